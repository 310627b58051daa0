"""Counter-based action sampling for policies: uniform random actions and categorical draws.

Every draw is the hash `draw_u32(seed, episode, step, stream, agent, 0)` of kernels/common.py, so
the action an agent gets in step `step` of episode `episode` is the same whatever the number of
environments beside it, the order in which they run, or the backend. The categorical draw uses
inverse-CDF ("roulette wheel") selection on a uniform number in [0, 1) with 24 random bits.
"""
import taichi as ti

from .common import F32_3, I32_1, I32_2, STREAM_POLICY_ACTION, STREAM_POLICY_SAMPLE, U8_1, below, copied_in, draw_u32

NUM_ACTIONS = 4


@ti.func
def random_action(seed: ti.u32, episode: ti.i32, step: ti.i32, agent: ti.i32) -> ti.i32:
    """A uniform action in 0..3 for (seed, episode, step, agent)."""
    return below(draw_u32(seed, episode, step, STREAM_POLICY_ACTION, agent, 0), NUM_ACTIONS)


@ti.func
def unit_uniform(h: ti.u32) -> ti.f32:
    """A float in [0, 1) from the top 24 bits of a hash (exact in f32)."""
    return ti.cast(h >> ti.u32(8), ti.f32) * (1.0 / 16777216.0)


@ti.kernel
def random_actions(episode: I32_1, step: I32_1, active: U8_1, actions: I32_2, seed: ti.u32):
    """actions[e, a] = a uniform action in 0..3 for every agent of every active environment."""
    copied_in(actions)   # written for the active environments only, never read
    for e, a in actions:
        if active[e]:
            actions[e, a] = random_action(seed, episode[e], step[e], a)


@ti.kernel
def sample_categorical(probs: F32_3, episode: I32_1, step: I32_1, active: U8_1, actions: I32_2, seed: ti.u32):
    """actions[e, a] = inverse-CDF draw from probs[e, a, :] (non-negative, need not sum to 1).

    The uniform number is scaled by the row's total, and float round-off that leaves it past the
    last partial sum picks the last action of positive probability. A row of zeros gives action 0."""
    copied_in(actions)   # written for the active environments only, never read
    for e, a in actions:
        if active[e]:
            total = 0.0
            last = 0
            for k in ti.static(range(NUM_ACTIONS)):
                p = probs[e, a, k]
                if p > 0.0:
                    total += p
                    last = k
            u = unit_uniform(draw_u32(seed, episode[e], step[e], STREAM_POLICY_SAMPLE, a, 0)) * total
            pick = last
            acc = 0.0
            done = 0
            for k in ti.static(range(NUM_ACTIONS)):
                p = probs[e, a, k]
                if not done and p > 0.0:
                    acc += p
                    if u < acc:
                        pick = k
                        done = 1
            actions[e, a] = pick
