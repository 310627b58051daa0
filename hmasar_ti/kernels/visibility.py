"""Line of sight and the per-agent view terms of the reward (docs/rules.md §World Visibility, 3 m_ex and r_s).

A cell c is visible from a at radius r when |c - a| <= r and every cell strictly
between them on the rounded line a + round(k * d / L), k = 1..L-1, is free.
"""
import numpy as np
import taichi as ti

from .common import (F32_2, I8_3, I32_1, I32_2, I32_3, STREAM_VIEW_RADIUS, U8_1, U8_3, UNKNOWN, below, copied_in,
                     draw_u32, is_wall_hw, map_of)

# columns of a disc table row: offset, squared distance, number of cells between, then those cells
D_ROW, D_COL, D_DIST2, D_COUNT, D_CELLS = 0, 1, 2, 3, 4


def disc_table(max_radius: int) -> np.ndarray:
    """Every offset within `max_radius`, nearest first, with the cells strictly between it and the
    centre on its rounded line (halves away from zero, as `round_ratio`): (P, 4 + 2 * (max_radius - 1))
    int32. Computing the lines once lets the view kernels check a cell with table reads only."""
    rows = []
    width = D_CELLS + 2 * max(max_radius - 1, 0)
    for dr in range(-max_radius, max_radius + 1):
        for dc in range(-max_radius, max_radius + 1):
            if dr * dr + dc * dc > max_radius * max_radius:
                continue
            span = max(abs(dr), abs(dc))
            row = [dr, dc, dr * dr + dc * dc, max(span - 1, 0)]
            for k in range(1, span):
                row += [int(np.sign(k * dr)) * ((2 * abs(k * dr) + span) // (2 * span)),
                        int(np.sign(k * dc)) * ((2 * abs(k * dc) + span) // (2 * span))]
            rows.append(row + [0] * (width - len(row)))
    rows.sort(key=lambda r: (r[D_DIST2], r[D_ROW], r[D_COL]))
    return np.array(rows, dtype=np.int32).reshape(-1, width)


@ti.func
def round_ratio(x: ti.i32, n: ti.i32) -> ti.i32:
    """round(x / n) with halves away from zero, for n > 0, in integers so every backend agrees."""
    q = (2 * ti.abs(x) + n) // (2 * n)
    if x < 0:
        q = -q
    return q


@ti.func
def line_clear(maps: ti.template(), m: ti.i32, ar: ti.i32, ac: ti.i32, cr: ti.i32, cc: ti.i32, height: ti.template(),
               width: ti.template()) -> ti.i32:
    dr = cr - ar
    dc = cc - ac
    span = ti.max(ti.abs(dr), ti.abs(dc))
    clear = 1
    for k in range(1, span):
        if is_wall_hw(maps, m, ar + round_ratio(k * dr, span), ac + round_ratio(k * dc, span), height, width):
            clear = 0
    return clear


@ti.func
def visible_hw(maps: ti.template(), m: ti.i32, ar: ti.i32, ac: ti.i32, cr: ti.i32, cc: ti.i32, radius: ti.i32,
               height: ti.template(), width: ti.template()) -> ti.i32:
    """1 when cell (cr, cc) is inside the height x width grid, within `radius` of (ar, ac) and in its line of sight."""
    dr = cr - ar
    dc = cc - ac
    seen = 0
    if 0 <= cr < height and 0 <= cc < width and dr * dr + dc * dc <= radius * radius:
        seen = line_clear(maps, m, ar, ac, cr, cc, height, width)
    return seen


@ti.func
def visible(maps: ti.template(), m: ti.i32, ar: ti.i32, ac: ti.i32, cr: ti.i32, cc: ti.i32, radius: ti.i32) -> ti.i32:
    return visible_hw(maps, m, ar, ac, cr, cc, radius, maps.shape[1], maps.shape[2])


@ti.func
def draw_radius(radius_choices: ti.template(), seed: ti.u32, episode: ti.i32, step: ti.i32, agent: ti.i32) -> ti.i32:
    h = draw_u32(seed, episode, step, STREAM_VIEW_RADIUS, agent, 0)
    return radius_choices[below(h, radius_choices.shape[0])]


@ti.func
def disc_visible(maps: ti.template(), m: ti.i32, disc: ti.template(), p: ti.i32, ar: ti.i32, ac: ti.i32,
                 radius: ti.i32, height: ti.template(), width: ti.template()) -> ti.i32:
    """1 when the cell at disc offset p from (ar, ac) is inside the grid, within `radius` and in sight."""
    cr = ar + disc[p, D_ROW]
    cc = ac + disc[p, D_COL]
    seen = 0
    if disc[p, D_DIST2] <= radius * radius and 0 <= cr < height and 0 <= cc < width:
        seen = 1
        for k in range(disc[p, D_COUNT]):
            if maps[m, ar + disc[p, D_CELLS + 2 * k], ac + disc[p, D_CELLS + 2 * k + 1]] != 0:
                seen = 0
    return seen


@ti.func
def view_agent(maps: ti.template(), m: ti.i32, known: ti.template(), last_seen: ti.template(), episode: ti.i32,
               step: ti.i32, agent_pos: ti.template(), radius_choices: ti.template(), disc: ti.template(),
               view_r: ti.template(), sight: ti.template(), new_cells: ti.template(), freshness: ti.template(),
               e: ti.i32, a: ti.i32, seed: ti.u32, inv_stale: ti.f32, num_disc: ti.template(), height: ti.template(),
               width: ti.template()):
    """Agent (e, a)'s part of `view_terms`; the sizes may be compile-time constants or shape reads."""
    shown_at = step - 1
    radius = draw_radius(radius_choices, seed, episode, step, a)
    view_r[e, a] = radius
    ar = agent_pos[e, a, 0]
    ac = agent_pos[e, a, 1]
    revealed = 0
    fresh = 0.0
    for p in range(num_disc):
        seen = disc_visible(maps, m, disc, p, ar, ac, radius, height, width)
        sight[e, a, p] = ti.cast(seen, ti.u8)
        cr = ar + disc[p, D_ROW]
        cc = ac + disc[p, D_COL]
        if seen and maps[m, cr, cc] == 0:
            if known[e, cr, cc] == UNKNOWN:
                revealed += 1  # unknown counts as tau = 0.3: adds nothing to fresh
            else:
                age = ti.cast(shown_at - last_seen[e, cr, cc], ti.f32)
                fresh += 1.0 - ti.min(1.0, age * inv_stale)
    new_cells[e, a] = revealed
    freshness[e, a] = fresh


@ti.kernel
def view_terms(maps: U8_3, known: I8_3, last_seen: I32_3, episode: I32_1, step: I32_1, agent_pos: I32_3,
               radius_choices: I32_1, disc: I32_2, view_r: I32_2, sight: U8_3, new_cells: I32_2, freshness: F32_2,
               mask: U8_1, seed: ti.u32, stale_steps: ti.i32):
    """Draw each agent's radius for this step and record which disc offsets it sees in `sight`
    (E, N, P); then count, against the map as it was before this step's refresh, the free cells it
    reveals (m_ex) and the sum of (1 - tau / 0.3) over the free cells it sees (r_s), with tau as the
    observation the agent acted on showed it (now - 1)."""
    inv_stale = 1.0 / stale_steps
    # written for the masked environments only, never read
    for arr in ti.static((view_r, sight, new_cells, freshness)):
        copied_in(arr)
    for e, a in view_r:
        if mask[e]:
            view_agent(maps, map_of(episode[e], maps.shape[0]), known, last_seen, episode[e], step[e], agent_pos,
                       radius_choices, disc, view_r, sight, new_cells, freshness, e, a, seed, inv_stale,
                       disc.shape[0], maps.shape[1], maps.shape[2])
