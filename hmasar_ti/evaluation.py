"""Headless evaluation (SPEC 5, 8): run policies on a map set and compute SR, ASC, VSC, AFT, VFT.

    cfg.eval -> load_maps(eval.maps) -> per (scenario, agents, policy): SearchEnv with eval.num_envs
    environments (env.collision forced to forbid, env.max_steps = eval.max_steps) -> policy.act /
    env.step until exactly eval.episodes episodes have finished -> per-episode steps / found /
    success, keyed by episode index -> metrics

Environments start new episodes as soon as theirs end (episode indices in order); episodes with an
index >= eval.episodes are simulated but ignored (and not planned for), so every evaluated episode
i runs on map i of the set with randomness from (eval.seed, i) whatever the batch size. Per-episode
results stay in device tensors until the run ends; the loop reads one count per step.

Metrics (SPEC 5): steps = the step at which the last target was found (success) or the step limit;
SR = 100 * successes / episodes, ASC / VSC = mean / population variance of steps, AFT / VFT = mean /
population variance of targets found.

Robot level (`evaluate(..., robot=NAME)`, `evaluate.py --robot NAME`): every env step also goes
through one `RobotTracker.update` launch (kernels/unicycle.py) with the positions before and after
the step's moves. Those come from the step itself, not from the position ring: prev = agent_pos
before `env.step`, new = prev + the action's move where the agent was not blocked (info.collided;
one launch of kernels.unicycle.moved_cells), which is the finished episode's true last position
even where the auto-reset has already moved the agents to the next episode's start (so the last
move counts and the reset jump never does).
The finished episode's tallies are kept per episode index (`RobotTracker(num_episodes=...)`), so
the robot numbers (`summarize_episodes`: feasible share, mission time at the minimal step durations
and at the fixed step period, turns, end-pose errors) do not depend on eval.num_envs either.

Export (`evaluate(..., export_dir=DIR)`): the positions of the first episodes are logged per step
beside their actions, and `hmasar_ti.export.export_episodes` writes their timed trajectories and
maps (CSV and ROS map_server .yaml/.pgm).
"""
from __future__ import annotations

import copy
import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from .config import Config, ConfigError
from .env import SearchEnv
from .intervals import differs, metric_intervals
from .maps import MapError, MapSet, load_maps
from .policies import PolicyError, make_policy
from .robot import RUN_KEYS, RobotProfile, load_robot
from .runtime import REPO_ROOT

_NPZ_SLICE = re.compile(r"^(?P<file>.*\.npz)(?P<slice>:[+-]?\d*:[+-]?\d*)$", re.IGNORECASE)
METRICS = ("SR", "ASC", "VSC", "AFT", "VFT")
# robot numbers copied to the top level of a JSON results entry (all of them are under "robot")
ROBOT_KEYS = ("feasible_share", "feasible_share_moves", "team_feasible_share", "mission_time_s",
              "mission_time_period_s", "turns", "u_turns", "max_pose_error_m", "max_heading_error_rad")


class EvaluationError(ValueError):
    """The evaluation workload cannot be run as configured."""


def as_list(value) -> list:
    return list(value) if isinstance(value, (list, tuple)) else [value]


# ---------------------------------------------------------------- metrics
def compute_metrics(steps: Sequence[int], found: Sequence[int], success: Sequence[bool]) -> dict:
    """SR, ASC, VSC, AFT, VFT of SPEC 5 over the given episodes (variances are population variances)."""
    steps = np.asarray(steps, dtype=np.float64)
    found = np.asarray(found, dtype=np.float64)
    success = np.asarray(success, dtype=bool)
    if steps.size == 0:
        raise EvaluationError("no episode to compute metrics over")
    return {"SR": 100.0 * float(success.mean()), "ASC": float(steps.mean()), "VSC": float(steps.var()),
            "AFT": float(found.mean()), "VFT": float(found.var())}


