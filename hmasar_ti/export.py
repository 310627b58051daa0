"""Export of evaluated episodes for a replay in RViz or Gazebo: timed robot trajectories and ROS maps.

For each of the first K episodes of an evaluation run (`evaluate.py --export DIR`, K = --render or
--export-episodes, default 1) `export_episodes` writes into DIR, with TAG = <policy>_<scenario>_<N>a
(the renderer's tag) and i the episode index (4 digits):

* `TAG_ep<i>_agent<j>.csv`, one per agent j: header `t,x,y,theta,v,omega`, one row per control
  period (robot.control_dt_s) from t = 0: the pose at t (x, y in metres, theta in radians wrapped
  to (-pi, pi]) and the command (v m/s, omega rad/s) held over [t, t + dt); the last row is the
  final pose with a zero command. Built by `trajectory_rows` from the cells the agent occupied
  at each env step: each grid step is a rotation in place then a one-cell move at the profile's
  limits (as kernels/unicycle.py times it); timing "period" (default) starts env step k at
  k * step_period_s for every agent, so the team stays in step as in the simulation; "minimal"
  runs each agent's steps back to back (stays take no time; agents then drift apart in time).
  Every agent starts facing north (theta = pi/2), as in the robot-level evaluation.
* `TAG_ep<i>_map.yaml` + `.pgm`: the true map of the episode (map i of the set, padded with walls
  to env.map_size, not the agents' known map) as a ROS map_server pair via `maps.save_ros_map`:
  resolution = robot.cell_size_m, origin [0, 0, 0] at the grid's lower-left corner, image row 0 =
  grid row 0 = the top (largest y). `load_maps(yaml, map_size)` returns the same grid.
* `TAG_ep<i>_meta.json`: the profile, timing, cell size, step period, map size, the frame
  convention, and per agent its cells per env step.

World frame (the map frame of map_server): x along the columns (east), y up = decreasing row
(north); cell (row, col) of an H x H grid has its centre at ((col + 0.5) c, (H - 1 - row + 0.5) c).
Every file is written atomically (temporary file beside it, then os.replace).
"""
from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text
from .kernels.unicycle import MAX_REPLAY_TICKS
from .maps import save_ros_map
from .robot import RobotError, RobotProfile, heading_code

TRAJECTORY_COLUMNS = ("t", "x", "y", "theta", "v", "omega")
TIMINGS = ("period", "minimal")
INITIAL_HEADING = "north"
FRAME = ("map frame of map_server: origin at the grid's lower-left corner, x = column direction (east), "
         "y = up = decreasing row (north); cell (row, col) centre = ((col + 0.5) * cell, (H - 1 - row + 0.5) * cell)")


def check_timing(timing: str) -> str:
    if timing not in TIMINGS:
        raise RobotError(f"export timing {timing!r} is not one of {', '.join(TIMINGS)}")
    return timing


def cell_centre(row: int, col: int, map_size: int, cell_size_m: float) -> tuple[float, float]:
    """Centre of cell (row, col) in the map frame (origin at the grid's lower-left corner, y up)."""
    return (col + 0.5) * cell_size_m, (map_size - 1 - row + 0.5) * cell_size_m


def _profile_velocity(s: float, t: float, peak: float, accel: float) -> float:
    if s < 0.0 or s >= t:
        return 0.0
    ramp = peak / accel
    if s < ramp:
        return min(accel * s, peak)
    if s < t - ramp:
        return peak
    return min(accel * (t - s), peak)


