"""Helpers shared by the kernels: the counter-based random generator and grid look-ups.

Every random draw is a hash of (seed, episode, step, stream, entity, draw), so an
episode's course depends only on the seed, its index and the actions it gets,
never on how many environments run beside it or on the backend.
"""
import taichi as ti

# ndarray types of the state tensors (torch tensors handed in zero-copy)
I8_3 = ti.types.ndarray(dtype=ti.i8, ndim=3)
U8_1 = ti.types.ndarray(dtype=ti.u8, ndim=1)
U8_2 = ti.types.ndarray(dtype=ti.u8, ndim=2)
U8_3 = ti.types.ndarray(dtype=ti.u8, ndim=3)
I32_1 = ti.types.ndarray(dtype=ti.i32, ndim=1)
I32_2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
I32_3 = ti.types.ndarray(dtype=ti.i32, ndim=3)
I32_4 = ti.types.ndarray(dtype=ti.i32, ndim=4)
F32_2 = ti.types.ndarray(dtype=ti.f32, ndim=2)
F32_4 = ti.types.ndarray(dtype=ti.f32, ndim=4)
F32_3 = ti.types.ndarray(dtype=ti.f32, ndim=3)

# Random streams: one per kind of draw, so that adding a draw of one kind never shifts another.
STREAM_START_CENTRE = 1
STREAM_AGENT_PLACE = 2
STREAM_TARGET_PLACE = 3
STREAM_TARGET_WALK = 4
STREAM_VIEW_RADIUS = 5
STREAM_BETA_SPAWN = 6
STREAM_STEP_LIMIT = 7
STREAM_POLICY_ACTION = 8   # planners' uniformly random actions (kernels/sampling.py)
STREAM_POLICY_SAMPLE = 9   # categorical sampling of learned policies' actions (kernels/sampling.py)

UNKNOWN = -1
FREE = 0
WALL = 1

NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))  # (d_row, d_col) in the action order: up, down, left, right


@ti.func
def mix32(h: ti.u32) -> ti.u32:
    # lowbias32 finaliser (Wellons): full avalanche on 32 bits with two multiplies
    h ^= h >> 16
    h *= ti.u32(0x7FEB352D)
    h ^= h >> 15
    h *= ti.u32(0x846CA68B)
    h ^= h >> 16
    return h


@ti.func
def draw_u32(seed: ti.u32, episode: ti.i32, step: ti.i32, stream: ti.i32, entity: ti.i32, draw: ti.i32) -> ti.u32:
    h = mix32(seed ^ ti.u32(0x9E3779B9))
    h = mix32(h ^ ti.cast(episode, ti.u32))
    h = mix32(h ^ ti.cast(step, ti.u32))
    h = mix32(h ^ (ti.cast(stream, ti.u32) * ti.u32(0x85EBCA6B)))
    h = mix32(h ^ ti.cast(entity, ti.u32))
    h = mix32(h ^ ti.cast(draw, ti.u32))
    return h


@ti.func
def below(h: ti.u32, n: ti.i32) -> ti.i32:
    """An integer uniform in [0, n) from a hash (n >= 1): the high 32 bits of h * n, bias-free enough."""
    return ti.cast((ti.cast(h, ti.u64) * ti.cast(n, ti.u64)) >> ti.u64(32), ti.i32)


@ti.func
def is_wall_hw(maps: ti.template(), m: ti.i32, r: ti.i32, c: ti.i32, height: ti.template(),
               width: ti.template()) -> ti.i32:
    """1 where (r, c) of map m is a wall or outside the height x width grid (sizes may be compile-time)."""
    wall = 1
    if 0 <= r < height and 0 <= c < width:
        wall = ti.cast(maps[m, r, c], ti.i32)
    return wall


@ti.func
def is_wall(maps: ti.template(), m: ti.i32, r: ti.i32, c: ti.i32) -> ti.i32:
    """1 where (r, c) of map m is a wall or outside the grid."""
    return is_wall_hw(maps, m, r, c, maps.shape[1], maps.shape[2])


@ti.func
def map_of(episode: ti.i32, num_maps: ti.i32) -> ti.i32:
    return episode % num_maps


@ti.func
def copied_in(arr: ti.template()):
    """Makes `arr` an argument the kernel reads, without reading it at run time.

    Where Taichi copies a CPU tensor to the device and back at each launch (Vulkan, Metal), it
    copies in only the arguments the kernel reads, but copies back every argument it writes, whole:
    the elements of a write-only argument that the kernel leaves alone come back as whatever the
    device buffer held. A kernel that writes part of an array (a mask, a subset of rows) and never
    reads it calls this for that array, once, anywhere in the kernel."""
    if arr.shape[0] < 0:
        if ti.static(len(arr.shape) == 1):
            arr[0] = arr[0]
        elif ti.static(len(arr.shape) == 2):
            arr[0, 0] = arr[0, 0]
        elif ti.static(len(arr.shape) == 3):
            arr[0, 0, 0] = arr[0, 0, 0]
        else:
            arr[0, 0, 0, 0] = arr[0, 0, 0, 0]