# ---------------------------------------------------------------- maps
def _resolve_file(text: str, root: Path) -> tuple[Path, str]:
    """(file path, slice suffix) of a file source, relative paths resolved against `root` (or the
    current directory where only that holds the file)."""
    m = _NPZ_SLICE.match(text)
    file_part, suffix = (m["file"], m["slice"]) if m and not Path(text).exists() else (text, "")
    path = Path(file_part).expanduser()
    if not path.is_absolute():
        rooted = root / path
        path = rooted if rooted.exists() or not path.exists() else path.resolve()
    return path, suffix


def shipped_eval_maps() -> str:
    """eval.maps as configs/default.yaml ships it: the one source that may fall back."""
    from .config import DEFAULT_CONFIG
    import yaml
    return str(yaml.safe_load(DEFAULT_CONFIG.read_text())["eval"]["maps"])


def resolve_maps(cfg: Config, root: Path = REPO_ROOT, notice: Callable[[str], None] = print) -> MapSet:
    """The evaluation map set: eval.maps (relative paths from the repo root). Where that file does
    not exist, eval.fallback_maps is used with a notice only if eval.maps is the shipped default
    (a checkout without ../shared); a source the user named (on the command line or in a config)
    that does not exist is an EvaluationError naming the path, never a silent change of workload."""
    source = cfg.eval.maps
    size, largest = cfg.env.map_size, cfg.maps.largest_region
    if not source.startswith("generated:"):
        path, suffix = _resolve_file(source, root)
        if not path.exists():
            if source != shipped_eval_maps():
                raise EvaluationError(f"eval.maps = {source!r}: map file {path} does not exist (eval.fallback_maps "
                                      f"only stands in for the shipped default {shipped_eval_maps()!r})")
            fallback = cfg.eval.fallback_maps
            if not fallback:
                raise EvaluationError(f"eval.maps = {source!r}: {path} does not exist (and eval.fallback_maps is "
                                      f"empty)")
            notice(f"notice: eval.maps {source!r} is absent ({path}); evaluating on eval.fallback_maps "
                   f"{fallback!r} instead")
            if fallback.startswith("generated:"):
                return load_maps(fallback, size, largest)
            fpath, fsuffix = _resolve_file(fallback, root)
            return load_maps(f"{fpath}{fsuffix}", size, largest)
        source = f"{path}{suffix}"
    return load_maps(source, size, largest)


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
    return load_robot(name or section.profile, {k: section[k] for k in RUN_KEYS})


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
        from .robot import RobotTracker
        tracker = RobotTracker(robot, num_envs, env.num_agents, dev, num_episodes=episodes)
    prev = torch.zeros_like(env.agent_pos)
    new = torch.zeros_like(env.agent_pos)
    if tracker is not None or log is not None:
        from .kernels.unicycle import moved_cells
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
             export_timing: str = "period", seeds: int = 1, render_belief: bool = False) -> list[RunResult]:
    """Every (scenario, agents, policy) of cfg.eval; returns one RunResult each (metrics filled).

    robot: a profile name or file (True: cfg.robot.profile) to track every step at the robot level
    (RunResult.robot). export_dir: write the timed trajectories and maps of the first
    `export_episodes` episodes (default: `render`, at least 1) of every run there (see
    hmasar_ti.export; the trajectories use the `robot` profile, else cfg.robot.profile).
    render_belief: draw the target belief of SPEC 7 as a heat map in the `render` episodes.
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
    record = max(int(render), export_count)
    scenarios = as_list(cfg.eval.scenarios)
    agent_counts = [int(a) for a in as_list(cfg.eval.agents)]
    if maps is None:
        maps = resolve_maps(cfg, notice=notice)
    check_workload(cfg, maps)
    # fail fast on names and checkpoints (a shipped model for every scenario and team size) before any simulation
    from .policies import POLICIES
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
                    if export_count:
                        from .export import export_episodes as write_exports
                        write_exports(run_cfg, maps, res, export_count, Path(export_dir), export_profile,
                                      timing=export_timing)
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
    from .policies import POLICIES
    if checkpoint is None and name not in POLICIES:  # learned policy, no --checkpoint: the shipped model
        from .checkpoint import LEARNED_POLICIES, SCRATCH_POLICIES, default_model_path, missing_model_message
        shipped = default_model_path(name, run_cfg)
        if not shipped.is_file() and name in LEARNED_POLICIES + SCRATCH_POLICIES:
            raise PolicyError(missing_model_message(name, run_cfg))
        checkpoint = str(shipped) if shipped.is_file() else None
    return make_policy(name, run_cfg, None if name in POLICIES else checkpoint, hybrid)


# ---------------------------------------------------------------- Tables I and II
TABLE_PLANNERS = ("frontier", "rescue", "coordinated")
# the paper's rows (SPEC 6): SR (%), ASC, AFT, 2 agents, 250 test maps
PAPER_ROWS = {
    "alpha": {"HMA-SAR": (97.61, 125.91, 5.96), "HAPPO": (82.07, 173.37, 5.62), "HAPPO-NC": (80.48, 177.62, 5.65),
              "MASAC": (76.49, 195.01, 5.57), "MAPPO": (75.70, 188.49, 5.53), "Frontier": (23.90, 213.26, 3.68)},
    "beta": {"HMA-SAR": (80.88, 185.04, 5.68), "HAPPO": (55.78, 213.29, 4.71), "HAPPO-NC": (39.84, 227.97, 5.08),
             "MASAC": (25.90, 239.74, 4.10), "MAPPO": (22.31, 242.33, 4.04), "Frontier": (1.20, 249.57, 0.96)},
}
# the HMA-SAR points of Figs. 8-9 that the paper's text states: agents -> (SR %, ASC)
PAPER_AGENT_POINTS = {"alpha": {2: (97.61, 125.91), 5: (100.0, 81.65)}, "beta": {2: (80.88, 185.04), 5: (99.60, 110.42)}}
# our row -> the paper's row beside it; the from-scratch rows face the same ones (the paper trained from scratch)
PAPER_NAME = {"hct+hybrid": "HMA-SAR", "happo": "HAPPO", "happo_nc": "HAPPO-NC", "masac": "MASAC", "mappo": "MAPPO",
              "frontier": "Frontier", "hct_scratch+hybrid": "HMA-SAR", "happo_scratch": "HAPPO",
              "happo_nc_scratch": "HAPPO-NC", "masac_scratch": "MASAC", "mappo_scratch": "MAPPO"}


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
        maps = resolve_maps(cfg, notice=notice)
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


def format_paper_tables(results: Sequence[RunResult], missing: Sequence[str] = ()) -> str:
    """Table I (alpha) and Table II (beta): our rows with 95 % intervals, the paper's rows beside them."""
    out = []
    for scenario, title in (("alpha", "Table I (scenario alpha)"), ("beta", "Table II (scenario beta)")):
        rows = [r for r in results if r.scenario == scenario and r.agents == 2]
        if not rows:
            continue
        width = max(14, *(len(r.policy) for r in rows))
        lines = [f"{title}: 2 agents, {rows[0].episodes} episodes" + (f" ({rows[0].seeds} seeds per map)"
                                                                         if rows[0].seeds > 1 else ""),
                 f"{'Algorithm':<{width}}  {'SR (%)':>7}  {'SR 95% CI':>13}  {'ASC':>7}  {'ASC 95% CI':>15}  "
                 f"{'AFT':>5}   {'paper row':<9}  {'SR':>6}  {'ASC':>7}  {'AFT':>5}"]
        for r in rows:
            m = r.metrics
            paper = PAPER_NAME.get(r.policy)
            ref = PAPER_ROWS[scenario].get(paper) if paper else None
            tail = f"   {paper:<9}  {ref[0]:6.2f}  {ref[1]:7.2f}  {ref[2]:5.2f}" if ref else ""
            lines.append(f"{_sr_asc(r, width)}  {m['AFT']:5.2f}{tail}")
        shown = {PAPER_NAME.get(r.policy) for r in rows}
        for paper, ref in PAPER_ROWS[scenario].items():
            if paper not in shown:
                lines.append(f"{'(no model)':<{width}}  {'':>7}  {'':>13}  {'':>7}  {'':>15}  {'':>5}   "
                             f"{paper:<9}  {ref[0]:6.2f}  {ref[1]:7.2f}  {ref[2]:5.2f}")
        lines += _difference_line(rows)
        out.append("\n".join(lines))
    if missing:
        out.append("left out: " + "; ".join(missing))
    return "\n\n".join(out)


