"""One live episode kept in a one-environment SearchEnv, and the policy asked for the robots' next cells.

The robots' cells come from outside (their snapped poses), so the episode never calls
`SearchEnv.step`: each decision writes the cells with `SearchEnv.place_agents` (the clock, the
position history, the views of docs/rules.md §World refreshing the known map, the observation),
the targets the robots reported go into `found` (and in beta `spawned`, which the belief reads),
and the policy's actions become next cells by the grid's movement rule
(`kernels.movement.move_agents` on scratch copies: a move into a wall or onto a teammate's cell
is blocked, agents in index order). No simulated target exists in this environment.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..config import Config
from ..env import SearchEnv
from ..kernels import movement
from ..maps import MapSet
from ..policies import POLICIES, PolicyError, make_policy, policy_checkpoint


def resolve_policy(name: str, cfg: Config, checkpoint: str | None = None, hybrid: bool | None = None):
    """The policy `name` for cfg's scenario and team size, as the evaluation makes it: a planner, or a
    learned one from `checkpoint` or its shipped model in models/ (policies.policy_checkpoint)."""
    check_policy_name(name, cfg, checkpoint)
    return make_policy(name, cfg, policy_checkpoint(name, cfg, checkpoint), hybrid)


def check_policy_name(name: str, cfg: Config, checkpoint: str | None = None) -> None:
    """Fail fast (no model loaded, no kernel compiled) where `resolve_policy` would: an unknown name, a
    planner given a checkpoint, a checkpoint or shipped model that does not exist."""
    if name in POLICIES:
        if getattr(POLICIES[name], "privileged", False):
            raise PolicyError(f"policy {name!r} reads the simulator's true target positions (a bound for the "
                              f"evaluation, not a policy a robot team can run); a live team has none")
        if checkpoint is not None:
            raise PolicyError(f"policy {name!r} is a planner and takes no checkpoint (got {checkpoint!r})")
        return
    path = policy_checkpoint(name, cfg, checkpoint)
    if path is None:
        make_policy(name, cfg)   # raises the error that says what exists
    if not Path(path).exists():
        raise PolicyError(f"checkpoint {path!r} for policy {name!r} does not exist")


class LiveEpisode:
    """The SearchEnv state of one live episode on `walls` (S x S, 1 = wall) for N agents.

    `start(cells)` begins it at step 0, `advance(cells)` moves it to the next step; both apply the
    views and rebuild the observation. `next_cells(policy)` asks the policy and returns the (N, 2)
    cells the robots are to reach. `known` is the team's known map (S x S int8)."""

    def __init__(self, cfg: Config, walls: np.ndarray, device: str | None = "cpu"):
        self.cfg = cfg
        maps = MapSet(walls=np.asarray(walls, np.uint8)[None], start=None, names=["live"], source="live map")
        self.env = SearchEnv(cfg, maps, 1, device=device, keep_final_obs=False,
                             history_len=max(int(cfg.hybrid.window), 3), hold_finished=True)
        env = self.env
        self.num_agents = env.num_agents
        self.step = -1
        i32 = dict(dtype=torch.int32, device=env.device)
        # the movement rule runs on copies, so that the episode's own state changes only with the robots' cells
        self._pos = torch.zeros_like(env.agent_pos)
        self._hist = torch.zeros_like(env.history)
        self._clock = torch.zeros(1, **i32)
        self._collided = torch.zeros((1, env.num_agents), dtype=torch.uint8, device=env.device)
        self._repeating = torch.zeros_like(self._collided)
        self._beta_need = float(cfg.env.beta_spawn) * float(env.free_count[0])

    def start(self, cells) -> None:
        env = self.env
        env.known.fill_(-1)
        env.last_seen.fill_(-1)
        env.known_free.zero_()
        env.found.zero_()
        env.target_pos.fill_(-1)
        env.spawned.fill_(1 if env.alpha else 0)
        self.step = -1
        self.advance(cells)

    def advance(self, cells) -> None:
        self.step += 1
        self.env.place_agents(torch.as_tensor(np.asarray(cells), dtype=torch.int32).view(1, -1, 2), self.step)
        if not self.env.alpha and int(self.env.spawned[0]) == 0 and float(self.env.known_free[0]) >= self._beta_need:
            self.env.spawned.fill_(1)   # beta's spawn rule on the team's own map: the belief starts then

    def add_found(self, count: int) -> int:
        """Record `count` more targets found (capped at K); returns the total."""
        env = self.env
        total = min(int(env.found[0]) + int(count), env.num_targets)
        env.found.fill_(total)
        if count:
            env.spawned.fill_(1)
        return total

    @property
    def found(self) -> int:
        return int(self.env.found[0])

    @property
    def known(self) -> np.ndarray:
        return self.env.known[0].cpu().numpy()

    @property
    def cells(self) -> np.ndarray:
        return self.env.agent_pos[0].cpu().numpy()

    def next_cells(self, policy) -> np.ndarray:
        env = self.env
        actions = policy.act(env)
        self._pos.copy_(env.agent_pos)
        self._hist.copy_(env.history)
        self._clock.copy_(env.step_count)
        movement.move_agents(env.maps, env.episode, self._clock, self._pos, actions.to(torch.int32).contiguous(),
                             self._hist, self._collided, self._repeating, 1, 1)
        return self._pos[0].cpu().numpy().astype(np.int64)


__all__ = ["LiveEpisode", "resolve_policy", "check_policy_name"]
