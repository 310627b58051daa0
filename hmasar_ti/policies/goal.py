"""The goal-level policy `hct_goal`: each agent, every step, picks one of C candidate goals and takes the
first step of a shortest path there (kernels/goal_candidates.py has the rounds, candidates and features).

`GoalRounds` is the decision machinery over one env batch, shared by evaluation (`GoalPolicy`, the arg-max
of the trained actors) and training (hmasar_ti/algorithms/hct_goal.py, which samples and records every
round). A step: the target belief moves (TargetBelief), the BFS and value tables of every agent, then N
rounds, in each of which the round's agent (Burgard's winner under the planner's utility) chooses among
its candidates through `choose(round, agent, candidates, features)`, then every agent moves.
"""
from __future__ import annotations

from typing import Callable

import torch

from ..config import Config
from ..kernels import belief_search, coordination, goal_candidates as gc
from .base import Policy, PolicyError
from .planners import AssignmentRounds, TargetBelief

# choose(round, round_agent (E,) int32, cand (E, C) int32, feats (E, C, F) float32) -> choice (E,) int64
Choose = Callable[[int, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def candidate_count(cfg: Config) -> int:
    """goal.candidates as an integer in 1..MAX_CANDIDATES, else a PolicyError naming the key."""
    c = cfg.goal.candidates
    if isinstance(c, bool) or not isinstance(c, int) or not 1 <= c <= gc.MAX_CANDIDATES:
        raise PolicyError(f"goal.candidates = {c!r}; expected an integer in 1..{gc.MAX_CANDIDATES}")
    return c


def log_prior(cand: torch.Tensor, feats: torch.Tensor) -> None:
    """feats[..., F_PRIOR]: the kernel's utility ratio (0, 1] becomes its logarithm, 0 in the empty slots.
    The logarithm is torch's so that every Taichi backend gives the same features: SPIR-V's is
    implementation-defined in its last bits (docs/gpu.md)."""
    prior = feats[..., gc.F_PRIOR]                              # a view: changed in place, nothing allocated
    prior.log_().clamp_(max=0.0).masked_fill_(cand < 0, 0.0)


class GoalRounds:
    """The rounds of the goal-level policy for env `env` under `cfg` (the planner's parameters, `planner.*`,
    shape the candidates and their prior; `goal.*` their number and spacing)."""

    def __init__(self, env, cfg: Config):
        E, N, S = env.num_envs, env.num_agents, env.map_size
        C = candidate_count(cfg)
        dev = env.device
        i32 = dict(dtype=torch.int32, device=dev)
        self.tracker = TargetBelief(env)
        self.state = torch.full((E, N, belief_search.STATE_COLUMNS), -1, **i32)
        self.integral = torch.zeros((E, belief_search.LAYERS * (S + 1) * (S + 1)), **i32)
        self.util_num = torch.zeros((E, S * S), dtype=torch.int64, device=dev)
        self.util_den = torch.ones((E, S * S), dtype=torch.int64, device=dev)
        self.excluded = torch.zeros((E, S * S), dtype=torch.uint8, device=dev)
        self.winner = torch.full((E, 4), -1, dtype=torch.int64, device=dev)
        self.round_agent = torch.full((E,), -1, **i32)
        self.cand = torch.full((E, C), -1, **i32)
        self.feats = torch.zeros((E, C, gc.FEATURES), dtype=torch.float32, device=dev)
        self.actions = torch.zeros((E, N), **i32)
        p = cfg.planner
        self.unknown_milli = round(p.belief_unknown_weight * 1000)
        self.explore_mass = round(p.belief_explore * belief_search.MASS_UNIT)
        self.avoid_agents = int(p.avoid_agents)
        self.separation = int(cfg.goal.separation)
        c = env.cfg.env
        self.stale_steps, self.max_steps, self.num_targets = int(c.stale_steps), int(c.max_steps), int(env.num_targets)
        # belief's utility parameters in the kernels' integer units: radius, offset, hysteresis and rank cost in 1/1000
        self.utility = (int(p.belief_radius), int(p.belief_offset), round(p.belief_hysteresis * 1000),
                        round(p.belief_rank_cost * 1000))
        self.assignment = AssignmentRounds(env, belief_search.best_goal, self.utility, self.avoid_agents)

    def decide(self, env, active: torch.Tensor, choose: Choose) -> torch.Tensor:
        """(E, N) int32 actions of the active environments (active (E,) uint8), every round's goal from
        `choose`."""
        self.tracker.update(env, active)
        belief_search.belief_search_start(env.known, self.tracker.belief, env.episode, env.agent_pos, active,
                                          env.bfs_dist, env.bfs_queue, self.integral, self.state, self.unknown_milli,
                                          self.explore_mass, self.avoid_agents)
        for r in range(env.num_agents):
            self.assignment.select(env, self.integral, self.state, active, r, self.winner)
            gc.round_candidates(env.known, active, env.bfs_dist, env.bfs_queue, self.integral, self.state, self.winner,
                                self.round_agent, self.cand, self.feats, self.util_num, self.util_den, self.excluded,
                                *self.utility)
            for slot in range(1, self.cand.shape[1]):
                gc.round_slot(env.known, active, env.bfs_queue, self.state, self.round_agent, self.cand, self.util_num,
                              self.util_den, self.excluded, slot, self.separation)
            gc.round_features(env.known, env.last_seen, env.step_count, env.found, active, env.bfs_dist,
                              self.integral, self.state, self.winner, self.round_agent, self.cand, self.feats, r,
                              *self.utility, self.explore_mass, self.stale_steps, self.max_steps, self.num_targets)
            log_prior(self.cand, self.feats)
            choice = choose(r, self.round_agent, self.cand, self.feats)
            gc.goal_commit(active, self.state, self.round_agent, self.cand, choice.contiguous())
        coordination.goal_steps(env.known, env.step_count, env.episode, env.agent_pos, active, env.bfs_dist,
                                self.state, self.actions, env.seed)
        return self.actions

    @property
    def goal(self) -> torch.Tensor:
        return self.state[..., belief_search.GOAL]

    def state_dict(self) -> dict:
        """What carries over from one step to the next (a resume restores it): the belief and the goals."""
        return {"belief": self.tracker.belief.clone(), "belief_state": self.tracker.state.clone(),
                "goal_state": self.state.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.tracker.belief.copy_(state["belief"])
        self.tracker.state.copy_(state["belief_state"])
        self.state.copy_(state["goal_state"])

    def copy_rows(self, src: "GoalRounds", rows: torch.Tensor) -> None:
        """Environment e takes the belief and goals of `src`'s environment rows[e] (with SearchEnv.copy_rows)."""
        rows = torch.as_tensor(rows, device=self.state.device).long()
        self.load_state_dict({k: v[rows] for k, v in src.state_dict().items()})


def round_logits(actors, round_agent: torch.Tensor, cand: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
    """(E, C) logits of each environment's round agent: actor m scores the rows whose round agent is m
    (every actor runs on every row, so nothing is read back to the host)."""
    mask = cand >= 0
    out = None
    for m, actor in enumerate(actors):
        logits = actor(feats, mask)                                                # (E, C)
        out = logits if out is None else torch.where((round_agent == m).unsqueeze(-1), logits, out)
    return out


class GoalPolicy(Policy):
    """The trained goal-level policy for evaluation: in every round the arg-max of the round agent's actor
    (hmasar_ti.network.GoalActor). `cfg` gives the planner's and goal's parameters the actors were
    trained with."""

    learned = True

    def __init__(self, cfg: Config, actors, num_agents: int, name: str = "hct_goal", source: str | None = None):
        super().__init__(cfg)
        if len(actors) != num_agents:
            raise PolicyError(f"policy {name!r}: {len(actors)} goal actors for {num_agents} agents")
        self.actors = list(actors)
        self.num_agents = int(num_agents)
        self.name = name
        self.source = source
        # observe(env, round, round_agent, cand, feats, choice), called after every round's choice: a read-only
        # tap for diagnostics (benchmarks/goal_disagreement.py); None in evaluation
        self.observe = None

    def reset(self, env) -> None:
        super().reset(env)
        for actor in self.actors:
            actor.to(env.device)
        self.rounds = GoalRounds(env, self.cfg)

    @property
    def goal(self) -> torch.Tensor:
        return self.rounds.goal

    @property
    def belief(self) -> torch.Tensor:
        return self.rounds.tracker.belief

    def act(self, env) -> torch.Tensor:
        self._check(env)

        def choose(r, round_agent, cand, feats):
            choice = round_logits(self.actors, round_agent, cand, feats).argmax(-1)
            if self.observe is not None:
                self.observe(env, r, round_agent, cand, feats, choice)
            return choice

        with torch.no_grad():
            self.actions.copy_(self.rounds.decide(env, self.active(env), choose))
        return self.actions
