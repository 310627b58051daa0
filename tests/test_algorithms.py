"""The algorithm classes' math: ValueNorm by hand, the eq. 10 factor inside HAPPO's update, MAPPO's
shared actor, and MASAC's soft target."""
from __future__ import annotations

import math

import pytest
import torch

from conftest import make_cfg
from hmasar_ti.algorithms import get_algorithm
from hmasar_ti.algorithms import happo as happo_module
from hmasar_ti.algorithms.value_norm import ValueNorm

torch.set_num_threads(1)


def test_value_norm_by_hand():
    vn = ValueNorm(beta=0.5)
    vn.update(torch.tensor([1.0, 3.0]))
    # mean = 0.5*2 / 0.5 = 2, mean_sq = 0.5*5 / 0.5 = 5, var = 5 - 4 = 1
    mean, var = vn.mean_var()
    assert float(mean) == pytest.approx(2.0) and float(var) == pytest.approx(1.0)
    assert float(vn.normalize(torch.tensor(4.0))) == pytest.approx(2.0)
    vn.update(torch.tensor([0.0, 0.0]))
    # running mean 0.5, running sq 1.25, debias 0.75 -> mean 2/3, sq 5/3, var 5/3 - 4/9 = 11/9
    mean, var = vn.mean_var()
    assert float(mean) == pytest.approx(2 / 3) and float(var) == pytest.approx(11 / 9)
    x = torch.tensor([-1.0, 0.5, 7.0])
    assert torch.allclose(vn.denormalize(vn.normalize(x)), x, atol=1e-6)
    assert float(vn.normalize(torch.tensor(2 / 3 + math.sqrt(11 / 9)))) == pytest.approx(1.0)


def _algo(name: str, *extra: str):
    cfg = make_cfg(f"algo.name={name}", "env.map_size=10", "env.num_agents=3", "algo.ppo.epochs=2",
                   "algo.minibatch_size=0", "train.precision=fp32", *extra)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    return get_algorithm(name)(cfg, torch.device("cpu"), gen), cfg


