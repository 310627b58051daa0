"""Mixed precision: bf16 autocast against fp32 for one update, the resolution of `train.precision`."""
from __future__ import annotations

import pytest
import torch

from hmasar_ti.algorithms.losses import clipped_surrogate, clipped_value_loss
from hmasar_ti.network import Actor, Critic, team_state
from hmasar_ti.precision import autocast, cpu_bf16_flags, resolve_precision

torch.set_num_threads(1)
CPU = torch.device("cpu")


def spec_observations(B: int, N: int, S: int, seed: int) -> torch.Tensor:
    """Maps with the values: unknown 0.5, wall 1.0, free tau in [0, 0.3], marks -4.5/-5.5/-6.5/5.5."""
    g = torch.Generator().manual_seed(seed)
    kind = torch.randint(0, 3, (B, N, S, S), generator=g)
    obs = torch.where(kind == 0, 0.5, torch.where(kind == 1, 1.0, 0.3 * torch.rand((B, N, S, S), generator=g)))
    for mark in (-4.5, -5.5, -6.5, 5.5):
        r, c = torch.randint(0, S, (2, B, N), generator=g)
        obs[torch.arange(B)[:, None], torch.arange(N)[None], r, c] = mark
    return obs


def _loss_and_grads(net, loss_fn, precision):
    net.zero_grad(set_to_none=True)
    with autocast(CPU, precision):
        out = net(OBS_CACHE[net.trunk.in_channels])
    loss = loss_fn(out)
    loss.backward()
    return float(loss), torch.cat([p.grad.flatten() for p in net.parameters()])


OBS_CACHE = {}


@pytest.mark.parametrize("which", ["actor", "critic_team"])
def test_one_bf16_update_agrees_with_fp32(which):
    """Tolerance: the loss within 2 %, the gradient within 10 % in norm, its cosine to fp32's above
    0.98 for the actor and 0.85 for the team critic, and in both closer to fp32's than the gradient of
    another minibatch of the same size is (bf16's error is below the sampling noise SGD lives with).
    bf16 keeps 8 mantissa bits in the convolutions and linear layers; log-softmax, losses and reductions
    run in fp32. The team critic's input is all positive (the max over the agents' maps drops the
    negative own-marks), so its convolutions' weight gradients are sums of large terms that cancel, which
    bf16 rounding hurts most: measured cosine 0.89-0.91 in its 2nd and 3rd convolutions, 0.99+ elsewhere."""
    if resolve_precision("auto", CPU) != "bf16":
        pytest.skip("this CPU has no fast bf16 (amx_bf16 / avx512_bf16): auto resolves to fp32")
    torch.manual_seed(0)
    B, S = 256, 60
    obs = spec_observations(B, 2, S, seed=1)
    g = torch.Generator().manual_seed(2)
    if which == "actor":
        net = Actor(map_size=S)
        OBS_CACHE[1] = obs[:, 0]
        actions = torch.randint(0, 4, (B,), generator=g)
        old_logp = torch.log(torch.full((B,), 0.25)) + 0.1 * torch.randn(B, generator=g)
        adv = torch.randn(B, generator=g)

        def loss_fn(logits):
            logp = Actor.log_prob_from_logits(logits, actions)
            return clipped_surrogate(logp, old_logp, adv, 0.2) - 0.01 * Actor.entropy_from_logits(logits).mean()
    else:
        net = Critic(map_size=S, in_channels=2)
        OBS_CACHE[2] = team_state(obs, torch.rand(B, generator=g))
        ret = torch.randn(B, generator=g)
        old = ret + 0.3 * torch.randn(B, generator=g)

        def loss_fn(v):
            return clipped_value_loss(v, old, ret, 0.2, 10.0)
    l32, g32 = _loss_and_grads(net, loss_fn, "fp32")
    l16, g16 = _loss_and_grads(net, loss_fn, "bf16")
    assert l16 == pytest.approx(l32, rel=0.02, abs=1e-3), (l16, l32)
    cos = float(torch.nn.functional.cosine_similarity(g32, g16, dim=0))
    assert cos > (0.98 if which == "actor" else 0.85), cos
    # the sampling noise: the fp32 gradient of another minibatch of the same size (same loss, new samples)
    obs2 = spec_observations(B, 2, S, seed=7)
    OBS_CACHE[1] = obs2[:, 0]
    OBS_CACHE[2] = team_state(obs2, torch.rand(B, generator=torch.Generator().manual_seed(8)))
    _, g_other = _loss_and_grads(net, loss_fn, "fp32")
    cos_other = float(torch.nn.functional.cosine_similarity(g32, g_other, dim=0))
    assert cos > cos_other, (cos, cos_other)
    assert abs(float(g16.norm() / g32.norm()) - 1) < 0.10
    # and bf16 did run: the results are not bit-identical
    assert not torch.equal(g16, g32)


def test_fp32_weights_and_log_probs_stay_fp32_under_autocast():
    if resolve_precision("auto", CPU) != "bf16":
        pytest.skip("no fast bf16 on this CPU")
    net = Actor(map_size=20)
    with autocast(CPU, "bf16"):
        logits = net(torch.rand(4, 20, 20))
        logp = Actor.log_prob_from_logits(logits, torch.zeros(4, dtype=torch.long))
    assert logits.dtype == torch.bfloat16 and logp.dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in net.parameters())


def test_precision_resolution():
    assert resolve_precision("fp32", CPU) == "fp32"
    assert resolve_precision("bf16", CPU) == "bf16"
    assert resolve_precision("auto", CPU) == ("bf16" if cpu_bf16_flags() and torch.backends.mkldnn.is_available()
                                              else "fp32")
    with pytest.raises(ValueError, match="train.precision"):
        resolve_precision("fp16", CPU)

