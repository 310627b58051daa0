"""One closed-loop episode: the simulator node and the team node against the master in ROS_MASTER_URI.

`run_closed_loop` checks everything it can before any process starts (the policy's name or
model, the map, the master), then starts `python -m hmasar_ti.ros sim` and
`python -m hmasar_ti.ros team` as two processes (a rospy node each), waits for the simulator to end
the episode (bounded: --timeout, by default the startup allowance plus twice the episode's
simulated time at worst), stops the team, and writes RESULT.json (atomically) and RESULT.png
beside it. The nodes' logs go to RESULT.sim.log and RESULT.team.log.

RESULT.json holds RESULT_KEYS: the run (policy, scenario, agents, map, max_steps), the outcome
(found of targets, success, steps, mission_time_s: simulated seconds to the last target or the
end), the physics (wall_contacts, robot_contacts and distance_m per robot), the traffic
(commands_received per robot), the timing (sim_s, wall_s, wall_per_sim_s over the episode, the
start-up left out), every robot's trajectory [t, x, y, theta] at ros.trajectory_hz, the targets'
cells per grid step, the targets found (by whom, when, where) and the team's summary (decisions,
late periods, late snaps).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ..atomic import atomic_write, atomic_write_text
from ..maps import MapError, load_maps, resolve_eval_maps, split_source
from . import RosError

RESULT_KEYS = ("policy", "scenario", "agents", "map", "map_index", "max_steps", "found", "targets", "success", "steps",
               "mission_time_s", "wall_contacts", "robot_contacts", "distance_m", "commands_received", "sim_s",
               "wall_s", "wall_per_sim_s", "trajectories", "target_cells", "found_targets", "team")
VALIDATION = ("validation", "eval")
STOP_WAIT_S = 15.0


def load_episode_map(cfg, spec: str, notice=print):
    """(map set, index) of --map SOURCE:INDEX: any load_maps source, or `validation` (eval.maps with
    its fall-back), then the map's index in it."""
    source, sep, index = str(spec).rpartition(":")
    if not sep or not index.strip().lstrip("-").isdigit():
        raise MapError(f"--map {spec!r}: expected SOURCE:INDEX, e.g. generated:20:3:0 or validation:0 (INDEX an "
                       f"integer)")
    index = int(index)
    if source in VALIDATION:
        maps = resolve_eval_maps(cfg, notice=notice)
    else:
        if not source.startswith("generated:"):
            path, suffix = split_source(source)
            source = f"{path}{suffix}"
        maps = load_maps(source, int(cfg.env.map_size), bool(cfg.maps.largest_region))
    count = len(np.asarray(maps.walls))
    if not 0 <= index < count:
        raise MapError(f"--map {spec!r}: map index {index} is outside the {count} maps of {maps.source!r} "
                       f"(0..{count - 1})")
    return maps, index


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT to the process group this module started, then SIGKILL after STOP_WAIT_S."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=STOP_WAIT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def run_closed_loop(policy: str, scenario: str, agents: int, map_spec: str, max_steps: int, out: Path,
                    config=None, overrides=(), checkpoint: str | None = None, hybrid: bool | None = None,
                    timeout_s: float | None = None, log=print) -> dict:
    """Run one closed-loop episode (see the module doc) and return its result."""
    from ..config import load_config
    from ..evaluation import run_config
    from ..robot import robot_from_config
    from .live import check_policy_name
    from .rospy_nodes import import_rospy, wait_for_master
    cfg = run_config(load_config(config, list(overrides)), scenario, agents)
    check_policy_name(policy, cfg, checkpoint)
    maps, index = load_episode_map(cfg, map_spec, notice=log)
    profile = robot_from_config(cfg)
    import_rospy()
    uri = wait_for_master(cfg.ros.master_timeout_s)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if timeout_s is None:
        timeout_s = float(cfg.ros.startup_timeout_s) + 2.0 * max_steps * (profile.step_period_s + cfg.ros.late_wait_s) + 60
    configs = [] if config is None else [config] if isinstance(config, (str, Path)) else list(config)
    common = [a for c in configs for a in ("--config", str(c))]
    sim_json, team_json = out.with_suffix(".sim.json"), out.with_suffix(".team.json")
    for p in (sim_json, team_json):
        p.unlink(missing_ok=True)
    base = [sys.executable, "-m", "hmasar_ti.ros"]
    sim_cmd = [*base, "sim", "--scenario", scenario, "--agents", str(agents), "--map", map_spec, "--max-steps",
               str(max_steps), "--out", str(sim_json), *common, *overrides]
    team_cmd = [*base, "team", "--policy", policy, "--scenario", scenario, "--robots",
                ",".join(f"tb3_{i}" for i in range(agents)), "--max-steps", str(max_steps), "--summary", str(team_json),
                *(["--checkpoint", checkpoint] if checkpoint else []),
                *([] if hybrid is None else ["--hybrid" if hybrid else "--no-hybrid"]), *common, *overrides]
    log(f"closed loop against {uri}: {policy} on map {map_spec}, {scenario}, {agents} robots, {max_steps} steps")
    logs = {name: open(out.with_suffix(f".{name}.log"), "w") for name in ("sim", "team")}
    procs = {}
    start = time.perf_counter()
    try:
        for name, cmd in (("sim", sim_cmd), ("team", team_cmd)):
            procs[name] = subprocess.Popen(cmd, stdout=logs[name], stderr=subprocess.STDOUT, start_new_session=True)
        while procs["sim"].poll() is None:
            if procs["team"].poll() is not None:
                raise RosError(f"the team node ended (exit status {procs['team'].returncode}) before the episode "
                               f"did:\n{_tail(out.with_suffix('.team.log'))}")
            if time.perf_counter() - start > timeout_s:
                raise RosError(f"the closed loop did not end within {timeout_s:.0f} s (--timeout); the simulator's "
                               f"log:\n{_tail(out.with_suffix('.sim.log'))}")
            time.sleep(0.2)
    finally:
        for proc in reversed(list(procs.values())):
            _stop(proc)
        for f in logs.values():
            f.close()
    if procs["sim"].returncode != 0 or not sim_json.exists():
        raise RosError(f"the simulator node failed (exit status {procs['sim'].returncode}):\n"
                       f"{_tail(out.with_suffix('.sim.log'))}\nthe team's log:\n{_tail(out.with_suffix('.team.log'))}")
    sim = json.loads(sim_json.read_text())
    team = json.loads(team_json.read_text()) if team_json.exists() else {}
    result = {"policy": team.get("policy") or policy, "scenario": scenario, "agents": agents, "map": map_spec,
              "map_index": index, "max_steps": max_steps, "robot": profile.name, "ros_master": uri,
              "control_hz": float(cfg.ros.control_hz), "step_period_s": profile.step_period_s, **sim, "team": team,
              "total_wall_s": round(time.perf_counter() - start, 3)}
    atomic_write_text(out, json.dumps(result) + "\n")
    picture(out.with_suffix(".png"), result, np.asarray(maps.walls)[index % len(maps.walls)], profile.cell_size_m,
            int(cfg.env.map_size))
    for p in (sim_json, team_json):
        p.unlink(missing_ok=True)
    return result


