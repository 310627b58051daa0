"""Coordinated multi-agent goal assignment in the manner of Burgard et al. (2005), for the `coordinated` planner.

Per environment, every step:

1. one BFS per agent over the known free cells (all (environment, agent) pairs in parallel), the
   cells of the other agents blocked (`avoid_agents`) so that an agent does not plan through a
   teammate standing in its way; an agent boxed in by teammates plans through them instead;
2. two value layers per cell, in integer units (so that every backend and batch size makes the
   same choices): `unknown` = UNIT for an unknown cell with a known free 4-neighbour (the unknown
   side of a frontier), `stale` = stale_milli * min(age, stale_steps) / stale_steps for a known
   free cell, age = steps since it was last seen (tau / 0.3 scaled by the stale weight); once no
   agent can reach a frontier the stale weight is UNIT, so the team turns to re-searching the
   cells it has not seen for longest. Each layer's summed-area table is built once per
   environment, so any window sum costs four look-ups;
3. Burgard's greedy assignment: in each of N rounds every agent without a goal finds its best
   goal given the goals assigned so far, and the agent whose best goal has the largest utility
   takes it (ties to the lower index). The gain of a candidate goal cell is the
   stale value in the square window of Chebyshev radius `radius` around it, plus, if the cell is a
   frontier cell, the unknown value there (only a frontier cell is sure to reveal its unknown
   neighbours once reached); minus, for every goal already assigned, the value in
   the overlap of the two windows (Burgard's discount of what other robots will already cover).
   Utility = gain - beta * path length - rank_cost * (number of teammates nearer to the cell by
   path, MinPos-style, so that a frontier closer to a teammate is left to it) + a hysteresis bonus
   for the agent's previous goal (against dithering between goals of nearly equal utility).
   Candidates are the reached cells other than the agent's own with a positive gain, in BFS order,
   so ties go to the nearer cell. The agent takes the first action of a shortest path to its goal;
   with no candidate it moves at random (counter-based draw).

With stale_weight 0 (the default) the planner works frontiers first and stale cells once the map
is explored; a positive weight mixes re-search into the exploration. A step costs N BFS plus
O(N^3 * reached cells) look-ups per environment.

The planner's launches: `coordinated_search_start` (steps 1-2), the rounds of step 3 as
kernels/assignment.py runs them (one thread per agent, `coordinated_goal` scoring), `goal_steps`.
`assign_rounds` / `round_winner` are the same rounds in one thread per environment, the reference
the launches are tested against (tests/test_planners.py).
"""
import taichi as ti

from .common import FREE, I32_1, I32_2, I32_3, I8_3, U8_1, copied_in
from .paths import NEIGHBOURS, NO_CELL, bfs_search, first_step, is_frontier
from .sampling import random_action

UNIT = 1000             # value of one unknown frontier-side cell
# state columns
OWNER = 0               # episode index the row belongs to
GOAL = 1                # the agent's goal (cell row * W + col), NO_CELL none
REACHED = 2             # cells reached by this step's BFS
FRONTIER = 3            # nearest frontier cell of this step's BFS, NO_CELL none
ASSIGNED = 4            # 1 once the agent has its goal in this step's assignment
THROUGH = 5             # 1 once this step's BFS was redone through the teammates' cells
STATE_COLUMNS = 6


@ti.func
def cell_values(known: ti.template(), last_seen: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32, now: ti.i32,
                stale_steps: ti.i32, stale_milli: ti.i32) -> ti.math.ivec2:
    """(unknown value, stale value) of one cell: UNIT for an unknown cell next to a known free one,
    stale_milli * min(age, stale_steps) / stale_steps for a known free cell."""
    height = known.shape[1]
    width = known.shape[2]
    k = known[e, r, c]
    v = ti.math.ivec2(0, 0)
    if k == FREE:
        age = ti.min(now - last_seen[e, r, c], stale_steps)
        v[1] = (stale_milli * age) // stale_steps
    elif k < 0:
        for n in ti.static(range(4)):
            nr = r + NEIGHBOURS[n][0]
            nc = c + NEIGHBOURS[n][1]
            if 0 <= nr < height and 0 <= nc < width:
                if known[e, nr, nc] == FREE:
                    v[0] = UNIT
    return v


