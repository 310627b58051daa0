"""The per-agent observation of docs/rules.md §Observation (Fig. 4): the team's timestamp map plus position marks.

obs arrives flattened to (E*N*H*W,): the CPU backend indexes a flat row faster than a 4-d one,
and this kernel is the widest write of a step. The team map (known, last_seen) arrives as (E, H, W)
or flattened to (E*H*W,) (`map_at` reads either); flat, the reads have constant strides, which on
the CPU takes a third fewer instructions than (E, H, W) indexing.

Elsewhere every storage is one argument of a kernel: on a backend that copies each tensor argument to the
device and back (Vulkan, Metal: Taichi does so for CPU tensors), two views of one tensor passed
side by side are two copies, and the copy-back of one overwrites what was written through the
other. So where the CPU writes the observation as int64 float pairs (`packed`), obs is that int64
view alone, and single floats (the position marks) are written into their half of a pair.
"""
import taichi as ti

from .common import FREE, I32_1, I32_3, I32_4, U8_1, WALL, copied_in

UNKNOWN_VALUE = 0.5
WALL_VALUE = 1.0
TAU_MAX = 0.3
SELF_MARKS = (-4.5, -5.5, -6.5)  # this agent now, 1 and 2 steps ago
OTHER_MARK = 5.5

I8_FLAT = ti.types.ndarray(dtype=ti.i8, ndim=1)
I32_FLAT = ti.types.ndarray(dtype=ti.i32, ndim=1)
F32_FLAT = ti.types.ndarray(dtype=ti.f32, ndim=1)
# a team map as (E, H, W) or flattened (E*H*W,): `map_at` reads either
I8_MAP = ti.types.ndarray(dtype=ti.i8)
I32_MAP = ti.types.ndarray(dtype=ti.i32)


@ti.func
def cell_value(k: ti.i8, seen_at: ti.i32, now: ti.i32, inv_stale: ti.f32) -> ti.f32:
    age = ti.cast(now - seen_at, ti.f32)
    return ti.select(k == WALL, WALL_VALUE, ti.select(k == FREE, TAU_MAX * ti.min(1.0, age * inv_stale),
                                                      UNKNOWN_VALUE))


@ti.kernel
def value_table(table: F32_FLAT, stale_steps: ti.i32):
    """table[i] = cell_value of a free cell of age i for i = 0..stale_steps + 1 (every older one shows the
    last), then the unknown and the wall values: the chunked observation looks cells up here instead
    of computing them (one load instead of a conversion, two multiplies and a min per cell)."""
    inv_stale = 1.0 / stale_steps
    for i in range(stale_steps + 2):
        table[i] = cell_value(ti.i8(FREE), 0, i, inv_stale)
    table[stale_steps + 2] = UNKNOWN_VALUE
    table[stale_steps + 3] = WALL_VALUE


@ti.func
def table_value(table: ti.template(), k: ti.i8, seen_at: ti.i32, now: ti.i32, stale_steps: ti.i32) -> ti.f32:
    """cell_value through `value_table`: ages past stale_steps + 1 give 0.3 * 1.0 like every age from there."""
    i = ti.select(k == FREE, ti.min(now - seen_at, stale_steps + 1), ti.select(k == WALL, stale_steps + 3,
                                                                                stale_steps + 2))
    return table[i]


@ti.func
def trail_ring(history: ti.template(), e: ti.i32, a: ti.i32, t: ti.i32, back: ti.i32,
               ring: ti.template()) -> ti.math.ivec2:
    """Position `back` steps ago; before the agent has it, its start cell."""
    slot = ti.max(t - back, 0) % ring
    return ti.math.ivec2(history[e, a, slot, 0], history[e, a, slot, 1])


@ti.func
def map_at(arr: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32, height: ti.template(), width: ti.template()):
    """arr[e, r, c] of a team map given as (E, H, W) or flattened to (E*H*W,)."""
    if ti.static(len(arr.shape) == 1):
        return arr[(e * height + r) * width + c]
    else:
        return arr[e, r, c]


def packs(width: int, cell_threads: bool) -> bool:
    """Whether the one-thread-per-environment observation stores int64 float pairs: rows of even width."""
    return not cell_threads and width % 2 == 0