def trajectory_rows(positions, map_size: int, profile: RobotProfile, initial_heading: int | str = "north",
                    timing: str = "period", steps_out: list | None = None) -> np.ndarray:
    """Timed trajectory of one agent for CSV export: an (M, 6) float64 array of TRAJECTORY_COLUMNS.

    positions: (T, 2) integer (row, col) cells, one per env step. Each step is replayed as in the
    kernel (rotate, then one cell; commands at the middle of each control period, clamped, Euler
    integrated from the step's start cell centre and heading). Row j is the pose at t = j * dt and the
    command held over [t, t + dt). timing='period': every step takes max(its periods, step_period /
    dt rounded) periods (the robot idles until the next tick); 'minimal': steps back to back, stays
    take no time. The last row is the final pose with zero command. `steps_out`, a list, receives
    per env step (first row, rows of motion, rows in all, target x, target y, target theta).
    """
    if timing not in ("period", "minimal"):
        raise RobotError(f"trajectory timing {timing!r} is not one of period, minimal")
    pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
    p = profile
    dt, cell, half = p.control_dt_s, p.cell_size_m, p.half_track
    period_ticks = max(1, round(p.step_period_s / dt))
    heading = heading_code(initial_heading)
    rows: list[tuple[float, float, float, float, float, float]] = []
    tick = 0
    x, y = cell_centre(int(pos[0, 0]), int(pos[0, 1]), map_size, cell)
    theta = heading * math.pi / 2
    for k in range(len(pos) - 1):
        (r0, c0), (r1, c1) = pos[k], pos[k + 1]
        dr, dc = int(r1 - r0), int(c1 - c0)
        x, y = cell_centre(int(r0), int(c0), map_size, cell)
        theta = heading * math.pi / 2
        t_r = t_l = pk_w = pk_v = 0.0
        sgn = 1.0
        n = 0
        if abs(dr) + abs(dc) == 1:
            h1 = {(-1, 0): 1, (1, 0): 3, (0, -1): 2, (0, 1): 0}[(dr, dc)]
            dq = (h1 - heading) % 4
            quarter = {0: 0, 1: 1, 2: 2, 3: 1}[dq]
            sgn = -1.0 if dq == 3 else 1.0
            t_r, pk_w = p.segment(quarter * math.pi / 2, p.omega_limit, p.angular_acceleration_radps2)
            t_l, pk_v = p.segment(cell, p.v_limit, p.linear_acceleration_mps2)
            duration = t_r + t_l
            n = math.ceil(duration / dt)
            if n > MAX_REPLAY_TICKS:
                n = MAX_REPLAY_TICKS
            heading = h1
        elif dr != 0 or dc != 0:
            raise RobotError(f"trajectory step {k}: cells {tuple(pos[k])} -> {tuple(pos[k + 1])} are not one grid step")
        dt_eff = dt if n == 0 or n * dt >= t_r + t_l else (t_r + t_l) / n
        total = max(n, period_ticks) if timing == "period" else n
        if steps_out is not None:
            tx, ty = cell_centre(int(r1), int(c1), map_size, cell)
            steps_out.append((tick, n, total, tx, ty, heading * math.pi / 2))
        for j in range(total):
            v = w = 0.0
            if j < n:
                tm = (j + 0.5) * dt_eff
                if tm < t_r:
                    w = sgn * _profile_velocity(tm, t_r, pk_w, p.angular_acceleration_radps2)
                else:
                    v = _profile_velocity(tm - t_r, t_l, pk_v, p.linear_acceleration_mps2)
                v = min(max(v, -p.max_linear_velocity_mps), p.max_linear_velocity_mps)
                w = min(max(w, -p.max_angular_velocity_radps), p.max_angular_velocity_radps)
                wr = min(max(v + w * half, -p.wheel_speed_max_mps), p.wheel_speed_max_mps)
                wl = min(max(v - w * half, -p.wheel_speed_max_mps), p.wheel_speed_max_mps)
                v, w = 0.5 * (wr + wl), (wr - wl) / (2.0 * half)
            step_dt = dt_eff if j < n else dt
            rows.append((tick * dt, x, y, math.atan2(math.sin(theta), math.cos(theta)), v, w))
            x += v * math.cos(theta) * step_dt
            y += v * math.sin(theta) * step_dt
            theta += w * step_dt
            tick += 1
    rows.append((tick * dt, x, y, math.atan2(math.sin(theta), math.cos(theta)), 0.0, 0.0))
    return np.asarray(rows, dtype=np.float64)


