"""Loss terms of HCT (paper §IV-B, eqs. 9-12) and GAE [25], as pure torch functions.

Shapes: T = rollout steps, B = parallel samples per step (environments, or environments x agents
flattened; every function also accepts extra trailing dimensions as long as all its inputs share them).

How they fit together in one HCT iteration (HAPPO's sequential update, eqs. 6-10):

    adv, ret = compute_gae(...)                       # A_pi(s, a) and R
    factor = torch.ones(B)                            # empty product for the first agent
    for agent in order:                               # a random permutation of the agents
        M = factor * adv                              # eq. 10
        ... several epochs of: loss = clipped_surrogate(logp_new, logp_old, M, clip) - c_ent * entropy
        factor = update_factor(factor, logp_after_update, logp_old)   # pi_bar / pi, detached
    critic: clipped_value_loss(V_new, V_old, ret, value_clip, huber_delta)   # eqs. 11-12
"""
from __future__ import annotations

import torch


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, truncated: torch.Tensor,
                last_values: torch.Tensor, final_values: torch.Tensor, gamma: float,
                lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a rollout whose environments reset themselves.

    rewards      (T, B)  r_t, received for the action at t
    values       (T, B)  V(o_t)
    dones        (T, B)  bool: the episode ended at step t, so o_{t+1} is the next episode's first
    truncated    (T, B)  bool: that end was the step limit, not a success (read only where done)
    last_values  (B,)    V(o_T), the observation after the rollout
    final_values (T, B)  V(final observation of the finished episode), read only where done & truncated
    returns      advantages (T, B), returns (T, B) = advantages + values (the critic's target R)

    A termination has no future, so it is not bootstrapped; a truncation cut off a future the policy
    would have had, so it is bootstrapped from the finished episode's own final observation, never
    from values[t + 1], which belongs to the next episode. Either way the trace stops at the boundary.
    """
    dones = dones.bool()
    trunc = truncated.bool() & dones                                       # (T, B)
    next_values = torch.cat([values[1:], last_values.unsqueeze(0)], 0)     # (T, B) V(o_{t+1})
    zero = torch.zeros((), dtype=values.dtype, device=values.device)
    # value of the state after step t *within the same episode*
    bootstrap = torch.where(dones, torch.where(trunc, final_values, zero), next_values)  # (T, B)
    deltas = rewards + gamma * bootstrap - values                          # (T, B) TD errors
    carry = (~dones).to(values.dtype) * (gamma * lam)                      # (T, B) 0 across a boundary
    advantages = torch.empty_like(values)
    gae = torch.zeros_like(last_values)                                    # (B,)
    for t in range(values.shape[0] - 1, -1, -1):
        gae = deltas[t] + carry[t] * gae
        advantages[t] = gae
    return advantages, advantages + values


def normalize(adv: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """(adv - mean) / (std + eps) over all elements; population std, so one sample gives 0, not NaN."""
    return (adv - adv.mean()) / (adv.std(correction=0) + eps)


def happo_factor(new_logp: torch.Tensor, old_logp: torch.Tensor) -> torch.Tensor:
    """pi_bar^m(a^m|s) / pi^m(a^m|s) for one agent m, per sample (B,), detached.

    new_logp: log-prob of the taken action under agent m's policy *after* its update this iteration;
    old_logp: the same under the rollout policy. Detached because for the next agents it is a fixed
    importance weight (eq. 10), not something their loss should push agent m's parameters along.
    """
    return torch.exp(new_logp - old_logp).detach()


def update_factor(factor: torch.Tensor, new_logp: torch.Tensor, old_logp: torch.Tensor) -> torch.Tensor:
    """Running product over the agents updated so far (eq. 10's pi_bar^{1:m-1} / pi^{1:m-1}), (B,)."""
    return factor * happo_factor(new_logp, old_logp)


def weighted_advantage(factor: torch.Tensor, advantages: torch.Tensor) -> torch.Tensor:
    """M^{i:1:m} = factor * A_pi(s, a) (eq. 10), (B,)."""
    return factor.detach() * advantages


def clipped_surrogate(logp_new: torch.Tensor, logp_old: torch.Tensor, weighted_adv: torch.Tensor,
                      clip: float) -> torch.Tensor:
    """L^policy of eq. 9, as a loss to minimise: -mean(min(r M, clip(r, 1-eps, 1+eps) M)), a scalar.

    logp_new (B,) with grad, logp_old (B,), weighted_adv (B,) = M of eq. 10.
    Because the factor in M is positive this equals HARL's factor * min(r A, clip(r) A).
    """
    ratio = torch.exp(logp_new - logp_old)                                 # (B,) r
    surr_unclipped = ratio * weighted_adv                                  # (B,)
    surr_clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * weighted_adv  # (B,)
    return -torch.min(surr_unclipped, surr_clipped).mean()


def policy_stats(logp_new: torch.Tensor, logp_old: torch.Tensor, clip: float) -> dict[str, torch.Tensor]:
    """Diagnostics for the log, as device scalars (no host sync): CleanRL's k3 estimate of KL(old || new)
    and the share of ratios outside [1 - clip, 1 + clip]."""
    with torch.no_grad():
        logratio = logp_new - logp_old
        ratio = logratio.exp()
        return {"approx_kl": ((ratio - 1) - logratio).mean(),
                "clip_fraction": ((ratio - 1.0).abs() > clip).float().mean()}


def explained_variance(predicted: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """1 - Var(R - V) / Var(R) over all elements (a device scalar): 1 is a perfect critic, 0 one that
    predicts no better than the mean return, negative a worse one; NaN when the returns are constant."""
    var = returns.var(correction=0)
    return torch.where(var > 0, 1 - (returns - predicted).var(correction=0) / var, torch.full_like(var, float("nan")))


def huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    """H(x, delta) of eq. 12, elementwise: x^2 / 2 inside [-delta, delta], linear with slope delta outside."""
    ax = x.abs()
    return torch.where(ax <= delta, 0.5 * x * x, delta * (ax - 0.5 * delta))


def clipped_value_loss(values_new: torch.Tensor, values_old: torch.Tensor, returns: torch.Tensor,
                       clip: float, delta: float) -> torch.Tensor:
    """L^value of eq. 11, averaged: mean(max(H(R - V), H(R - (V_old + clamp(V - V_old, -c, c))))).

    values_new (B,) with grad, values_old (B,) from the rollout, returns (B,) = R; a scalar.
    The max makes the clipped branch a pessimistic bound: the critic gains nothing by moving its
    estimate more than c away from the rollout's in one iteration.
    """
    values_clipped = values_old + torch.clamp(values_new - values_old, -clip, clip)  # (B,)
    loss_unclipped = huber(returns - values_new, delta)                    # (B,)
    loss_clipped = huber(returns - values_clipped, delta)                  # (B,)
    return torch.max(loss_unclipped, loss_clipped).mean()
