"""Sequential agent movement with collision flags, and agent placement at an episode start (docs/rules.md §World)."""
import taichi as ti

from .common import (I32_1, I32_2, I32_3, I32_4, STREAM_AGENT_PLACE, STREAM_START_CENTRE, U8_2, U8_3, below,
                     draw_u32, is_wall, is_wall_hw, map_of)


@ti.func
def action_delta(action: ti.i32) -> ti.math.ivec2:
    """0 = up (row-1), 1 = down (row+1), 2 = left (col-1), 3 = right (col+1)."""
    d = ti.math.ivec2(0, 0)
    if action == 0:
        d = ti.math.ivec2(-1, 0)
    elif action == 1:
        d = ti.math.ivec2(1, 0)
    elif action == 2:
        d = ti.math.ivec2(0, -1)
    elif action == 3:
        d = ti.math.ivec2(0, 1)
    return d


@ti.func
def repeats_in_ring(history: ti.template(), e: ti.i32, a: ti.i32, t: ti.i32, r: ti.i32, c: ti.i32,
                    window: ti.i32, ring: ti.template()) -> ti.i32:
    """How often (r, c) occurs among the agent's last `window` positions p_{t-window+1..t}."""
    count = 0
    for j in range(window):
        if t - j >= 0:
            slot = (t - j) % ring
            if history[e, a, slot, 0] == r and history[e, a, slot, 1] == c:
                count += 1
    return count


@ti.func
def repeats_at(history: ti.template(), e: ti.i32, a: ti.i32, t: ti.i32, r: ti.i32, c: ti.i32,
               window: ti.i32) -> ti.i32:
    return repeats_in_ring(history, e, a, t, r, c, window, history.shape[2])


@ti.func
def move_env(maps: ti.template(), m: ti.i32, step: ti.template(), agent_pos: ti.template(), actions: ti.template(),
             history: ti.template(), collided: ti.template(), repeating: ti.template(), e: ti.i32,
             repeat_count: ti.i32, repeat_window: ti.i32, num_agents: ti.template(), ring: ti.template(),
             height: ti.template(), width: ti.template()):
    """Environment e's step of `move_agents`; the sizes may be compile-time constants or shape reads."""
    t = step[e]
    for a in range(num_agents):
        hits = repeats_in_ring(history, e, a, t, agent_pos[e, a, 0], agent_pos[e, a, 1], repeat_window, ring)
        repeating[e, a] = ti.u8(1) if hits >= repeat_count else ti.u8(0)
    for a in range(num_agents):
        d = action_delta(actions[e, a])
        nr = agent_pos[e, a, 0] + d[0]
        nc = agent_pos[e, a, 1] + d[1]
        blocked = is_wall_hw(maps, m, nr, nc, height, width)
        for b in range(num_agents):
            if b != a and agent_pos[e, b, 0] == nr and agent_pos[e, b, 1] == nc:
                blocked = 1
        if blocked:
            collided[e, a] = ti.u8(1)
        else:
            collided[e, a] = ti.u8(0)
            agent_pos[e, a, 0] = nr
            agent_pos[e, a, 1] = nc
    step[e] = t + 1
    slot = (t + 1) % ring
    for a in range(num_agents):
        history[e, a, slot, 0] = agent_pos[e, a, 0]
        history[e, a, slot, 1] = agent_pos[e, a, 1]


@ti.kernel
def move_agents(maps: U8_3, episode: I32_1, step: I32_1, agent_pos: I32_3, actions: I32_2, history: I32_4,
                collided: U8_2, repeating: U8_2, repeat_count: ti.i32, repeat_window: ti.i32):
    """Agents move in index order; a move into a wall or onto an agent (where it stands at that
    moment) is blocked: the agent stays with i_c = 1. Also flags, before the move, the agents
    whose current cell repeats `repeat_count` times in their last `repeat_window` positions."""
    for e in range(agent_pos.shape[0]):
        m = map_of(episode[e], maps.shape[0])
        move_env(maps, m, step, agent_pos, actions, history, collided, repeating, e, repeat_count, repeat_window,
                 agent_pos.shape[1], history.shape[2], maps.shape[1], maps.shape[2])


@ti.func
def kth_free_cell(maps: ti.template(), m: ti.i32, k: ti.i32) -> ti.math.ivec2:
    """The k-th free cell of map m in row-major order."""
    seen = 0
    cell = ti.math.ivec2(-1, -1)
    for r, c in ti.ndrange(maps.shape[1], maps.shape[2]):
        if maps[m, r, c] == 0:
            if seen == k:
                cell = ti.math.ivec2(r, c)
            seen += 1
    return cell


@ti.func
def free_in_disc(maps: ti.template(), m: ti.i32, cr: ti.i32, cc: ti.i32, reach: ti.i32, r2: ti.f32) -> ti.i32:
    count = 0
    for dr, dc in ti.ndrange((-reach, reach + 1), (-reach, reach + 1)):
        if ti.cast(dr * dr + dc * dc, ti.f32) <= r2 and not is_wall(maps, m, cr + dr, cc + dc):
            count += 1
    return count


@ti.func
def place_agents(maps: ti.template(), map_start: ti.template(), free_count: ti.template(), agent_pos: ti.template(),
                 history: ti.template(), e: ti.i32, episode: ti.i32, seed: ti.u32, start_radius: ti.f32):
    """Distinct free cells within start_radius of the start centre (the map's start cell, else a
    uniform free cell); the radius grows by 1 until the disc holds enough free cells."""
    m = map_of(episode, maps.shape[0])
    num_agents = agent_pos.shape[1]
    centre = ti.math.ivec2(map_start[m, 0], map_start[m, 1])
    if centre[0] < 0:
        k = below(draw_u32(seed, episode, 0, STREAM_START_CENTRE, 0, 0), free_count[m])
        centre = kth_free_cell(maps, m, k)
    radius = start_radius
    reach = ti.cast(ti.floor(radius), ti.i32)
    count = free_in_disc(maps, m, centre[0], centre[1], reach, radius * radius)
    while count < num_agents:
        radius += 1.0
        reach = ti.cast(ti.floor(radius), ti.i32)
        count = free_in_disc(maps, m, centre[0], centre[1], reach, radius * radius)
    for a in range(num_agents):
        # the k-th disc cell (row-major) not taken by agents 0..a-1
        k = below(draw_u32(seed, episode, 0, STREAM_AGENT_PLACE, a, 0), count - a)
        seen = 0
        for dr, dc in ti.ndrange((-reach, reach + 1), (-reach, reach + 1)):
            r = centre[0] + dr
            c = centre[1] + dc
            if ti.cast(dr * dr + dc * dc, ti.f32) <= radius * radius and not is_wall(maps, m, r, c):
                taken = 0
                for b in range(a):
                    if agent_pos[e, b, 0] == r and agent_pos[e, b, 1] == c:
                        taken = 1
                if not taken:
                    if seen == k:
                        agent_pos[e, a, 0] = r
                        agent_pos[e, a, 1] = c
                    seen += 1
        history[e, a, 0, 0] = agent_pos[e, a, 0]
        history[e, a, 0, 1] = agent_pos[e, a, 1]