# ---------------------------------------------------------------- reporting
def format_tables(results: Sequence[RunResult], cfg: Config | None = None) -> str:
    """One table per (scenario, agents), laid out like the paper's Tables I and II."""
    out = []
    keys = []
    for r in results:
        if (r.scenario, r.agents) not in keys:
            keys.append((r.scenario, r.agents))
    for scenario, agents in keys:
        rows = [r for r in results if r.scenario == scenario and r.agents == agents]
        head = f"Scenario {scenario}: {agents} agents, {rows[0].episodes} episodes"
        if cfg is not None:
            head += f", max {cfg.eval.max_steps} steps, seed {cfg.eval.seed}"
        if rows[0].seeds > 1:
            head += f", {rows[0].seeds} seeds per map"
        width = max(9, *(len(r.policy) for r in rows))
        lines = [head, f"{'Algorithm':<{width}}  {'SR (%)':>7}  {'SR 95% CI':>13}  {'ASC':>7}  {'ASC 95% CI':>15}  "
                       f"{'VSC':>9}  {'AFT':>5}  {'VFT':>5}"]
        for r in rows:
            m = r.metrics
            lines.append(f"{_sr_asc(r, width)}  {m['VSC']:9.2f}  {m['AFT']:5.2f}  {m['VFT']:5.2f}")
        lines += _difference_line(rows)
        out.append("\n".join(lines))
        robot_rows = [r for r in rows if r.robot is not None]
        if robot_rows:
            out.append(format_robot_table(robot_rows, width))
    return "\n\n".join(out)


