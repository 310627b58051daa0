"""HCT, HAPPO and HAPPO-NC (paper §IV-B, eqs. 6-12): one actor per agent, sequential updates.

One class, three names; what differs is the config (`configs/<name>.yaml`):

    hct        env.collision: forbid   curriculum on (eqs. 3-4, applied by the trainer)
    happo      env.collision: reset    no curriculum: a collision ends the training episode
    happo_nc   env.collision: forbid   no curriculum

Per iteration, read top to bottom:
  1. GAE [25] over the rollout -> A_pi(s, a) and R, per agent (its own reward r_i, or the team mean
     with algo.team_reward); truncated episodes bootstrap from V of their final observation.
  2. A is normalised over the whole rollout (all agents) before the factor is applied.
  3. A fresh random agent order (algo.fixed_order: false). For the m-th agent in it:
        M = factor * A                                      eq. 10
        ppo_epochs x num_minibatches steps on L^policy (eq. 9) - entropy_coef * H(pi)
        factor *= pi_new(a^m|o^m) / pi_old(a^m|o^m)           after its update, detached, per sample
  4. The critic (shared by the agents, reading each agent's own map) on L^value (eqs. 11-12):
     Huber with delta, value clipping with c, on normalised returns when algo.value_norm.
Every network step clips the global gradient norm to algo.max_grad_norm.
"""
from __future__ import annotations

import torch
import torch.nn as nn

from ..network import Actor, Critic
from . import register
from .losses import (clipped_surrogate, clipped_value_loss, compute_gae, normalize, policy_stats, update_factor,
                     weighted_advantage)
from .rollout import Rollout
from .value_norm import ValueNorm


