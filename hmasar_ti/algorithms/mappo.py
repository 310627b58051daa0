"""MAPPO [27] baseline: one actor shared by all agents, all agents updated at once, no eq. 10 factor.

Everything but the actor update is HAPPO's (happo.py): GAE, advantage normalisation, the Huber
value loss with clipping (eqs. 11-12) on the shared critic, gradient clipping. The actor step is
the plain PPO clipped surrogate (eq. 9 with M = A) over the samples of every agent together,
so the agents are N samples of the same policy (parameter sharing; the observation tells an
agent which mark is its own).
"""
from __future__ import annotations

import torch

from .registry import register
from .happo import HAPPO


@register("mappo")
class MAPPO(HAPPO):
    shared_actor = True

    def update_actors(self, obs: torch.Tensor, actions: torch.Tensor, old_logp: torch.Tensor,
                      adv: torch.Tensor, diag=None):
        """Simultaneous update. obs (B, N, S, S), actions (B, N), old_logp (B, N), adv (B, N)."""
        a = self.cfg.algo
        diag = diag if diag is not None else self.diagnostics()
        B, N = actions.shape
        S = obs.shape[-1]
        obs, actions = obs.reshape(B * N, S, S), actions.reshape(B * N)                 # (B*N, S, S), (B*N,)
        old_logp, adv = old_logp.reshape(B * N), adv.reshape(B * N)                     # (B*N,), (B*N,)
        actor, opt = self.actors[0], self.actor_opts[0]
        for _ in range(a.ppo.epochs):
            for mb in self._minibatches(B * N):
                # eq. 9 with M = A; the shared actor's entropy and gradient norm land in the agent-0 columns
                self._policy_step(actor, opt, obs[mb], actions[mb], old_logp[mb], adv[mb], diag, 0)
        return diag
