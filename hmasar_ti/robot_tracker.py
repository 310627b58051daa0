"""Robot-level tracking of grid policies: every env step's moves turned into unicycle commands by one
launch of `kernels.unicycle` and checked against a robot profile's limits (`robot.RobotProfile`).

`RobotTracker` keeps per-(env, agent) headings and accumulators on the simulator's device and folds
one env step into them with one kernel launch (`update(prev_pos, new_pos, done, episode)`);
`summarize_episodes` (through `RobotTracker.episode_summary`) gives the per-policy numbers over
finished episodes. `unicycle_step` and `moved_cells` are the kernels' other torch entry points.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
import torch

from .kernels.unicycle import (A_FEASIBLE, A_FEASIBLE_MOVES, A_JUMPS, A_MAX_HEAD_ERR, A_MAX_POS_ERR, A_MAX_WHEEL,
                               A_MOVES, A_STEPS, A_TURNS, A_UTURNS, NUM_ACC, NUM_LIMITS, NUM_OUT, NUM_TEAM,
                               T_EPISODES, T_FEASIBLE, T_MAX_STEP, T_STEPS, T_TIME, moved_cells_kernel,
                               unicycle_step_kernel, unicycle_track_kernel)
from .robot import RobotError, RobotProfile, heading_code, robot_from_config


def as_int32(t: torch.Tensor) -> torch.Tensor:
    return t if t.dtype == torch.int32 and t.is_contiguous() else t.to(torch.int32).contiguous()


def unicycle_step(prev_pos: torch.Tensor, new_pos: torch.Tensor, heading: torch.Tensor,
                  limits: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """One launch for every (env, agent) step.

    prev_pos, new_pos: (E, N, 2) int32 (row, col); heading: (E, N) int32 quarter-turn codes, updated
    in place; limits: (NUM_LIMITS,) float32; out: (E, N, NUM_OUT) float32, allocated if None.
    Returns out (channels O_*).
    """
    if heading.dtype != torch.int32 or not heading.is_contiguous():
        raise TypeError("heading must be a contiguous int32 tensor (it is updated in place)")
    E, N = heading.shape
    if prev_pos.shape != (E, N, 2) or new_pos.shape != (E, N, 2):
        raise ValueError(f"positions must be (E, N, 2) = ({E}, {N}, 2); got {tuple(prev_pos.shape)} "
                         f"and {tuple(new_pos.shape)}")
    if limits.shape != (NUM_LIMITS,) or limits.dtype != torch.float32:
        raise ValueError(f"limits must be a float32 vector of {NUM_LIMITS}; got {limits.dtype} {tuple(limits.shape)}")
    if out is None:
        out = torch.empty((E, N, NUM_OUT), dtype=torch.float32, device=heading.device)
    unicycle_step_kernel(as_int32(prev_pos), as_int32(new_pos), heading, limits, out)
    return out


def moved_cells(prev_pos: torch.Tensor, actions: torch.Tensor, blocked: torch.Tensor,
                out: torch.Tensor | None = None) -> torch.Tensor:
    """The cells after an env step's moves, before any auto-reset, in one launch: prev_pos (E, N, 2)
    int32 plus the move of `actions` (E, N; 0 up, 1 down, 2 left, 3 right) where `blocked` (E, N,
    bool/uint8: the step's StepInfo.collided) is 0; a blocked agent stays. Returns out (E, N, 2) int32."""
    if out is None:
        out = torch.empty_like(as_int32(prev_pos))
    b = blocked.contiguous()
    b = b.view(torch.uint8) if b.dtype == torch.bool else b.to(torch.uint8)
    moved_cells_kernel(as_int32(prev_pos), as_int32(actions), b, out)
    return out


class RobotTracker:
    """Per-(env, agent) headings and feasibility accumulators, updated by one launch per env step.

    Tensors (on `device`): heading (E, N) int32 quarter-turn codes; out (E, N, NUM_OUT) float32, the
    last step's per-agent results (channels kernels.unicycle.O_*); acc (E, N, 2 * NUM_ACC) float64,
    the current episode's per-agent tallies (A_*) then their lifetime totals; team (E, 2 * NUM_TEAM)
    float64, the same per environment (T_*: steps, steps where every agent fits, team time, slowest
    step, episodes).

    With `num_episodes` = P > 0 it also keeps per-episode-index results: ep_acc (P, N, NUM_ACC) and
    ep_team (P, NUM_TEAM) float64 hold, in row i, the tallies of episode i once it has finished
    (`update(..., done, episode)` with episode = the index of the episode each environment ran;
    ep_team[i, T_EPISODES] = 1 marks a finished row). Episodes with an index outside 0..P-1 only go
    into the lifetime totals. `episode_summary()` reads those rows; they do not depend on how the
    episodes were spread over environments. `update` launches a Taichi kernel: Taichi must have been
    initialised on the tensors' device (runtime.init_taichi).
    """

    def __init__(self, profile: RobotProfile, num_envs: int, num_agents: int,
                 device: str | torch.device = "cpu", initial_heading: int | str = "north", replay: bool = True,
                 num_episodes: int = 0):
        self.profile = profile
        self.device = torch.device(device)
        self.num_envs, self.num_agents = int(num_envs), int(num_agents)
        self.initial_heading = heading_code(initial_heading)
        self.limits = profile.limits_tensor(self.device, replay)
        E, N = self.num_envs, self.num_agents
        self.heading = torch.full((E, N), self.initial_heading, dtype=torch.int32, device=self.device)
        self.out = torch.zeros((E, N, NUM_OUT), dtype=torch.float32, device=self.device)
        self.acc = torch.zeros((E, N, 2 * NUM_ACC), dtype=torch.float64, device=self.device)
        self.team = torch.zeros((E, 2 * NUM_TEAM), dtype=torch.float64, device=self.device)
        self._no_done = torch.zeros(E, dtype=torch.uint8, device=self.device)
        self.num_episodes = P = max(0, int(num_episodes))
        self.ep_acc = torch.zeros((max(P, 1), N, NUM_ACC), dtype=torch.float64, device=self.device)
        self.ep_team = torch.zeros((max(P, 1), NUM_TEAM), dtype=torch.float64, device=self.device)
        self._no_episode = torch.full((E,), -1, dtype=torch.int32, device=self.device)

    @classmethod
    def from_config(cls, cfg: Mapping, num_envs: int, device: str | torch.device = "cpu", **kw) -> "RobotTracker":
        return cls(robot_from_config(cfg), num_envs, cfg["env"]["num_agents"], device, **kw)

    def reset(self) -> None:
        self.heading.fill_(self.initial_heading)
        self.out.zero_()
        self.acc.zero_()
        self.team.zero_()
        self.ep_acc.zero_()
        self.ep_team.zero_()

    def update(self, prev_pos: torch.Tensor, new_pos: torch.Tensor, done: torch.Tensor | None = None,
               episode: torch.Tensor | None = None) -> torch.Tensor:
        """Fold one env step into the accumulators; returns `out` (E, N, NUM_OUT).

        prev_pos, new_pos: (E, N, 2) int32 (row, col) before and after the step's moves (before any
        auto-reset); done: (E,) bool/uint8, environments whose episode ended with this step (their
        tallies move into the totals and their headings go back to the initial heading); episode:
        (E,) int32, the index of the episode each environment ran in this step (the finished one
        where done), for the per-episode rows (see the class doc; None: none recorded).
        """
        E, N = self.num_envs, self.num_agents
        if tuple(prev_pos.shape) != (E, N, 2) or tuple(new_pos.shape) != (E, N, 2):
            raise ValueError(f"positions must be (E, N, 2) = ({E}, {N}, 2); got {tuple(prev_pos.shape)} "
                             f"and {tuple(new_pos.shape)}")
        if done is None:
            done_u8 = self._no_done
        else:
            if tuple(done.shape) != (E,):
                raise ValueError(f"done must be ({E},); got {tuple(done.shape)}")
            done_u8 = done.contiguous().view(torch.uint8) if done.dtype == torch.bool else done.to(torch.uint8)
        if episode is None or self.num_episodes == 0:
            ep = self._no_episode
        else:
            if tuple(episode.shape) != (E,):
                raise ValueError(f"episode must be ({E},); got {tuple(episode.shape)}")
            ep = as_int32(episode)
        unicycle_track_kernel(as_int32(prev_pos), as_int32(new_pos), self.heading, done_u8, self.limits, self.out,
                              self.acc, self.team, ep, self.ep_acc, self.ep_team, self.initial_heading)
        return self.out

    def episode_summary(self, count: int | None = None) -> dict:
        """Per-policy numbers over the recorded episodes 0..count-1 (default: all P), as
        `summarize_episodes` gives them; raises RobotError when one of them has not finished."""
        count = self.num_episodes if count is None else int(count)
        if not 0 < count <= self.num_episodes:
            raise RobotError(f"episode_summary: count {count} is not in 1..{self.num_episodes} (the recorded episodes)")
        acc = self.ep_acc[:count].detach().cpu().numpy()
        team = self.ep_team[:count].detach().cpu().numpy()
        missing = np.flatnonzero(team[:, T_EPISODES] == 0)
        if len(missing):
            raise RobotError(f"episode_summary: episodes {missing[:5].tolist()} have not finished")
        return summarize_episodes(acc, team, self.profile)


def summarize_episodes(ep_acc: np.ndarray, ep_team: np.ndarray, profile: RobotProfile) -> dict:
    """Per-policy robot numbers from per-episode rows: ep_acc (P, N, NUM_ACC), ep_team (P, NUM_TEAM).

    Keys: feasible_share (feasible agent steps / agent steps, stays included: a stay always fits),
    feasible_share_moves (the same over one-cell moves), team_feasible_share (env steps in which every
    agent's step fits), mission_time_s (mean over episodes of the sum over env steps of the slowest
    agent's minimal step duration: the team waits for its slowest robot), mission_time_period_s (mean
    steps * step period), turns (mean turns per episode, all agents; a 180 degree turn counts once),
    u_turns, moves (mean one-cell moves per episode, all agents), max_pose_error_m and
    max_heading_error_rad (largest end-pose errors of the Euler replay), max_wheel_mps, slowest_step_s,
    jumps (agent position changes that were not grid steps), and the per-episode lists
    episode_mission_time_s and episode_turns.
    """
    acc = np.asarray(ep_acc, dtype=np.float64)
    team = np.asarray(ep_team, dtype=np.float64)
    count = len(team)
    p = profile
    if count == 0:
        raise RobotError("summarize_episodes: no episode")
    agent_sum = acc.sum(axis=1)                       # (P, NUM_ACC) over agents
    steps = float(agent_sum[:, A_STEPS].sum())
    moves = float(agent_sum[:, A_MOVES].sum())
    team_steps = float(team[:, T_STEPS].sum())

    def share(num: float, den: float) -> float | None:
        return float(num / den) if den > 0 else None

    return {
        "robot": p.name,
        "step_period_s": p.step_period_s,
        "cell_size_m": p.cell_size_m,
        "episodes": count,
        "agent_steps": int(steps),
        "feasible_share": share(float(agent_sum[:, A_FEASIBLE].sum()), steps),
        "feasible_share_moves": share(float(agent_sum[:, A_FEASIBLE_MOVES].sum()), moves),
        "team_feasible_share": share(float(team[:, T_FEASIBLE].sum()), team_steps),
        "mission_time_s": float(team[:, T_TIME].mean()),
        "mission_time_period_s": float(team[:, T_STEPS].mean() * p.step_period_s),
        "turns": float(agent_sum[:, A_TURNS].mean()),
        "u_turns": float(agent_sum[:, A_UTURNS].mean()),
        "moves": float(agent_sum[:, A_MOVES].mean()),
        "max_pose_error_m": float(acc[..., A_MAX_POS_ERR].max()),
        "max_heading_error_rad": float(acc[..., A_MAX_HEAD_ERR].max()),
        "max_wheel_mps": float(acc[..., A_MAX_WHEEL].max()),
        "slowest_step_s": float(team[:, T_MAX_STEP].max()),
        "jumps": int(agent_sum[:, A_JUMPS].sum()),
        "episode_mission_time_s": [round(float(x), 6) for x in team[:, T_TIME]],
        "episode_turns": [int(x) for x in agent_sum[:, A_TURNS]],
    }


__all__ = ["RobotTracker", "summarize_episodes", "unicycle_step", "moved_cells", "as_int32"]
