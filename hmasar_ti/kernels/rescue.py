"""The rescue algorithm of docs/rules.md §Planners (paper §IV-C) and the switch of the hybrid decision mechanism.

Goal = the nearest frontier cell; if none is left, the nearest cell of largest tau. The agent walks
a shortest path to it over the known free cells (recomputed each step, so a shortcut that opens up
is taken; the length never exceeds the planned one) and re-plans when

* the goal is reached;
* a frontier goal stops being a frontier because another agent's view revealed its unknown
  neighbour (a neighbour, or the goal, stamped this step lies in another agent's view of this
  step); when the agent's own view did it, the goal turns into a plain walk target;
* a tau goal's last_seen changes because another agent saw it this step (its own view only
  updates the stored stamp).

With `replan_any`, any view (the agent's own included) triggers the re-plan: a departure from
the rules' (docs/rules.md) literal rule, switched by `planner.rescue_replan: any`.

Per-(environment, agent) state, one int32 row `state[e, a, :]`:
OWNER (episode index the row belongs to; a new episode clears the row), GOAL (cell row * W + col),
KIND (none / frontier / tau / walk), SEEN (the goal's last_seen when planned) and MODE (hybrid:
0 = the wrapped policy acts, 1 = the rescue algorithm acts).

Hybrid (`hybrid` = 1): an agent in mode 0 whose current cell occurs at least `repeat_count` times
among its last `window` positions (the current one included) switches to mode 1 with a fresh goal;
an agent in mode 1 standing on its goal switches back to mode 0 (and may trigger again at once).
Mode-0 agents keep the action already in `actions` (the wrapped policy's).
"""
import taichi as ti

from .common import I32_1, I32_2, I32_3, I32_4, I8_3, U8_1, U8_3, copied_in, map_of
from .movement import repeats_at
from .paths import NEIGHBOURS, NO_CELL, bfs_search, first_step, is_frontier, stalest_reached
from .sampling import random_action
from .visibility import visible

# state columns
OWNER = 0
GOAL = 1
KIND = 2
SEEN = 3
MODE = 4
STATE_COLUMNS = 5

# goal kinds
KIND_NONE = 0
KIND_FRONTIER = 1
KIND_TAU = 2
KIND_WALK = 3


@ti.func
def seen_by_other(maps: ti.template(), m: ti.i32, agent_pos: ti.template(), view_r: ti.template(), e: ti.i32,
                  a: ti.i32, r: ti.i32, c: ti.i32) -> ti.i32:
    """1 when some agent other than a sees (r, c) in this step's view."""
    out = 0
    for b in range(agent_pos.shape[1]):
        if b != a and visible(maps, m, agent_pos[e, b, 0], agent_pos[e, b, 1], r, c, view_r[e, b]):
            out = 1
    return out


@ti.func
def revealed_by_other(maps: ti.template(), m: ti.i32, last_seen: ti.template(), agent_pos: ti.template(),
                      view_r: ti.template(), e: ti.i32, a: ti.i32, goal: ti.i32, now: ti.i32) -> ti.i32:
    """1 when the goal or one of its 4-neighbours was stamped this step by another agent's view."""
    width = last_seen.shape[2]
    height = last_seen.shape[1]
    gr = goal // width
    gc = goal % width
    out = 0
    if last_seen[e, gr, gc] == now and seen_by_other(maps, m, agent_pos, view_r, e, a, gr, gc):
        out = 1
    for n in ti.static(range(4)):
        nr = gr + NEIGHBOURS[n][0]
        nc = gc + NEIGHBOURS[n][1]
        if out == 0 and 0 <= nr < height and 0 <= nc < width:
            if last_seen[e, nr, nc] == now and seen_by_other(maps, m, agent_pos, view_r, e, a, nr, nc):
                out = 1
    return out


@ti.kernel
def rescue_actions(maps: U8_3, known: I8_3, last_seen: I32_3, step: I32_1, episode: I32_1, agent_pos: I32_3,
                   history: I32_4, view_r: I32_2, active: U8_1, dist: I32_3, queue: I32_3, state: I32_3,
                   actions: I32_2, seed: ti.u32, stale_steps: ti.i32, replan_any: ti.i32, hybrid: ti.i32,
                   repeat_count: ti.i32, window: ti.i32):
    """One step of the rescue algorithm (and, with `hybrid`, the mode switch) for every agent of the
    active environments; writes actions[e, a] where the rescue algorithm acts."""
    copied_in(actions)   # written for the active environments only, never read
    width = known.shape[2]
    height = known.shape[1]
    for e, a in actions:
        if active[e]:
            now = step[e]
            m = map_of(episode[e], maps.shape[0])
            if state[e, a, OWNER] != episode[e]:
                state[e, a, OWNER] = episode[e]
                state[e, a, GOAL] = NO_CELL
                state[e, a, KIND] = KIND_NONE
                state[e, a, SEEN] = -1
                state[e, a, MODE] = 0
            pr = agent_pos[e, a, 0]
            pc = agent_pos[e, a, 1]
            pos = pr * width + pc
            goal = state[e, a, GOAL]
            kind = state[e, a, KIND]
            use = 1
            if hybrid:
                mode = state[e, a, MODE]
                if mode == 1 and goal == pos:
                    mode = 0
                    kind = KIND_NONE
                if mode == 0 and repeats_at(history, e, a, now, pr, pc, window) >= repeat_count:
                    mode = 1
                    kind = KIND_NONE
                state[e, a, MODE] = mode
                use = mode
            if use:
                replan = 0
                if kind == KIND_NONE or goal == pos:
                    replan = 1
                if not replan:
                    if kind == KIND_FRONTIER and not is_frontier(known, e, goal):
                        if replan_any or revealed_by_other(maps, m, last_seen, agent_pos, view_r, e, a, goal, now):
                            replan = 1
                        else:
                            kind = KIND_WALK
                    elif kind == KIND_TAU and last_seen[e, goal // width, goal % width] != state[e, a, SEEN]:
                        if replan_any or seen_by_other(maps, m, agent_pos, view_r, e, a, goal // width,
                                                       goal % width):
                            replan = 1
                        else:
                            state[e, a, SEEN] = last_seen[e, goal // width, goal % width]
                if replan:
                    res = bfs_search(known, e, dist, queue, e, a, pos, -1, 1, agent_pos, 0)
                    goal = res[1]
                    kind = KIND_FRONTIER
                    if goal < 0:
                        goal = stalest_reached(last_seen, queue, e, e, a, res[0], now, stale_steps)
                        kind = KIND_TAU
                    state[e, a, SEEN] = last_seen[e, goal // width, goal % width]
                else:
                    bfs_search(known, e, dist, queue, e, a, pos, goal, 0, agent_pos, 0)
                act = first_step(dist, e, a, width, height, pos, goal)
                if act < 0:  # the goal is the agent's own cell (nothing stale anywhere): move at random
                    act = random_action(seed, episode[e], now, a)
                    kind = KIND_NONE
                state[e, a, GOAL] = goal
                state[e, a, KIND] = kind
                actions[e, a] = act
