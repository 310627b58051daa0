"""Belief-guided goal assignment for the `belief` planner: expected targets found per step of travel.

Per environment, every step (the belief of kernels/belief.py moves every step, so the plan is
redone every step; a hysteresis factor keeps an agent on its goal against near ties):

1. one BFS per agent over the known free cells, teammates' cells blocked (`avoid_agents`; through
   them where that leaves an agent with no goal), as in kernels/coordination.py;
2. three value layers per cell in integer units (MASS_UNIT = one expected target, so every backend
   and batch size makes the same choices), each with its summed-area table:
   `seen` = the belief on a known free cell, `behind` = unknown_milli / 1000 x the belief on an
   unknown cell (the mass of the unknown area behind a frontier), `open` = explore_mass for an
   unknown cell with a known free 4-neighbour (the frontier side; what drives exploration while
   there is no belief, in beta before the targets spawn);
3. a greedy coordinated assignment in N rounds (Burgard's order: the agent whose best goal is best
   takes it): the gain of a goal cell g is the `seen` mass in the square window of Chebyshev radius
   `radius` around g (what an agent standing at g would see), plus, if g is a frontier cell, the
   `behind` and `open` values in that window; minus what the windows of the goals already assigned
   cover of it, so that two agents do not chase the same mass. Utility = gain x (1 + hysteresis for
   the previous goal) x (1 - rank per teammate nearer to g by path) / (path length + offset): the
   expected targets found per step of travel. Candidates are the reached cells other than the
   agent's own with a positive gain, in BFS order (ties to the nearer cell); the comparison is an
   exact 64-bit cross-multiplication. With no candidate the agent moves at random.
"""
import taichi as ti

from .common import F32_3, FREE, I32_1, I32_2, I32_3, I8_3, U8_1
# the state columns and steps 1 and 4 are coordination's (FRONTIER is unused here), the rounds of step 3
# kernels/assignment.py's; this module brings the tables and the utility
from .coordination import ASSIGNED, GOAL, I64_3, STATE_COLUMNS, search_from_agent, window_sum  # noqa: F401
from .paths import NEIGHBOURS, NO_CELL, is_frontier

MASS_UNIT = 1_000_000   # integer units of one expected target
LAYERS = 3
SEEN = 0                # layer order in the `integral` scratch
BEHIND = 1
OPEN = 2