@ti.func
def box_sum(integral: ti.template(), e: ti.i32, base: ti.i32, stride: ti.i32, r0: ti.i32, c0: ti.i32, r1: ti.i32,
            c1: ti.i32) -> ti.i32:
    """Sum of one layer's values (the layer's table starts at `base`) in rows r0..r1, columns c0..c1
    (inclusive, already clamped to the grid)."""
    s = 0
    if r0 <= r1 and c0 <= c1:
        s = (integral[e, base + (r1 + 1) * stride + c1 + 1] - integral[e, base + r0 * stride + c1 + 1]
             - integral[e, base + (r1 + 1) * stride + c0] + integral[e, base + r0 * stride + c0])
    return s


@ti.func
def window_sum(integral: ti.template(), e: ti.i32, base: ti.i32, stride: ti.i32, height: ti.i32, width: ti.i32,
               r0: ti.i32, c0: ti.i32, r1: ti.i32, c1: ti.i32, radius: ti.i32) -> ti.i32:
    """Sum over the intersection of the windows of radius `radius` around (r0, c0) and (r1, c1)."""
    return box_sum(integral, e, base, stride, ti.max(ti.max(r0, r1) - radius, 0), ti.max(ti.max(c0, c1) - radius, 0),
                   ti.min(ti.min(r0, r1) + radius, height - 1), ti.min(ti.min(c0, c1) + radius, width - 1))


I64_3 = ti.types.vector(3, ti.i64)


@ti.func
def best_goal(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
              state: ti.template(), e: ti.i32, a: ti.i32, reached: ti.i32, previous: ti.i32,
              params: ti.math.ivec4) -> I64_3:
    """(cell, utility, 1): the reached cell (other than the agent's own) of largest utility with a positive
    gain, given the goals of the agents already assigned; NO_CELL if none. params = (radius,
    beta_milli, hysteresis_milli, rank_milli)."""
    radius = params[0]
    beta_milli = params[1]
    hysteresis_milli = params[2]
    rank_milli = params[3]
    height = known.shape[1]
    width = known.shape[2]
    stride = width + 1
    layer = (height + 1) * stride
    num_agents = state.shape[1]
    best = NO_CELL
    best_u = 0
    for i in range(1, reached):
        cell = queue[e, a, i]
        r = cell // width
        c = cell % width
        frontier = is_frontier(known, e, cell)
        gain = window_sum(integral, e, layer, stride, height, width, r, c, r, c, radius)
        if frontier:
            gain += window_sum(integral, e, 0, stride, height, width, r, c, r, c, radius)
        for b in range(num_agents):   # Burgard: what assigned agents' goals will cover is worth nothing
            g = state[e, b, GOAL]
            if state[e, b, ASSIGNED] and g >= 0 and gain > 0:
                gr = g // width
                gc = g % width
                gain -= window_sum(integral, e, layer, stride, height, width, r, c, gr, gc, radius)
                if frontier and is_frontier(known, e, g):
                    gain -= window_sum(integral, e, 0, stride, height, width, r, c, gr, gc, radius)
        if gain > 0:
            d = dist[e, a, cell]
            u = gain - beta_milli * d
            for b in range(num_agents):   # MinPos: teammates nearer to the cell
                db = dist[e, b, cell]
                if b != a and 0 <= db < d:
                    u -= rank_milli
            if cell == previous:
                u += hysteresis_milli
            if best < 0 or u > best_u:
                best = cell
                best_u = u
    return I64_3(ti.cast(best, ti.i64), ti.cast(best_u, ti.i64), ti.i64(1))


# ---------------------------------------------------------------- the steps kernels/belief_search.py shares
@ti.func
def search_from_agent(known: ti.template(), dist: ti.template(), queue: ti.template(), agent_pos: ti.template(),
                      state: ti.template(), episode: ti.template(), e: ti.i32, a: ti.i32,
                      avoid_agents: ti.i32) -> ti.math.ivec2:
    """Step 1 for one (environment, agent): a new episode clears the goal; the BFS from the agent, the
    teammates' cells blocked when avoid_agents. Returns bfs_search's (reached, nearest frontier)."""
    width = known.shape[2]
    if state[e, a, OWNER] != episode[e]:
        state[e, a, OWNER] = episode[e]
        state[e, a, GOAL] = NO_CELL
    src = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
    res = bfs_search(known, e, dist, queue, e, a, src, -1, 0, agent_pos, avoid_agents)
    state[e, a, REACHED] = res[0]
    state[e, a, THROUGH] = 0
    return ti.math.ivec2(res[0], res[1])


