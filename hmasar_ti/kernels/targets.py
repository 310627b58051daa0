"""Targets: placement, the random walk of Fig. 1, detection and the beta-scenario spawn (docs/rules.md §World)."""
import taichi as ti

from .common import (FREE, I8_3, I32_1, I32_2, I32_3, NEIGHBOURS, STREAM_BETA_SPAWN, STREAM_TARGET_PLACE,
                     STREAM_TARGET_WALK, U8_3, below, draw_u32, is_wall_hw, map_of)
from .visibility import visible, visible_hw


@ti.func
def walk_target(maps: ti.template(), m: ti.i32, target_pos: ti.template(), e: ti.i32, k: ti.i32, episode: ti.i32,
                step: ti.i32, seed: ti.u32, height: ti.template(), width: ti.template()):
    r = target_pos[e, k, 0]
    c = target_pos[e, k, 1]
    if r >= 0:
        free = 0
        for n in ti.static(range(4)):
            free += 1 - is_wall_hw(maps, m, r + NEIGHBOURS[n][0], c + NEIGHBOURS[n][1], height, width)
        pick = below(draw_u32(seed, episode, step, STREAM_TARGET_WALK, k, 0), 1 + free)
        # pick 0 = stay, then the free neighbours in the order up, down, left, right
        nr = r
        nc = c
        for n in ti.static(range(4)):
            if pick > 0 and not is_wall_hw(maps, m, r + NEIGHBOURS[n][0], c + NEIGHBOURS[n][1], height, width):
                pick -= 1
                if pick == 0:
                    nr = r + NEIGHBOURS[n][0]
                    nc = c + NEIGHBOURS[n][1]
        target_pos[e, k, 0] = nr
        target_pos[e, k, 1] = nc


@ti.kernel
def walk_targets(maps: U8_3, episode: I32_1, step: I32_1, target_pos: I32_3, seed: ti.u32):
    """Each active target picks uniformly among {stay} and its free 4-neighbours."""
    for e, k in ti.ndrange(target_pos.shape[0], target_pos.shape[1]):
        walk_target(maps, map_of(episode[e], maps.shape[0]), target_pos, e, k, episode[e], step[e], seed,
                    maps.shape[1], maps.shape[2])


@ti.func
def hidden_from_starts(maps: ti.template(), m: ti.i32, agent_pos: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32,
                       radius: ti.i32) -> ti.i32:
    hidden = 1
    for a in range(agent_pos.shape[1]):
        if visible(maps, m, agent_pos[e, a, 0], agent_pos[e, a, 1], r, c, radius):
            hidden = 0
    return hidden


@ti.func
def alpha_row_count(maps: ti.template(), agent_pos: ti.template(), row_counts: ti.template(), e: ti.i32, r: ti.i32,
                    episode: ti.i32, exclusion_radius: ti.i32):
    """Scenario alpha: targets start independently and uniformly on free cells not visible at
    `exclusion_radius` from any agent's start cell (all free cells if no such cell exists).

    First pass: row_counts[e, 0, r] = the eligible cells of row r, one thread per (environment,
    row), so that no thread scans the whole map once per target: a GPU thread's loops stay short
    (Mesa's software Vulkan device stops a shader invocation after 65,535 loop iterations in all)."""
    m = map_of(episode, maps.shape[0])
    count = 0
    for c in range(maps.shape[2]):
        if maps[m, r, c] == 0 and hidden_from_starts(maps, m, agent_pos, e, r, c, exclusion_radius):
            count += 1
    row_counts[e, 0, r] = count


@ti.func
def place_target_alpha(maps: ti.template(), agent_pos: ti.template(), target_pos: ti.template(),
                       row_counts: ti.template(), e: ti.i32, k: ti.i32, episode: ti.i32, seed: ti.u32,
                       exclusion_radius: ti.i32):
    """Scenario alpha, second pass: target k starts on a cell drawn uniformly among those the first
    pass counted (among all free cells where it counted none), the pick-th in row-major order: the
    row from the counts, then the cell within it."""
    m = map_of(episode, maps.shape[0])
    height = maps.shape[1]
    width = maps.shape[2]
    eligible = 0
    for r in range(height):
        eligible += row_counts[e, 0, r]
    use_all = eligible == 0
    if use_all:
        for r, c in ti.ndrange(height, width):
            eligible += 1 - ti.cast(maps[m, r, c], ti.i32)
    pick = below(draw_u32(seed, episode, 0, STREAM_TARGET_PLACE, k, 0), eligible)
    if use_all:
        seen = 0
        for r, c in ti.ndrange(height, width):
            if maps[m, r, c] == 0:
                if seen == pick:
                    target_pos[e, k, 0] = r
                    target_pos[e, k, 1] = c
                seen += 1
    else:
        row = 0
        before = 0
        while before + row_counts[e, 0, row] <= pick:
            before += row_counts[e, 0, row]
            row += 1
        seen = before
        for c in range(width):
            if maps[m, row, c] == 0 and hidden_from_starts(maps, m, agent_pos, e, row, c, exclusion_radius):
                if seen == pick:
                    target_pos[e, k, 0] = row
                    target_pos[e, k, 1] = c
                seen += 1


