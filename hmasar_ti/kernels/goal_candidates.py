"""Candidate goals and their features for the goal-level policy (`hct_goal`, hmasar_ti/policies/goal.py).

The policy decides as the `belief` planner does (kernels/belief_search.py), round by round, and leaves
each round's choice of goal to a network:

1. `belief_search.belief_search_start`: the BFS of every agent (teammates blocked where avoid_agents),
   the belief's summed-area tables, every agent unassigned: belief's steps 1-2;
2. N rounds, each as launches: the round's agent is Burgard's winner under belief's utility (the
   unassigned agent whose best goal is best: kernels/assignment.py's round_scores, round_through and
   round_select, as `belief` assigns); `round_candidates` gives it slot 0, that best goal, and its
   utility of every cell its search reached; `round_slot`, once per slot 1..C-1, the reached cell of
   next largest utility more than `separation` cells (Chebyshev) from every earlier candidate, so
   that the slots are distinct places rather than the neighbours of one peak; `round_features` the
   FEATURES numbers (below) of every candidate. Then the network chooses, and `goal_commit` gives
   the agent that candidate; the next round's gains discount it as an assigned teammate's goal;
3. `coordination.goal_steps`: every agent takes the first action of a shortest path to its goal
   (random without one), as `belief`.

Choosing slot 0 in every round is `belief` exactly: the same winners, the same goals, the same moves.
The features need nothing an agent does not observe (the known map, the team's belief, the step, the
targets found so far); the belief itself is told beta's spawn moment, as the `belief` planner is.
"""
import taichi as ti

from .belief_search import BEHIND, MASS_UNIT, OPEN, SEEN, gain_parts, goal_utility
from .common import F32_3, FREE, I32_1, I32_2, I32_3, I8_3, U8_1, U8_2, copied_in
from .coordination import ASSIGNED, GOAL, REACHED
from .paths import NO_CELL, is_frontier

MAX_CANDIDATES = 16     # the most candidates per decision (goal.candidates)
I64_1 = ti.types.ndarray(dtype=ti.i64, ndim=1)
I64_2 = ti.types.ndarray(dtype=ti.i64, ndim=2)

# feature columns of a candidate
F_PRIOR = 0       # ln(utility / utility of slot 0), <= 0: the planner's own score (0 for slot 0); see log_prior
F_DIST = 1        # path length from the agent / map size
F_TEAM_DIST = 2   # path length from the nearest teammate that reaches it / map size (2 when none does)
F_SEEN = 3        # belief mass in the goal's window after the assigned goals' discount, in expected targets
F_BEHIND = 4      # at a frontier goal: the weighted mass on unknown cells in the window, in expected targets
F_OPEN = 5        # at a frontier goal: the share of the window's cells that are unknown beside a known free one
F_FRONTIER = 6    # 1 at a frontier cell
F_AGE = 7         # steps since the goal cell was last seen / env.stale_steps, at most 1
F_GOAL_GAP = 8    # Chebyshev distance to the nearest goal already assigned / map size (1 when none is)
F_PREVIOUS = 9    # 1 at the agent's goal of the previous step
F_NEARER = 10     # teammates nearer to it by path / (N - 1)
F_ROUND = 11      # this round's index / N (how many teammates have chosen)
F_TIME = 12       # step / env.max_steps
F_FOUND = 13      # targets found so far / env.num_targets
FEATURES = 14