def _ci(ci, width: int) -> str:
    return f"{'':>{width}}" if ci is None else f"{f'[{ci[0]:.1f}, {ci[1]:.1f}]':>{width}}"


def _sr_asc(r: RunResult, width: int) -> str:
    """A row's name, SR and ASC with their 95 % intervals."""
    m = r.metrics
    return (f"{r.policy:<{width}}  {m['SR']:7.2f}  {_ci(m.get('SR_ci'), 13)}  {m['ASC']:7.2f}  "
            f"{_ci(m.get('ASC_ci'), 15)}")


def _difference_line(rows: Sequence[RunResult]) -> list[str]:
    notes = real_differences(rows)
    return ["differences the 95 % intervals call real: " + "; ".join(notes)] if notes else []


def real_differences(rows: Sequence[RunResult]) -> list[str]:
    """'a > b' for every pair of rows whose SR intervals are apart (higher first), and 'a < b' for ASC
    (fewer steps first): the gaps that are real at 95 % (intervals.differs)."""
    notes = []
    for key, better in (("SR", max), ("ASC", min)):
        pairs = []
        for i, a in enumerate(rows):
            for b in rows[i + 1:]:
                ca, cb = a.metrics.get(f"{key}_ci"), b.metrics.get(f"{key}_ci")
                if ca is not None and cb is not None and differs(ca, cb):
                    hi, lo = (a, b) if better(a.metrics[key], b.metrics[key]) == a.metrics[key] else (b, a)
                    pairs.append(f"{hi.policy} {'>' if key == 'SR' else '<'} {lo.policy}")
        if pairs:
            notes.append(f"{key}: " + ", ".join(pairs))
    return notes


def _pct(x: float | None) -> str:
    return "    n/a" if x is None else f"{100.0 * x:7.2f}"