@ti.func
def spawn_beta(maps: ti.template(), known: ti.template(), last_seen: ti.template(), target_pos: ti.template(),
               e: ti.i32, m: ti.i32, episode: ti.i32, now: ti.i32, seed: ti.u32, min_explored: ti.i32,
               height: ti.template(), width: ti.template(), num_targets: ti.template()):
    """Scenario beta: all K targets appear at once on free cells no agent sees now; the first
    `min_explored` of them on known free cells (fewer when none exists), the rest on any such cell."""
    hidden = 0
    hidden_known = 0
    for r, c in ti.ndrange(height, width):
        if maps[m, r, c] == 0 and last_seen[e, r, c] != now:
            hidden += 1
            if known[e, r, c] == FREE:
                hidden_known += 1
    for k in range(num_targets):
        on_known = k < min_explored and hidden_known > 0
        pool = hidden_known if on_known else hidden
        if pool > 0:
            pick = below(draw_u32(seed, episode, now, STREAM_BETA_SPAWN, k, 0), pool)
            seen = 0
            for r, c in ti.ndrange(height, width):
                if maps[m, r, c] == 0 and last_seen[e, r, c] != now and (not on_known or known[e, r, c] == FREE):
                    if seen == pick:
                        target_pos[e, k, 0] = r
                        target_pos[e, k, 1] = c
                    seen += 1


@ti.func
def detect_env(maps: ti.template(), m: ti.i32, known: ti.template(), last_seen: ti.template(), episode: ti.i32,
               now: ti.i32, agent_pos: ti.template(), view_r: ti.template(), target_pos: ti.template(),
               found: ti.template(), found_by: ti.template(), spawned: ti.template(), known_free: ti.template(),
               free_count: ti.template(), e: ti.i32, seed: ti.u32, beta_spawn: ti.f32, min_explored: ti.i32,
               num_agents: ti.template(), num_targets: ti.template(), height: ti.template(), width: ti.template()):
    """Environment e's step of `detect_and_spawn`; the sizes may be compile-time constants or shape reads."""
    for a in range(num_agents):
        found_by[e, a] = 0
    for k in range(num_targets):
        r = target_pos[e, k, 0]
        c = target_pos[e, k, 1]
        if r >= 0:
            seen = 0
            for a in range(num_agents):
                if visible_hw(maps, m, agent_pos[e, a, 0], agent_pos[e, a, 1], r, c, view_r[e, a], height, width):
                    found_by[e, a] = found_by[e, a] + 1
                    seen = 1
            if seen:
                target_pos[e, k, 0] = -1
                target_pos[e, k, 1] = -1
                found[e] = found[e] + 1
    if spawned[e] == 0 and ti.cast(known_free[e], ti.f32) >= beta_spawn * ti.cast(free_count[m], ti.f32):
        spawn_beta(maps, known, last_seen, target_pos, e, m, episode, now, seed, min_explored, height, width,
                   num_targets)
        spawned[e] = 1


@ti.kernel
def detect_and_spawn(maps: U8_3, known: I8_3, last_seen: I32_3, episode: I32_1, step: I32_1, agent_pos: I32_3,
                     view_r: I32_2, target_pos: I32_3, found: I32_1, found_by: I32_2, spawned: I32_1,
                     known_free: I32_1, free_count: I32_1, seed: ti.u32, beta_spawn: ti.f32, min_explored: ti.i32):
    """Every active target on a cell some agent sees is found and removed (each agent that sees
    it is credited); then, in beta, targets spawn once enough of the map is known."""
    for e in range(agent_pos.shape[0]):
        detect_env(maps, map_of(episode[e], maps.shape[0]), known, last_seen, episode[e], step[e], agent_pos, view_r,
                   target_pos, found, found_by, spawned, known_free, free_count, e, seed, beta_spawn, min_explored,
                   agent_pos.shape[1], target_pos.shape[1], maps.shape[1], maps.shape[2])
