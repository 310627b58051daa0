"""Shortest paths over the known free cells (4-connected, unit cost) and the repeat term i_rep of SPEC 3.

The BFS keeps its distance field and queue in caller-provided scratch rows of H*W cells,
so per-thread memory is bounded on every backend.
"""
import taichi as ti

from .common import FREE, I8_3, I32_1, I32_2, I32_3, I32_4, U8_2

NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))  # the action order: up, down, left, right


@ti.func
def bfs(known: ti.template(), e: ti.i32, dist: ti.template(), queue: ti.template(), s0: ti.i32, s1: ti.i32,
        src: ti.i32, stop_at: ti.i32) -> ti.i32:
    """Distances from cell index `src` (row * W + col) over known free cells of environment e into
    dist[s0, s1, :] (-1 unreached); visit order into queue[s0, s1, :]. Stops once `stop_at` is
    dequeued (-1: never). Returns how many cells were reached."""
    width = known.shape[2]
    height = known.shape[1]
    for i in range(height * width):
        dist[s0, s1, i] = -1
    dist[s0, s1, src] = 0
    queue[s0, s1, 0] = src
    head = 0
    tail = 1
    while head < tail:
        cur = queue[s0, s1, head]
        head += 1
        if cur == stop_at:
            break
        r = cur // width
        c = cur % width
        for n in ti.static(range(4)):
            nr = r + NEIGHBOURS[n][0]
            nc = c + NEIGHBOURS[n][1]
            if 0 <= nr < height and 0 <= nc < width:
                nxt = nr * width + nc
                if known[e, nr, nc] == FREE and dist[s0, s1, nxt] < 0:
                    dist[s0, s1, nxt] = dist[s0, s1, cur] + 1
                    queue[s0, s1, tail] = nxt
                    tail += 1
    return tail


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


@ti.kernel
def repeat_terms(known: I8_3, last_seen: I32_3, step: I32_1, agent_pos: I32_3, history: I32_4, repeating: U8_2,
                 repeat_term: I32_2, dist: I32_3, queue: I32_3, stale_steps: ti.i32, toward: ti.i32):
    """i_rep for agents in the repeat condition: g = the known free cell with the largest tau
    (nearest from the cell before the move among ties); p_t, p_t+1 = path lengths to g from the
    cells before and after the move; +1 when p_t+1 < p_t (`toward`), else the paper's literal sign."""
    width = known.shape[2]
    for e, a in repeat_term:
        term = 0
        if repeating[e, a]:
            now = step[e]
            slot = (now - 1) % history.shape[2]
            before = history[e, a, slot, 0] * width + history[e, a, slot, 1]
            after = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
            reached = bfs(known, e, dist, queue, e, a, before, -1)
            goal = stalest_reached(last_seen, queue, e, e, a, reached, now, stale_steps)
            p_before = dist[e, a, goal]
            bfs(known, e, dist, queue, e, a, after, goal)
            p_after = dist[e, a, goal]
            closer = (0 <= p_after < p_before) if toward else (p_before < p_after)
            term = 1 if closer else -1
        repeat_term[e, a] = term