def picture(path: Path, result: dict, walls: np.ndarray, cell: float, size: int) -> Path:
    """The map, each robot's trajectory (start o, end square), the targets' walks and where they were found (*)."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..export import cell_centre
    grid = np.ones((size, size), np.uint8)
    grid[:walls.shape[0], :walls.shape[1]] = walls != 0
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    ax.imshow(grid, cmap="Greys", origin="upper", extent=(0, size * cell, 0, size * cell), vmin=0, vmax=1.6)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, path_i in enumerate(result["trajectories"]):
        p = np.asarray(path_i)
        col = colours[i % len(colours)]
        ax.plot(p[:, 1], p[:, 2], "-", color=col, lw=1.5, label=f"{result['robots'][i]} "
                f"({result['distance_m'][i]:.1f} m, {result['wall_contacts'][i]} wall contacts)")
        ax.plot(p[0, 1], p[0, 2], "o", color=col, ms=6)
        ax.plot(p[-1, 1], p[-1, 2], "s", color=col, ms=6)
    cells = result["target_cells"]
    for k in range(result["targets"]):
        track = [cell_centre(*c[k], size, cell) for c in cells if c[k] is not None]
        if track:
            t = np.asarray(track)
            ax.plot(t[:, 0], t[:, 1], ":", color="tab:green", lw=1.0)
    for f in result["found_targets"]:
        ax.plot(f["x"], f["y"], "*", color=colours[f["robot"] % len(colours)], ms=13, mec="black", mew=0.6)
    free = np.argwhere(grid == 0)
    x0, y0 = cell_centre(int(free[:, 0].max()), int(free[:, 1].min()), size, cell)
    x1, y1 = cell_centre(int(free[:, 0].min()), int(free[:, 1].max()), size, cell)
    ax.set_xlim(x0 - 2 * cell, x1 + 2 * cell)
    ax.set_ylim(y0 - 2 * cell, y1 + 2 * cell)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{result['policy']}, {result['scenario']}, map {result['map']}: {result['found']}/{result['targets']} "
                 f"found, {result['steps']} steps, {result['mission_time_s']:.0f} s", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return atomic_write(path, lambda f: f.write(buf.getvalue()))


__all__ = ["run_closed_loop", "load_episode_map", "picture", "RESULT_KEYS"]
