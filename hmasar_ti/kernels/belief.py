"""Target belief (docs/rules.md §Belief, Fig. 1): where the targets not yet found can be, given the team's observations.

belief[e, r, c] is the expected number of missing targets on cell (r, c) of environment e; it lives
on the cells that may hold one, the known free cells and the unknown cells (assumed free), and sums
to K - found. One launch of `update_belief` per step (after the env step, before the planner):

1. diffuse by the random walk of docs/rules.md §World: a cell keeps p / (n + 1) and passes p / (n + 1) to each of
   its n open 4-neighbours (open = inside the grid and not a known wall; an unknown cell counts as
   free, as a target there would see it). Mass on a cell that has just turned out to be a wall is
   dropped, not diffused: no target ever stood there;
2. zero the cells an agent sees this step (last_seen == now): any target on them was found;
3. renormalise to the number of targets still missing (the posterior of K - found exchangeable,
   independent walkers after a negative observation of the seen cells).

The belief starts once targets exist (`spawned`, the docs/rules.md §World event; in beta its moment depends on the
map's free area, which the known map alone does not tell):

* alpha: uniform over the open cells not visible at `exclusion_radius` from any agent's cell (the
  start cells in step 0). The line of sight is checked on the known map: an unknown cell on the
  line counts as blocking, so a cell is excluded only where the team could see that it was visible;
* beta (`alpha` = 0), in the spawn step: `min_explored` targets uniformly on the known free cells not
  seen now, the rest uniformly on all free cells not seen now. Unknown cells are free with the
  probability q = min(1, F_u / U), U unknown cells, F_u = known_free * (1 - beta_spawn) / beta_spawn
  the free cells still unknown: the spawn fires the first step the known free cells reach
  beta_spawn of all free cells, so the free area is about known_free / beta_spawn.

Where every candidate cell has been seen (total mass 0 with targets still missing) the belief
restarts uniform over the open cells not seen now. Every sum runs serially inside one environment's
thread, so the values do not depend on the batch size.
"""
import taichi as ti

from .common import FREE, I8_3, I32_1, I32_2, I32_3, NEIGHBOURS, U8_1, UNKNOWN, WALL, F32_3
from .visibility import round_ratio

F32_1 = ti.types.ndarray(dtype=ti.f32, ndim=1)

# state columns
OWNER = 0           # episode index the row belongs to; a new episode restarts the belief
PHASE = 1           # PHASE_WAIT: no target exists yet (or not started); PHASE_TRACK: belief live
STATE_COLUMNS = 2
PHASE_WAIT = 0
PHASE_TRACK = 1


@ti.func
def is_open(known: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32) -> ti.i32:
    """1 where a target could stand: inside the grid and not a known wall."""
    out = 0
    if 0 <= r < known.shape[1] and 0 <= c < known.shape[2]:
        out = ti.cast(known[e, r, c] != WALL, ti.i32)
    return out


@ti.func
def open_neighbours(known: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32) -> ti.i32:
    n = 0
    for k in ti.static(range(4)):
        n += is_open(known, e, r + NEIGHBOURS[k][0], c + NEIGHBOURS[k][1])
    return n


@ti.func
def outflow(known: ti.template(), belief: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32) -> ti.f32:
    """p / (n + 1): what an open cell keeps and passes to each open neighbour (0 on known walls)."""
    out = 0.0
    if known[e, r, c] != WALL:
        out = belief[e, r, c] / ti.cast(open_neighbours(known, e, r, c) + 1, ti.f32)
    return out


@ti.func
def inflow(share: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32) -> ti.f32:
    """The mass on cell (r, c) after one step of the walk, from the outflow shares of it and its neighbours."""
    p = share[e, r, c]
    for k in ti.static(range(4)):
        nr = r + NEIGHBOURS[k][0]
        nc = c + NEIGHBOURS[k][1]
        if 0 <= nr < share.shape[1] and 0 <= nc < share.shape[2]:
            p += share[e, nr, nc]
    return p


@ti.func
def seen_from(known: ti.template(), ar: ti.i32, ac: ti.i32, e: ti.i32, r: ti.i32, c: ti.i32,
              radius: ti.i32) -> ti.i32:
    """1 when the known map shows (r, c) within `radius` of (ar, ac) with every cell between known free."""
    dr = r - ar
    dc = c - ac
    out = 0
    if dr * dr + dc * dc <= radius * radius:
        out = 1
        span = ti.max(ti.abs(dr), ti.abs(dc))
        for k in range(1, span):
            if known[e, ar + round_ratio(k * dr, span), ac + round_ratio(k * dc, span)] != FREE:
                out = 0
    return out


@ti.func
def alpha_eligible(known: ti.template(), agent_pos: ti.template(), e: ti.i32, r: ti.i32, c: ti.i32,
                   radius: ti.i32) -> ti.i32:
    out = 1
    for a in range(agent_pos.shape[1]):
        if seen_from(known, agent_pos[e, a, 0], agent_pos[e, a, 1], e, r, c, radius):
            out = 0
    return out


@ti.func
def start_alpha(known: ti.template(), last_seen: ti.template(), agent_pos: ti.template(), out: ti.template(),
                e: ti.i32, now: ti.i32, radius: ti.i32):
    """Unnormalised alpha prior into out[e]: 1 on the eligible open cells not seen now."""
    count = 0
    for r in range(known.shape[1]):
        for c in range(known.shape[2]):
            v = 0.0
            if known[e, r, c] != WALL and last_seen[e, r, c] != now and alpha_eligible(known, agent_pos, e, r, c,
                                                                                        radius):
                v = 1.0
                count += 1
            out[e, r, c] = v
    if count == 0:   # docs/rules.md §World: with no eligible cell the targets start on any free cell
        uniform_unseen(known, last_seen, out, e, now)


