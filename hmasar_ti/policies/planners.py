"""The classical planners (the package docstring lists them) and the hybrid decision mechanism around any policy."""
from __future__ import annotations

import torch

from ..kernels import assignment, belief, belief_search, coordination, lookahead, paths, rescue, sampling

from ..config import Config
from .base import Policy, PolicyError, register_policy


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


class AssignmentRounds:
    """Burgard's greedy assignment of a goal-assigning planner as launches (kernels/assignment.py): N rounds,
    each the unassigned agents' best goals in parallel (goal_of), the searches through teammates in index
    order (with avoid_agents), and the round winner's goal: the one goal_of found (choose =
    coordination.keep_goal) or the one `choose` picks from the choice map (kernels/lookahead.py)."""

    def __init__(self, env, goal_of, params, avoid_agents: bool, choose=coordination.keep_goal, choice_params=()):
        E, N = env.num_envs, env.num_agents
        self.score = torch.zeros((E, N, 3), dtype=torch.int64, device=env.device)
        self.pending = torch.full((E,), -1, dtype=torch.int32, device=env.device)
        self.no_map = torch.zeros((1, 1, 1), dtype=torch.float32, device=env.device)   # for a choose that reads none
        self.goal_of, self.choose = goal_of, choose
        self.params = assignment.PARAMS(*(list(params) + [0] * (5 - len(params))))
        self.choice_params = assignment.CHOICE_PARAMS(*(list(choice_params) + [0] * (3 - len(choice_params))))
        self.avoid_agents = bool(avoid_agents)

    def assign(self, env, integral: torch.Tensor, state: torch.Tensor, active: torch.Tensor,
               choice_map: torch.Tensor | None = None) -> None:
        """Every agent of the active environments gets state[..., GOAL] (the search-start kernel has run)."""
        choice_map = self.no_map if choice_map is None else choice_map
        for r in range(env.num_agents):
            args = self._score(env, integral, state, active, r)
            assignment.round_take(*args, state, self.score, self.pending, active, self.params, choice_map,
                                  self.choice_params, self.goal_of, self.choose)

    def select(self, env, integral: torch.Tensor, state: torch.Tensor, active: torch.Tensor, round_index: int,
               winner: torch.Tensor) -> None:
        """Round `round_index` up to its winner, nothing assigned: winner (E, 4) int64 = (agent, its best goal,
        utility numerator, denominator), agent -1 once every agent is assigned (the caller assigns)."""
        args = self._score(env, integral, state, active, round_index)
        assignment.round_select(*args, state, self.score, self.pending, active, self.params, winner, self.goal_of)

    def _score(self, env, integral, state, active, round_index: int) -> tuple:
        """The unassigned agents' best goals of a round, the searches through teammates included; returns
        the map arguments of the round's launches."""
        args = (env.known, env.bfs_dist, env.bfs_queue, integral)
        assignment.round_scores(*args, state, self.score, active, self.params, self.goal_of)
        if self.avoid_agents:   # at most one search through teammates per unassigned agent
            for _ in range(env.num_agents - round_index):
                assignment.round_through(*args, env.agent_pos, state, self.score, self.pending, active,
                                         self.params, self.goal_of)
        return args


@register_policy("coordinated")
class CoordinatedPolicy(Policy):
    """Burgard-style coordinated goal assignment over frontiers and stale cells (kernels/coordination.py)."""

    def reset(self, env) -> None:
        super().reset(env)
        E, N, S = env.num_envs, env.num_agents, env.map_size
        self.state = torch.full((E, N, coordination.STATE_COLUMNS), -1, dtype=torch.int32, device=env.device)
        self.integral = torch.zeros((E, 2 * (S + 1) * (S + 1)), dtype=torch.int32, device=env.device)
        p = self.cfg.planner
        self._start = (env.cfg.env.stale_steps, round(p.stale_weight * coordination.UNIT), int(p.avoid_agents))
        self.rounds = AssignmentRounds(env, coordination.coordinated_goal,
                                 (int(p.gain_radius), round(p.distance_cost * coordination.UNIT),
                                  round(p.hysteresis * coordination.UNIT), round(p.rank_cost * coordination.UNIT),
                                  round(p.stale_distance_cost * coordination.UNIT)), p.avoid_agents)

    @property
    def goal(self) -> torch.Tensor:
        return self.state[..., coordination.GOAL]

    def act(self, env) -> torch.Tensor:
        self._check(env)
        active = self.active(env)
        coordination.coordinated_search_start(env.known, env.last_seen, env.step_count, env.episode, env.agent_pos,
                                              active, env.bfs_dist, env.bfs_queue, self.integral, self.state,
                                              *self._start)
        self.rounds.assign(env, self.integral, self.state, active)
        coordination.goal_steps(env.known, env.step_count, env.episode, env.agent_pos, active, env.bfs_dist,
                                self.state, self.actions, env.seed)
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
        radius, offset, unknown_milli, explore_mass, hysteresis_milli, rank_milli, avoid = self._params
        self._start = (unknown_milli, explore_mass, avoid)
        self.rounds = AssignmentRounds(env, belief_search.best_goal, (radius, offset, hysteresis_milli, rank_milli),
                                       avoid, *self._choice(unknown_milli))

    def _choice(self, unknown_milli: int) -> tuple:
        """The round winner's choice and its parameters: the goal the rounds found."""
        return coordination.keep_goal, ()

    @property
    def belief(self) -> torch.Tensor:
        return self.tracker.belief

    @property
    def goal(self) -> torch.Tensor:
        return self.state[..., belief_search.GOAL]

    def assign(self, env, belief: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        """The actions of the active environments under `belief` (E, H, W): the search, the rounds, the moves."""
        belief_search.belief_search_start(env.known, belief, env.episode, env.agent_pos, active, env.bfs_dist,
                                          env.bfs_queue, self.integral, self.state, *self._start)
        self.rounds.assign(env, self.integral, self.state, active, belief)
        coordination.goal_steps(env.known, env.step_count, env.episode, env.agent_pos, active, env.bfs_dist,
                                self.state, self.actions, env.seed)
        return self.actions

    def act(self, env) -> torch.Tensor:
        self._check(env)
        active = self.active(env)
        self.tracker.update(env, active)
        return self.assign(env, self.tracker.belief, active)



@register_policy("belief_lookahead")
class BeliefLookaheadPolicy(BeliefPolicy):
    """`belief` whose agents re-score their `planner.lookahead_k` goals of largest utility by a rollout of
    `planner.lookahead_steps` steps along each path (kernels/lookahead.py); k = 1 or 0 steps is `belief`."""

    def reset(self, env) -> None:
        p = self.cfg.planner
        self._lookahead = (lookahead_parameter(p, "lookahead_k", 1, lookahead.MAX_K),
                           lookahead_parameter(p, "lookahead_steps", 0, 10_000))
        super().reset(env)

    def _choice(self, unknown_milli: int) -> tuple:
        """The round winner's goal: the best of its top k after the rollout over the belief."""
        return lookahead.rollout_choice, (*self._lookahead, unknown_milli)


def lookahead_parameter(planner, key: str, lo: int, hi: int) -> int:
    """planner.<key> as an integer in lo..hi, else a PolicyError that names the key."""
    value = getattr(planner, key, None)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise PolicyError(f"policy 'belief_lookahead': planner.{key} = {value!r}; expected an integer in {lo}..{hi}")
    return value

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
