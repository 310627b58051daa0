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
  With timing "period" and `robot.wait_for_leader` (default), an agent entering the cell a teammate
  leaves in the same step holds still until the teammate's drive starts (`team_trajectories`,
  `leader_waits`), so the two bodies do not meet. Every agent starts facing north (theta = pi/2),
  as in the robot-level evaluation.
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


MOVE_HEADING = {(-1, 0): 1, (1, 0): 3, (0, -1): 2, (0, 1): 0}   # (d_row, d_col) -> quarter-turn heading code
TURN_QUARTERS = {0: 0, 1: 1, 2: 2, 3: 1}                          # (new - old) % 4 -> quarter turns taken


def trajectory_rows(positions, map_size: int, profile: RobotProfile, initial_heading: int | str = "north",
                    timing: str = "period", steps_out: list | None = None, waits=None) -> np.ndarray:
    """Timed trajectory of one agent for CSV export: an (M, 6) float64 array of TRAJECTORY_COLUMNS.

    positions: (T, 2) integer (row, col) cells, one per env step. Each step is replayed as in the
    kernel (rotate, then one cell; commands at the middle of each control period, clamped, Euler
    integrated from the step's start cell centre and heading). Row j is the pose at t = j * dt and the
    command held over [t, t + dt). timing='period': every step takes max(its periods, step_period /
    dt rounded) periods (the robot idles until the next tick); 'minimal': steps back to back, stays
    take no time. The last row is the final pose with zero command. `steps_out`, a list, receives
    per env step (first row, rows until the plan arrives, rows in all, target x, target y, target
    theta). `waits`, with timing 'period': per env step, seconds the robot holds still before its
    motion starts (team_trajectories: a follower waiting for its leader); the wait's periods count
    among the rows until arrival, and the step's rows in all are max(wait + motion, period) periods.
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
            h1 = MOVE_HEADING[(dr, dc)]
            dq = (h1 - heading) % 4
            quarter = TURN_QUARTERS[dq]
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
        hold = 0
        if waits is not None and timing == "period" and n > 0:
            hold = math.ceil(float(waits[k]) / dt - 1e-9)
        total = max(hold + n, period_ticks) if timing == "period" else n
        if steps_out is not None:
            tx, ty = cell_centre(int(r1), int(c1), map_size, cell)
            steps_out.append((tick, hold + n, total, tx, ty, heading * math.pi / 2))
        for i in range(total):
            v = w = 0.0
            j = i - hold
            if 0 <= j < n:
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
            step_dt = dt_eff if 0 <= j < n else dt
            rows.append((tick * dt, x, y, math.atan2(math.sin(theta), math.cos(theta)), v, w))
            x += v * math.cos(theta) * step_dt
            y += v * math.sin(theta) * step_dt
            theta += w * step_dt
            tick += 1
    rows.append((tick * dt, x, y, math.atan2(math.sin(theta), math.cos(theta)), 0.0, 0.0))
    return np.asarray(rows, dtype=np.float64)


def rotation_times(positions, profile: RobotProfile, initial_heading: int | str = "north") -> np.ndarray:
    """(T - 1,) seconds of each env step's turn in place (0 for stays and straight moves), the headings
    followed as trajectory_rows follows them."""
    pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
    heading = heading_code(initial_heading)
    out = np.zeros(max(len(pos) - 1, 0))
    for k in range(len(pos) - 1):
        dr, dc = (int(v) for v in pos[k + 1] - pos[k])
        if abs(dr) + abs(dc) == 1:
            h1 = MOVE_HEADING[(dr, dc)]
            quarter = TURN_QUARTERS[(h1 - heading) % 4]
            out[k] = profile.segment(quarter * math.pi / 2, profile.omega_limit, profile.angular_acceleration_radps2)[0]
            heading = h1
    return out


def leader_waits(path, profile: RobotProfile, initial_headings) -> np.ndarray:
    """(T - 1, N) seconds each robot waits at the start of each env step (the wait_for_leader rule).

    The grid moves agents in index order, so in one step agent b may enter the cell agent a < b
    leaves; their bodies, a cell apart, would meet if b drove while a still turned in place. So b's
    turn is put off until it ends when a's drive starts: wait_b = max(0, wait_a + turn_a - turn_b),
    which a chain of followers inherits in index order. Every robot still starts its drive no later
    than the slowest robot of its chain, so a step that fits the period alone fits it here."""
    cells = np.asarray(path, dtype=np.int64)               # (T, N, 2)
    T, N = cells.shape[0], cells.shape[1]
    turns = np.stack([rotation_times(cells[:, j], profile, initial_headings[j]) for j in range(N)], axis=1)
    waits = np.zeros((max(T - 1, 0), N))
    for k in range(T - 1):
        moved = (cells[k + 1] != cells[k]).any(axis=1)
        for b in range(N):
            if not moved[b]:
                continue
            for a in range(b):
                if moved[a] and (cells[k + 1, b] == cells[k, a]).all():
                    waits[k, b] = max(waits[k, b], waits[k, a] + turns[k, a] - turns[k, b])
    return waits


def team_trajectories(path, map_size: int, profile: RobotProfile, initial_headings=None, timing: str = "period",
                      steps_out: list | None = None) -> list[np.ndarray]:
    """The timed plans of a team, one trajectory_rows array per agent: path (T, N, 2) cells per env step;
    initial_headings one per agent (default INITIAL_HEADING); with timing 'period' and
    profile.wait_for_leader, a follower waits for its leader (leader_waits). steps_out, a list,
    receives each agent's steps list (trajectory_rows' steps_out)."""
    cells = np.asarray(path, dtype=np.int64)
    N = cells.shape[1]
    headings = list(initial_headings) if initial_headings is not None else [INITIAL_HEADING] * N
    waits = (leader_waits(cells, profile, headings) if timing == "period" and profile.wait_for_leader
             and len(cells) > 1 else None)
    out = []
    for j in range(N):
        steps: list = []
        out.append(trajectory_rows(cells[:, j], map_size, profile, headings[j], timing=timing, steps_out=steps,
                                   waits=None if waits is None else waits[:, j]))
        if steps_out is not None:
            steps_out.append(steps)
    return out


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
        for j, rows in enumerate(team_trajectories(path, size, profile, timing=timing)):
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


__all__ = ["export_episodes", "episode_map", "trajectory_rows", "team_trajectories", "leader_waits", "rotation_times", "trajectory_csv", "cell_centre", "check_timing",
           "TRAJECTORY_COLUMNS", "TIMINGS", "FRAME"]
