"""Learned policies: a network's logits turned into actions by the counter-based sampler."""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Callable

import torch

from ..kernels import sampling

from ..checkpoint import GOAL_ALGOS, load_trained_actors, trained_algo
from ..config import Config, as_config, lookup
from ..network import NUM_ACTIONS, Actor
from .base import Policy, PolicyError


class LearnedPolicy(Policy):
    """A policy from a network: `logits_fn(obs (E, N, H, W)) -> logits (E, N, 4)`.

    Actions are drawn by roulette-wheel selection from softmax(logits) with the counter-based hash
    of kernels/sampling.py (stream STREAM_POLICY_SAMPLE), so the draw of an agent depends only on
    (seed, episode, step, agent) and its probabilities. `temperature` T draws from softmax(logits / T)
    instead (T = 1: the trained distribution; T = 0, or `greedy`: the arg-max). `load_learned` builds
    one around a checkpoint's actors."""

    learned = True

    def __init__(self, cfg: Config, logits_fn: Callable[[torch.Tensor], torch.Tensor], num_agents: int,
                 name: str = "learned", source: str | None = None, greedy: bool = False,
                 temperature: float = 1.0):
        super().__init__(cfg)
        if not temperature >= 0.0:
            raise PolicyError(f"policy {name!r}: temperature = {temperature!r}; expected a number >= 0 "
                              f"(0 = arg-max, 1 = the trained distribution)")
        self.logits_fn = logits_fn
        self.num_agents = int(num_agents)
        self.name = name
        self.source = source
        self.temperature = 0.0 if greedy else float(temperature)

    def act(self, env) -> torch.Tensor:
        self._check(env)
        with torch.no_grad():
            logits = self.logits_fn(env.obs)
        if logits.shape != (env.num_envs, env.num_agents, sampling.NUM_ACTIONS):
            raise PolicyError(f"policy {self.name!r}: logits of shape {tuple(logits.shape)}; expected "
                              f"({env.num_envs}, {env.num_agents}, {sampling.NUM_ACTIONS})")
        if self.temperature == 0.0:
            self.actions.copy_(logits.argmax(-1))
        else:
            logits = logits.float()
            if self.temperature != 1.0:
                logits = logits / self.temperature
            probs = torch.softmax(logits, -1).contiguous()
            sampling.sample_categorical(probs, env.episode, env.step_count, self.active(env), self.actions,
                                        env.seed)
        return self.actions


# ---------------------------------------------------------------- learned policies
def logits_function(actors: list[Actor], shared: bool) -> Callable[[torch.Tensor], torch.Tensor]:
    """obs (E, N, S, S) -> logits (E, N, 4) of the actor(s); moves them to the observation's device."""
    placed = {"device": None}

    def logits(obs: torch.Tensor) -> torch.Tensor:
        E, N = obs.shape[:2]
        with torch.no_grad():
            if placed["device"] != obs.device:   # once, not every step
                for a in actors:
                    a.to(obs.device)
                placed["device"] = obs.device
            if shared:
                return actors[0](obs.flatten(0, 1)).view(E, N, NUM_ACTIONS)       # (E, N, 4)
            return torch.stack([actors[i](obs[:, i]) for i in range(N)], 1)       # (E, N, 4)
    return logits


def load_learned(name: str, path: str | Path | None, cfg: Config, greedy: bool = False) -> LearnedPolicy:
    """The evaluation policy of checkpoint `path` (a train or model checkpoint, or a run folder) for `cfg`.

    A `LearnedPolicy` (reset(env), act(env) -> (E, N) actions drawn by roulette-wheel selection with
    the counter-based sampler of kernels/sampling.py, so results do not depend on the batch size), at
    cfg.eval.temperature (`greedy`: the arg-max), with the checkpoint's meta as `.meta`. `path` None
    takes the shipped model `models/<name>_<scenario>/model.pt`. Raises CheckpointError when the
    checkpoint was trained by another algorithm, or for another agent count or map size than `cfg`
    asks for."""
    trained = load_trained_actors(name, path, cfg)
    if trained_algo(name) in GOAL_ALGOS:   # goal choices (policies/goal.py), with the planner it was trained on
        from .goal import GoalPolicy
        rounds_cfg = copy.deepcopy(cfg)
        for section in ("planner", "goal"):
            rounds_cfg[section] = as_config(copy.deepcopy(trained.config[section]))
        policy = GoalPolicy(rounds_cfg, trained.actors, trained.num_agents, name=name, source=trained.path)
        policy.meta = trained.meta
        return policy
    policy = LearnedPolicy(cfg, logits_function(trained.actors, trained.shared), trained.num_agents, name=name,
                           source=trained.path, greedy=greedy, temperature=float(lookup(cfg, "eval.temperature")))
    policy.meta = trained.meta
    return policy