@ti.func
def start_beta(known: ti.template(), last_seen: ti.template(), out: ti.template(), e: ti.i32, now: ti.i32,
               num_targets: ti.i32, beta_spawn: ti.f32, min_explored: ti.i32):
    """Beta prior (expected targets per cell) into out[e] in the spawn step."""
    hidden_known = 0
    known_free = 0
    unknown = 0
    for r in range(known.shape[1]):
        for c in range(known.shape[2]):
            k = known[e, r, c]
            if k == FREE:
                known_free += 1
                if last_seen[e, r, c] != now:
                    hidden_known += 1
            elif k == UNKNOWN:
                unknown += 1
    q = 0.0
    if unknown > 0:
        q = 1.0
        if beta_spawn > 0.0:
            q = ti.min(1.0, ti.cast(known_free, ti.f32) * (1.0 - beta_spawn) / beta_spawn / ti.cast(unknown, ti.f32))
    on_known = 0
    if hidden_known > 0:
        on_known = ti.min(min_explored, num_targets)
    rest = ti.cast(num_targets - on_known, ti.f32)
    pool = ti.cast(hidden_known, ti.f32) + q * ti.cast(unknown, ti.f32)
    known_mass = 0.0
    unknown_mass = 0.0
    if hidden_known > 0:
        known_mass = ti.cast(on_known, ti.f32) / ti.cast(hidden_known, ti.f32)
    if pool > 0.0:
        known_mass += rest / pool
        unknown_mass = rest * q / pool
    for r in range(known.shape[1]):
        for c in range(known.shape[2]):
            k = known[e, r, c]
            v = 0.0
            if k == FREE and last_seen[e, r, c] != now:
                v = known_mass
            elif k == UNKNOWN:
                v = unknown_mass
            out[e, r, c] = v


@ti.func
def uniform_unseen(known: ti.template(), last_seen: ti.template(), out: ti.template(), e: ti.i32, now: ti.i32):
    for r in range(known.shape[1]):
        for c in range(known.shape[2]):
            out[e, r, c] = ti.select(known[e, r, c] != WALL and last_seen[e, r, c] != now, 1.0, 0.0)


@ti.kernel
def update_belief(known: I8_3, last_seen: I32_3, step: I32_1, episode: I32_1, agent_pos: I32_3, spawned: I32_1,
                  found: I32_1, active: U8_1, belief: F32_3, scratch: F32_3, state: I32_2, scale: F32_1,
                  num_targets: ti.i32, alpha: ti.i32, beta_spawn: ti.f32, min_explored: ti.i32,
                  exclusion_radius: ti.i32):
    """One step of the belief of every active environment (see the module docstring).

    belief: (E, H, W) f32, updated in place; scratch: (E, H, W) f32 (the outflow shares); state:
    (E, STATE_COLUMNS) i32; scale: (E,) f32 scratch (missing / mass before the normalisation)."""
    for e in range(state.shape[0]):
        if active[e] and state[e, OWNER] != episode[e]:
            state[e, OWNER] = episode[e]
            state[e, PHASE] = PHASE_WAIT
    # 1-2. diffusion and this step's negative observations: the shares first (each cell's neighbour
    # count once, not once per neighbour), then the sums. One thread per map row: on the CPU a
    # struct-for over the 3-d array costs 3x more in index arithmetic than the work itself
    height = known.shape[1]
    width = known.shape[2]
    for e, r in ti.ndrange(state.shape[0], height):
        if active[e] and state[e, PHASE] == PHASE_TRACK:
            for c in range(width):
                scratch[e, r, c] = outflow(known, belief, e, r, c)
    for e, r in ti.ndrange(state.shape[0], height):
        if active[e] and state[e, PHASE] == PHASE_TRACK:
            now = step[e]
            for c in range(width):
                v = 0.0
                if known[e, r, c] != WALL and last_seen[e, r, c] != now:
                    v = inflow(scratch, e, r, c)
                belief[e, r, c] = v
    # the prior once targets exist; 3. the normalisation, serially per environment
    for e in range(state.shape[0]):
        if active[e]:
            now = step[e]
            if state[e, PHASE] == PHASE_WAIT and spawned[e] != 0:
                if alpha:
                    start_alpha(known, last_seen, agent_pos, belief, e, now, exclusion_radius)
                else:
                    start_beta(known, last_seen, belief, e, now, num_targets, beta_spawn, min_explored)
                state[e, PHASE] = PHASE_TRACK
            s = 0.0
            if state[e, PHASE] == PHASE_TRACK:
                missing = num_targets - found[e]
                total = 0.0
                for r in range(height):
                    for c in range(width):
                        total += belief[e, r, c]
                if total <= 0.0 and missing > 0:
                    uniform_unseen(known, last_seen, belief, e, now)
                    for r in range(height):
                        for c in range(width):
                            total += belief[e, r, c]
                if total > 0.0 and missing > 0:
                    s = ti.cast(missing, ti.f32) / total
            scale[e] = s
    for e, r in ti.ndrange(state.shape[0], height):
        if active[e]:
            for c in range(width):
                belief[e, r, c] *= scale[e]
