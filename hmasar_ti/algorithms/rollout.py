"""The rollout buffer the trainer fills from the env's tensors and every algorithm reads.

It lives on the simulator's device and is allocated once; each step copies the env's own
buffers (which the next step overwrites) into slot t. T = algo.rollout_steps, E = environments,
N = agents, S = env.map_size.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Rollout:
    obs: torch.Tensor        # (T, E, N, S, S) float32  o_t, what the policy acted on
    actions: torch.Tensor    # (T, E, N) int64          a_t
    logp: torch.Tensor       # (T, E, N) float32        log pi_old(a_t | o_t)
    values: torch.Tensor     # (T, E, N) float32        critic output at o_t (normalised scale if value_norm); 0 for masac
    rewards: torch.Tensor    # (T, E, N) float32        r_t of each agent (docs/rules.md §Reward)
    dones: torch.Tensor      # (T, E) bool              the episode ended at step t (o_{t+1} is the next episode's)
    truncated: torch.Tensor  # (T, E) bool              ... at its step limit, without success
    final_obs: torch.Tensor  # (T, E, N, S, S) float32  last obs of the episode that ended at t (valid where dones)
    next_obs: torch.Tensor   # (E, N, S, S) float32     o_T, the observation after the rollout
    time_frac: torch.Tensor  # (T, E) float32           step / step limit of the episode at o_t (the team critic's time input)
    next_time_frac: torch.Tensor  # (E,) float32        the same at o_T
    privileged: torch.Tensor      # (T, E, P, S, S) uint8 env.privileged_state at o_t (P = 0 unless algo.critic_privileged)
    next_privileged: torch.Tensor  # (E, P, S, S) uint8  the same at o_T

    @classmethod
    def allocate(cls, steps: int, num_envs: int, num_agents: int, map_size: int, device,
                 privileged_planes: int = 0) -> "Rollout":
        T, E, N, S, P = steps, num_envs, num_agents, map_size, privileged_planes
        f32 = dict(dtype=torch.float32, device=device)
        return cls(obs=torch.zeros((T, E, N, S, S), **f32),
                   actions=torch.zeros((T, E, N), dtype=torch.int64, device=device),
                   logp=torch.zeros((T, E, N), **f32),
                   values=torch.zeros((T, E, N), **f32),
                   rewards=torch.zeros((T, E, N), **f32),
                   dones=torch.zeros((T, E), dtype=torch.bool, device=device),
                   truncated=torch.zeros((T, E), dtype=torch.bool, device=device),
                   final_obs=torch.zeros((T, E, N, S, S), **f32),
                   next_obs=torch.zeros((E, N, S, S), **f32),
                   time_frac=torch.zeros((T, E), **f32),
                   next_time_frac=torch.zeros(E, **f32),
                   privileged=torch.zeros((T, E, P, S, S), dtype=torch.uint8, device=device),
                   next_privileged=torch.zeros((E, P, S, S), dtype=torch.uint8, device=device))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.rewards.shape)  # type: ignore[return-value]

    def next_observations(self) -> torch.Tensor:
        """o'_t of every transition (T, E, N, S, S): o_{t+1} inside an episode, the final obs where it ended."""
        nxt = torch.cat([self.obs[1:], self.next_obs.unsqueeze(0)], 0)            # (T, E, N, S, S)
        return torch.where(self.dones[:, :, None, None, None], self.final_obs, nxt)
