"""A planner that labels the states of a rollout: the teacher of DAgger (imitate.py).

Every step the teacher (`algo.imitation.teacher`, any planner name) plans on the env's state, reading the env's
tensors with its own kernels, and writes, at rollout slot t, for every (environment, agent):
  actions[t]   its action (E, N)
  targets[t]   the moves it counts as right (E, N, 4): with `algo.imitation.target: path` and a planner
               that has goals, every move that starts a shortest path to its goal
               (kernels/paths.shortest_moves), so that a loss on their summed probability does not punish
               a network for a tie-break between equally short moves that it cannot see; otherwise the
               one action.
Its planner state (goals, frontier, belief) is part of a resume state (state_dict), its scratch is not.
"""
from __future__ import annotations

import torch

from ..kernels import paths

from ..policies import make_policy

# planner state kept in a checkpoint (not its scratch); dotted: an attribute's tensor (the belief planner's tracker)
TEACHER_TENSORS = ("state", "frontier", "stalest", "tracker.belief", "tracker.state")


class TeacherLabels:
    def __init__(self, cfg, env, steps: int):
        a = cfg.algo
        try:
            teacher = make_policy(a.imitation.teacher, cfg, hybrid=False)
        except ValueError as exc:
            raise ValueError(f"algo.imitation.teacher={a.imitation.teacher!r}: {exc}") from None
        if getattr(teacher, "learned", False):
            raise ValueError(f"algo.imitation.teacher={a.imitation.teacher!r} must be a planner")
        teacher.reset(env)
        self.teacher, self.env = teacher, env
        self.avoid_agents = int(cfg.planner.avoid_agents)
        self.has_goal = hasattr(teacher, "goal")      # then the path set is labelled (and reported) either way
        self.set_target = self.has_goal and a.imitation.target == "path"
        T, E, N, S = steps, env.num_envs, env.num_agents, env.map_size
        dev = env.device
        self.path_sets = torch.zeros((T, E, N, 4), dtype=torch.uint8, device=dev)   # shortest-path moves
        self.actions = torch.zeros((T, E, N), dtype=torch.int64, device=dev)
        self.moves = torch.zeros((E, N, 4), dtype=torch.uint8, device=dev)
        self.scratch_dist = torch.zeros((E, N, S * S), dtype=torch.int32, device=dev)
        self.scratch_queue = torch.zeros((E, N, S * S), dtype=torch.int32, device=dev)

    @torch.no_grad()
    def label(self, t: int) -> torch.Tensor:
        """Plan on the env's current state and label slot t; returns the teacher's actions (E, N) int64."""
        env = self.env
        teacher = self.teacher.act(env).long()                                      # (E, N)
        self.actions[t].copy_(teacher)
        if self.has_goal:
            paths.shortest_moves(env.known, env.agent_pos, self.teacher.goal.contiguous(),
                                 self.teacher.actions, self.scratch_dist, self.scratch_queue,
                                 self.avoid_agents, self.moves)
            self.path_sets[t].copy_(self.moves)
        else:
            self.path_sets[t].zero_()
            self.path_sets[t].scatter_(-1, teacher.unsqueeze(-1), 1)
        return teacher

    def flat(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The rollout's labels with (T, E) flattened to B: the teacher's actions (B, N), the path sets
        (B, N, 4) bool, and the targets the loss uses (B, N, 4) bool (the path set or the one action)."""
        T, E, N = self.actions.shape
        actions = self.actions.view(T * E, N)                                       # (B, N)
        path_set = self.path_sets.view(T * E, N, 4).bool()                          # (B, N, 4)
        if self.set_target:
            return actions, path_set, path_set
        return actions, path_set, torch.zeros_like(path_set).scatter_(-1, actions.unsqueeze(-1), True)

    def state_dict(self) -> dict:
        return {k: _teacher_tensor(self.teacher, k).clone() for k in TEACHER_TENSORS
                if isinstance(_teacher_tensor(self.teacher, k), torch.Tensor)}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            _teacher_tensor(self.teacher, k).copy_(v)


def target_log_prob(logp: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """log P(target set): logp (b, 4) fp32 log-probabilities, targets (b, 4) bool -> (b,)."""
    return torch.logsumexp(logp.masked_fill(~targets, float("-inf")), -1)


def _teacher_tensor(teacher, name: str):
    """teacher.<name>, following dots (None where an attribute is missing)."""
    obj = teacher
    for part in name.split("."):
        obj = getattr(obj, part, None)
    return obj
