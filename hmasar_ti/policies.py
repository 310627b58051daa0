"""Policies: one interface, `reset(env)` then `act(env) -> (E, N) int32 actions`, for planners and learned nets.

A policy reads the environment's tensors in place (`env.known`, `env.last_seen`, `env.agent_pos`,
`env.history`, `env.obs`, ...) and writes its actions with one Taichi kernel launch per step; it
never loops in Python over environments or agents and never copies state to the host. Every
per-environment choice depends on that environment's state and on (seed, episode, step, agent)
alone, so results do not depend on the batch size.

Registered planners (`POLICIES`, `make_policy(name, cfg)`):

* `random`: uniformly random actions (counter-based, kernels/sampling.py).
* `frontier`: the paper's baseline [28] as docs/rules.md §Planners states it: each agent, every step, walks the
  shortest path to its nearest frontier cell, without coordination; uniformly random actions once
  no frontier is reachable. Ties between equally near frontier cells go to the first in BFS order
  (neighbours up, down, left, right).
* `rescue`: the rescue algorithm of docs/rules.md §Planners / paper §IV-C as the whole policy (kernels/rescue.py):
  nearest frontier, else the nearest cell of largest tau, re-planned on arrival and when another
  agent's view makes the goal known or refreshes it (`planner.rescue_replan: others`, the rules' (docs/rules.md)
  rule; `any` lets the agent's own view trigger it too).
* `coordinated`: Burgard-style coordinated exploration and re-search (kernels/coordination.py),
  re-planned every step: Burgard's greedy assignment gives each agent in turn (the one with the
  best remaining utility first) a goal of utility = information gain in a window around the goal
  (unknown frontier-side cells at frontier goals; stale cells by tau), minus the part already
  covered by assigned teammates' goals, minus a path-length cost, minus a MinPos-style cost per
  teammate nearer to the goal, plus a hysteresis bonus for the previous goal. Frontiers first;
  once the map is explored the team spreads over the stalest regions. Paths avoid teammates'
  cells. Parameters under `planner.*`.
* `belief`: search guided by the target belief of docs/rules.md §Belief (kernels/belief.py, one launch per step:
  diffusion by the targets' random walk, the team's negative observations, the scenario's prior),
  with a greedy coordinated assignment of goals by expected targets found per step of travel
  (kernels/belief_search.py): belief mass in view of the goal, plus at frontier cells the mass of
  the unknown area behind them, over path length + `planner.belief_offset`, minus what teammates'
  goals cover. Re-planned every step, since the belief moves every step. Parameters
  `planner.belief_*`.

`Hybrid(policy, cfg)` is the hybrid decision mechanism of docs/rules.md §Planners around any policy: an agent whose
cell occurs `hybrid.repeat_count` times in its last `hybrid.window` positions hands over to the
rescue algorithm until it reaches the rescue goal. `make_policy(..., hybrid=None)` wraps learned
policies by default and planners only on request.

Learned policies: `load_learned(name, path, cfg)` is a `LearnedPolicy` around the actors that
`hmasar_ti.checkpoint.load_trained_actors` reads from a checkpoint; `make_policy(name, cfg, path)`
goes through it for every name that is not a planner.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch

from .kernels import belief, belief_search, coordination, paths, rescue, sampling

from .checkpoint import load_trained_actors
from .config import Config, lookup
from .network import NUM_ACTIONS, Actor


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


@register_policy("random")
class RandomPolicy(Policy):
    """Uniformly random actions from the hash of (seed, episode, step, agent)."""

    def act(self, env) -> torch.Tensor:
        self._check(env)
        sampling.random_actions(env.episode, env.step_count, self.active(env), self.actions, env.seed)
        return self.actions


@register_policy("frontier")
class FrontierPolicy(Policy):
    """Nearest frontier per agent, re-planned every step, no coordination; random once none is left."""

    def reset(self, env) -> None:
        super().reset(env)
        E, N = env.num_envs, env.num_agents
        self.frontier = torch.full((E, N), -1, dtype=torch.int32, device=env.device)
        self.stalest = torch.full((E, N), -1, dtype=torch.int32, device=env.device)

    def act(self, env) -> torch.Tensor:
        self._check(env)
        paths.plan_paths(env.known, env.last_seen, env.step_count, env.episode, env.agent_pos, self.active(env),
                         env.bfs_dist, env.bfs_queue, self.frontier, self.stalest, self.actions, env.seed,
                         env.cfg.env.stale_steps, paths.FALLBACK_RANDOM, 0)
        return self.actions


def _replan_any(cfg: Config) -> int:
    return int(cfg.planner.rescue_replan == "any")


@register_policy("rescue")
class RescuePolicy(Policy):
    """The rescue algorithm of docs/rules.md §Planners as the whole policy (kernels/rescue.py)."""

    def reset(self, env) -> None:
        super().reset(env)
        E, N = env.num_envs, env.num_agents
        self.state = torch.full((E, N, rescue.STATE_COLUMNS), -1, dtype=torch.int32, device=env.device)

    @property
    def goal(self) -> torch.Tensor:
        return self.state[..., rescue.GOAL]

    @property
    def kind(self) -> torch.Tensor:
        return self.state[..., rescue.KIND]

    def act(self, env) -> torch.Tensor:
        self._check(env)
        rescue.rescue_actions(env.maps, env.known, env.last_seen, env.step_count, env.episode, env.agent_pos,
                              env.history, env.view_r, self.active(env), env.bfs_dist, env.bfs_queue, self.state,
                              self.actions, env.seed, env.cfg.env.stale_steps, _replan_any(self.cfg), 0, 1, 1)
        return self.actions


@register_policy("coordinated")
class CoordinatedPolicy(Policy):
    """Burgard-style coordinated goal assignment over frontiers and stale cells (kernels/coordination.py)."""

    def reset(self, env) -> None:
        super().reset(env)
        E, N, S = env.num_envs, env.num_agents, env.map_size
        self.state = torch.full((E, N, coordination.STATE_COLUMNS), -1, dtype=torch.int32, device=env.device)
        self.integral = torch.zeros((E, 2 * (S + 1) * (S + 1)), dtype=torch.int32, device=env.device)
        p = self.cfg.planner
        self._params = (int(p.gain_radius), round(p.stale_weight * coordination.UNIT),
                        round(p.distance_cost * coordination.UNIT), round(p.stale_distance_cost * coordination.UNIT),
                        round(p.hysteresis * coordination.UNIT),
                        round(p.rank_cost * coordination.UNIT), int(p.avoid_agents))

    @property
    def goal(self) -> torch.Tensor:
        return self.state[..., coordination.GOAL]

    def act(self, env) -> torch.Tensor:
        self._check(env)
        coordination.coordinated_actions(env.known, env.last_seen, env.step_count, env.episode, env.agent_pos,
                                         self.active(env), env.bfs_dist, env.bfs_queue, self.integral, self.state,
                                         self.actions, env.seed, env.cfg.env.stale_steps, *self._params)
        return self.actions


class TargetBelief:
    """The target belief of docs/rules.md §Belief for one environment batch (kernels/belief.py): `update(env, active)`
    once per step after env.step; `belief` (E, H, W) float32 is the expected number of missing targets
    per cell. Used by the `belief` planner and by `--render-belief`."""

    def __init__(self, env):
        E, S = env.num_envs, env.map_size
        f32 = dict(dtype=torch.float32, device=env.device)
        self.belief = torch.zeros((E, S, S), **f32)
        self._scratch = torch.zeros((E, S, S), **f32)
        self._scale = torch.zeros(E, **f32)
        self.state = torch.full((E, belief.STATE_COLUMNS), -1, dtype=torch.int32, device=env.device)
        c = env.cfg.env
        self._params = (int(env.num_targets), int(env.alpha), float(c.beta_spawn), int(c.beta_min_explored),
                        int(c.target_exclusion_radius))

    def update(self, env, active: torch.Tensor) -> torch.Tensor:
        belief.update_belief(env.known, env.last_seen, env.step_count, env.episode, env.agent_pos, env.spawned,
                             env.found, active, self.belief, self._scratch, self.state, self._scale, *self._params)
        return self.belief


@register_policy("belief")
class BeliefPolicy(Policy):
    """Goals by expected targets found per step of travel under the target belief (kernels/belief_search.py)."""

    def reset(self, env) -> None:
        super().reset(env)
        E, N, S = env.num_envs, env.num_agents, env.map_size
        self.tracker = TargetBelief(env)
        self.state = torch.full((E, N, belief_search.STATE_COLUMNS), -1, dtype=torch.int32, device=env.device)
        self.integral = torch.zeros((E, belief_search.LAYERS * (S + 1) * (S + 1)), dtype=torch.int32,
                                    device=env.device)
        p = self.cfg.planner
        self._params = (int(p.belief_radius), int(p.belief_offset), round(p.belief_unknown_weight * 1000),
                        round(p.belief_explore * belief_search.MASS_UNIT), round(p.belief_hysteresis * 1000),
                        round(p.belief_rank_cost * 1000), int(p.avoid_agents))

    @property
    def belief(self) -> torch.Tensor:
        return self.tracker.belief

    @property
    def goal(self) -> torch.Tensor:
        return self.state[..., belief_search.GOAL]

    def act(self, env) -> torch.Tensor:
        self._check(env)
        active = self.active(env)
        self.tracker.update(env, active)
        belief_search.belief_actions(env.known, self.tracker.belief, env.step_count, env.episode, env.agent_pos,
                                     active, env.bfs_dist, env.bfs_queue, self.integral, self.state, self.actions,
                                     env.seed, *self._params)
        return self.actions


class Hybrid(Policy):
    """The hybrid decision mechanism (docs/rules.md §Planners) around any policy: stuck agents hand over to the rescue
    algorithm until they reach its goal. `mode` (E, N): 1 where the rescue algorithm acts."""

    def __init__(self, base, cfg: Config):
        super().__init__(cfg)
        if isinstance(base, Hybrid):
            raise PolicyError("the hybrid decision mechanism is already applied to this policy")
        self.base = base   # a Policy, or any object with reset(env) / act(env) (a trainer's learned policy)
        self.name = f"{getattr(base, 'name', type(base).__name__)}+hybrid"
        self.learned = bool(getattr(base, "learned", False))
        self.num_agents = getattr(base, "num_agents", None)
        self.source = getattr(base, "source", None)
        self.repeat_count = int(cfg.hybrid.repeat_count)
        self.window = int(cfg.hybrid.window)

    @property
    def episode_limit(self):
        return self._limit

    @episode_limit.setter
    def episode_limit(self, value):
        self._limit = value
        if hasattr(self, "base"):
            self.base.episode_limit = value

    def reset(self, env) -> None:
        if env.history.shape[2] < self.window:
            raise PolicyError(f"hybrid.window = {self.window} needs a position history of that length; the "
                              f"environment keeps {env.history.shape[2]} (construct SearchEnv with "
                              f"history_len >= {self.window})")
        self.base.reset(env)
        super().reset(env)
        E, N = env.num_envs, env.num_agents
        self.state = torch.full((E, N, rescue.STATE_COLUMNS), -1, dtype=torch.int32, device=env.device)
        self.state[..., rescue.MODE] = 0

    @property
    def mode(self) -> torch.Tensor:
        return self.state[..., rescue.MODE]

    @property
    def goal(self) -> torch.Tensor:
        return self.state[..., rescue.GOAL]

    def act(self, env) -> torch.Tensor:
        self._check(env)
        self.actions.copy_(self.base.act(env))
        rescue.rescue_actions(env.maps, env.known, env.last_seen, env.step_count, env.episode, env.agent_pos,
                              env.history, env.view_r, self.active(env), env.bfs_dist, env.bfs_queue, self.state,
                              self.actions, env.seed, env.cfg.env.stale_steps, _replan_any(self.cfg), 1,
                              self.repeat_count, self.window)
        return self.actions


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
    policy = LearnedPolicy(cfg, logits_function(trained.actors, trained.shared), trained.num_agents, name=name,
                           source=trained.path, greedy=greedy, temperature=float(lookup(cfg, "eval.temperature")))
    policy.meta = trained.meta
    return policy


def make_policy(name: str, cfg: Config, checkpoint: str | Path | None = None, hybrid: bool | None = None):
    """The policy `name`: a registered planner, or a learned one loaded from `checkpoint`.

    hybrid: True / False wrap it (or not) in the hybrid decision mechanism; None wraps learned
    policies only (the paper uses the mechanism around its networks in evaluation)."""
    if name in POLICIES:
        if checkpoint is not None:
            raise PolicyError(f"policy {name!r} is a planner and takes no checkpoint (got {str(checkpoint)!r})")
        policy = POLICIES[name](cfg)
    elif checkpoint is not None:
        path = Path(checkpoint)
        if not path.exists():
            raise PolicyError(f"checkpoint {str(path)!r} for policy {name!r} does not exist")
        policy = load_learned(name, path, cfg)
    else:
        raise PolicyError(f"unknown policy {name!r}; planners: {', '.join(sorted(POLICIES))}; a learned policy "
                          f"(e.g. hct) needs --checkpoint PATH")
    if hybrid is None:
        hybrid = bool(getattr(policy, "learned", False))
    return Hybrid(policy, cfg) if hybrid else policy
