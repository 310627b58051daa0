"""Privileged planners: bounds on what a team could reach, never shipped policies. They read state
that no agent observes (the true target positions and map), and their names say so."""
from __future__ import annotations

import torch

from ..kernels import oracle
from .base import register_policy
from .planners import BeliefPolicy


@register_policy("oracle_bound")
class OraclePolicy(BeliefPolicy):
    """Knows every active target's true position and the true map (kernels/oracle.py): agents are paired
    greedily with targets by true path length and walk to them; agents without a target act as
    `belief` (all of them before beta's spawn). A bound, not a policy a team could run."""

    privileged = True

    def reset(self, env) -> None:
        super().reset(env)
        E, N, S = env.num_envs, env.num_agents, env.map_size
        i32 = dict(dtype=torch.int32, device=env.device)
        self.true_dist = torch.zeros((E, N, S * S), **i32)
        self.true_queue = torch.zeros((E, N, S * S), **i32)
        self.chase = torch.full((E, N), oracle.NO_TARGET, **i32)

    def act(self, env) -> torch.Tensor:
        self._check(env)
        active = self.active(env)
        self.tracker.update(env, active)
        unknown_milli, explore_mass, avoid = self._start
        oracle.oracle_search_start(env.maps, env.known, self.tracker.belief, env.target_pos, env.episode,
                                   env.agent_pos, active, env.bfs_dist, env.bfs_queue, self.true_dist,
                                   self.true_queue, self.integral, self.state, self.chase, unknown_milli,
                                   explore_mass, avoid)
        self.rounds.assign(env, self.integral, self.state, active)
        oracle.oracle_steps(env.known, env.target_pos, env.step_count, env.episode, env.agent_pos, active,
                            env.bfs_dist, self.true_dist, self.state, self.chase, self.actions, env.seed)
        return self.actions
