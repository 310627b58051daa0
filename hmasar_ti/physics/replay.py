"""The replay of an episode's timed plans in MuJoCo, with the per-agent numbers of the physics check.

`simulate(grid, profile, plans)` builds the world (`world.build_world`) with every agent at its
plan's first pose, then per control period (robot.control_dt_s) reads each base pose, commands the
wheels through `tracker.PoseTracker` and the wheel ramp, and advances the physics by
round(control_dt_s / timestep) steps, scanning MuJoCo's contacts after every physics step. It runs
until the longest plan has ended plus `settle_s`; an agent whose plan has ended holds its last pose
as reference. The pose feedback is the simulated base pose (perfect localization).

Per agent (`AgentStats`, over the plan's rows; times in s, lengths in m, angles in rad):

* max / RMS position error (distance of the base from the plan's pose at the same time) and
  max / RMS heading error;
* wall contacts: onsets of contact (active contact between the chassis or a wheel and a wall),
  time in contact, deepest penetration; the smallest clearance between the footprint (chassis and
  wheels) and any wall over the simulated poses (`clearance.path_clearance`; 0 after a contact);
* robot-robot contacts (onsets, time in contact);
* per env step of the plan: completed when, at the step's start plus robot.step_period_s, the base
  is within `reach_tol_m` of the step's cell centre and `reach_tol_rad` of its heading and no contact
  happened during the step; the share of such steps; for moves, the time the cell was reached (base
  within reach_tol_m of its centre) against the plan's arrival: mean and largest lag, and the moves
  never reached before the next step began.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..robot import RobotProfile
from .tracker import Gains, PoseTracker, WheelRamp, check_ramp, wrap
from .clearance import footprint, path_clearance
from .world import TIMESTEP_S, base_pose, build_world

REACH_TOL_M = 0.02
REACH_TOL_RAD = 0.05
SETTLE_S = 0.5


@dataclass
class Plan:
    """One agent's timed plan: trajectory rows (export.TRAJECTORY_COLUMNS) and its env steps
    (first row, rows of motion, rows in all, target x, y, theta) from `trajectory_rows(steps_out=)`."""
    rows: np.ndarray
    steps: list = field(default_factory=list)


@dataclass
class AgentStats:
    """The physics check's numbers for one agent in one episode (see the module doc)."""
    max_pos_err_m: float
    rms_pos_err_m: float
    max_head_err_rad: float
    rms_head_err_rad: float
    wall_contacts: int
    wall_contact_s: float
    max_penetration_m: float
    min_clearance_m: float | None
    robot_contacts: int
    robot_contact_s: float
    steps: int
    steps_completed: int
    moves: int
    mean_reach_lag_s: float
    max_reach_lag_s: float
    moves_unreached: int
    plan_s: float

    def to_dict(self) -> dict:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _onsets(flags: np.ndarray) -> int:
    f = flags.astype(np.int8)
    return int(f[0] + np.count_nonzero(np.diff(f) == 1)) if len(f) else 0


def _step_numbers(plan: Plan, path: np.ndarray, contact: np.ndarray, period_ticks: int, dt: float,
                  reach_tol_m: float, reach_tol_rad: float):
    last = len(path) - 1
    done = moves = unreached = 0
    lags = []
    for start, n, total, tx, ty, tth in plan.steps:
        deadline = min(start + period_ticks, last)
        x, y, th = path[deadline]
        clean = not contact[start:deadline].any()
        if clean and math.hypot(x - tx, y - ty) <= reach_tol_m and abs(wrap(th - tth)) <= reach_tol_rad:
            done += 1
        if n > 0:
            moves += 1
            seg = path[start:min(start + total, last) + 1]
            near = np.flatnonzero(np.hypot(seg[:, 0] - tx, seg[:, 1] - ty) <= reach_tol_m)
            if len(near):
                lags.append((near[0] - n) * dt)
            else:
                unreached += 1
    return done, moves, unreached, lags


