"""The per-agent reward r = r_e + r_s of docs/rules.md §Reward (eqs. 1-2)."""
import taichi as ti

from .common import F32_2, I32_2, U8_2


@ti.func
def reward_of(new_cells: ti.template(), collided: ti.template(), repeat_term: ti.template(), found_by: ti.template(),
              freshness: ti.template(), reward: ti.template(), e: ti.i32, a: ti.i32, explore_scale: ti.f32,
              explore_weight: ti.f32, collision_weight: ti.f32, repeat_weight: ti.f32, find_reward: ti.f32,
              view_weight: ti.f32, view_offset: ti.f32):
    # eq. 1: r_e = 0.1 (4 m_ex - 30 i_c + i)
    r_e = explore_scale * (explore_weight * new_cells[e, a] - collision_weight * collided[e, a]
                           + repeat_weight * repeat_term[e, a])
    # eq. 2: r_s = 0.1 per target found, else 0.03 sum(1 - tau_i / 0.3) - 1
    r_s = find_reward * found_by[e, a]
    if found_by[e, a] == 0:
        r_s = view_weight * freshness[e, a] - view_offset
    reward[e, a] = r_e + r_s


@ti.kernel
def combine_reward(new_cells: I32_2, collided: U8_2, repeat_term: I32_2, found_by: I32_2, freshness: F32_2,
                   reward: F32_2, explore_scale: ti.f32, explore_weight: ti.f32, collision_weight: ti.f32,
                   repeat_weight: ti.f32, find_reward: ti.f32, view_weight: ti.f32, view_offset: ti.f32):
    for e, a in reward:
        reward_of(new_cells, collided, repeat_term, found_by, freshness, reward, e, a, explore_scale, explore_weight,
                  collision_weight, repeat_weight, find_reward, view_weight, view_offset)