def format_robot_table(rows: Sequence[RunResult], width: int = 9) -> str:
    """The robot-level table of one (scenario, agents): feasibility, mission times, turns, pose error."""
    first = rows[0].robot
    head = (f"Robot {first['robot']}: cell {first['cell_size_m']:g} m, step period {first['step_period_s']:g} s; "
            f"feasible share of agent steps / moves / team steps (%), mission time at the minimal step "
            f"durations / at the step period (s), turns and U-turns per episode (all agents), largest end-pose error"
            + ("; over the first seed's episodes" if any(r.robot.get("seeds") == 1 and r.seeds > 1 for r in rows)
               else ""))
    lines = [head, f"{'Algorithm':<{width}}  {'Feas%':>7}  {'FeasMv%':>7}  {'Team%':>7}  {'T_min s':>8}  "
                   f"{'T_per s':>8}  {'Turns':>7}  {'U-turns':>7}  {'PoseErr mm':>10}"]
    for r in rows:
        b = r.robot
        lines.append(f"{r.policy:<{width}}  {_pct(b['feasible_share'])}  {_pct(b['feasible_share_moves'])}  "
                     f"{_pct(b['team_feasible_share'])}  {b['mission_time_s']:8.1f}  "
                     f"{b['mission_time_period_s']:8.1f}  {b['turns']:7.2f}  {b['u_turns']:7.2f}  "
                     f"{1000.0 * b['max_pose_error_m']:10.3f}")
    return "\n".join(lines)


