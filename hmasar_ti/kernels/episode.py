"""Episode start: forget the known map, place agents (and alpha targets), draw the step limit (docs/rules.md §World)."""
import taichi as ti

from .common import I8_3, I32_1, I32_2, I32_3, I32_4, STREAM_STEP_LIMIT, U8_1, U8_3, below, copied_in, draw_u32
from .movement import place_agents
from .targets import alpha_row_count, place_target_alpha
from .timestamps import clear_env_hw


@ti.func
def start_env(maps: ti.template(), map_start: ti.template(), free_count: ti.template(), known: ti.template(),
              last_seen: ti.template(), episode: ti.template(), step: ti.template(), found: ti.template(),
              spawned: ti.template(), step_limit: ti.template(), known_free: ti.template(), agent_pos: ti.template(),
              history: ti.template(), target_pos: ti.template(), e: ti.i32, seed: ti.u32, start_radius: ti.f32,
              alpha: ti.i32, limit_lo: ti.i32, limit_hi: ti.i32, num_targets: ti.template(), height: ti.template(),
              width: ti.template()):
    """Start the episode `episode[e]` in environment e (the first view comes after); alpha's targets
    are placed after, by `place_alpha_targets`, once every started environment's agents are placed."""
    ep = episode[e]
    clear_env_hw(known, last_seen, e, height, width)
    known_free[e] = 0
    step[e] = 0
    found[e] = 0
    step_limit[e] = limit_lo + below(draw_u32(seed, ep, 0, STREAM_STEP_LIMIT, 0, 0), limit_hi - limit_lo + 1)
    place_agents(maps, map_start, free_count, agent_pos, history, e, ep, seed, start_radius)
    for k in range(num_targets):
        target_pos[e, k, 0] = -1
        target_pos[e, k, 1] = -1
    spawned[e] = 1 if alpha else 0


@ti.func
def place_alpha_targets(maps: ti.template(), episode: ti.template(), agent_pos: ti.template(),
                        target_pos: ti.template(), row_counts: ti.template(), started: ti.template(),
                        enabled: ti.i32, seed: ti.u32, exclusion_radius: ti.i32):
    """Scenario alpha's targets in every started environment (started: a (E,) mask, or the step's
    (3, E) flags whose row 0 is `done`), where `enabled`, as two top-level loops of the calling
    kernel: row counts, then one thread per target. row_counts is scratch of (E, >= 1, >= H) int32."""
    for e, r in ti.ndrange(agent_pos.shape[0], maps.shape[1]):
        if enabled and is_started(started, e):
            alpha_row_count(maps, agent_pos, row_counts, e, r, episode[e], exclusion_radius)
    for e, k in ti.ndrange(agent_pos.shape[0], target_pos.shape[1]):
        if enabled and is_started(started, e):
            place_target_alpha(maps, agent_pos, target_pos, row_counts, e, k, episode[e], seed, exclusion_radius)


@ti.func
def place_alpha_targets_env(maps: ti.template(), episode: ti.template(), agent_pos: ti.template(),
                            target_pos: ti.template(), row_counts: ti.template(), e: ti.i32, seed: ti.u32,
                            exclusion_radius: ti.i32):
    """`place_alpha_targets` for environment e in one thread (the CPU structure of the step, where a
    loop of its own would cost more to launch than it does)."""
    for r in range(maps.shape[1]):
        alpha_row_count(maps, agent_pos, row_counts, e, r, episode[e], exclusion_radius)
    for k in range(target_pos.shape[1]):
        place_target_alpha(maps, agent_pos, target_pos, row_counts, e, k, episode[e], seed, exclusion_radius)


@ti.func
def is_started(started: ti.template(), e: ti.i32) -> ti.i32:
    flag = ti.u8(0)
    if ti.static(len(started.shape) == 1):
        flag = started[e]
    else:
        flag = started[0, e]
    return ti.cast(flag, ti.i32)


@ti.kernel
def start_episodes(maps: U8_3, map_start: I32_2, free_count: I32_1, known: I8_3, last_seen: I32_3, episode: I32_1,
                   step: I32_1, found: I32_1, spawned: I32_1, step_limit: I32_1, known_free: I32_1,
                   agent_pos: I32_3, history: I32_4, target_pos: I32_3, row_counts: I32_3, mask: U8_1, seed: ti.u32,
                   start_radius: ti.f32, exclusion_radius: ti.i32, alpha: ti.template(), limit_lo: ti.i32,
                   limit_hi: ti.i32):
    """Start the episode `episode[e]` in every masked environment e (the first view comes after);
    row_counts is scratch (the BFS queue rows serve)."""
    # written for the masked environments only, and some never read
    for arr in ti.static((known, last_seen, step, found, spawned, step_limit, known_free, agent_pos, history,
                          target_pos)):
        copied_in(arr)
    for e in range(agent_pos.shape[0]):
        if mask[e]:
            start_env(maps, map_start, free_count, known, last_seen, episode, step, found, spawned, step_limit,
                      known_free, agent_pos, history, target_pos, e, seed, start_radius, ti.static(1 if alpha else 0),
                      limit_lo, limit_hi, target_pos.shape[1], known.shape[1], known.shape[2])
    if ti.static(alpha):
        copied_in(row_counts)
        place_alpha_targets(maps, episode, agent_pos, target_pos, row_counts, mask, 1, seed, exclusion_radius)