@ti.func
def store_value(obs: ti.template(), i: ti.i32, v: ti.f32, packed: ti.template()):
    """obs element i = v, obs being the float32 elements or, `packed`, their int64 pairs (little-endian:
    element 2j in the low half of word j)."""
    if ti.static(packed):
        shift = ti.cast((i % 2) * 32, ti.u64)
        word = ti.cast(obs[i // 2], ti.u64)
        bits = ti.cast(ti.bit_cast(ti.cast(v, ti.f32), ti.u32), ti.u64)
        obs[i // 2] = ti.cast((word & ~(ti.u64(0xFFFFFFFF) << shift)) | (bits << shift), ti.i64)
    else:
        obs[i] = v


@ti.func
def write_row(obs: ti.template(), known: ti.template(), last_seen: ti.template(), e: ti.i32, r: ti.i32, now: ti.i32,
              inv_stale: ti.f32, num_agents: ti.template(), height: ti.template(), width: ti.template()):
    """One map row of every agent's observation (float32 elements): the team map is the same for all of them."""
    cells = height * width
    dst = e * num_agents * cells + r * width
    for c in range(width):
        v = cell_value(map_at(known, e, r, c, height, width), map_at(last_seen, e, r, c, height, width), now,
                       inv_stale)
        for a in range(num_agents):
            obs[dst + a * cells + c] = v


CELL_CHUNK = 32   # cells one thread computes before it stores them (unrolled at compile time)


def cell_chunk(cells: int) -> int:
    """The largest even divisor of `cells` up to CELL_CHUNK (0 if none)."""
    return max([d for d in range(2, min(cells, CELL_CHUNK) + 1, 2) if cells % d == 0] or [0])


@ti.func
def write_chunk(obs64: ti.template(), known: ti.template(), last_seen: ti.template(), table: ti.template(), e: ti.i32,
                r: ti.i32, q: ti.i32, now: ti.i32, stale_steps: ti.i32, num_agents: ti.template(),
                height: ti.template(), width: ti.template(), chunk: ti.template()):
    """Cells chunk*q .. chunk*(q+1)-1 of row r of environment e's team map into every agent's observation.

    The values are computed first, unrolled into registers: no store intervenes, so the inputs'
    data pointers are loaded once and LLVM can vectorise the arithmetic. Then they are stored as
    int64 pairs: Taichi 1.7's CPU code reloads an ndarray's data pointer before every store, so
    halving the stores matters more than their width."""
    cells = ti.static(height * width)
    col = q * chunk
    bits = ti.Vector([ti.u32(0)] * chunk, dt=ti.u32)
    for i in ti.static(range(chunk)):
        bits[i] = ti.bit_cast(table_value(table, map_at(known, e, r, col + i, height, width),
                                          map_at(last_seen, e, r, col + i, height, width), now, stale_steps), ti.u32)
    for a in range(num_agents):
        dst = ((e * num_agents + a) * cells + r * width + col) // 2
        for j in ti.static(range(chunk // 2)):
            obs64[dst + j] = ti.cast(ti.cast(bits[2 * j], ti.u64) | (ti.cast(bits[2 * j + 1], ti.u64) << ti.u64(32)),
                                     ti.i64)


@ti.func
def write_marks(obs: ti.template(), history: ti.template(), agent_pos: ti.template(), e: ti.i32, t: ti.i32,
                height: ti.i32, width: ti.i32):
    write_marks_n(obs, history, agent_pos, e, t, agent_pos.shape[1], history.shape[2], height, width, False)


@ti.func
def write_marks_n(obs: ti.template(), history: ti.template(), agent_pos: ti.template(), e: ti.i32, t: ti.i32,
                  num_agents: ti.template(), ring: ti.template(), height: ti.template(), width: ti.template(),
                  packed: ti.template()):
    """The position marks of environment e into obs (float32 elements, or int64 pairs where `packed`)."""
    cells = height * width
    for a in range(num_agents):
        base = (e * num_agents + a) * cells
        # lowest value first so that where marks overlap the highest one stays
        for back in ti.static(range(2, -1, -1)):
            cell = trail_ring(history, e, a, t, back, ring)
            if ti.static(back == 0):
                cell = ti.math.ivec2(agent_pos[e, a, 0], agent_pos[e, a, 1])
            store_value(obs, base + cell[0] * width + cell[1], SELF_MARKS[back], packed)
        for b in range(num_agents):
            if b != a:
                store_value(obs, base + agent_pos[e, b, 0] * width + agent_pos[e, b, 1], OTHER_MARK, packed)


@ti.kernel
def build_observation(known: I8_FLAT, last_seen: I32_FLAT, step: I32_1, agent_pos: I32_3, history: I32_4,
                      obs: F32_FLAT, mask: U8_1, stale_steps: ti.i32, height: ti.i32, width: ti.i32,
                      all_envs: ti.template()):
    """obs (E, N, H, W) flattened. `all_envs` builds every environment, one thread per map row;
    otherwise only the masked environments (final observations of finished episodes), one thread each."""
    inv_stale = 1.0 / stale_steps
    num_agents = agent_pos.shape[1]
    copied_in(obs)   # written for the masked environments only, never read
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


@ti.func
def write_cell(obs: ti.template(), known: ti.template(), last_seen: ti.template(), step: ti.template(), i: ti.i32,
               inv_stale: ti.f32, num_agents: ti.template(), height: ti.template(), width: ti.template()):
    """Flat observation element i from the team map: one thread per element, so that on a GPU a
    warp's stores land in consecutive addresses."""
    cells = ti.static(height * width)
    e = i // (num_agents * cells)
    c = i % cells
    r, col = c // width, c % width
    obs[i] = cell_value(map_at(known, e, r, col, height, width), map_at(last_seen, e, r, col, height, width), step[e],
                        inv_stale)


@ti.func
def write_env_observation(obs: ti.template(), known: ti.template(), last_seen: ti.template(), table: ti.template(),
                          step: ti.template(), agent_pos: ti.template(), history: ti.template(), e: ti.i32,
                          stale_steps: ti.i32, inv_stale: ti.f32, num_agents: ti.template(), height: ti.template(),
                          width: ti.template(), ring: ti.template()):
    """Environment e's observation in one thread (CPU): for an even width in chunks of a row's cells
    stored as float pairs (obs is the int64 view, `packs`), else row by row; then the position marks."""
    packed = ti.static(packs(width, False))
    if ti.static(packed):
        chunk = ti.static(cell_chunk(width))
        for r in range(height):
            for q in range(width // chunk):
                write_chunk(obs, known, last_seen, table, e, r, q, step[e], stale_steps, num_agents, height, width,
                            chunk)
    else:
        for r in range(height):
            write_row(obs, known, last_seen, e, r, step[e], inv_stale, num_agents, height, width)
    write_marks_n(obs, history, agent_pos, e, step[e], num_agents, ring, height, width, packed)


@ti.func
def write_observation(obs: ti.template(), known: ti.template(), last_seen: ti.template(), table: ti.template(),
                      step: ti.template(), agent_pos: ti.template(), history: ti.template(), stale_steps: ti.i32,
                      inv_stale: ti.f32, num_agents: ti.template(), height: ti.template(), width: ti.template(),
                      ring: ti.template(), cell_threads: ti.template()):
    """Every environment's observation (parallel loops: call it at a kernel's outermost scope); obs
    as `env.observation_argument` gives it.

    `cell_threads` (GPU): one thread per element, so that a warp's stores are consecutive, then
    the marks. Otherwise one thread per environment (`write_env_observation`): one parallel loop,
    so one wait for the slowest thread, which on a busy CPU is the cost of a loop."""
    if ti.static(cell_threads):
        for i in range(step.shape[0] * num_agents * height * width):
            write_cell(obs, known, last_seen, step, i, inv_stale, num_agents, height, width)
        for e in range(step.shape[0]):
            write_marks_n(obs, history, agent_pos, e, step[e], num_agents, ring, height, width, False)
    else:
        for e in range(step.shape[0]):
            write_env_observation(obs, known, last_seen, table, step, agent_pos, history, e, stale_steps, inv_stale,
                                  num_agents, height, width, ring)


@ti.kernel
def build_observation_static(known: I8_MAP, last_seen: I32_MAP, table: F32_FLAT, step: I32_1, agent_pos: I32_3,
                             history: I32_4, obs: ti.types.ndarray(ndim=1), stale_steps: ti.i32,
                             num_agents: ti.template(), height: ti.template(), width: ti.template(),
                             ring: ti.template(), cell_threads: ti.template()):
    """`build_observation` of every environment, compiled for one (agents, height, width, ring):
    constant sizes give constant strides and loop bounds. known and last_seen are (E, H, W) or flat,
    obs is `env.observation_argument(obs, width, cell_threads)`, table the `value_table` of stale_steps."""
    write_observation(obs, known, last_seen, table, step, agent_pos, history, stale_steps, 1.0 / stale_steps,
                      num_agents, height, width, ring, cell_threads)
