"""Burgard's greedy goal assignment (kernels/coordination.py, step 3) as kernel launches, one thread per
(environment, agent) for the agents' best goals.

`coordination.assign_rounds` runs an environment's N rounds in one thread: every round scores every
reached cell for every unassigned agent, about N^2 x H x W x (1 + 2N) loop iterations per
environment and step, a long serial thread on a GPU and, with 3 or more agents on a 60 x 60 map, past
what Mesa's software Vulkan device lets one invocation loop (docs/gpu.md). Here each round is three
kinds of launch over the tensors the planner hands in:

1. `round_scores`: every unassigned agent's best goal given the goals assigned so far (goal_of),
   one thread per (environment, agent), into score[e, a] = (cell, utility numerator, denominator);
2. up to N - round times `round_through`: the first agent in index order that finds no goal and has
   not yet searched through its teammates this step (coordination.search_through_teammates) does
   so and scores again; the agents after it score again, since their rank terms read its new
   distances. This is the order in which `round_winner` meets them, so the choices are the same;
3. `round_take`: the agents after the last re-search score again, then per environment the
   unassigned agent whose best goal is best (ties to the lower index) takes choose(...) of it; or
   `round_select`, for a policy that makes the round's choice itself (kernels/goal_candidates.py):
   the same winner and its best goal, written out, nothing assigned.

goal_of and choose are the ti.func arguments `assign_rounds` takes; choose's `extra` is
(choice_map, choice_params), the planner's map and parameters for it (kernels/lookahead.py: the
belief and (k, steps, unknown_milli); coordination.keep_goal reads neither). The results equal
`assign_rounds` bit for bit on every backend (tests/test_planners.py). pending: (E,) the agent whose
BFS went through its teammates in the last `round_through` (-1 none); score: (E, N, 3) int64 scratch.
"""
import taichi as ti

from .common import F32_3, I32_1, I32_2, I32_3, I8_3, U8_1, copied_in
from .coordination import ASSIGNED, GOAL, I64_4, REACHED, THROUGH, better_goal, search_through_teammates

I64_2D = ti.types.ndarray(dtype=ti.i64, ndim=2)
I64_3D = ti.types.ndarray(dtype=ti.i64, ndim=3)
PARAMS = ti.types.vector(5, ti.i32)   # goal_of's parameters (its planner names them), unused ones 0
CHOICE_PARAMS = ti.types.vector(3, ti.i32)   # choose's parameters, unused ones 0


@ti.func
def score_agent(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
                state: ti.template(), score: ti.template(), e: ti.i32, a: ti.i32, params: ti.template(),
                goal_of: ti.template()):
    res = goal_of(known, dist, queue, integral, state, e, a, state[e, a, REACHED], state[e, a, GOAL], params)
    for k in ti.static(range(3)):
        score[e, a, k] = res[k]


@ti.func
def rescore_after_pending(known: ti.template(), dist: ti.template(), queue: ti.template(), integral: ti.template(),
                          state: ti.template(), score: ti.template(), pending: ti.template(), active: ti.template(),
                          e: ti.i32, a: ti.i32, params: ti.template(), goal_of: ti.template()):
    """An unassigned agent after pending[e] scores again with pending's new distances."""
    p = pending[e]
    if active[e] and p >= 0 and a > p and not state[e, a, ASSIGNED]:
        score_agent(known, dist, queue, integral, state, score, e, a, params, goal_of)


@ti.func
def round_winner_of(state: ti.template(), score: ti.template(), e: ti.i32) -> I64_4:
    """(agent, goal, utility numerator, denominator) of the unassigned agent whose scored goal is best
    (coordination.better_goal: ties to the lower index); agent -1 when every agent is assigned."""
    pick = -1
    pick_goal = ti.i64(-1)
    pick_num = ti.i64(0)
    pick_den = ti.i64(1)
    for a in range(score.shape[1]):
        if not state[e, a, ASSIGNED]:
            if better_goal(score[e, a, 0], score[e, a, 1], score[e, a, 2], pick, pick_goal, pick_num, pick_den):
                pick = a
                pick_goal = score[e, a, 0]
                pick_num = score[e, a, 1]
                pick_den = score[e, a, 2]
    return I64_4(ti.cast(pick, ti.i64), pick_goal, pick_num, pick_den)


