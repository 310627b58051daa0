"""Headless evaluation (docs/rules.md §Metrics, §Interfaces): run policies on a map set and compute SR, ASC, VSC, AFT, VFT.

    cfg.eval -> load_maps(eval.maps) -> per (scenario, agents, policy): SearchEnv with eval.num_envs
    environments (env.collision forced to forbid, env.max_steps = eval.max_steps) -> policy.act /
    env.step until exactly eval.episodes episodes have finished -> per-episode steps / found /
    success, keyed by episode index -> metrics

Environments start new episodes as soon as theirs end (episode indices in order); episodes with an
index >= eval.episodes are simulated but ignored (and not planned for), so every evaluated episode
i runs on map i of the set with randomness from (eval.seed, i) whatever the batch size. Per-episode
results stay in device tensors until the run ends; the loop reads one count per step.

Metrics (docs/rules.md §Metrics): steps = the step at which the last target was found (success) or the step limit;
SR = 100 * successes / episodes, ASC / VSC = mean / population variance of steps, AFT / VFT = mean /
population variance of targets found.

Robot level (`evaluate(..., robot=NAME)`, `evaluate.py --robot NAME`): every env step also goes
through one `RobotTracker.update` launch (kernels/unicycle.py) with the positions before and after
the step's moves. Those come from the step itself, not from the position ring: prev = agent_pos
before `env.step`, new = prev + the action's move where the agent was not blocked (info.collided;
one launch of robot_tracker.moved_cells), which is the finished episode's true last position
even where the auto-reset has already moved the agents to the next episode's start (so the last
move counts and the reset jump never does).
The finished episode's tallies are kept per episode index (`RobotTracker(num_episodes=...)`), so
the robot numbers (`summarize_episodes`: feasible share, mission time at the minimal step durations
and at the fixed step period, turns, end-pose errors) do not depend on eval.num_envs either.

Export (`evaluate(..., export_dir=DIR)`): the positions of the first episodes are logged per step
beside their actions, and `hmasar_ti.export.export_episodes` writes their timed trajectories and
maps (CSV and ROS map_server .yaml/.pgm).

The tables of a run's results are in hmasar_ti.tables; results files (JSON) and the plots against
the team size in hmasar_ti.results.
"""
from __future__ import annotations

import copy
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from .config import Config
from .env import SearchEnv
from .intervals import metric_intervals
from .maps import MapSet, resolve_eval_maps
from .policies import POLICIES, PolicyError, make_policy, policy_checkpoint
from .robot import RUN_KEYS, SWITCH_KEYS, RobotProfile, load_robot
from .robot_tracker import RobotTracker, moved_cells

METRICS = ("SR", "ASC", "VSC", "AFT", "VFT")
# robot numbers copied to the top level of a JSON results entry (all of them are under "robot")
ROBOT_KEYS = ("feasible_share", "feasible_share_moves", "team_feasible_share", "mission_time_s",
              "mission_time_period_s", "turns", "u_turns", "max_pose_error_m", "max_heading_error_rad")
# the planners of Tables I and II, beside every learned algorithm with a shipped model
TABLE_PLANNERS = ("frontier", "rescue", "coordinated")


class EvaluationError(ValueError):
    """The evaluation workload cannot be run as configured."""


def as_list(value) -> list:
    return list(value) if isinstance(value, (list, tuple)) else [value]


# ---------------------------------------------------------------- metrics
def compute_metrics(steps: Sequence[int], found: Sequence[int], success: Sequence[bool]) -> dict:
    """SR, ASC, VSC, AFT, VFT of docs/rules.md §Metrics over the given episodes (variances are population variances)."""
    steps = np.asarray(steps, dtype=np.float64)
    found = np.asarray(found, dtype=np.float64)
    success = np.asarray(success, dtype=bool)
    if steps.size == 0:
        raise EvaluationError("no episode to compute metrics over")
    return {"SR": 100.0 * float(success.mean()), "ASC": float(steps.mean()), "VSC": float(steps.var()),
            "AFT": float(found.mean()), "VFT": float(found.var())}