@ti.func
def search_through_teammates(known: ti.template(), dist: ti.template(), queue: ti.template(),
                             agent_pos: ti.template(), state: ti.template(), e: ti.i32, a: ti.i32) -> ti.i32:
    """An agent boxed in by teammates (a one-cell corridor) plans through them, they will move: its BFS
    again without blocking them (once per step, THROUGH). Returns the cells reached."""
    width = known.shape[2]
    src = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
    res = bfs_search(known, e, dist, queue, e, a, src, -1, 0, agent_pos, 0)
    state[e, a, REACHED] = res[0]
    state[e, a, THROUGH] = 1
    return res[0]


@ti.func
def keep_goal(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
              state: ti.template(), e: ti.i32, a: ti.i32, goal: ti.i32, params: ti.template(),
              extra: ti.template()) -> ti.i32:
    """The round winner takes the goal goal_of found (Burgard's choice)."""
    return goal


@ti.func
def assign_rounds(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
                  agent_pos: ti.template(), state: ti.template(), e: ti.i32, avoid_agents: ti.i32,
                  params: ti.template(), goal_of: ti.template(), choose: ti.template(), extra: ti.template()):
    """Burgard's greedy assignment for environment e in one thread: each of N rounds, of the agents whose
    ASSIGNED is 0 (the caller sets it; the agents already assigned keep their GOAL, which counts as a
    teammate's goal), the one whose best goal is best (round_winner) takes choose(known, dist, queue,
    integral, state, e, winner, goal, params, extra): the goal goal_of found or another (keep_goal:
    that one; kernels/lookahead.py re-scores the top k). goal_of(known, dist, queue, integral, state,
    e, a, reached, previous, params) -> (cell, utility numerator, denominator > 0) is the planner's
    utility of the agent's best goal given the goals assigned so far; utilities compare as fractions
    (cross products in 64 bits). An agent with no goal that teammates box in plans again through them."""
    for _ in range(agent_pos.shape[1]):
        win = round_winner(known, dist, queue, integral, agent_pos, state, e, avoid_agents, params, goal_of)
        pick = ti.cast(win[0], ti.i32)
        pick_goal = ti.cast(win[1], ti.i32)
        if pick >= 0:
            if pick_goal >= 0:
                pick_goal = choose(known, dist, queue, integral, state, e, pick, pick_goal, params, extra)
            state[e, pick, GOAL] = pick_goal
            state[e, pick, ASSIGNED] = 1


I64_4 = ti.types.vector(4, ti.i64)


@ti.func
def better_goal(goal: ti.i64, num: ti.i64, den: ti.i64, pick: ti.i32, pick_goal: ti.i64, pick_num: ti.i64,
                pick_den: ti.i64) -> ti.i32:
    """round_winner's order: any agent beats none; a goal beats no goal; a larger utility (exact cross
    product) beats a smaller one; ties keep the earlier agent."""
    return pick < 0 or (goal >= 0 and (pick_goal < 0 or num * pick_den > pick_num * den))


@ti.func
def round_winner(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
                 agent_pos: ti.template(), state: ti.template(), e: ti.i32, avoid_agents: ti.i32,
                 params: ti.template(), goal_of: ti.template()) -> I64_4:
    """One round of the assignment: (agent, its goal, utility numerator, denominator) of the agent without
    a goal (ASSIGNED 0) whose best goal is best (ties to the lower index; an agent whose goal_of finds
    none loses to any with a goal and, boxed in by teammates, plans again through them); agent -1 when
    every agent is assigned. Writes nothing but the re-planned BFS."""
    num_agents = agent_pos.shape[1]
    pick = -1
    pick_goal = NO_CELL
    pick_num = ti.i64(0)
    pick_den = ti.i64(1)
    for a in range(num_agents):
        if not state[e, a, ASSIGNED]:
            res = goal_of(known, dist, queue, integral, state, e, a, state[e, a, REACHED], state[e, a, GOAL],
                          params)
            if res[0] < 0 and avoid_agents and not state[e, a, THROUGH]:
                reached = search_through_teammates(known, dist, queue, agent_pos, state, e, a)
                res = goal_of(known, dist, queue, integral, state, e, a, reached, state[e, a, GOAL], params)
            goal = ti.cast(res[0], ti.i32)
            num = res[1]
            den = res[2]
            if better_goal(ti.cast(goal, ti.i64), num, den, pick, ti.cast(pick_goal, ti.i64), pick_num, pick_den):
                pick = a
                pick_goal = goal
                pick_num = num
                pick_den = den
    return I64_4(ti.cast(pick, ti.i64), ti.cast(pick_goal, ti.i64), pick_num, pick_den)