@ti.kernel
def round_scores(known: I8_3, dist: I32_3, queue: I32_3, integral: I32_2,
                 state: I32_3, score: I64_3D, active: U8_1, params: PARAMS,
                 goal_of: ti.template()):
    """Launch 1 of a round (module docstring)."""
    copied_in(score)   # written for the unassigned agents only, never read
    for e, a in ti.ndrange(score.shape[0], score.shape[1]):
        if active[e] and not state[e, a, ASSIGNED]:
            score_agent(known, dist, queue, integral, state, score, e, a, params, goal_of)


@ti.kernel
def round_through(known: I8_3, dist: I32_3, queue: I32_3, integral: I32_2,
                  agent_pos: I32_3, state: I32_3, score: I64_3D, pending: I32_1, active: U8_1, params: PARAMS,
                  goal_of: ti.template()):
    """Launch 2 of a round: the previous re-search's followers score again, then the next agent to plan
    through its teammates does (pending[e]), and scores again."""
    for e, a in ti.ndrange(score.shape[0], score.shape[1]):
        rescore_after_pending(known, dist, queue, integral, state, score, pending, active, e, a, params, goal_of)
    for e in range(score.shape[0]):
        if active[e]:
            first = -1
            for a in range(score.shape[1]):
                if first < 0 and not state[e, a, ASSIGNED] and score[e, a, 0] < 0 and not state[e, a, THROUGH]:
                    first = a
            pending[e] = first
    for e, a in ti.ndrange(score.shape[0], score.shape[1]):
        if active[e] and a == pending[e]:
            search_through_teammates(known, dist, queue, agent_pos, state, e, a)
            score_agent(known, dist, queue, integral, state, score, e, a, params, goal_of)


@ti.kernel
def round_take(known: I8_3, dist: I32_3, queue: I32_3, integral: I32_2,
               state: I32_3, score: I64_3D, pending: I32_1, active: U8_1, params: PARAMS,
               choice_map: F32_3, choice_params: CHOICE_PARAMS, goal_of: ti.template(), choose: ti.template()):
    """Launch 3 of a round: the last re-search's followers score again, then the winner takes its goal
    (choose may replace it, as in coordination.assign_rounds); pending is cleared for the next round."""
    for e, a in ti.ndrange(score.shape[0], score.shape[1]):
        rescore_after_pending(known, dist, queue, integral, state, score, pending, active, e, a, params, goal_of)
    for e in range(score.shape[0]):
        if active[e]:
            win = round_winner_of(state, score, e)
            pick = ti.cast(win[0], ti.i32)
            if pick >= 0:
                goal = ti.cast(win[1], ti.i32)
                if goal >= 0:
                    goal = choose(known, dist, queue, integral, state, e, pick, goal, params, (choice_map, choice_params))
                state[e, pick, GOAL] = goal
                state[e, pick, ASSIGNED] = 1
            pending[e] = -1


@ti.kernel
def round_select(known: I8_3, dist: I32_3, queue: I32_3, integral: I32_2,
                 state: I32_3, score: I64_3D, pending: I32_1, active: U8_1, params: PARAMS, winner: I64_2D,
                 goal_of: ti.template()):
    """Launch 3 of a round whose choice is made elsewhere: the last re-search's followers score again, then
    winner[e] = (agent, its best goal, utility numerator, denominator) of the round's winner (agent -1
    when every agent is assigned), nothing assigned; pending is cleared for the next round."""
    copied_in(winner)   # written for the active environments only, never read
    for e, a in ti.ndrange(score.shape[0], score.shape[1]):
        rescore_after_pending(known, dist, queue, integral, state, score, pending, active, e, a, params, goal_of)
    for e in range(score.shape[0]):
        if active[e]:
            win = round_winner_of(state, score, e)
            for k in ti.static(range(4)):
                winner[e, k] = win[k]
            pending[e] = -1
