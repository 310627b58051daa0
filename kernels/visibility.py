"""Line of sight and the per-agent view terms of the reward (SPEC 1 Visibility, 3 m_ex and r_s).

A cell c is visible from a at radius r when |c - a| <= r and every cell strictly
between them on the rounded line a + round(k * d / L), k = 1..L-1, is free.
"""
import taichi as ti

from .common import (F32_2, I8_3, I32_1, I32_2, I32_3, STREAM_VIEW_RADIUS, U8_1, U8_3, UNKNOWN, below,
                     draw_u32, is_wall, map_of)


@ti.func
def round_ratio(x: ti.i32, n: ti.i32) -> ti.i32:
    """round(x / n) with halves away from zero, for n > 0, in integers so every backend agrees."""
    q = (2 * ti.abs(x) + n) // (2 * n)
    if x < 0:
        q = -q
    return q


@ti.func
def line_clear(maps: ti.template(), m: ti.i32, ar: ti.i32, ac: ti.i32, cr: ti.i32, cc: ti.i32) -> ti.i32:
    dr = cr - ar
    dc = cc - ac
    span = ti.max(ti.abs(dr), ti.abs(dc))
    clear = 1
    for k in range(1, span):
        if is_wall(maps, m, ar + round_ratio(k * dr, span), ac + round_ratio(k * dc, span)):
            clear = 0
    return clear


@ti.func
def visible(maps: ti.template(), m: ti.i32, ar: ti.i32, ac: ti.i32, cr: ti.i32, cc: ti.i32, radius: ti.i32) -> ti.i32:
    """1 when cell (cr, cc) is inside the grid, within `radius` of (ar, ac) and in its line of sight."""
    dr = cr - ar
    dc = cc - ac
    seen = 0
    if 0 <= cr < maps.shape[1] and 0 <= cc < maps.shape[2] and dr * dr + dc * dc <= radius * radius:
        seen = line_clear(maps, m, ar, ac, cr, cc)
    return seen


@ti.func
def draw_radius(radius_choices: ti.template(), seed: ti.u32, episode: ti.i32, step: ti.i32, agent: ti.i32) -> ti.i32:
    h = draw_u32(seed, episode, step, STREAM_VIEW_RADIUS, agent, 0)
    return radius_choices[below(h, radius_choices.shape[0])]


@ti.kernel
def view_terms(maps: U8_3, known: I8_3, last_seen: I32_3, episode: I32_1, step: I32_1, agent_pos: I32_3,
               radius_choices: I32_1, view_r: I32_2, new_cells: I32_2, freshness: F32_2, mask: U8_1,
               seed: ti.u32, stale_steps: ti.i32, max_radius: ti.i32):
    """Draw each agent's radius for this step, then count, against the map as it was before this
    step's refresh, the free cells it reveals (m_ex) and the sum of (1 - tau / 0.3) over the free
    cells it sees (r_s), with tau as the observation the agent acted on showed it (now - 1)."""
    for e in range(agent_pos.shape[0]):
        if mask[e]:
            m = map_of(episode[e], maps.shape[0])
            shown_at = step[e] - 1
            for a in range(agent_pos.shape[1]):
                radius = draw_radius(radius_choices, seed, episode[e], step[e], a)
                view_r[e, a] = radius
                ar = agent_pos[e, a, 0]
                ac = agent_pos[e, a, 1]
                revealed = 0
                fresh = 0.0
                for dr, dc in ti.ndrange((-max_radius, max_radius + 1), (-max_radius, max_radius + 1)):
                    cr = ar + dr
                    cc = ac + dc
                    if visible(maps, m, ar, ac, cr, cc, radius) and maps[m, cr, cc] == 0:
                        if known[e, cr, cc] == UNKNOWN:
                            revealed += 1  # unknown counts as tau = 0.3: adds nothing to fresh
                        else:
                            age = ti.cast(shown_at - last_seen[e, cr, cc], ti.f32)
                            fresh += 1.0 - ti.min(1.0, age / stale_steps)
                new_cells[e, a] = revealed
                freshness[e, a] = fresh