@ti.func
def step_towards_goals(known: ti.template(), dist: ti.template(), agent_pos: ti.template(), state: ti.template(),
                       actions: ti.template(), seed: ti.u32, episode: ti.template(), now: ti.i32, e: ti.i32):
    """Every agent of environment e takes the first action of a shortest path (this step's BFS) to its
    goal, or a random one (counter-based draw) without a goal."""
    height = known.shape[1]
    width = known.shape[2]
    for a in range(agent_pos.shape[1]):
        src = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
        act = first_step(dist, e, a, width, height, src, state[e, a, GOAL])
        if act < 0:
            act = random_action(seed, episode[e], now, a)
        actions[e, a] = act


@ti.kernel
def coordinated_search_start(known: I8_3, last_seen: I32_3, step: I32_1, episode: I32_1, agent_pos: I32_3,
                             active: U8_1, dist: I32_3, queue: I32_3, integral: I32_2, state: I32_3,
                             stale_steps: ti.i32, stale_milli: ti.i32, avoid_agents: ti.i32):
    """Steps 1-2 for every active environment (see the module docstring), every agent unassigned; the
    assignment's rounds follow (kernels/assignment.py), then `goal_steps`.

    integral: (E, 2 * (H+1) * (W+1)) scratch for the two summed-area tables (unknown, stale)."""
    height = known.shape[1]
    width = known.shape[2]
    stride = width + 1
    layer = (height + 1) * stride
    num_agents = agent_pos.shape[1]
    for e, a in ti.ndrange(agent_pos.shape[0], num_agents):   # the BFS of every (environment, agent)
        if active[e]:
            res = search_from_agent(known, dist, queue, agent_pos, state, episode, e, a, avoid_agents)
            state[e, a, FRONTIER] = res[1]
            state[e, a, ASSIGNED] = 0
    for e in range(agent_pos.shape[0]):
        if active[e]:
            now = step[e]
            explored = 1
            for a in range(num_agents):
                if state[e, a, FRONTIER] >= 0:
                    explored = 0
            weight = UNIT if explored else stale_milli
            for c in range(stride):
                integral[e, c] = 0
                integral[e, layer + c] = 0
            for r in range(height):
                integral[e, (r + 1) * stride] = 0
                integral[e, layer + (r + 1) * stride] = 0
                row = ti.math.ivec2(0, 0)
                for c in range(width):
                    row += cell_values(known, last_seen, e, r, c, now, stale_steps, weight)
                    at = (r + 1) * stride + c + 1
                    integral[e, at] = integral[e, at - stride] + row[0]
                    integral[e, layer + at] = integral[e, layer + at - stride] + row[1]


@ti.func
def coordinated_goal(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
                     state: ti.template(), e: ti.i32, a: ti.i32, reached: ti.i32, previous: ti.i32,
                     params: ti.template()) -> I64_3:
    """best_goal with the distance cost of this step: the stale one once no agent's BFS reached a
    frontier (step 2; a search through teammates leaves FRONTIER as the first BFS found it).
    params = (radius, beta_milli, hysteresis_milli, rank_milli, stale_beta_milli)."""
    explored = 1
    for b in range(state.shape[1]):
        if state[e, b, FRONTIER] >= 0:
            explored = 0
    cost = params[4] if explored else params[1]
    return best_goal(known, dist, queue, integral, state, e, a, reached, previous,
                     ti.math.ivec4(params[0], cost, params[2], params[3]))


@ti.kernel
def goal_steps(known: I8_3, step: I32_1, episode: I32_1, agent_pos: I32_3, active: U8_1, dist: I32_3, state: I32_3,
               actions: I32_2, seed: ti.u32):
    """The last step of a goal-assigning planner: actions[e, a] of every active environment (the first
    action of a shortest path to its goal, random without one)."""
    copied_in(actions)   # written for the active environments only, never read
    for e in range(actions.shape[0]):
        if active[e]:
            step_towards_goals(known, dist, agent_pos, state, actions, seed, episode, step[e], e)