def write_json(results: Sequence[RunResult], path: str | os.PathLike, cfg: Config, extra: dict | None = None) -> Path:
    """{"results": [...], "config": ...} written atomically (tmp file, then os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    common = {"maps": cfg.eval.maps, "seed": cfg.eval.seed, "max_steps": cfg.eval.max_steps,
              "temperature": cfg.eval.temperature}
    payload = {"results": [r.row(common) for r in results], "eval": cfg.eval.to_dict(), **(extra or {})}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)
    return path


def read_rows(path: Path) -> list[tuple[RunResult, dict]]:
    """Each result of a file that write_json wrote, with its raw row (which also keeps the evaluation
    setting: maps, seed, max_steps); an EvaluationError names the file and what is wrong."""
    try:
        payload = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise EvaluationError(f"results file {path} cannot be read as JSON ({exc})") from None
    rows = payload.get("results") if isinstance(payload, dict) else None
    if not isinstance(rows, list):
        raise EvaluationError(f"results file {path} has no 'results' list (it was not written by evaluate.py --out)")
    out = []
    for i, row in enumerate(rows):
        missing = [k for k in ("policy", "scenario", "agents", "episodes", "SR", "ASC", "episode_steps",
                               "episode_found") if k not in row]
        if missing:
            raise EvaluationError(f"results file {path}: result {i} lacks {', '.join(missing)}")
        steps, found = np.asarray(row["episode_steps"]), np.asarray(row["episode_found"])
        # files written before episode_success was stored: an episode that ended before the step limit succeeded
        success = np.asarray(row["episode_success"], dtype=bool) if "episode_success" in row else \
            steps < int(row.get("max_steps", 250))
        metrics = {k: (tuple(v) if isinstance(v, list) else v) for k, v in row.items()
                   if k in {"SR", "ASC", "VSC", "AFT", "VFT", "SR_ci", "ASC_ci", "AFT_ci"}}
        out.append((RunResult(row["policy"], row["scenario"], int(row["agents"]), int(row["episodes"]), steps, found,
                              success, float(row.get("wall_s", 0.0)),
                              metrics=metrics, seeds=int(row.get("seeds", 1))), row))
    return out


def read_json(path: str | os.PathLike) -> list[RunResult]:
    """The results of a file that write_json wrote, with their metrics and intervals as stored (for plotting
    them again, or together with another file's); an EvaluationError names the file and what is wrong."""
    return [result for result, _ in read_rows(Path(path))]


def tables_from_files(paths: Sequence[str | os.PathLike]) -> list[RunResult]:
    """The 2-agent rows of results files (evaluate.py --out, e.g. one per model) for format_paper_tables,
    so that Tables I and II can be assembled from evaluations already made. Each (policy, scenario) must
    come from one file, and the rows of a scenario from one setting (maps, seed, step limit, episodes,
    seeds per map); an EvaluationError names the files otherwise."""
    results, source, setting = [], {}, {}
    for path in map(Path, paths):
        for result, row in read_rows(path):
            if result.agents != 2:
                continue
            key = (result.policy, result.scenario)
            if key in source:
                raise EvaluationError(f"{result.policy} in scenario {result.scenario} is in both {source[key]} and "
                                      f"{path}: give one of them")
            source[key] = path
            this = {"maps": row.get("maps"), "seed": row.get("seed"), "max_steps": row.get("max_steps"),
                    "episodes": result.episodes, "seeds": result.seeds,
                    "temperature": row.get("temperature", 1.0)}
            first, first_path = setting.setdefault(result.scenario, (this, path))
            if this != first:
                diff = ", ".join(f"{k} {this[k]!r} against {first[k]!r}" for k in this if this[k] != first[k])
                raise EvaluationError(f"scenario {result.scenario}: {path} and {first_path} were not evaluated alike "
                                      f"({diff}); a table's rows must share maps, seed, step limit, episodes "
                                      f"and temperature")
            results.append(result)
    if not results:
        raise EvaluationError(f"none of {', '.join(map(str, paths))} holds 2-agent results")
    return results


def plot_agents(results: Sequence[RunResult], prefix: str | os.PathLike) -> list[Path]:
    """Per scenario, SR and ASC against the team size (the paper's Figs. 8 and 9), with 95 % interval bars;
    one PNG each."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    prefix = Path(prefix)
    for scenario in dict.fromkeys(r.scenario for r in results):
        rows = [r for r in results if r.scenario == scenario]
        if len({r.agents for r in rows}) < 2:
            continue
        fig, (ax_sr, ax_asc) = plt.subplots(1, 2, figsize=(9, 3.6))
        for policy in dict.fromkeys(r.policy for r in rows):
            pr = sorted((r for r in rows if r.policy == policy), key=lambda r: r.agents)
            n = [r.agents for r in pr]
            for ax, key, marker in ((ax_sr, "SR", "o"), (ax_asc, "ASC", "s")):
                y = [r.metrics[key] for r in pr]
                ci = [r.metrics.get(f"{key}_ci") for r in pr]
                # the 95 % interval as an error bar where every point has one (metric_intervals)
                err = None if any(c is None for c in ci) else \
                    [[v - c[0] for v, c in zip(y, ci)], [c[1] - v for v, c in zip(y, ci)]]
                ax.errorbar(n, y, yerr=err, marker=marker, capsize=3, label=policy)
        # the paper's HMA-SAR points that its text gives (SPEC 6): 2 and 5 agents, drawn where we evaluated them
        paper = {n: v for n, v in PAPER_AGENT_POINTS.get(scenario, {}).items() if n in {r.agents for r in rows}}
        if paper:
            n = sorted(paper)
            ax_sr.plot(n, [paper[k][0] for k in n], "kx", markersize=8, label="HMA-SAR (paper)")
            ax_asc.plot(n, [paper[k][1] for k in n], "kx", markersize=8, label="HMA-SAR (paper)")
        for ax, label in ((ax_sr, "SR (%)"), (ax_asc, "ASC (steps)")):
            ax.set_xlabel("agents")
            ax.set_ylabel(label)
            ax.set_xticks(sorted({r.agents for r in rows}))
            ax.grid(alpha=0.3)
        ax_sr.set_ylim(0, 103)
        ax_asc.legend(fontsize=8)
        fig.suptitle(f"Scenario {scenario}: SR and ASC against the number of agents")
        fig.tight_layout()
        out = prefix.with_name(f"{prefix.name}_{scenario}_agents.png")
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        os.replace(tmp, out)
        written.append(out)
    return written


__all__ = ["EvaluationError", "compute_metrics", "resolve_maps", "check_workload", "run_config", "run_episodes",
           "evaluate", "format_tables", "format_robot_table", "robot_profile", "write_json", "read_json", "plot_agents",
           "RunResult", "ConfigError", "MapError", "ROBOT_KEYS"]