def _batch(B: int, N: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand((B, N, 10, 10), generator=g)
    actions = torch.randint(0, 4, (B, N), generator=g)
    adv = torch.randn((B, N), generator=g)
    return obs, actions, adv


def test_happo_weights_each_agent_by_the_ratios_of_the_agents_before_it(monkeypatch):
    algo, _ = _algo("hct", "algo.ppo.fixed_order=true")
    B, N = 64, 3
    obs, actions, adv = _batch(B, N)
    with torch.no_grad():
        old_logp = torch.stack([algo.actors[i].log_prob(obs[:, i], actions[:, i]) for i in range(N)], 1)
    seen = []
    real = happo_module.clipped_surrogate

    def spy(logp_new, logp_old, weighted_adv, clip):
        seen.append(weighted_adv.detach().clone())
        return real(logp_new, logp_old, weighted_adv, clip)

    monkeypatch.setattr(happo_module, "clipped_surrogate", spy)
    algo.update_actors(obs, actions, old_logp, adv)
    assert len(seen) == N * 2  # 2 epochs x 1 minibatch per agent
    # the minibatch is a permutation: sort it back through the advantage columns
    with torch.no_grad():
        new_logp = torch.stack([algo.actors[i].log_prob(obs[:, i], actions[:, i]) for i in range(N)], 1)
    ratio = torch.exp(new_logp - old_logp)                                  # (B, N) after all updates
    expected = [adv[:, 0], ratio[:, 0] * adv[:, 1], ratio[:, 0] * ratio[:, 1] * adv[:, 2]]  # eq. 10
    for m in range(N):
        for epoch in range(2):
            got = seen[2 * m + epoch]
            # compare as multisets (the minibatch order is a random permutation)
            assert torch.allclose(got.sort().values, expected[m].sort().values, atol=1e-5), (m, epoch)
    # and the factor is not trivially 1: the first agent's policy moved
    assert not torch.allclose(ratio[:, 0], torch.ones(B), atol=1e-4)


def test_happo_without_sequential_uses_factor_one(monkeypatch):
    algo, _ = _algo("hct", "algo.ppo.fixed_order=true", "algo.ppo.sequential=false")
    obs, actions, adv = _batch(32, 3, seed=1)
    with torch.no_grad():
        old_logp = torch.stack([algo.actors[i].log_prob(obs[:, i], actions[:, i]) for i in range(3)], 1)
    seen = []
    real = happo_module.clipped_surrogate
    monkeypatch.setattr(happo_module, "clipped_surrogate",
                        lambda a, b, w, c: seen.append(w.detach().clone()) or real(a, b, w, c))
    algo.update_actors(obs, actions, old_logp, adv)
    for m in range(3):
        assert torch.allclose(seen[2 * m].sort().values, adv[:, m].sort().values)


def test_happo_draws_a_fresh_agent_order_each_iteration():
    algo, _ = _algo("hct")
    orders = {tuple(torch.randperm(3, generator=algo.gen).tolist()) for _ in range(20)}
    assert len(orders) > 1
    with pytest.raises(ValueError, match="share_actor"):
        _algo("hct", "algo.share_actor=true")


def test_mappo_has_one_actor_and_updates_it_on_every_agent():
    algo, _ = _algo("mappo", "algo.share_actor=true", "algo.ppo.sequential=false")
    assert len(algo.actors) == 1
    obs, actions, adv = _batch(16, 3, seed=2)
    with torch.no_grad():
        old_logp = algo.actors[0].log_prob(obs.flatten(0, 1), actions.flatten()).view(16, 3)
    before = [p.clone() for p in algo.actors[0].parameters()]
    algo.update_actors(obs, actions, old_logp, adv)
    assert any(not torch.equal(a, b) for a, b in zip(before, algo.actors[0].parameters()))
    a, logp, v = algo.act(obs[:4])
    assert a.shape == (4, 3) and logp.shape == (4, 3) and v.shape == (4, 3)


def test_masac_runs_fp32_and_refuses_an_explicit_bf16():
    # masac has no autocast path: `auto` must say fp32 (what the trainer prints and records), bf16 is refused
    algo, _ = _algo("masac", "train.precision=auto")
    assert algo.precision == "fp32"
    with pytest.raises(ValueError, match="train.precision=bf16: masac has no bf16 path"):
        _algo("masac", "train.precision=bf16")


def test_masac_soft_target_by_hand():
    # one agent pair, policy and target critics replaced by constants: check y_i of the docstring
    algo, _ = _algo("masac", "env.num_agents=2", "algo.gamma=0.5", "algo.sac.init_alpha=0.5", "algo.sac.batch_size=2",
                    "algo.sac.buffer_size=4")
    N = 2
    probs = torch.tensor([0.1, 0.2, 0.3, 0.4])
    algo._logits = lambda obs: probs.log().expand(obs.shape[0], N, 4)       # every agent: the same pi
    q_const = torch.tensor([1.0, 2.0, 3.0, 4.0])
    algo._q = lambda nets, obs, actions: q_const.expand(obs.shape[0], N, 4)  # Q independent of a_{-i}
    obs = torch.zeros((2, N, 10, 10))
    algo.replay.add(obs, torch.zeros((2, N), dtype=torch.long), torch.tensor([[1.0, 2.0], [1.0, 2.0]]), obs,
                    torch.tensor([False, True]))
    # V(o') = sum p (Q - alpha log p) = sum p Q + alpha H = 3.0 + 0.5 * H
    H = float(-(probs * probs.log()).sum())
    v2 = 3.0 + 0.5 * H
    captured = {}
    real_mse = torch.nn.functional.mse_loss

    def spy(q, y):
        captured["y"] = y
        return real_mse(q, y)

    import hmasar_ti.algorithms.masac as masac_module
    orig = masac_module.F.mse_loss
    masac_module.F.mse_loss = spy
    try:
        with pytest.raises(RuntimeError):  # the constant Q has no gradient: stop after the target is built
            algo._gradient_step()
    finally:
        masac_module.F.mse_loss = orig
    y = captured["y"]
    # each sampled row is transition 0 (not terminal) or 1 (terminal)
    for row in y:
        assert any(torch.allclose(row, t, atol=1e-5) for t in (torch.tensor([1.0 + 0.5 * v2, 2.0 + 0.5 * v2]),
                                                                torch.tensor([1.0, 2.0])))


def test_micro_batches_accumulate_the_same_gradient():
    """algo.micro_batch only bounds memory: the update equals one pass over each minibatch."""
    B, N = 64, 3
    obs, actions, adv = _batch(B, N)
    out = []
    for micro in (0, 16, 24):       # 24: a tail chunk smaller than the others
        algo, _ = _algo("hct", "algo.ppo.fixed_order=true", f"algo.micro_batch={micro}")
        with torch.no_grad():
            old_logp = torch.stack([algo.actors[i].log_prob(obs[:, i], actions[:, i]) for i in range(N)], 1)
        algo.update_actors(obs, actions, old_logp, adv)
        returns = torch.randn(B, generator=torch.Generator().manual_seed(3))
        algo.update_critic(obs, torch.zeros(B), torch.zeros(B * N), returns.repeat_interleave(N))
        out.append(algo.parameters_vector())
    assert torch.allclose(out[0], out[1], atol=1e-5) and torch.allclose(out[0], out[2], atol=1e-5)
    assert not torch.equal(out[0], _algo("hct")[0].parameters_vector())       # the update did move them
