"""Episode start: forget the known map, place agents (and alpha targets), draw the step limit (docs/rules.md §World)."""
import taichi as ti

from .common import I8_3, I32_1, I32_2, I32_3, I32_4, STREAM_STEP_LIMIT, U8_1, U8_3, below, copied_in, draw_u32
from .movement import place_agents
from .targets import place_targets_alpha
from .timestamps import clear_env_hw


@ti.func
def start_env(maps: ti.template(), map_start: ti.template(), free_count: ti.template(), known: ti.template(),
              last_seen: ti.template(), episode: ti.template(), step: ti.template(), found: ti.template(),
              spawned: ti.template(), step_limit: ti.template(), known_free: ti.template(), agent_pos: ti.template(),
              history: ti.template(), target_pos: ti.template(), e: ti.i32, seed: ti.u32, start_radius: ti.f32,
              exclusion_radius: ti.i32, alpha: ti.i32, limit_lo: ti.i32, limit_hi: ti.i32, num_targets: ti.template(),
              height: ti.template(), width: ti.template()):
    """Start the episode `episode[e]` in environment e (the first view comes after)."""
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
    spawned[e] = 0
    if alpha:
        place_targets_alpha(maps, agent_pos, target_pos, e, ep, seed, exclusion_radius)
        spawned[e] = 1


@ti.kernel
def start_episodes(maps: U8_3, map_start: I32_2, free_count: I32_1, known: I8_3, last_seen: I32_3, episode: I32_1,
                   step: I32_1, found: I32_1, spawned: I32_1, step_limit: I32_1, known_free: I32_1,
                   agent_pos: I32_3, history: I32_4, target_pos: I32_3, mask: U8_1, seed: ti.u32,
                   start_radius: ti.f32, exclusion_radius: ti.i32, alpha: ti.i32, limit_lo: ti.i32, limit_hi: ti.i32):
    """Start the episode `episode[e]` in every masked environment e (the first view comes after)."""
    # written for the masked environments only, and some never read
    for arr in ti.static((known, last_seen, step, found, spawned, step_limit, known_free, agent_pos, history,
                          target_pos)):
        copied_in(arr)
    for e in range(agent_pos.shape[0]):
        if mask[e]:
            start_env(maps, map_start, free_count, known, last_seen, episode, step, found, spawned, step_limit,
                      known_free, agent_pos, history, target_pos, e, seed, start_radius, exclusion_radius, alpha,
                      limit_lo, limit_hi, target_pos.shape[1], known.shape[1], known.shape[2])