@ti.func
def layer_values(known: ti.template(), belief: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32,
                 unknown_milli: ti.i32, explore_mass: ti.i32) -> ti.math.ivec3:
    height = known.shape[1]
    width = known.shape[2]
    k = known[e, r, c]
    v = ti.math.ivec3(0, 0, 0)
    mass = ti.cast(belief[e, r, c] * MASS_UNIT + 0.5, ti.i32)
    if k == FREE:
        v[SEEN] = mass
    elif k < 0:
        v[BEHIND] = ti.cast((ti.cast(mass, ti.i64) * unknown_milli) // 1000, ti.i32)
        for n in ti.static(range(4)):
            nr = r + NEIGHBOURS[n][0]
            nc = c + NEIGHBOURS[n][1]
            if 0 <= nr < height and 0 <= nc < width:
                if known[e, nr, nc] == FREE:
                    v[OPEN] = explore_mass
    return v


@ti.func
def belief_tables(known: ti.template(), belief: ti.template(), integral: ti.template(), e: ti.i32,
                  unknown_milli: ti.i32, explore_mass: ti.i32):
    """Step 2 for environment e: the summed-area tables of the LAYERS value layers."""
    height = known.shape[1]
    width = known.shape[2]
    stride = width + 1
    layer = (height + 1) * stride
    for c in range(stride):
        for L in ti.static(range(LAYERS)):
            integral[e, L * layer + c] = 0
    for r in range(height):
        for L in ti.static(range(LAYERS)):
            integral[e, L * layer + (r + 1) * stride] = 0
        row = ti.math.ivec3(0, 0, 0)
        for c in range(width):
            row += layer_values(known, belief, e, r, c, unknown_milli, explore_mass)
            at = (r + 1) * stride + c + 1
            for L in ti.static(range(LAYERS)):
                integral[e, L * layer + at] = integral[e, L * layer + at - stride] + row[L]


@ti.func
def gain_parts(known: ti.template(), integral: ti.template(), state: ti.template(), e: ti.i32, cell: ti.i32,
               radius: ti.i32) -> ti.math.ivec3:
    """The (seen, behind, open) parts of the gain of `cell` given the goals already assigned (module
    docstring, step 3; behind and open count at frontier cells only). A teammate's goal is discounted
    while the gain so far is positive."""
    height = known.shape[1]
    width = known.shape[2]
    stride = width + 1
    layer = (height + 1) * stride
    r = cell // width
    c = cell % width
    frontier = is_frontier(known, e, cell)
    parts = ti.math.ivec3(window_sum(integral, e, SEEN * layer, stride, height, width, r, c, r, c, radius), 0, 0)
    if frontier:
        parts[BEHIND] = window_sum(integral, e, BEHIND * layer, stride, height, width, r, c, r, c, radius)
        parts[OPEN] = window_sum(integral, e, OPEN * layer, stride, height, width, r, c, r, c, radius)
    for b in range(state.shape[1]):
        g = state[e, b, GOAL]
        if state[e, b, ASSIGNED] and g >= 0 and parts.sum() > 0:
            gr = g // width
            gc = g % width
            parts[SEEN] -= window_sum(integral, e, SEEN * layer, stride, height, width, r, c, gr, gc, radius)
            if frontier and is_frontier(known, e, g):
                parts[BEHIND] -= window_sum(integral, e, BEHIND * layer, stride, height, width, r, c, gr, gc, radius)
                parts[OPEN] -= window_sum(integral, e, OPEN * layer, stride, height, width, r, c, gr, gc, radius)
    return parts


@ti.func
def goal_gain(known: ti.template(), integral: ti.template(), state: ti.template(), e: ti.i32, cell: ti.i32,
              radius: ti.i32) -> ti.i32:
    """The gain of `cell` given the goals already assigned (module docstring, step 3)."""
    return gain_parts(known, integral, state, e, cell, radius).sum()


@ti.func
def goal_utility(dist: ti.template(), e: ti.i32, a: ti.i32, cell: ti.i32, gain: ti.i32, previous: ti.i32,
                 num_agents: ti.i32, params: ti.template()) -> I64_3:
    """(numerator, denominator, factor) of the utility of `cell` with `gain` for agent a (module docstring,
    step 3): numerator = gain x factor, factor = 1000 (+ hysteresis for the previous goal, - rank per
    teammate nearer by path, at least 0), denominator = path length + offset.
    params = (radius, offset, hysteresis_milli, rank_milli).

    The numerator is below 2^31 x 2^12, the denominator below 2^17, so cross products fit in 64 bits."""
    d = dist[e, a, cell]
    factor = 1000
    if cell == previous:
        factor += params[2]
    for b in range(num_agents):   # MinPos: teammates nearer to the cell
        db = dist[e, b, cell]
        if b != a and 0 <= db < d:
            factor -= params[3]
    factor = ti.max(factor, 0)
    return I64_3(ti.cast(gain, ti.i64) * ti.cast(factor, ti.i64), ti.cast(d + params[1], ti.i64),
                 ti.cast(factor, ti.i64))


@ti.func
def best_goal(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
              state: ti.template(), e: ti.i32, a: ti.i32, reached: ti.i32, previous: ti.i32,
              params: ti.template()) -> I64_3:
    """(cell, utility numerator, utility denominator) of the agent's best goal (goal_utility); NO_CELL if
    none. params = (radius, offset, hysteresis_milli, rank_milli)."""
    num_agents = state.shape[1]
    best = NO_CELL
    best_num = ti.i64(0)
    best_den = ti.i64(1)
    for i in range(1, reached):
        cell = queue[e, a, i]
        gain = goal_gain(known, integral, state, e, cell, params[0])
        if gain > 0:
            u = goal_utility(dist, e, a, cell, gain, previous, num_agents, params)
            if u[0] > 0 and (best < 0 or u[0] * best_den > best_num * u[1]):
                best = cell
                best_num = u[0]
                best_den = u[1]
    return I64_3(ti.cast(best, ti.i64), best_num, best_den)


@ti.kernel
def belief_search_start(known: I8_3, belief: F32_3, episode: I32_1, agent_pos: I32_3, active: U8_1, dist: I32_3,
                        queue: I32_3, integral: I32_2, state: I32_3, unknown_milli: ti.i32, explore_mass: ti.i32,
                        avoid_agents: ti.i32):
    """Step 1 for every active environment (state's GOAL keeps the previous step's goal: the hysteresis)."""
    for e, a in ti.ndrange(agent_pos.shape[0], agent_pos.shape[1]):
        if active[e]:
            search_from_agent(known, dist, queue, agent_pos, state, episode, e, a, avoid_agents)
            state[e, a, ASSIGNED] = 0
    for e in range(agent_pos.shape[0]):
        if active[e]:
            belief_tables(known, belief, integral, e, unknown_milli, explore_mass)
