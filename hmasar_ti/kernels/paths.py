"""Shortest paths over the known free cells (4-connected, unit cost) and the repeat term i_rep of docs/rules.md §Reward.

The BFS keeps its distance field and queue in caller-provided scratch rows of H*W cells,
so per-thread memory is bounded on every backend.

For the planners (docs/rules.md §Planners): `bfs_search` (BFS that also finds the nearest frontier cell, optionally
stopping there, optionally not entering teammates' cells), `first_step` (the first action of a
shortest path, walked back from the goal through the distance field) and the kernel `plan_paths`,
one BFS per (environment, agent) in one launch: the distance field, the nearest frontier cell, the
nearest cell of largest tau and the first action towards the goal. BFS and A* with the Manhattan
heuristic give the same lengths; BFS is used because the planners need the whole field anyway.
"""
import taichi as ti

from .common import FREE, I32_1, I32_2, I32_3, I32_4, I8_3, NEIGHBOURS, U8_1, U8_2, U8_3, copied_in
from .sampling import random_action



@ti.func
def stalest_reached(last_seen: ti.template(), queue: ti.template(), e: ti.i32, s0: ti.i32, s1: ti.i32,
                    reached: ti.i32, now: ti.i32, stale_steps: ti.i32) -> ti.i32:
    """The reached cell with the largest tau; BFS order makes the first one found the nearest."""
    width = last_seen.shape[2]
    best = queue[s0, s1, 0]
    best_age = -1
    for i in range(reached):
        cell = queue[s0, s1, i]
        age = ti.min(now - last_seen[e, cell // width, cell % width], stale_steps)
        if age > best_age:
            best_age = age
            best = cell
    return best



# ---------------------------------------------------------------- planners' shortest paths
NO_CELL = -1
BLOCKED = -2        # dist value of a cell that another agent occupies (not entered by `bfs_search`)

FALLBACK_RANDOM = 0   # plan_paths: no frontier left -> a uniformly random action
FALLBACK_STALEST = 1  # plan_paths: no frontier left -> walk to the nearest cell of largest tau
NO_BOUND = -(1 << 30)  # oldest_seen of repeat_terms: any state (its tests hand it arbitrary last_seen)


@ti.func
def is_frontier(known: ti.template(), e: ti.i32, cell: ti.i32) -> ti.i32:
    """1 when `cell` (row * W + col) is known free with an unknown 4-neighbour (outside the grid is wall)."""
    width = known.shape[2]
    height = known.shape[1]
    r = cell // width
    c = cell % width
    out = 0
    if known[e, r, c] == FREE:
        for n in ti.static(range(4)):
            nr = r + NEIGHBOURS[n][0]
            nc = c + NEIGHBOURS[n][1]
            if 0 <= nr < height and 0 <= nc < width:
                if known[e, nr, nc] < 0:
                    out = 1
    return out


@ti.func
def bfs_search(known: ti.template(), e: ti.i32, dist: ti.template(), queue: ti.template(), s0: ti.i32, s1: ti.i32,
               src: ti.i32, stop_at: ti.i32, stop_at_frontier: ti.i32, agent_pos: ti.template(),
               avoid_agents: ti.i32) -> ti.math.ivec2:
    """BFS like `bfs` that also finds the nearest frontier cell other than `src`.

    Distances from `src` over known free cells into dist[s0, s1, :] (-1 unreached), visit order
    into queue[s0, s1, :]. With `avoid_agents`, the cells of environment e's agents other than
    agent s1 are not entered (dist BLOCKED). Stops once `stop_at` is dequeued, or, with
    `stop_at_frontier`, once the first frontier cell is dequeued. Returns (cells reached, the
    first frontier cell dequeued or NO_CELL); BFS order makes that frontier a nearest one, ties
    going to the earlier cell in the visit order (neighbours expanded up, down, left, right)."""
    return grid_bfs(known, e, dist, queue, s0, s1, src, stop_at, stop_at_frontier, agent_pos, e, avoid_agents, 1)


@ti.func
def grid_bfs(grid: ti.template(), g: ti.i32, dist: ti.template(), queue: ti.template(), s0: ti.i32, s1: ti.i32,
             src: ti.i32, stop_at: ti.i32, stop_at_frontier: ti.i32, agent_pos: ti.template(), e: ti.i32,
             avoid_agents: ti.i32, find_frontier: ti.template()) -> ti.math.ivec2:
    """`bfs_search` over the FREE cells of grid[g] (a known map, or a true map of walls: kernels/oracle.py),
    environment e's agents blocked with avoid_agents; the frontier is looked for only with find_frontier."""
    width = grid.shape[2]
    height = grid.shape[1]
    for i in range(height * width):
        dist[s0, s1, i] = -1
    if avoid_agents:
        for b in range(agent_pos.shape[1]):
            if b != s1:
                dist[s0, s1, agent_pos[e, b, 0] * width + agent_pos[e, b, 1]] = BLOCKED
    dist[s0, s1, src] = 0
    queue[s0, s1, 0] = src
    head = 0
    tail = 1
    frontier = NO_CELL
    while head < tail:
        cur = queue[s0, s1, head]
        head += 1
        if ti.static(find_frontier):
            if frontier < 0 and cur != src and is_frontier(grid, g, cur):
                frontier = cur
                if stop_at_frontier:
                    break
        if cur == stop_at:
            break
        r = cur // width
        c = cur % width
        for n in ti.static(range(4)):
            nr = r + NEIGHBOURS[n][0]
            nc = c + NEIGHBOURS[n][1]
            if 0 <= nr < height and 0 <= nc < width:
                nxt = nr * width + nc
                if grid[g, nr, nc] == FREE and dist[s0, s1, nxt] == -1:
                    dist[s0, s1, nxt] = dist[s0, s1, cur] + 1
                    queue[s0, s1, tail] = nxt
                    tail += 1
    return ti.math.ivec2(tail, frontier)


@ti.func
def step_back(dist: ti.template(), s0: ti.i32, s1: ti.i32, width: ti.i32, height: ti.i32, cur: ti.i32,
              d: ti.i32) -> ti.i32:
    """The first neighbour (up, down, left, right) of `cur`, d steps from the BFS root of dist[s0, s1, :],
    that is d - 1 steps from it: one step back along a shortest path (-1 at the root)."""
    r = cur // width
    c = cur % width
    nxt = -1
    for n in ti.static(range(4)):
        nr = r + NEIGHBOURS[n][0]
        nc = c + NEIGHBOURS[n][1]
        if nxt < 0 and 0 <= nr < height and 0 <= nc < width:
            if dist[s0, s1, nr * width + nc] == d - 1:
                nxt = nr * width + nc
    return nxt


@ti.func
def first_step(dist: ti.template(), s0: ti.i32, s1: ti.i32, width: ti.i32, height: ti.i32, src: ti.i32,
               goal: ti.i32) -> ti.i32:
    """The first action (0 up, 1 down, 2 left, 3 right) of a shortest path from `src` to `goal` in
    the BFS field dist[s0, s1, :] rooted at src; -1 when goal is src or was not reached.

    Walks back from the goal, each time to the first neighbour (up, down, left, right) one step
    nearer, until the cell next to src; every cell on the way lies on a shortest path."""
    action = -1
    d = -1
    if goal >= 0:
        d = dist[s0, s1, goal]
    if d >= 1:
        cur = goal
        while d > 1:
            cur = step_back(dist, s0, s1, width, height, cur, d)
            d -= 1
        dr = cur // width - src // width
        dc = cur % width - src % width
        if dr == -1:
            action = 0
        elif dr == 1:
            action = 1
        elif dc == -1:
            action = 2
        else:
            action = 3
    return action


@ti.kernel
def plan_paths(known: I8_3, last_seen: I32_3, step: I32_1, episode: I32_1, agent_pos: I32_3, active: U8_1,
               dist: I32_3, queue: I32_3, frontier: I32_2, stalest: I32_2, actions: I32_2, seed: ti.u32,
               stale_steps: ti.i32, fallback: ti.i32, full: ti.i32):
    """Shortest paths for every (environment, agent) of the active environments, one BFS each.

    Writes frontier[e, a] (the nearest frontier cell, NO_CELL if none is reachable), stalest[e, a]
    (the nearest reached cell of largest tau; computed with `full` or when no frontier is left,
    else NO_CELL), the distance field from the agent into dist[e, a, :] (complete with `full`;
    without it the BFS stops at the first frontier) and actions[e, a]: the first action of a
    shortest path to the frontier goal; where none is left, per `fallback`, a uniformly random
    action (FALLBACK_RANDOM) or the path to the stalest cell (FALLBACK_STALEST). A goal equal to
    the agent's own cell also gives a random action. Cells are row * W + col."""
    copied_in(actions)   # written for the active environments only, never read
    width = known.shape[2]
    height = known.shape[1]
    for e, a in frontier:
        if active[e]:
            src = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
            res = bfs_search(known, e, dist, queue, e, a, src, -1, 1 - full, agent_pos, 0)
            goal = res[1]
            frontier[e, a] = goal
            stale = NO_CELL
            if full or (goal < 0 and fallback == FALLBACK_STALEST):
                stale = stalest_reached(last_seen, queue, e, e, a, res[0], step[e], stale_steps)
            stalest[e, a] = stale
            if goal < 0 and fallback == FALLBACK_STALEST:
                goal = stale
            act = first_step(dist, e, a, width, height, src, goal)
            if act < 0:
                act = random_action(seed, episode[e], step[e], a)
            actions[e, a] = act


@ti.func
def bfs_through_first_step(known: ti.template(), last_seen: ti.template(), e: ti.i32, dist: ti.template(),
                           queue: ti.template(), s0: ti.i32, s1: ti.i32, src: ti.i32, first: ti.i32, now: ti.i32,
                           stale_steps: ti.i32, height: ti.template(), width: ti.template(),
                           clean: ti.template(), oldest_seen: ti.i32) -> ti.math.ivec2:
    """One BFS from `src` over known free cells that finds the repeat term's goal g (the reached cell of
    largest tau, the first in BFS order among ties) and, for every reached cell c, whether a shortest
    path from src to c can start with the step to the neighbour `first`.

    dist[s0, s1, c] = 2 * d(c) + f(c), -1 unreached: f(c) = 1 where some predecessor of c on a shortest
    path has f = 1, seeded f(first) = 1. Predecessors of c all lie one level nearer, so they are dequeued
    (and have passed f on) before c is. The search stops once a cell of the largest possible tau is
    dequeued (age min(stale_steps, now - oldest_seen), oldest_seen a lower bound on the last_seen of
    known cells): no later cell can beat it, and ties go to the earlier one. Returns
    (g, cells enqueued: queue[s0, s1, :tail]). With `clean` the row must be all -1 on entry (the
    caller resets the enqueued cells after use), which saves clearing all H*W cells when the search
    stops early; otherwise it is cleared here. With compile-time height and width the cell <-> (row,
    col) divisions become multiplies."""
    if ti.static(not clean):
        for i in range(height * width):
            dist[s0, s1, i] = -1
    top = ti.min(stale_steps, now - oldest_seen)   # the largest age any known cell can have
    dist[s0, s1, src] = 0
    queue[s0, s1, 0] = src
    head = 0
    tail = 1
    best = src
    best_age = -1
    while head < tail:
        cur = queue[s0, s1, head]
        head += 1
        age = ti.min(now - last_seen[e, cur // width, cur % width], stale_steps)
        if age > best_age:
            best_age = age
            best = cur
            if age >= top:
                break
        r = cur // width
        c = cur % width
        code = dist[s0, s1, cur]
        for n in ti.static(range(4)):
            nr = r + NEIGHBOURS[n][0]
            nc = c + NEIGHBOURS[n][1]
            if 0 <= nr < height and 0 <= nc < width:
                nxt = nr * width + nc
                if known[e, nr, nc] == FREE:
                    flag = code & 1
                    if cur == src:
                        flag = 1 if nxt == first else 0
                    level = (code >> 1) + 1
                    if dist[s0, s1, nxt] == -1:
                        dist[s0, s1, nxt] = 2 * level + flag
                        queue[s0, s1, tail] = nxt
                        tail += 1
                    elif (dist[s0, s1, nxt] >> 1) == level:
                        # a plain read-modify-write (the row is this thread's): an atomic OR on an
                        # ndarray element silently voids the whole shader on Vulkan
                        dist[s0, s1, nxt] = dist[s0, s1, nxt] | flag
    return ti.math.ivec2(best, tail)


@ti.func
def repeat_term_of(known: ti.template(), last_seen: ti.template(), now: ti.i32, agent_pos: ti.template(),
                   history: ti.template(), dist: ti.template(), queue: ti.template(), e: ti.i32, a: ti.i32,
                   stale_steps: ti.i32, toward: ti.i32, ring: ti.template(), height: ti.template(),
                   width: ti.template(), clean: ti.template(), oldest_seen: ti.i32) -> ti.i32:
    """i_rep of agent (e, a), which is in the repeat condition (see `repeat_terms`). With `clean`, the
    dist row is all -1 on entry and is left so; oldest_seen bounds last_seen of known cells from
    below (see `bfs_through_first_step`)."""
    slot = (now - 1) % ring
    before = history[e, a, slot, 0] * width + history[e, a, slot, 1]
    after = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
    res = bfs_through_first_step(known, last_seen, e, dist, queue, e, a, before, after, now, stale_steps, height,
                                 width, clean, oldest_seen)
    goal = res[0]
    code = dist[e, a, goal]
    if ti.static(clean):
        for i in range(res[1]):
            dist[e, a, queue[e, a, i]] = -1
    p_before = code >> 1
    p_after = p_before
    if after != before:
        p_after = p_before - 1 if (code & 1) else p_before + 1
    closer = (p_after < p_before) if toward else (p_before < p_after)
    return 1 if closer else -1


@ti.kernel
def repeat_terms(known: I8_3, last_seen: I32_3, step: I32_1, agent_pos: I32_3, history: I32_4, repeating: U8_2,
                 repeat_term: I32_2, dist: I32_3, queue: I32_3, stale_steps: ti.i32, toward: ti.i32):
    """i_rep for agents in the repeat condition: g = the known free cell with the largest tau
    (nearest from the cell before the move among ties); p_t, p_t+1 = path lengths to g from the
    cells before and after the move; +1 when p_t+1 < p_t (`toward`), else the paper's literal sign.

    One BFS (bfs_through_first_step): the grid is bipartite, so for a move to a neighbour p_t+1 is
    p_t - 1 exactly where a shortest path to g can start with that step, and p_t + 1 elsewhere; an
    agent that did not move has p_t+1 = p_t."""
    for e, a in repeat_term:
        term = 0
        if repeating[e, a]:
            term = repeat_term_of(known, last_seen, step[e], agent_pos, history, dist, queue, e, a, stale_steps,
                                  toward, history.shape[2], known.shape[1], known.shape[2], False, NO_BOUND)
        repeat_term[e, a] = term


@ti.kernel
def shortest_moves(known: I8_3, agent_pos: I32_3, goal: I32_2, taken: I32_2, dist: I32_3, queue: I32_3,
                   avoid_agents: ti.i32, moves: U8_3):
    """The set of moves that start a shortest path to each agent's goal (the imitation target).

    For every (environment, agent): one BFS from goal[e, a] over the known free cells (teammates'
    cells not entered with `avoid_agents`; through them where that leaves the agent cut off), then
    moves[e, a, k] = 1 for each action k whose neighbour cell is one step nearer the goal than the
    agent's cell. The action actually taken, taken[e, a], is always in the set (so it is never
    empty); with no goal (NO_CELL), or the goal being the agent's own cell, the set is that action alone."""
    width = known.shape[2]
    height = known.shape[1]
    for e, a in goal:
        for k in ti.static(range(4)):
            moves[e, a, k] = ti.u8(0)
        src = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
        g = goal[e, a]
        if g >= 0 and g != src:
            bfs_search(known, e, dist, queue, e, a, g, src, 0, agent_pos, avoid_agents)
            if avoid_agents and dist[e, a, src] < 0:
                bfs_search(known, e, dist, queue, e, a, g, src, 0, agent_pos, 0)
            d = dist[e, a, src]
            if d > 0:
                r = src // width
                c = src % width
                for k in ti.static(range(4)):
                    nr = r + NEIGHBOURS[k][0]
                    nc = c + NEIGHBOURS[k][1]
                    if 0 <= nr < height and 0 <= nc < width:
                        if dist[e, a, nr * width + nc] == d - 1:
                            moves[e, a, k] = ti.u8(1)
        moves[e, a, taken[e, a]] = ti.u8(1)
