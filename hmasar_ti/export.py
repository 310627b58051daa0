"""Export of evaluated episodes for a replay in RViz or Gazebo: timed robot trajectories and ROS maps.

For each of the first K episodes of an evaluation run (`evaluate.py --export DIR`, K = --render or
--export-episodes, default 1) `export_episodes` writes into DIR, with TAG = <policy>_<scenario>_<N>a
(the renderer's tag) and i the episode index (4 digits):

* `TAG_ep<i>_agent<j>.csv`, one per agent j: header `t,x,y,theta,v,omega`, one row per control
  period (robot.control_dt_s) from t = 0: the pose at t (x, y in metres, theta in radians wrapped
  to (-pi, pi]) and the command (v m/s, omega rad/s) held over [t, t + dt); the last row is the
  final pose with a zero command. Built by `robot.trajectory_rows` from the cells the agent occupied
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
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text
from .maps import save_ros_map
from .robot import TRAJECTORY_COLUMNS, RobotError, RobotProfile, cell_centre, trajectory_rows

TIMINGS = ("period", "minimal")
INITIAL_HEADING = "north"
FRAME = ("map frame of map_server: origin at the grid's lower-left corner, x = column direction (east), "
         "y = up = decreasing row (north); cell (row, col) centre = ((col + 0.5) * cell, (H - 1 - row + 0.5) * cell)")


def check_timing(timing: str) -> str:
    if timing not in TIMINGS:
        raise RobotError(f"export timing {timing!r} is not one of {', '.join(TIMINGS)}")
    return timing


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


def export_episodes(run_cfg, maps, result, count: int, out_dir: Path, profile: RobotProfile,
                    timing: str = "period") -> list[Path]:
    """Write the trajectories, map and metadata of episodes 0..count-1 of `result` (which must hold
    their cells, `result.positions`) into out_dir; returns the paths written."""
    check_timing(timing)
    count = min(int(count), result.episodes)
    if count <= 0:
        return []
    if result.positions is None or result.positions.shape[0] < count:
        raise RuntimeError(f"export of {count} episodes: the run recorded the cells of "
                           f"{0 if result.positions is None else result.positions.shape[0]}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    size = int(run_cfg.env.map_size)
    cells = result.positions[:count].cpu().numpy()
    tag = f"{result.policy}_{result.scenario}_{result.agents}a".replace("+", "-")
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


__all__ = ["export_episodes", "episode_map", "trajectory_csv", "check_timing", "TIMINGS", "FRAME"]
