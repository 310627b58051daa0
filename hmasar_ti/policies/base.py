"""The policy interface: `Policy`, the registry of planners (`POLICIES`, `register_policy`) and `PolicyError`."""
from __future__ import annotations

from typing import Callable

import torch

from ..config import Config


class PolicyError(ValueError):
    """An unknown policy name, a missing or unusable checkpoint, or a policy that does not fit the env."""


POLICIES: dict[str, type] = {}


def register_policy(name: str) -> Callable[[type], type]:
    """Class decorator: make the class selectable as `name` (in `make_policy` and `evaluate.py --policy`)."""
    def wrap(cls: type) -> type:
        if name in POLICIES and POLICIES[name] is not cls:
            raise ValueError(f"policy {name!r} is already registered as {POLICIES[name].__name__}")
        POLICIES[name] = cls
        cls.name = name
        return cls
    return wrap


class Policy:
    """Base class. Subclasses implement `act`; `reset(env)` allocates per-env buffers and state.

    `episode_limit` (set by the evaluation): environments whose episode index is at or beyond it
    are not planned for (their actions stay as they were), which saves the planning of episodes
    whose results are thrown away. `num_agents` (learned policies): the team size the policy was
    trained for; `reset` refuses an env with another one."""

    name = "policy"
    learned = False
    num_agents: int | None = None
    source: str | None = None   # where a learned policy came from (checkpoint path)
    privileged = False          # reads state that no agent observes (a bound, policies/bounds.py)

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.episode_limit: int | None = None
        self._env = None

    def reset(self, env) -> None:
        if self.num_agents is not None and env.num_agents != self.num_agents:
            where = f"checkpoint {self.source!r}" if self.source else f"policy {self.name!r}"
            raise PolicyError(f"{where} was trained for {self.num_agents} agents; the environment has "
                              f"{env.num_agents} (env.num_agents / eval.agents)")
        E, N = env.num_envs, env.num_agents
        self._env = env
        self.actions = torch.zeros((E, N), dtype=torch.int32, device=env.device)
        self._active = torch.ones(E, dtype=torch.uint8, device=env.device)
        self._active_bool = torch.ones(E, dtype=torch.bool, device=env.device)

    def active(self, env) -> torch.Tensor:
        """(E,) uint8: 1 where the environment's episode is to be planned."""
        if self.episode_limit is not None:
            torch.lt(env.episode, self.episode_limit, out=self._active_bool)
            self._active.copy_(self._active_bool)
        return self._active

    def _check(self, env) -> None:
        if env is not self._env:
            raise PolicyError(f"policy {self.name!r}: call reset(env) with this environment before act(env)")

    def act(self, env) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"
