"""The `oracle_bound` planner: a privileged bound, never a shipped policy. It reads what no agent can
observe, every active target's true position (`target_pos`) and the true map (`maps`), to measure
how far above the planners a team could get.

Per environment, every step (`oracle_search_start`, the belief rounds of kernels/assignment.py,
`oracle_steps`):

1. every agent's BFS over the known free cells, as `belief` (kernels/belief_search.py); and, once a
   target is active, its BFS over the true map's free cells, teammates' cells blocked with
   `avoid_agents` (through them where that leaves the agent with no active target in reach);
2. a greedy assignment of agents to active targets by true path length: of the agents and targets
   not yet paired, the pair of the shortest path is paired (ties to the lower agent index, then
   the lower target index), until agents or targets run out. A paired agent takes the first
   action of a shortest true-map path to its target's cell of this step (the walk of
   paths.first_step), re-planned every step as the target moves;
3. the agents left without a target (all of them before a target exists: beta before its spawn;
   the surplus once fewer targets than agents remain) act as `belief` does: the greedy belief
   assignment of kernels/belief_search.py over them alone, the paired agents' goals (their
   targets' cells) counting as teammates' goals whose windows the others' gains discount.

With no active target the actions are `belief`'s exactly.
"""
import taichi as ti

from .belief_search import belief_tables
from .common import F32_3, I32_1, I32_2, I32_3, I8_3, U8_1, U8_3, copied_in
from .coordination import ASSIGNED, GOAL, search_from_agent, step_towards_goals
from .paths import first_step, grid_bfs

NO_TARGET = -1


@ti.func
def target_cell(target_pos: ti.template(), e: ti.i32, k: ti.i32, width: ti.i32) -> ti.i32:
    """Target k's cell (row * W + col), -1 where it is inactive."""
    cell = -1
    if target_pos[e, k, 0] >= 0:
        cell = target_pos[e, k, 0] * width + target_pos[e, k, 1]
    return cell


@ti.func
def reaches_a_target(dist: ti.template(), target_pos: ti.template(), e: ti.i32, a: ti.i32, width: ti.i32) -> ti.i32:
    out = 0
    for k in range(target_pos.shape[1]):
        cell = target_cell(target_pos, e, k, width)
        if cell >= 0:
            if dist[e, a, cell] >= 0:
                out = 1
    return out


@ti.func
def pair_targets(tdist: ti.template(), target_pos: ti.template(), chase: ti.template(), e: ti.i32,
                 width: ti.i32):
    """Step 2's greedy pairing into chase[e, a] (the target index, NO_TARGET if none)."""
    num_agents = chase.shape[1]
    num_targets = target_pos.shape[1]
    for a in range(num_agents):
        chase[e, a] = NO_TARGET
    for _ in range(num_agents):
        best_a = -1
        best_k = -1
        best_d = 0
        for a in range(num_agents):
            if chase[e, a] == NO_TARGET:
                for k in range(num_targets):
                    cell = target_cell(target_pos, e, k, width)
                    if cell >= 0:
                        taken = 0
                        for b in range(num_agents):
                            if chase[e, b] == k:
                                taken = 1
                        d = tdist[e, a, cell]
                        if not taken and d >= 0 and (best_a < 0 or d < best_d):
                            best_a = a
                            best_k = k
                            best_d = d
        if best_a >= 0:
            chase[e, best_a] = best_k


@ti.kernel
def oracle_search_start(maps: U8_3, known: I8_3, belief: F32_3, target_pos: I32_3, episode: I32_1,
                        agent_pos: I32_3, active: U8_1, dist: I32_3, queue: I32_3, tdist: I32_3, tqueue: I32_3,
                        integral: I32_2, state: I32_3, chase: I32_2, unknown_milli: ti.i32, explore_mass: ti.i32,
                        avoid_agents: ti.i32):
    """Steps 1-2 for every active environment, and step 3's start: the paired agents assigned their
    targets' cells, the others unassigned; the belief rounds follow (kernels/assignment.py with
    belief_search.best_goal), then `oracle_steps`.

    tdist, tqueue: (E, N, H*W) scratch of the true-map BFS; chase: (E, N) the paired target (out)."""
    width = known.shape[2]
    for e, a in ti.ndrange(agent_pos.shape[0], agent_pos.shape[1]):
        if active[e]:
            search_from_agent(known, dist, queue, agent_pos, state, episode, e, a, avoid_agents)
            any_target = 0
            for k in range(target_pos.shape[1]):
                if target_pos[e, k, 0] >= 0:
                    any_target = 1
            if any_target:
                m = episode[e] % maps.shape[0]
                src = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
                grid_bfs(maps, m, tdist, tqueue, e, a, src, -1, 0, agent_pos, e, avoid_agents, 0)
                if avoid_agents and not reaches_a_target(tdist, target_pos, e, a, width):
                    grid_bfs(maps, m, tdist, tqueue, e, a, src, -1, 0, agent_pos, e, 0, 0)
    for e in range(agent_pos.shape[0]):
        if active[e]:
            pair_targets(tdist, target_pos, chase, e, width)
            for a in range(agent_pos.shape[1]):
                k = chase[e, a]
                state[e, a, ASSIGNED] = 0
                if k != NO_TARGET:
                    state[e, a, ASSIGNED] = 1
                    state[e, a, GOAL] = target_cell(target_pos, e, k, width)
            belief_tables(known, belief, integral, e, unknown_milli, explore_mass)


@ti.kernel
def oracle_steps(known: I8_3, target_pos: I32_3, step: I32_1, episode: I32_1, agent_pos: I32_3, active: U8_1,
                 dist: I32_3, tdist: I32_3, state: I32_3, chase: I32_2, actions: I32_2, seed: ti.u32):
    """The moves: `belief`'s towards the goals, a paired agent's first step of a shortest true-map path to its
    target's cell instead."""
    copied_in(actions)   # written for the active environments only, never read
    height = known.shape[1]
    width = known.shape[2]
    for e in range(actions.shape[0]):
        if active[e]:
            step_towards_goals(known, dist, agent_pos, state, actions, seed, episode, step[e], e)
            for a in range(agent_pos.shape[1]):
                k = chase[e, a]
                if k != NO_TARGET:
                    src = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
                    act = first_step(tdist, e, a, width, height, src, target_cell(target_pos, e, k, width))
                    if act >= 0:
                        actions[e, a] = act
