"""Candidate goals and their features for the goal-level policy (`hct_goal`, hmasar_ti/policies/goal.py).

The policy decides as the `belief` planner does (kernels/belief_search.py), round by round, and leaves
each round's choice of goal to a network:

1. `belief_search.belief_search_start`: the BFS of every agent (teammates blocked where avoid_agents),
   the belief's summed-area tables, every agent unassigned: belief's steps 1-2;
2. N times `goal_round`, then the network, then `goal_commit`. The round's agent is Burgard's
   winner under belief's utility (the unassigned agent whose best goal is best, kernels/coordination.
   round_winner). Its candidates: slot 0 that best goal; slots 1..C-1 the reached cells of next
   largest utility, each more than `separation` cells (Chebyshev) from every earlier candidate, so
   that the slots are distinct places rather than the neighbours of one peak. Every candidate gets
   FEATURES numbers (below). `goal_commit` gives the agent the candidate the network chose; the
   next round's gains discount it as an assigned teammate's goal;
3. `coordination.goal_steps`: every agent takes the first action of a shortest path to its goal
   (random without one), as `belief`.

Choosing slot 0 in every round is `belief` exactly: the same winners, the same goals, the same moves.
The features need nothing an agent does not observe (the known map, the team's belief, the step, the
targets found so far); the belief itself is told beta's spawn moment, as the `belief` planner is.
"""
import taichi as ti

from .belief_search import BEHIND, MASS_UNIT, OPEN, SEEN, belief_tables, best_goal, gain_parts, goal_utility
from .common import F32_3, FREE, I32_1, I32_2, I32_3, I8_3, U8_1, copied_in
from .coordination import ASSIGNED, GOAL, REACHED, round_winner
from .paths import NO_CELL, is_frontier

MAX_CANDIDATES = 16     # the most candidates per decision (goal.candidates)
I64_1 = ti.types.ndarray(dtype=ti.i64, ndim=1)
I64_2 = ti.types.ndarray(dtype=ti.i64, ndim=2)

# feature columns of a candidate
F_PRIOR = 0       # ln(utility / utility of slot 0), <= 0: the planner's own score (0 for slot 0)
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
def goal_round(known: I8_3, last_seen: I32_3, step: I32_1, found: I32_1, agent_pos: I32_3, active: U8_1,
               dist: I32_3, queue: I32_3, integral: I32_2, state: I32_3, util_num: I64_2, util_den: I64_2,
               round_agent: I32_1, cand: I32_2, feats: F32_3, round_index: ti.i32, radius: ti.i32, offset: ti.i32,
               hysteresis_milli: ti.i32, rank_milli: ti.i32, avoid_agents: ti.i32, explore_mass: ti.i32,
               separation: ti.i32, stale_steps: ti.i32, max_steps: ti.i32, num_targets: ti.i32):
    """Step 2's round for every active environment: round_agent[e] (-1 once all are assigned), its
    candidates cand[e, :C] (NO_CELL in unused slots) and their features feats[e, :C, :FEATURES].

    util_num, util_den: (E, H * W) scratch, the round agent's utility of each reached cell in BFS order."""
    height = known.shape[1]
    width = known.shape[2]
    num_agents = agent_pos.shape[1]
    slots = cand.shape[1]
    params = ti.math.ivec4(radius, offset, hysteresis_milli, rank_milli)
    window = ti.cast((2 * radius + 1) * (2 * radius + 1), ti.f32)
    copied_in(round_agent)   # written for the active environments only, never read
    copied_in(feats)
    for e in range(agent_pos.shape[0]):
        if active[e]:
            for s in range(slots):
                cand[e, s] = NO_CELL
                for f in ti.static(range(FEATURES)):
                    feats[e, s, f] = 0.0
            win = round_winner(known, dist, queue, integral, agent_pos, state, e, avoid_agents, params, best_goal)
            a = ti.cast(win[0], ti.i32)
            round_agent[e] = a
            if a >= 0 and win[1] >= 0:
                previous = state[e, a, GOAL]
                reached = state[e, a, REACHED]
                # the agent's utility of every reached cell (0 where the gain is not positive)
                for i in range(1, reached):
                    cell = queue[e, a, i]
                    gain = gain_parts(known, integral, state, e, cell, radius).sum()
                    util_num[e, i] = 0
                    util_den[e, i] = 1
                    if gain > 0:
                        u = goal_utility(dist, e, a, cell, gain, previous, num_agents, params)
                        util_num[e, i] = u[0]
                        util_den[e, i] = u[1]
                cand[e, 0] = ti.cast(win[1], ti.i32)
                for s in range(1, slots):
                    best = -1
                    for i in range(1, reached):
                        better = 0
                        if util_num[e, i] > 0:
                            if best < 0:
                                better = 1
                            elif util_num[e, i] * util_den[e, best] > util_num[e, best] * util_den[e, i]:
                                better = 1
                        if better:
                            cell = queue[e, a, i]
                            apart = 1
                            for t in range(s):
                                if chebyshev(cell, cand[e, t], width) <= separation:
                                    apart = 0
                            if apart:
                                best = i
                    if best >= 0:
                        cand[e, s] = queue[e, a, best]
                # the features of every candidate
                top = win[2] / ti.cast(win[3], ti.f64)   # slot 0's utility
                now = step[e]
                for s in range(slots):
                    cell = cand[e, s]
                    if cell >= 0:
                        parts = gain_parts(known, integral, state, e, cell, radius)
                        u = goal_utility(dist, e, a, cell, parts.sum(), previous, num_agents, params)
                        prior = ti.f64(0.0)
                        if s > 0:
                            prior = ti.min(ti.log((u[0] / ti.cast(u[1], ti.f64)) / top), 0.0)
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
                        feats[e, s, F_PRIOR] = ti.cast(prior, ti.f32)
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
    for e in range(round_agent.shape[0]):
        a = round_agent[e]
        if active[e] and a >= 0:
            state[e, a, GOAL] = cand[e, ti.cast(choice[e], ti.i32)]
            state[e, a, ASSIGNED] = 1
