"""The per-agent observation of SPEC 2 (Fig. 4): the team's timestamp map plus position marks.

The maps arrive flattened (known and last_seen as (E*H*W,), obs as (E*N*H*W,)): the CPU
backend indexes a flat row faster than a 4-d one, and this kernel is the widest write of a step.
"""
import taichi as ti

from .common import FREE, I32_1, I32_3, I32_4, U8_1, WALL

UNKNOWN_VALUE = 0.5
WALL_VALUE = 1.0
TAU_MAX = 0.3
SELF_MARKS = (-4.5, -5.5, -6.5)  # this agent now, 1 and 2 steps ago
OTHER_MARK = 5.5

I8_FLAT = ti.types.ndarray(dtype=ti.i8, ndim=1)
I32_FLAT = ti.types.ndarray(dtype=ti.i32, ndim=1)
F32_FLAT = ti.types.ndarray(dtype=ti.f32, ndim=1)


@ti.func
def trail_cell(history: ti.template(), e: ti.i32, a: ti.i32, t: ti.i32, back: ti.i32) -> ti.math.ivec2:
    """Position `back` steps ago; before the agent has it, its start cell."""
    slot = ti.max(t - back, 0) % history.shape[2]
    return ti.math.ivec2(history[e, a, slot, 0], history[e, a, slot, 1])


@ti.func
def write_row(obs: ti.template(), known: ti.template(), last_seen: ti.template(), e: ti.i32, r: ti.i32, now: ti.i32,
              inv_stale: ti.f32, num_agents: ti.i32, height: ti.i32, width: ti.i32):
    """One map row of every agent's observation: the team map is the same for all of them."""
    cells = height * width
    src = e * cells + r * width
    dst = e * num_agents * cells + r * width
    for c in range(width):
        k = known[src + c]
        age = ti.cast(now - last_seen[src + c], ti.f32)
        v = ti.select(k == WALL, WALL_VALUE, ti.select(k == FREE, TAU_MAX * ti.min(1.0, age * inv_stale),
                                                       UNKNOWN_VALUE))
        for a in range(num_agents):
            obs[dst + a * cells + c] = v


@ti.func
def write_marks(obs: ti.template(), history: ti.template(), agent_pos: ti.template(), e: ti.i32, t: ti.i32,
                height: ti.i32, width: ti.i32):
    num_agents = agent_pos.shape[1]
    cells = height * width
    for a in range(num_agents):
        base = (e * num_agents + a) * cells
        # lowest value first so that where marks overlap the highest one stays
        for back in ti.static(range(2, -1, -1)):
            cell = trail_cell(history, e, a, t, back)
            if ti.static(back == 0):
                cell = ti.math.ivec2(agent_pos[e, a, 0], agent_pos[e, a, 1])
            obs[base + cell[0] * width + cell[1]] = SELF_MARKS[back]
        for b in range(num_agents):
            if b != a:
                obs[base + agent_pos[e, b, 0] * width + agent_pos[e, b, 1]] = OTHER_MARK


@ti.kernel
def build_observation(known: I8_FLAT, last_seen: I32_FLAT, step: I32_1, agent_pos: I32_3, history: I32_4,
                      obs: F32_FLAT, mask: U8_1, stale_steps: ti.i32, height: ti.i32, width: ti.i32,
                      all_envs: ti.template()):
    """obs (E, N, H, W) flattened. `all_envs` builds every environment, one thread per map row;
    otherwise only the masked environments (final observations of finished episodes), one thread each."""
    inv_stale = 1.0 / stale_steps
    num_agents = agent_pos.shape[1]
    if ti.static(all_envs):
        for e, r in ti.ndrange(step.shape[0], height):
            write_row(obs, known, last_seen, e, r, step[e], inv_stale, num_agents, height, width)
        for e in range(step.shape[0]):
            write_marks(obs, history, agent_pos, e, step[e], height, width)
    else:
        for e in range(step.shape[0]):
            if mask[e]:
                for r in range(height):
                    write_row(obs, known, last_seen, e, r, step[e], inv_stale, num_agents, height, width)
                write_marks(obs, history, agent_pos, e, step[e], height, width)