def trajectory_csv(rows: np.ndarray) -> str:
    """CSV text of trajectory rows (header t,x,y,theta,v,omega; t to 0.1 ms, the rest to 1e-6)."""
    buf = io.StringIO()
    np.savetxt(buf, rows, fmt=("%.4f", "%.6f", "%.6f", "%.6f", "%.6f", "%.6f"), delimiter=",",
               header=",".join(TRAJECTORY_COLUMNS), comments="")
    return buf.getvalue()


def episode_map(maps, index: int, map_size: int) -> np.ndarray:
    """The true (map_size, map_size) grid of episode `index` (map index mod M, padded with walls)."""
    walls_all = np.asarray(maps.walls)
    src = walls_all[index % len(walls_all)]
    grid = np.ones((map_size, map_size), np.uint8)
    grid[:src.shape[0], :src.shape[1]] = src != 0
    return grid


def recorded_cells(result, count: int, what: str):
    """(cells (count, T + 1, N, 2) numpy, file tag) of episodes 0..count-1 of an evaluation run that
    recorded them (`result.positions`); a RuntimeError naming `what` where it holds fewer."""
    if result.positions is None or result.positions.shape[0] < count:
        raise RuntimeError(f"{what} of {count} episodes: the run recorded the cells of "
                           f"{0 if result.positions is None else result.positions.shape[0]}")
    tag = f"{result.policy}_{result.scenario}_{result.agents}a".replace("+", "-")
    return result.positions[:count].cpu().numpy(), tag


def export_episodes(run_cfg, maps, result, count: int, out_dir: Path, profile: RobotProfile,
                    timing: str = "period") -> list[Path]:
    """Write the trajectories, map and metadata of episodes 0..count-1 of `result` (which must hold
    their cells, `result.positions`) into out_dir; returns the paths written."""
    check_timing(timing)
    count = min(int(count), result.episodes)
    if count <= 0:
        return []
    cells, tag = recorded_cells(result, count, "export")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    size = int(run_cfg.env.map_size)
    written = []
    for i in range(count):
        steps = int(result.steps[i])
        path = cells[i, :steps + 1]                                      # (steps + 1, N, 2)
        if (path < 0).any():
            raise RuntimeError(f"export of episode {i} ({tag}): its cells were not recorded for every step")
        grid = episode_map(maps, i, size)
        stem = f"{tag}_ep{i:04d}"
        yaml_path = save_ros_map(out_dir / f"{stem}_map.yaml", grid, profile.cell_size_m)
        written += [yaml_path, yaml_path.with_suffix(".pgm")]
        for j in range(path.shape[1]):
            rows = trajectory_rows(path[:, j], size, profile, INITIAL_HEADING, timing=timing)
            csv = out_dir / f"{stem}_agent{j}.csv"
            atomic_write_text(csv, trajectory_csv(rows))
            written.append(csv)
        meta = {
            "policy": result.policy, "scenario": result.scenario, "agents": result.agents, "episode": i,
            "map_index": i % len(np.asarray(maps.walls)), "steps": steps, "found": int(result.found[i]),
            "success": bool(result.success[i]), "robot": profile.name, "timing": timing,
            "cell_size_m": profile.cell_size_m, "step_period_s": profile.step_period_s,
            "control_dt_s": profile.control_dt_s, "map_size": size, "initial_heading": INITIAL_HEADING,
            "frame": FRAME, "map": yaml_path.name,
            "start_xy": [list(cell_centre(int(r), int(c), size, profile.cell_size_m)) for r, c in path[0]],
            "cells": [path[:, j].tolist() for j in range(path.shape[1])],
        }
        meta_path = out_dir / f"{stem}_meta.json"
        atomic_write_text(meta_path, json.dumps(meta) + "\n")
        written.append(meta_path)
    return written


__all__ = ["export_episodes", "episode_map", "trajectory_rows", "trajectory_csv", "cell_centre", "check_timing",
           "TRAJECTORY_COLUMNS", "TIMINGS", "FRAME"]