def simulate(grid: np.ndarray, profile: RobotProfile, plans: list[Plan], ramp: str = "profile",
             timestep: float = TIMESTEP_S, gains: Gains = Gains(), settle_s: float = SETTLE_S,
             reach_tol_m: float = REACH_TOL_M, reach_tol_rad: float = REACH_TOL_RAD,
             drive=None) -> dict:
    """Replay `plans` (one per agent) on the map `grid`; returns {"agents": [AgentStats], "paths":
    [(ticks, 3) simulated poses], "contacts": [(ticks,) wall contact flags], "sim_s", "wall_s"}.

    drive: None (the tracker follows the plans) or a function (tick, agent, pose) -> (left, right)
    rim speed targets that replaces the tracker (scripted motions for tests)."""
    from . import require
    mujoco = require("mujoco")
    check_ramp(ramp)
    dt = profile.control_dt_s
    nsub = max(1, round(dt / timestep))
    starts = [tuple(p.rows[0, 1:4]) for p in plans]
    world = build_world(grid, profile, starts, dt / nsub)
    m, d = world.model, world.data
    n_agents = len(plans)
    trackers = [PoseTracker(profile, gains) for _ in plans]
    ramps = [WheelRamp.for_profile(profile, ramp) for _ in plans]
    radius = profile.wheel_radius_m
    ticks = max(len(p.rows) for p in plans) + int(round(settle_s / dt))
    path = np.zeros((n_agents, ticks, 3))
    wall_flag = np.zeros((n_agents, ticks), bool)
    robot_flag = np.zeros((n_agents, ticks), bool)
    wall_sub = np.zeros(n_agents, np.int64)
    robot_sub = np.zeros(n_agents, np.int64)
    min_dist = np.zeros(n_agents)      # most negative contact distance: the deepest penetration
    g_agent, g_wall = world.geom_agent, world.geom_wall
    tick_min = np.empty(n_agents)
    t0 = time.perf_counter()
    for j in range(ticks):
        for i, plan in enumerate(plans):
            pose = base_pose(world, i)
            path[i, j] = pose
            if drive is None:
                ref = plan.rows[min(j, len(plan.rows) - 1)]
                if j >= len(plan.rows):
                    ref = (*ref[:4], 0.0, 0.0)
                left, right = trackers[i].command(pose, ref)
            else:
                left, right = drive(j, i, pose)
            left, right = ramps[i](left, right, dt)
            act_l, act_r = world.actuators[i]
            d.ctrl[act_l], d.ctrl[act_r] = left / radius, right / radius
        for _ in range(nsub):
            mujoco.mj_step(m, d)
            if d.ncon == 0:
                continue
            con = d.contact
            geom, dist = con.geom, con.dist
            a0, a1 = g_agent[geom[:, 0]], g_agent[geom[:, 1]]
            w0, w1 = g_wall[geom[:, 0]], g_wall[geom[:, 1]]
            walls = w0 | w1
            if walls.any():
                who = np.where(w0, a1, a0)[walls]
                tick_min.fill(np.inf)
                np.minimum.at(tick_min, who, dist[walls])
                np.minimum(min_dist, tick_min, out=min_dist)
                hit = tick_min < 0
                if hit.any():
                    wall_flag[hit, j] = True
                    wall_sub[hit] += 1
            pair = (a0 >= 0) & (a1 >= 0) & (a0 != a1) & (dist < 0)
            if pair.any():
                hit = np.zeros(n_agents, bool)
                hit[a0[pair]] = True
                hit[a1[pair]] = True
                robot_flag[hit, j] = True
                robot_sub[hit] += 1
    h = dt / nsub
    rects = footprint(profile)
    period_ticks = max(1, round(profile.step_period_s / dt))
    stats = []
    for i, plan in enumerate(plans):
        rows = plan.rows
        k = len(rows)
        sim = path[i, :k]
        pos_err = np.hypot(sim[:, 0] - rows[:, 1], sim[:, 1] - rows[:, 2])
        head_err = np.abs(np.arctan2(np.sin(sim[:, 2] - rows[:, 3]), np.cos(sim[:, 2] - rows[:, 3])))
        contact = wall_flag[i] | robot_flag[i]
        clear = 0.0 if wall_flag[i].any() else float(path_clearance(path[i], grid, profile.cell_size_m, rects).min())
        clear = clear if math.isfinite(clear) else None     # no wall within clearance.CELL_REACH cells
        done, moves, unreached, lags = _step_numbers(plan, path[i], contact, period_ticks, dt, reach_tol_m,
                                                     reach_tol_rad)
        stats.append(AgentStats(
            max_pos_err_m=float(pos_err.max()), rms_pos_err_m=float(np.sqrt(np.mean(pos_err ** 2))),
            max_head_err_rad=float(head_err.max()), rms_head_err_rad=float(np.sqrt(np.mean(head_err ** 2))),
            wall_contacts=_onsets(wall_flag[i]), wall_contact_s=float(wall_sub[i] * h),
            max_penetration_m=float(max(0.0, -min_dist[i])), min_clearance_m=clear,
            robot_contacts=_onsets(robot_flag[i]), robot_contact_s=float(robot_sub[i] * h),
            steps=len(plan.steps), steps_completed=done, moves=moves,
            mean_reach_lag_s=float(np.mean(lags)) if lags else 0.0,
            max_reach_lag_s=float(np.max(lags)) if lags else 0.0, moves_unreached=unreached,
            plan_s=float(rows[-1, 0])))
    wall_s = time.perf_counter() - t0
    return {"agents": stats, "paths": list(path), "contacts": list(wall_flag | robot_flag), "sim_s": ticks * dt,
            "wall_s": wall_s, "timestep_s": h}


__all__ = ["Plan", "AgentStats", "simulate", "REACH_TOL_M", "REACH_TOL_RAD", "SETTLE_S"]