def check_workload(cfg: Config, maps: MapSet) -> None:
    episodes, count = cfg.eval.episodes, len(maps)
    if count == 0:
        raise EvaluationError(f"map set {maps.source!r} (eval.maps = {cfg.eval.maps!r}) holds no map")
    if episodes > count and not cfg.eval.cycle_maps:
        raise EvaluationError(f"eval.episodes = {episodes} is larger than the {count} maps of {maps.source!r}; "
                              f"lower eval.episodes or set eval.cycle_maps=true (episode i on map i mod {count})")


def run_config(cfg: Config, scenario: str, agents: int) -> Config:
    """The config of one evaluation run: the scenario and team size, forbid collisions, eval.max_steps."""
    run = copy.deepcopy(cfg)
    run.env["scenario"] = scenario
    run.env["num_agents"] = int(agents)
    run.env["collision"] = "forbid"
    run.env["max_steps"] = int(cfg.eval.max_steps)
    return run


# ---------------------------------------------------------------- one run
@dataclass
class RunResult:
    policy: str
    scenario: str
    agents: int
    episodes: int
    steps: np.ndarray
    found: np.ndarray
    success: np.ndarray
    wall_s: float
    actions: torch.Tensor | None = None     # (render, max_steps, N) actions of the first episodes, for rendering
    metrics: dict = field(default_factory=dict)
    positions: torch.Tensor | None = None   # (record, max_steps + 1, N, 2) int32 cells of the first episodes
    robot: dict | None = None               # robot-level numbers (robot.summarize_episodes) with --robot
    seeds: int = 1                          # each map played this many times (eval.seed, eval.seed + 1, ...)

    def map_of_episode(self) -> np.ndarray:
        """(episodes,) the map index of each episode: seeds are stored one after another (merge_seeds), and
        within a seed episode i is on map i, so this labels the groups a cluster bootstrap resamples."""
        return np.tile(np.arange(self.episodes // self.seeds), self.seeds)

    def row(self, extra: dict | None = None) -> dict:
        out = {"policy": self.policy, "scenario": self.scenario, "agents": self.agents, "episodes": self.episodes,
               "seeds": self.seeds, **{k: list(v) if isinstance(v, tuple) else v for k, v in self.metrics.items()},
               "wall_s": round(self.wall_s, 3),
               "episode_steps": self.steps.tolist(), "episode_found": self.found.tolist(),
               "episode_success": np.asarray(self.success, dtype=bool).tolist()}
        if self.robot is not None:
            out.update({k: self.robot[k] for k in ROBOT_KEYS})
            out["robot"] = self.robot
        out.update(extra or {})
        return out


def robot_profile(cfg: Config, name: str | None = None) -> RobotProfile:
    """The robot profile `name` (default cfg.robot.profile) with the config's robot settings
    (cell_size_m, step_period_s, control_dt_s); an unknown name is a RobotError (a ConfigError)."""
    section = cfg.robot
    return load_robot(name or section.profile, {k: section[k] for k in (*RUN_KEYS, *SWITCH_KEYS) if k in section})


def run_episodes(run_cfg: Config, maps: MapSet, policy, name: str, progress=None, record: int = 0,
                 robot: RobotProfile | None = None) -> RunResult:
    """Run `policy` until episodes 0..eval.episodes-1 have all finished; `record` > 0 also keeps the
    actions and the cells of the first `record` episodes (for rendering and export); `robot` also
    tracks every step at the robot level (one launch per env step) and fills `RunResult.robot`."""
    ev = run_cfg.eval
    episodes = int(ev.episodes)
    num_envs = min(int(ev.num_envs), episodes)
    window = int(run_cfg.hybrid.window)
    t0 = time.perf_counter()
    env = SearchEnv(run_cfg, maps, num_envs, seed=ev.seed, device=run_cfg.device, keep_final_obs=False,
                    history_len=window)
    dev = env.device
    policy.episode_limit = episodes
    env.reset()
    policy.reset(env)
    steps = torch.full((episodes,), -1, dtype=torch.int32, device=dev)
    found = torch.full((episodes,), -1, dtype=torch.int32, device=dev)
    success = torch.zeros(episodes, dtype=torch.bool, device=dev)
    max_steps = int(run_cfg.env.max_steps)
    record = min(int(record), episodes)
    log = torch.zeros((max(record, 1), max_steps, env.num_agents), dtype=torch.int32, device=dev) if record else None
    pos_log = torch.full((max(record, 1), max_steps + 1, env.num_agents, 2), -1, dtype=torch.int32,
                         device=dev) if record else None
    tracker = None
    if robot is not None:
        tracker = RobotTracker(robot, num_envs, env.num_agents, dev, num_episodes=episodes)
    prev = torch.zeros_like(env.agent_pos)
    new = torch.zeros_like(env.agent_pos)
    finished = 0
    limit = (math.ceil(episodes / num_envs) + 1) * max_steps + 1
    for _ in range(limit):
        if finished >= episodes:
            break
        actions = policy.act(env)
        if tracker is not None or log is not None:
            prev.copy_(env.agent_pos)
        if log is not None:
            rows = env.episode < record
            ep_rows, t_rows = env.episode[rows].long(), env.step_count[rows].long()
            log[ep_rows, t_rows] = actions[rows].to(torch.int32)
            pos_log[ep_rows, t_rows] = prev[rows]
        _, _, done, info = env.step(actions)
        if tracker is not None or log is not None:
            # the cells after the moves, before any auto-reset: a blocked agent stays where it was
            moved_cells(prev, actions, info.collided, new)
            if tracker is not None:
                tracker.update(prev, new, done, info.episode_index)
            if log is not None:
                pos_log[ep_rows, t_rows + 1] = new[rows]
        # one read of the finished rows, then integer gathers (each boolean mask would sync again)
        sel = (done & (info.episode_index < episodes)).nonzero().squeeze(1)
        n = int(sel.numel())
        if n:
            idx = info.episode_index[sel].long()
            steps[idx] = info.episode_steps[sel]
            found[idx] = info.episode_found[sel]
            success[idx] = info.episode_success[sel]
            finished += n
            if progress is not None:
                progress.update(n)
    else:
        raise RuntimeError(f"evaluation of {name!r} did not finish {episodes} episodes in {limit} steps")
    res = RunResult(name, run_cfg.env.scenario, env.num_agents, episodes, steps.cpu().numpy(), found.cpu().numpy(),
                    success.cpu().numpy(), time.perf_counter() - t0, log, positions=pos_log)
    if (res.steps < 0).any():
        raise RuntimeError(f"evaluation of {name!r}: episodes {np.flatnonzero(res.steps < 0)[:5]} never finished")
    res.metrics = compute_metrics(res.steps, res.found, res.success)
    res.metrics.update(metric_intervals(res.steps, res.found, res.success))
    if tracker is not None:
        res.robot = tracker.episode_summary(episodes)
    return res


# ---------------------------------------------------------------- the whole evaluation
def evaluate(cfg: Config, policies: Sequence[str], checkpoint: str | None = None, hybrid: bool | None = None,
             progress: bool = True, render: int = 0, render_dir: str | os.PathLike | None = None,
             maps: MapSet | None = None, notice: Callable[[str], None] = print, robot: str | bool | None = None,
             export_dir: str | os.PathLike | None = None, export_episodes: int | None = None,
             export_timing: str = "period", seeds: int = 1, render_belief: bool = False,
             export_format: str = "csv", ros_distro: str = "jazzy", cmd_vel_stamped: bool = False,
             physics: str | None = None, physics_ramp: str = "profile",
             physics_report: Callable[[dict], None] | None = None) -> list[RunResult]:
    """Every (scenario, agents, policy) of cfg.eval; returns one RunResult each (metrics filled).

    robot: a profile name or file (True: cfg.robot.profile) to track every step at the robot level
    (RunResult.robot). export_dir: write the timed trajectories and maps of the first
    `export_episodes` episodes (default: `render`, at least 1) of every run there (see
    hmasar_ti.export; the trajectories use the `robot` profile, else cfg.robot.profile).
    render_belief: draw the target belief of docs/rules.md §Belief as a heat map in the `render` episodes.
    export_format: "csv" (CSV + map_server map), "rosbag" (a bag per episode for `ros_distro`, see
    hmasar_ti.physics.bags) or "both". physics: "mujoco" replays the exported episodes in MuJoCo
    with wheel ramp `physics_ramp` (hmasar_ti.physics.report; needs export_dir) and hands each run's
    summary to `physics_report`.
    """
    names = [p.strip() for p in policies if p.strip()]
    if int(seeds) < 1:
        raise EvaluationError(f"--seeds must be >= 1, got {seeds}")
    if not names:
        raise PolicyError("no policy given (--policy NAME[,NAME...])")
    profile = None
    if robot:
        profile = robot_profile(cfg, None if robot is True else str(robot))
    export_count = 0
    export_profile = None
    if export_dir is not None:
        from .export import check_timing
        check_timing(export_timing)
        export_count = int(export_episodes) if export_episodes is not None else max(int(render), 1)
        if export_count < 1:
            raise EvaluationError(f"export episodes = {export_count}; expected at least 1")
        export_count = min(export_count, int(cfg.eval.episodes))
        export_profile = profile or robot_profile(cfg)
    if physics is not None or export_format != "csv":
        from .physics.hooks import check_options
        check_options(export_dir, export_format, ros_distro, physics, physics_ramp, export_profile)
    record = max(int(render), export_count)
    scenarios = as_list(cfg.eval.scenarios)
    agent_counts = [int(a) for a in as_list(cfg.eval.agents)]
    if maps is None:
        maps = resolve_eval_maps(cfg, notice=notice)
    check_workload(cfg, maps)
    # fail fast on names and checkpoints (a shipped model for every scenario and team size) before any simulation
    for name in names:
        combos = [(s, n) for s in scenarios for n in agent_counts] if name not in POLICIES else [
            (scenarios[0], agent_counts[0])]
        for scenario, agents in combos:
            _make(name, run_config(cfg, scenario, agents), checkpoint, hybrid)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.eval.episodes * len(scenarios) * len(agent_counts) * len(names) * int(seeds), unit="ep",
                   desc="evaluate", dynamic_ncols=True)
    results = []
    try:
        for scenario in scenarios:
            for agents in agent_counts:
                run_cfg = run_config(cfg, scenario, agents)
                for name in names:
                    policy = _make(name, run_cfg, checkpoint, hybrid)
                    label = getattr(policy, "name", name)
                    if bar is not None:
                        bar.set_postfix_str(f"{label} {scenario} N={agents}")
                    res = run_episodes(run_cfg, maps, policy, label, bar, record=record, robot=profile)
                    if int(seeds) > 1:
                        more = []
                        for k in range(1, int(seeds)):
                            seed_cfg = copy.deepcopy(run_cfg)
                            seed_cfg.eval["seed"] = int(cfg.eval.seed) + k
                            more.append(run_episodes(seed_cfg, maps, _make(name, seed_cfg, checkpoint, hybrid), label,
                                                     bar, robot=profile))
                        res = merge_seeds(res, more)
                    results.append(res)
                    if render:
                        from .rendering import render_episodes
                        render_episodes(run_cfg, maps, res, render, Path(render_dir or "renders"),
                                        belief=render_belief)
                    if export_count and export_format in ("csv", "both"):
                        from .export import export_episodes as write_exports
                        write_exports(run_cfg, maps, res, export_count, Path(export_dir), export_profile,
                                      timing=export_timing)
                    if export_count and (export_format != "csv" or physics is not None):
                        from .physics.hooks import after_export
                        after_export(run_cfg, maps, res, export_count, Path(export_dir), export_profile, export_timing,
                                     export_format, ros_distro, cmd_vel_stamped, physics, physics_ramp,
                                     physics_report, notice)
    finally:
        if bar is not None:
            bar.close()
    return results


def merge_seeds(first: RunResult, more: Sequence[RunResult]) -> RunResult:
    """One result over several seeds of the same episodes: the episodes concatenated seed after seed,
    the metrics over all of them, the intervals by map (an episode's index is its map). The robot-level
    numbers stay the first seed's (tracked on its episodes only) and say so (`robot["seeds"]`)."""
    runs = [first, *more]
    steps = np.concatenate([r.steps for r in runs])
    found = np.concatenate([r.found for r in runs])
    success = np.concatenate([r.success for r in runs])
    merged = RunResult(first.policy, first.scenario, first.agents, first.episodes * len(runs), steps, found, success,
                       sum(r.wall_s for r in runs), first.actions, positions=first.positions,
                       robot=None if first.robot is None else {**first.robot, "seeds": 1}, seeds=len(runs))
    merged.metrics = compute_metrics(steps, found, success)
    merged.metrics.update(metric_intervals(steps, found, success, groups=merged.map_of_episode()))
    return merged


def _make(name: str, run_cfg: Config, checkpoint: str | None, hybrid: bool | None):
    return make_policy(name, run_cfg, policy_checkpoint(name, run_cfg, checkpoint), hybrid)


# ---------------------------------------------------------------- Tables I and II
def evaluate_tables(cfg: Config, progress: bool = True, notice: Callable[[str], None] = print,
                    seeds: int = 1, maps: MapSet | None = None) -> tuple[list[RunResult], list[str]]:
    """Tables I and II: in each evaluated scenario every learned algorithm with a shipped 2-agent model for it,
    in both regimes (warm-started `<algo>`, from scratch `<algo>_scratch`), without and with the hybrid
    mechanism, plus the planners; 2 agents. Returns the results and, per scenario, the learned algorithms
    left out for want of a model (each with the reason)."""
    from .checkpoint import LEARNED_POLICIES, SCRATCH_POLICIES, default_model_path, missing_model_message
    cfg = copy.deepcopy(cfg)
    cfg.eval["agents"] = [2]
    if maps is None:
        maps = resolve_eval_maps(cfg, notice=notice)
    kw = dict(progress=progress, notice=notice, seeds=seeds, maps=maps)
    results, missing = evaluate(cfg, list(TABLE_PLANNERS), hybrid=False, **kw), []
    for scenario in as_list(cfg.eval.scenarios):
        # an algorithm enters each scenario's table where it has a model (the baselines arrive one at a time)
        learned = []
        for name in LEARNED_POLICIES + SCRATCH_POLICIES:
            if default_model_path(name, run_config(cfg, scenario, 2)).is_file():
                learned.append(name)
            else:
                missing.append(missing_model_message(name, run_config(cfg, scenario, 2)))
        if learned:
            one = copy.deepcopy(cfg)
            one.eval["scenarios"] = [scenario]
            results += evaluate(one, learned, hybrid=False, **kw) + evaluate(one, learned, hybrid=True, **kw)
    return results, missing


__all__ = ["EvaluationError", "RunResult", "METRICS", "ROBOT_KEYS", "TABLE_PLANNERS", "compute_metrics",
           "check_workload", "run_config", "robot_profile", "run_episodes", "evaluate", "merge_seeds", "evaluate_tables"]
