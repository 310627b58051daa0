"""Loss terms of eqs. 9-12 and GAE, against numbers worked out by hand."""
import math

import pytest
import torch

from hmasar_ti.algorithms import ALGORITHMS, get_algorithm, register
from hmasar_ti.algorithms.losses import (clipped_surrogate, clipped_value_loss, compute_gae, happo_factor, huber,
                                         normalize, policy_stats, update_factor, weighted_advantage)

t = torch.tensor


def test_gae_with_a_termination_and_a_truncation():
    # one environment, T = 4, gamma = 0.9, lambda = 0.5
    # t:          0      1            2           3
    # reward:     1      2            3           4
    # value:      0.5    1.0          1.5         2.0
    # end:        -      truncated    terminated  -
    # final_values matter only at t = 1 (3.0); the other entries are junk that must not be read.
    rewards = t([[1.0], [2.0], [3.0], [4.0]])
    values = t([[0.5], [1.0], [1.5], [2.0]])
    dones = t([[False], [True], [True], [False]])
    truncated = t([[False], [True], [False], [False]])
    final_values = t([[100.0], [3.0], [200.0], [300.0]])
    last_values = t([5.0])
    # t=3: delta = 4 + 0.9 * 5 (last value) - 2.0 = 6.5;                A3 = 6.5
    # t=2: terminated, no bootstrap: delta = 3 - 1.5 = 1.5, trace cut;    A2 = 1.5
    # t=1: truncated, bootstrap from final 3.0: delta = 2 + 2.7 - 1 = 3.7, trace cut; A1 = 3.7
    # t=0: delta = 1 + 0.9 * 1.0 - 0.5 = 1.4; A0 = 1.4 + 0.9 * 0.5 * 3.7 = 1.4 + 1.665 = 3.065
    adv, ret = compute_gae(rewards, values, dones, truncated, last_values, final_values, 0.9, 0.5)
    assert torch.allclose(adv, t([[3.065], [3.7], [1.5], [6.5]]), atol=1e-6)
    # R = A + V
    assert torch.allclose(ret, t([[3.565], [4.7], [3.0], [8.5]]), atol=1e-6)


def test_gae_columns_are_independent_and_plain_case():
    # column 0 is the sequence above; column 1 never ends, with r = 1, V = 0, last V = 2
    # (gamma 0.9, lambda 0.5, so the trace decays by 0.45 per step):
    # t=3: 1 + 0.9*2 = 2.8; t=2: 1 + 0.45*2.8 = 2.26; t=1: 1 + 0.45*2.26 = 2.017; t=0: 1 + 0.45*2.017 = 1.90765
    rewards = t([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0], [4.0, 1.0]])
    values = t([[0.5, 0.0], [1.0, 0.0], [1.5, 0.0], [2.0, 0.0]])
    dones = t([[False, False], [True, False], [True, False], [False, False]])
    # a truncated flag without done is meaningless and must be ignored (column 1, t = 2)
    truncated = t([[False, False], [True, False], [False, True], [False, False]])
    final_values = t([[100.0, 50.0], [3.0, 50.0], [200.0, 50.0], [300.0, 50.0]])
    adv, _ = compute_gae(rewards, values, dones, truncated, t([5.0, 2.0]), final_values, 0.9, 0.5)
    assert torch.allclose(adv[:, 0], t([3.065, 3.7, 1.5, 6.5]), atol=1e-6)
    assert torch.allclose(adv[:, 1], t([1.90765, 2.017, 2.26, 2.8]), atol=1e-6)


def test_gae_termination_at_the_last_step_ignores_last_values():
    # the episode ends at the rollout's last step: last_values belong to the next episode
    # t=1: delta = 1 - 0 = 1; t=0: delta = 0 + 0.5 * 0 - 0 = 0, A0 = 0 + 0.5 * 1 * 1 = 0.5
    adv, ret = compute_gae(t([[0.0], [1.0]]), t([[0.0], [0.0]]), t([[False], [True]]), t([[False], [False]]),
                           t([99.0]), t([[0.0], [0.0]]), 0.5, 1.0)
    assert torch.allclose(adv, t([[0.5], [1.0]]))


def test_happo_factor_over_three_agents_in_order():
    # agents updated in the order 2, 0, 1 on B = 2 samples with A = (2, -3)
    adv = t([2.0, -3.0])
    old = {0: t([-1.0, -2.0]), 1: t([-0.5, -0.7]), 2: t([-1.5, -0.2])}
    # pi_new / pi_old of the taken actions after each agent's update
    after = {2: t([1.2, 0.5]), 0: t([0.9, 2.0])}
    factor = torch.ones(2)
    # agent 2 goes first: empty product, M = A
    assert torch.allclose(weighted_advantage(factor, adv), t([2.0, -3.0]))
    new_logp = (old[2] + torch.log(after[2])).requires_grad_()
    factor = update_factor(factor, new_logp, old[2])
    assert not factor.requires_grad
    # agent 0: M = (1.2 * 2, 0.5 * -3) = (2.4, -1.5)
    assert torch.allclose(weighted_advantage(factor, adv), t([2.4, -1.5]), atol=1e-6)
    factor = update_factor(factor, old[0] + torch.log(after[0]), old[0])
    # agent 1: factor = (1.2 * 0.9, 0.5 * 2.0) = (1.08, 1.0), M = (2.16, -3.0)
    assert torch.allclose(factor, t([1.08, 1.0]), atol=1e-6)
    assert torch.allclose(weighted_advantage(factor, adv), t([2.16, -3.0]), atol=1e-6)
    assert torch.allclose(happo_factor(t([0.0]), t([math.log(4.0)])), t([0.25]))