@ti.func
def chebyshev(a: ti.i32, b: ti.i32, width: ti.i32) -> ti.i32:
    return ti.max(ti.abs(a // width - b // width), ti.abs(a % width - b % width))


@ti.kernel
def round_candidates(known: I8_3, active: U8_1, dist: I32_3, queue: I32_3, integral: I32_2, state: I32_3,
                     winner: I64_2, round_agent: I32_1, cand: I32_2, feats: F32_3, util_num: I64_2, util_den: I64_2,
                     excluded: U8_2, radius: ti.i32, offset: ti.i32, hysteresis_milli: ti.i32, rank_milli: ti.i32):
    """The round's agent of every active environment (round_agent[e], -1 once all are assigned) from the
    rounds' winner (assignment.round_select), its slot 0 (the winner's best goal), every other slot
    NO_CELL and every feature 0; then, one thread per (environment, cell), the agent's utility of every
    cell its search reached (util_num / util_den in BFS order, 0 / 1 where the gain is not positive)
    and excluded[e, i] = 0 for the slots' picks (`round_slot`)."""
    num_agents = state.shape[1]
    params = ti.math.ivec4(radius, offset, hysteresis_milli, rank_milli)
    # written for the active environments (the utilities for the cells reached) only, never read
    copied_in(round_agent)
    copied_in(cand)
    copied_in(feats)
    copied_in(util_num)
    copied_in(util_den)
    copied_in(excluded)
    for e, s in cand:
        if active[e]:
            cand[e, s] = NO_CELL
            for f in ti.static(range(FEATURES)):
                feats[e, s, f] = 0.0
            if s == 0:
                a = ti.cast(winner[e, 0], ti.i32)
                round_agent[e] = a
                if a >= 0 and winner[e, 1] >= 0:
                    cand[e, 0] = ti.cast(winner[e, 1], ti.i32)
    for e, i in util_num:
        if active[e] and winner[e, 0] >= 0 and winner[e, 1] >= 0:
            a = ti.cast(winner[e, 0], ti.i32)
            if 1 <= i < state[e, a, REACHED]:
                cell = queue[e, a, i]
                gain = gain_parts(known, integral, state, e, cell, radius).sum()
                util_num[e, i] = 0
                util_den[e, i] = 1
                excluded[e, i] = ti.u8(0)
                if gain > 0:
                    u = goal_utility(dist, e, a, cell, gain, state[e, a, GOAL], num_agents, params)
                    util_num[e, i] = u[0]
                    util_den[e, i] = u[1]


@ti.kernel
def round_slot(known: I8_3, active: U8_1, queue: I32_3, state: I32_3, round_agent: I32_1, cand: I32_2,
               util_num: I64_2, util_den: I64_2, excluded: U8_2, slot: ti.i32, separation: ti.i32):
    """Candidate `slot` (>= 1) of every active environment's round agent: of the reached cells of positive
    utility, the one of largest utility (exact cross products; ties to the earlier cell in BFS order)
    more than `separation` cells (Chebyshev) from every earlier slot. The cells within `separation` of
    slot - 1 join the excluded ones here, so every slot scans the reached cells once."""
    width = known.shape[2]
    for e in range(cand.shape[0]):
        if active[e] and round_agent[e] >= 0 and cand[e, slot - 1] >= 0:
            a = round_agent[e]
            last = cand[e, slot - 1]
            best = -1
            for i in range(1, state[e, a, REACHED]):
                if util_num[e, i] > 0 and not excluded[e, i]:
                    if chebyshev(queue[e, a, i], last, width) <= separation:
                        excluded[e, i] = ti.u8(1)
                    elif best < 0 or util_num[e, i] * util_den[e, best] > util_num[e, best] * util_den[e, i]:
                        best = i
            if best >= 0:
                cand[e, slot] = queue[e, a, best]


@ti.kernel
def round_features(known: I8_3, last_seen: I32_3, step: I32_1, found: I32_1, active: U8_1, dist: I32_3,
                   integral: I32_2, state: I32_3, winner: I64_2, round_agent: I32_1, cand: I32_2, feats: F32_3,
                   round_index: ti.i32, radius: ti.i32, offset: ti.i32, hysteresis_milli: ti.i32,
                   rank_milli: ti.i32, explore_mass: ti.i32, stale_steps: ti.i32, max_steps: ti.i32,
                   num_targets: ti.i32):
    """feats[e, s, :FEATURES] of every filled slot, one thread per (environment, slot); F_PRIOR holds the
    utility ratio, whose logarithm the caller takes (`log_prior`)."""
    height = known.shape[1]
    width = known.shape[2]
    num_agents = state.shape[1]
    params = ti.math.ivec4(radius, offset, hysteresis_milli, rank_milli)
    window = ti.cast((2 * radius + 1) * (2 * radius + 1), ti.f32)
    copied_in(feats)   # written for the filled slots only, never read
    for e, s in cand:
        if active[e] and round_agent[e] >= 0 and cand[e, s] >= 0:
            a = round_agent[e]
            cell = cand[e, s]
            previous = state[e, a, GOAL]
            top = winner[e, 2] / ti.cast(winner[e, 3], ti.f64)   # slot 0's utility
            now = step[e]
            parts = gain_parts(known, integral, state, e, cell, radius)
            u = goal_utility(dist, e, a, cell, parts.sum(), previous, num_agents, params)
            ratio = 1.0
            if s > 0:
                ratio = ti.min(ti.cast((u[0] / ti.cast(u[1], ti.f64)) / top, ti.f32), 1.0)
            d = dist[e, a, cell]
            team = -1
            nearer = 0
            gap = height
            for b in range(num_agents):
                if b != a:
                    db = dist[e, b, cell]
                    if db >= 0 and (team < 0 or db < team):
                        team = db
                    if 0 <= db < d:
                        nearer += 1
                    g = state[e, b, GOAL]
                    if state[e, b, ASSIGNED] and g >= 0:
                        gap = ti.min(gap, chebyshev(cell, g, width))
            r = cell // width
            c = cell % width
            age = stale_steps
            if known[e, r, c] == FREE and last_seen[e, r, c] >= 0:
                age = ti.min(now - last_seen[e, r, c], stale_steps)
            feats[e, s, F_PRIOR] = ratio
            feats[e, s, F_DIST] = d / height
            feats[e, s, F_TEAM_DIST] = 2.0 if team < 0 else team / height
            feats[e, s, F_SEEN] = parts[SEEN] / MASS_UNIT
            feats[e, s, F_BEHIND] = parts[BEHIND] / MASS_UNIT
            feats[e, s, F_OPEN] = parts[OPEN] / ti.max(explore_mass, 1) / window
            feats[e, s, F_FRONTIER] = ti.cast(is_frontier(known, e, cell), ti.f32)
            feats[e, s, F_AGE] = age / stale_steps
            feats[e, s, F_GOAL_GAP] = ti.min(gap / height, 1.0)
            feats[e, s, F_PREVIOUS] = 1.0 if cell == previous else 0.0
            feats[e, s, F_NEARER] = nearer / ti.max(num_agents - 1, 1)
            feats[e, s, F_ROUND] = round_index / num_agents
            feats[e, s, F_TIME] = now / max_steps
            feats[e, s, F_FOUND] = found[e] / num_targets


@ti.kernel
def goal_commit(active: U8_1, state: I32_3, round_agent: I32_1, cand: I32_2, choice: I64_1):
    """The round agent of every active environment takes candidate choice[e] as its goal (NO_CELL in an
    unused slot: it moves at random) and counts as assigned."""
    copied_in(state)   # written for the round agents only, never read
    for e in range(round_agent.shape[0]):
        a = round_agent[e]
        if active[e] and a >= 0:
            state[e, a, GOAL] = cand[e, ti.cast(choice[e], ti.i32)]
            state[e, a, ASSIGNED] = 1
