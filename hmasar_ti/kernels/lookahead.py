"""The `belief_lookahead` planner: the `belief` planner (kernels/belief_search.py) whose agents re-score
their top k goals by a short rollout.

Every step, as `belief` (kernels/belief_search.belief_search_start, the rounds of
kernels/assignment.py): the BFS of every agent, the value tables, Burgard's greedy assignment in N
rounds, each round won by the agent whose goal of largest utility is best. The winner then takes
(`rollout_choice`, the rounds' choice), instead of that goal, the best of its `k` goals of largest
utility (the same utility, given the goals assigned so far; ties to the earlier cell in BFS order, so
the first is `belief`'s goal) after a rollout of `steps` steps adds to each what the agent would find
on the way:

* the rollout walks the agent along its shortest path to the candidate (the path `belief` walks:
  from the goal back, each time to the first neighbour one step nearer) for min(steps, path
  length) steps. At each step it sees the cells within Euclidean distance `radius` whose line of
  sight the known map shows free (an unknown cell on the line blocks it: kernels/belief.seen_from);
  the belief mass on the cells it sees that it did not see from the cell before, outside the
  goal's window (which the gain already counts), is found on the way (on unknown cells
  x unknown_milli / 1000, as the gain weighs the mass behind a frontier). The belief is held
  fixed over the rollout (no diffusion) and teammates' views are not modelled;
* score = (gain + mass found on the way) x the utility's hysteresis and rank factor / (path length
  + offset): `belief`'s expected targets found per step of travel, counting the targets met
  before the goal. The largest score wins, ties to the larger utility.

With k = 1 or steps = 0 the score is the utility and the planner is `belief` exactly.

All sums are integers (MASS_UNIT per expected target), so every backend and batch size make the
same choices. A rollout costs one walk back along the candidate's path and, per step of the walk,
two line-of-sight checks for each cell of the (2 radius + 1)^2 window.
"""
import taichi as ti

from .belief import seen_from
from .belief_search import MASS_UNIT, goal_gain, goal_utility
from .common import FREE, WALL
from .coordination import GOAL, REACHED
from .paths import NO_CELL, step_back

MAX_K = 8                               # the most candidates a rollout scores (planner.lookahead_k)
I64_K = ti.types.vector(MAX_K, ti.i64)


@ti.func
def view_mass(known: ti.template(), belief: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32, pr: ti.i32, pc: ti.i32,
              gr: ti.i32, gc: ti.i32, radius: ti.i32, unknown_milli: ti.i32) -> ti.i64:
    """The belief mass (MASS_UNIT) on the cells the known map shows visible from (r, c) at `radius` but not
    from (pr, pc), outside the goal (gr, gc)'s window: on known free cells whole, on unknown cells x
    unknown_milli / 1000."""
    height = known.shape[1]
    width = known.shape[2]
    total = ti.i64(0)
    for y in range(ti.max(r - radius, 0), ti.min(r + radius + 1, height)):
        for x in range(ti.max(c - radius, 0), ti.min(c + radius + 1, width)):
            k = known[e, y, x]
            if k != WALL and belief[e, y, x] > 0.0 and (ti.abs(y - gr) > radius or ti.abs(x - gc) > radius):
                if seen_from(known, r, c, e, y, x, radius) and not seen_from(known, pr, pc, e, y, x, radius):
                    mass = ti.cast(belief[e, y, x] * MASS_UNIT + 0.5, ti.i64)
                    if k != FREE:
                        mass = (mass * unknown_milli) // 1000
                    total += mass
    return total


@ti.func
def rollout_mass(known: ti.template(), belief: ti.template(), dist: ti.template(), e: ti.i32, a: ti.i32,
                 goal: ti.i32, steps: ti.i32, radius: ti.i32, unknown_milli: ti.i32) -> ti.i64:
    """The belief mass coming into the agent's view outside the goal's window over the first
    min(steps, path length) steps of its path to `goal` (module docstring), walked back from the goal."""
    height = known.shape[1]
    width = known.shape[2]
    d = dist[e, a, goal]
    m = ti.min(steps, d)
    total = ti.i64(0)
    cur = goal
    while d > 0:
        nxt = step_back(dist, e, a, width, height, cur, d)
        if d <= m:
            total += view_mass(known, belief, e, cur // width, cur % width, nxt // width, nxt % width, goal // width,
                               goal % width, radius, unknown_milli)
        cur = nxt
        d -= 1
    return total


@ti.func
def rollout_goal(known: ti.template(), belief: ti.template(), dist: ti.template(), queue: ti.template(),
                 integral: ti.template(), state: ti.template(), e: ti.i32, a: ti.i32, reached: ti.i32,
                 previous: ti.i32, params: ti.template(), rollout_params: ti.template()) -> ti.i32:
    """The agent's goal: its top-k goals by belief_search's utility, re-scored by the rollout (module
    docstring); NO_CELL if none."""
    k = rollout_params[0]
    steps = rollout_params[1]
    unknown_milli = rollout_params[2]
    num_agents = state.shape[1]
    cells = I64_K([NO_CELL] * MAX_K)
    nums = I64_K([0] * MAX_K)
    dens = I64_K([1] * MAX_K)
    factors = I64_K([0] * MAX_K)
    for i in range(1, reached):
        cell = queue[e, a, i]
        gain = goal_gain(known, integral, state, e, cell, params[0])
        if gain > 0:
            u = goal_utility(dist, e, a, cell, gain, previous, num_agents, params)
            x_cell = ti.cast(cell, ti.i64)
            x_num = u[0]
            x_den = u[1]
            x_factor = u[2]
            if x_num > 0:
                # insert into the sorted top k (a strictly larger utility moves ahead: ties keep BFS order)
                moving = 0   # once x is in, every later entry moves one slot down
                for s in ti.static(range(MAX_K)):
                    if s < k and x_cell >= 0 and (moving or cells[s] < 0 or x_num * dens[s] > nums[s] * x_den):
                        moving = 1
                        t_cell, t_num, t_den, t_factor = cells[s], nums[s], dens[s], factors[s]
                        cells[s], nums[s], dens[s], factors[s] = x_cell, x_num, x_den, x_factor
                        x_cell, x_num, x_den, x_factor = t_cell, t_num, t_den, t_factor
    best = 0
    if steps > 0 and k > 1:
        best_num = ti.i64(-1)   # the first candidate always beats it
        best_den = ti.i64(1)
        for s in ti.static(range(MAX_K)):
            if s < k and cells[s] >= 0:
                mass = rollout_mass(known, belief, dist, e, a, ti.cast(cells[s], ti.i32), steps, params[0],
                                    unknown_milli)
                num = nums[s] + mass * factors[s]
                if num * best_den > best_num * dens[s]:
                    best_num = num
                    best_den = dens[s]
                    best = s
    out = cells[0]
    for s in ti.static(range(MAX_K)):
        if s == best:
            out = cells[s]
    return ti.cast(out, ti.i32)


@ti.func
def rollout_choice(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
                   state: ti.template(), e: ti.i32, a: ti.i32, goal: ti.i32, params: ti.template(),
                   extra: ti.template()) -> ti.i32:
    """The round winner's goal (the `choose` of kernels/assignment.round_take and coordination.assign_rounds):
    `rollout_goal` among its top k; extra = (belief, (k, steps, unknown_milli))."""
    return rollout_goal(known, extra[0], dist, queue, integral, state, e, a, state[e, a, REACHED],
                        state[e, a, GOAL], params, extra[1])