def _surrogate(ratio: float, m: float, clip: float = 0.2):
    logp_old = t([-1.0])
    logp_new = (logp_old + math.log(ratio)).requires_grad_()
    loss = clipped_surrogate(logp_new, logp_old, t([m]), clip)
    loss.backward()
    return loss.item(), logp_new.grad.item()


def test_clipped_surrogate_edges():
    # r = 1.5 > 1 + eps with M = 2: min(3.0, 1.2 * 2 = 2.4) = 2.4, clipped, so no gradient
    loss, grad = _surrogate(1.5, 2.0)
    assert loss == pytest.approx(-2.4) and grad == 0.0
    # r = 0.5 < 1 - eps with M = -2: min(-1.0, 0.8 * -2 = -1.6) = -1.6, clipped, no gradient
    loss, grad = _surrogate(0.5, -2.0)
    assert loss == pytest.approx(1.6) and grad == 0.0
    # inside: r = 1.1, M = 3: 3.3 either way; d(-r M)/d log r = -r M = -3.3
    loss, grad = _surrogate(1.1, 3.0)
    assert loss == pytest.approx(-3.3) and grad == pytest.approx(-3.3, rel=1e-5)
    # the clip never helps: r = 1.5 with M = -2 keeps the unclipped -3.0 and its gradient (-r M = 3)
    loss, grad = _surrogate(1.5, -2.0)
    assert loss == pytest.approx(3.0) and grad == pytest.approx(3.0, rel=1e-5)
    # r = 0.5 with M = 2: min(1.0, 1.6) = 1.0
    loss, grad = _surrogate(0.5, 2.0)
    assert loss == pytest.approx(-1.0) and grad == pytest.approx(-1.0, rel=1e-5)


def test_clipped_surrogate_is_a_mean():
    # the five cases above together: -(2.4 - 1.6 + 3.3 - 3.0 + 1.0) / 5 = -2.1 / 5 = -0.42
    ratios, ms = t([1.5, 0.5, 1.1, 1.5, 0.5]), t([2.0, -2.0, 3.0, -2.0, 2.0])
    old = torch.zeros(5)
    assert clipped_surrogate(old + ratios.log(), old, ms, 0.2).item() == pytest.approx(-0.42, abs=1e-6)
    stats = policy_stats(old + ratios.log(), old, 0.2)
    assert stats["clip_fraction"].item() == pytest.approx(4 / 5)   # 1.5, 0.5, 1.5, 0.5 lie outside [0.8, 1.2]
    assert stats["approx_kl"].item() > 0


def test_huber():
    # delta 1: 0.5 -> 0.125 (quadratic); -2 -> 1 * (2 - 0.5) = 1.5 (linear); 1 -> 0.5 at the joint
    assert torch.allclose(huber(t([0.5, -2.0, 1.0, 0.0]), 1.0), t([0.125, 1.5, 0.5, 0.0]))
    # delta 10: 12 -> 10 * (12 - 5) = 70
    assert huber(t([12.0]), 10.0).item() == pytest.approx(70.0)


def test_clipped_value_loss_both_branches():
    # c = 0.2, delta = 1, V_old = 0, V_new = 0.5, so the clipped estimate is 0 + clamp(0.5, -0.2, 0.2) = 0.2
    v_old = t([0.0])
    # R = 0.6: unclipped H(0.1) = 0.005, clipped H(0.4) = 0.08 -> the clipped branch (0.08), whose
    # estimate does not depend on V_new, so no gradient
    v_new = t([0.5], requires_grad=True)
    loss = clipped_value_loss(v_new, v_old, t([0.6]), 0.2, 1.0)
    loss.backward()
    assert loss.item() == pytest.approx(0.08) and v_new.grad.item() == 0.0
    # R = -1: unclipped H(-1.5) = 1.5 - 0.5 = 1.0, clipped H(-1.2) = 0.7 -> the unclipped branch (1.0);
    # dH/dV = delta * sign(V - R) = 1
    v_new = t([0.5], requires_grad=True)
    loss = clipped_value_loss(v_new, v_old, t([-1.0]), 0.2, 1.0)
    loss.backward()
    assert loss.item() == pytest.approx(1.0) and v_new.grad.item() == pytest.approx(1.0)
    # both samples at once: mean (0.08 + 1.0) / 2 = 0.54
    both = clipped_value_loss(t([0.5, 0.5]), t([0.0, 0.0]), t([0.6, -1.0]), 0.2, 1.0)
    assert both.item() == pytest.approx(0.54)


def test_normalize():
    # mean 2.5, population std sqrt(1.25)
    s = math.sqrt(1.25)
    assert torch.allclose(normalize(t([1.0, 2.0, 3.0, 4.0])), t([-1.5 / s, -0.5 / s, 0.5 / s, 1.5 / s]), atol=1e-6)
    assert torch.equal(normalize(t([3.0])), t([0.0]))


def test_registry():
    @register("_test_algo")
    class Dummy:
        pass

    try:
        assert ALGORITHMS["_test_algo"] is Dummy and get_algorithm("_test_algo") is Dummy
        with pytest.raises(ValueError, match="already registered"):
            register("_test_algo")(type("Other", (), {}))
        with pytest.raises(KeyError, match="unknown algorithm"):
            get_algorithm("_no_such_algo")
    finally:
        ALGORITHMS.pop("_test_algo")
