"""The team's known map and the step at which each cell was last visible (docs/rules.md §World, shared map)."""
import taichi as ti

from .common import I8_3, I32_1, I32_2, I32_3, U8_1, U8_3, UNKNOWN, copied_in, map_of
from .visibility import D_COL, D_ROW


@ti.func
def refresh_env(maps: ti.template(), m: ti.i32, known: ti.template(), last_seen: ti.template(), now: ti.i32,
                agent_pos: ti.template(), disc: ti.template(), sight: ti.template(), known_free: ti.template(),
                e: ti.i32, num_agents: ti.template(), num_disc: ti.template()):
    """Environment e's part of `refresh_known`; the sizes may be compile-time constants or shape reads."""
    for a in range(num_agents):
        for p in range(num_disc):
            if sight[e, a, p]:
                cr = agent_pos[e, a, 0] + disc[p, D_ROW]
                cc = agent_pos[e, a, 1] + disc[p, D_COL]
                if known[e, cr, cc] == UNKNOWN and maps[m, cr, cc] == 0:
                    known_free[e] = known_free[e] + 1
                known[e, cr, cc] = ti.cast(maps[m, cr, cc], ti.i8)
                last_seen[e, cr, cc] = now


@ti.kernel
def refresh_known(maps: U8_3, known: I8_3, last_seen: I32_3, episode: I32_1, step: I32_1, agent_pos: I32_3,
                  disc: I32_2, sight: U8_3, known_free: I32_1, mask: U8_1):
    """Every cell an agent sees this step (`sight`, from the visibility kernel) becomes known
    (free or wall) and gets last_seen = now."""
    copied_in(last_seen)   # written where seen, never read
    for e in range(agent_pos.shape[0]):
        if mask[e]:
            refresh_env(maps, map_of(episode[e], maps.shape[0]), known, last_seen, step[e], agent_pos, disc, sight,
                        known_free, e, agent_pos.shape[1], disc.shape[0])


@ti.func
def clear_env_hw(known: ti.template(), last_seen: ti.template(), e: ti.i32, height: ti.template(),
                 width: ti.template()):
    """Forget environment e's known map at an episode start."""
    for r, c in ti.ndrange(height, width):
        known[e, r, c] = ti.i8(UNKNOWN)
        last_seen[e, r, c] = -1