@register("hct")
@register("happo")
@register("happo_nc")
class HAPPO:
    shared_actor = False

    def __init__(self, cfg, device: torch.device, generator: torch.Generator):
        a = cfg.algo
        self.cfg, self.device, self.gen = cfg, device, generator
        self.num_agents = N = cfg.env.num_agents
        if a.share_actor != self.shared_actor:
            raise ValueError(f"algo.name={a.name} uses {'one shared actor' if self.shared_actor else 'one actor per agent'};"
                             f" set algo.share_actor={str(self.shared_actor).lower()} (or pick another algorithm)")
        self.actors = nn.ModuleList(Actor.from_config(cfg) for _ in range(1 if self.shared_actor else N)).to(device)
        self.critic = Critic.from_config(cfg).to(device)
        self.actor_opts = [torch.optim.Adam(actor.parameters(), lr=a.lr, eps=a.adam_eps) for actor in self.actors]
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=a.critic_lr, eps=a.adam_eps)
        self.value_norm = ValueNorm().to(device) if a.value_norm else None

    # ------------------------------------------------------------------ acting
    def actor_of(self, agent: int) -> Actor:
        return self.actors[0 if self.shared_actor else agent]

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs (E, N, S, S) -> actions (E, N) int64, log pi(a|o) (E, N), critic values (E, N) (normalised scale)."""
        E, N = obs.shape[:2]
        if self.shared_actor:
            actions, logp = self.actors[0].act(obs.flatten(0, 1), generator=self.gen)  # (E*N,), (E*N,)
            actions, logp = actions.view(E, N), logp.view(E, N)
        else:
            out = [self.actors[i].act(obs[:, i], generator=self.gen) for i in range(N)]  # N x ((E,), (E,))
            actions = torch.stack([o[0] for o in out], 1)                             # (E, N)
            logp = torch.stack([o[1] for o in out], 1)                                # (E, N)
        values = self.critic(obs.flatten(0, 1)).view(E, N)                            # (E, N)
        return actions, logp, values

    def _denorm(self, v: torch.Tensor) -> torch.Tensor:
        return self.value_norm.denormalize(v) if self.value_norm is not None else v

    @torch.no_grad()
    def _final_values(self, buf: Rollout) -> torch.Tensor:
        """V(final obs) in return units (T, E, N) where an episode was truncated, 0 elsewhere (one sync)."""
        T, E, N = buf.shape
        out = torch.zeros((T, E, N), device=self.device)
        t_idx, e_idx = (buf.dones & buf.truncated).nonzero(as_tuple=True)               # (F,), (F,)
        if t_idx.numel():
            final = buf.final_obs[t_idx, e_idx]                                         # (F, N, S, S)
            out[t_idx, e_idx] = self._denorm(self.critic(final.flatten(0, 1)).view(-1, N))
        return out

    # ------------------------------------------------------------------ update
    def update(self, buf: Rollout) -> dict[str, float]:
        a = self.cfg.algo
        T, E, N = buf.shape
        B = T * E
        S = buf.obs.shape[-1]
        # 1. GAE in return units
        with torch.no_grad():
            values = self._denorm(buf.values)                                           # (T, E, N)
            last_values = self._denorm(self.critic(buf.next_obs.flatten(0, 1)).view(E, N))  # (E, N)
            final_values = self._final_values(buf)                                      # (T, E, N)
        rewards = buf.rewards                                                           # (T, E, N)
        if a.team_reward:
            rewards = rewards.mean(-1, keepdim=True).expand(T, E, N)
        dones = buf.dones.unsqueeze(-1).expand(T, E, N)                                 # (T, E, N)
        truncated = buf.truncated.unsqueeze(-1).expand(T, E, N)                         # (T, E, N)
        adv, returns = compute_gae(rewards, values, dones, truncated, last_values, final_values,
                                   a.gamma, a.gae_lambda)                               # (T, E, N) each
        # 2. normalise A over the rollout, before the factor of eq. 10
        if a.normalize_advantages:
            adv = normalize(adv)
        obs = buf.obs.view(B, N, S, S)                                                  # (B, N, S, S)
        stats = self.update_actors(obs, buf.actions.view(B, N), buf.logp.view(B, N), adv.reshape(B, N))
        stats.update(self.update_critic(obs.view(B * N, S, S), buf.values.view(B * N), returns.reshape(B * N)))
        stats["value_mean"] = float(values.mean())
        stats["return_mean"] = float(returns.mean())
        return stats

    def _minibatches(self, n: int) -> tuple[torch.Tensor, ...]:
        perm = torch.randperm(n, generator=self.gen, device=self.device)               # (n,)
        return perm.chunk(self.cfg.algo.num_minibatches)

    def _step(self, opt: torch.optim.Optimizer, module: nn.Module, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(module.parameters(), self.cfg.algo.max_grad_norm)
        opt.step()

    @torch.no_grad()
    def _log_prob(self, actor: Actor, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|o) (B,) in minibatch-sized chunks, to bound memory."""
        chunks = self.cfg.algo.num_minibatches
        return torch.cat([actor.log_prob(o, x) for o, x in zip(obs.chunk(chunks), actions.chunk(chunks))])

    def update_actors(self, obs: torch.Tensor, actions: torch.Tensor, old_logp: torch.Tensor,
                      adv: torch.Tensor) -> dict[str, float]:
        """Sequential update (3.). obs (B, N, S, S), actions (B, N), old_logp (B, N), adv (B, N)."""
        a = self.cfg.algo
        B, N = actions.shape
        if a.fixed_order:
            order = list(range(N))
        else:
            order = torch.randperm(N, generator=self.gen, device=self.device).tolist()  # a fresh order
        factor = torch.ones(B, device=self.device)                   # (B,) empty product for the first agent
        sums = {"policy_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0, "clip_fraction": 0.0}
        for m in order:
            actor, opt = self.actors[m], self.actor_opts[m]
            for _ in range(a.ppo_epochs):
                for mb in self._minibatches(B):
                    logp, entropy = actor.evaluate_actions(obs[mb, m], actions[mb, m])  # (b,), (b,)
                    M = weighted_advantage(factor[mb], adv[mb, m])                      # (b,) eq. 10
                    L_policy = clipped_surrogate(logp, old_logp[mb, m], M, a.clip)      # eq. 9
                    self._step(opt, actor, L_policy - a.entropy_coef * entropy.mean())
            # diagnostics of the last minibatch of this agent
            sums["policy_loss"] += float(L_policy.detach()) / N
            sums["entropy"] += float(entropy.mean().detach()) / N
            for k, v in policy_stats(logp, old_logp[mb, m], a.clip).items():
                sums[k] += v / N
            if a.sequential:
                new_logp = self._log_prob(actor, obs[:, m], actions[:, m])              # (B,) after the update
                factor = update_factor(factor, new_logp, old_logp[:, m])                # (B,) pi_bar / pi
        sums["factor_std"] = float(factor.std(correction=0))
        return sums

    def update_critic(self, obs: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor) -> dict[str, float]:
        """L^value (eqs. 11-12). obs (B*N, S, S), old_values (B*N,) as stored (normalised), returns (B*N,)."""
        a = self.cfg.algo
        if self.value_norm is not None:
            self.value_norm.update(returns)
            target = self.value_norm.normalize(returns)                                 # (B*N,)
        else:
            target = returns
        for _ in range(a.ppo_epochs):
            for mb in self._minibatches(obs.shape[0]):
                v = self.critic(obs[mb])                                                # (b,)
                L_value = clipped_value_loss(v, old_values[mb], target[mb], a.value_clip, a.huber_delta)
                self._step(self.critic_opt, self.critic, L_value)
        return {"value_loss": float(L_value.detach())}

    # ------------------------------------------------------------------ state
    def policy_state(self) -> dict:
        """What evaluation needs: the actor weights."""
        return {"shared": self.shared_actor, "actors": [actor.state_dict() for actor in self.actors]}

    def state_dict(self) -> dict:
        return {"actors": [actor.state_dict() for actor in self.actors],
                "critic": self.critic.state_dict(),
                "actor_opts": [opt.state_dict() for opt in self.actor_opts],
                "critic_opt": self.critic_opt.state_dict(),
                "value_norm": None if self.value_norm is None else self.value_norm.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        for actor, sd in zip(self.actors, state["actors"], strict=True):
            actor.load_state_dict(sd)
        self.critic.load_state_dict(state["critic"])
        for opt, sd in zip(self.actor_opts, state["actor_opts"], strict=True):
            opt.load_state_dict(sd)
        self.critic_opt.load_state_dict(state["critic_opt"])
        if self.value_norm is not None:
            self.value_norm.load_state_dict(state["value_norm"])

    def parameters_vector(self) -> torch.Tensor:
        """Every trained parameter in one flat tensor (tests compare runs with it)."""
        return torch.cat([p.detach().flatten() for p in [*self.actors.parameters(), *self.critic.parameters()]])
