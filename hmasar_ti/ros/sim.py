"""The simulated world of one closed-loop episode, which knows no ROS: MuJoCo robots and walking targets.

* Map, start cells and alpha's targets: episode `index` of the grid world on map `index` of the
  set (`SearchEnv.reset(first_episode=index)`), so a closed-loop episode starts where its grid
  episode starts; robots face north, as in the export.
* Robots: `physics.world` (walls as boxes, a TurtleBot3 body per robot). A velocity command
  (v, omega) becomes rim speeds v -+ omega L/2, scaled together to the wheel limit, then the wheel
  ramp (ros.wheel_ramp, `physics.tracker.WheelRamp`) and the wheel servos; the physics runs
  round(1 / (control_hz * physics.world.TIMESTEP_S)) steps per control tick.
* Targets: every robot.step_period_s of simulated time (a grid step) each active target draws its
  next cell by the grid world's random walk (`kernels.targets.walk_targets`, the same hash) and
  walks there at constant speed over the period. In beta no target exists until the spawn rule of
  docs/rules.md §World holds on the known map of the robots' true cells, refreshed at every grid
  step by their views (`SearchEnv.place_agents`); then `kernels.targets.detect_and_spawn` places them.
* Detection, every control tick: a target is found by the first robot (in index order) whose base
  is within r cells (r: the robot's view radius of this grid step, drawn as in the grid world) of
  the target and whose line to it crosses no wall cell (sampled every 1/8 cell); a found target
  leaves the world.
* Wall contacts: onsets of contact between a robot's chassis or wheels and a wall (MuJoCo's
  contacts after every physics step), as in the physics replay; robot-robot contacts likewise.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from ..config import Config
from ..env import SearchEnv
from ..export import cell_centre, episode_map
from ..kernels import targets as target_kernels
from ..physics import require
from ..physics.tracker import WheelRamp
from ..physics.world import TIMESTEP_S, base_pose, build_world, start_poses
from ..robot import RobotProfile
from .grid import GridFrame, snap_cells

LOS_SAMPLES_PER_CELL = 8


class SimWorld:
    """One episode of the simulated world; `advance()` runs one control tick and returns the detections."""

    def __init__(self, cfg: Config, maps, index: int, profile: RobotProfile, control_hz: float, ramp: str = "gazebo",
                 trajectory_hz: float = 10.0):
        self.mujoco = require("mujoco")
        self.cfg, self.profile = cfg, profile
        size = int(cfg.env.map_size)
        self.grid = episode_map(maps, index, size)
        self.frame = GridFrame(size, size, profile.cell_size_m)
        self.env = SearchEnv(cfg, maps, 1, seed=int(cfg.eval.seed), device="cpu", keep_final_obs=False,
                             hold_finished=True)
        self.env.reset(first_episode=int(index))
        self.num_agents, self.num_targets = self.env.num_agents, self.env.num_targets
        starts = self.env.agent_pos[0].numpy().copy()
        self.dt = 1.0 / float(control_hz)
        self.nsub = max(1, round(self.dt / TIMESTEP_S))
        self.world = build_world(self.grid, profile, start_poses(starts, size, profile.cell_size_m, math.pi / 2),
                                 self.dt / self.nsub)
        m = self.world.model
        self.dof = [int(m.jnt_dofadr[self.mujoco.mj_name2id(m, self.mujoco.mjtObj.mjOBJ_JOINT, f"tb3_{i}_root")])
                    for i in range(self.num_agents)]
        self.ramps = [WheelRamp.for_profile(profile, ramp) for _ in range(self.num_agents)]
        self.commands = [(0.0, 0.0)] * self.num_agents
        self.commands_received = [0] * self.num_agents
        self.t = 0.0
        self.ticks = 0
        self.grid_step = 0
        self.sample_every = max(1, round(float(control_hz) / float(trajectory_hz)))
        self.trajectories: list[list] = [[] for _ in range(self.num_agents)]
        self.distance_m = np.zeros(self.num_agents)
        self.wall_contacts = np.zeros(self.num_agents, np.int64)
        self.robot_contacts = np.zeros(self.num_agents, np.int64)
        self.wall_contact_s = np.zeros(self.num_agents)
        self._in_wall = np.zeros(self.num_agents, bool)
        self._in_robot = np.zeros(self.num_agents, bool)
        self.found: list[dict] = []
        self.spawn: dict | None = None
        self.target_cells: list[list] = []    # per grid step: each target's cell, None once found or before it exists
        self._prev = self._next = None
        self._walls = self.grid.astype(bool)
        self._grid_step(first=True)
        self._record()

    # ------------------------------------------------------------------ state
    def poses(self) -> list[tuple[float, float, float]]:
        return [base_pose(self.world, i) for i in range(self.num_agents)]

    def velocities(self) -> list[tuple[float, float]]:
        """(forward speed, yaw rate) of each base."""
        out = []
        qvel = self.world.data.qvel
        for i, (_, _, th) in enumerate(self.poses()):
            d = self.dof[i]
            out.append((float(qvel[d] * math.cos(th) + qvel[d + 1] * math.sin(th)), float(qvel[d + 5])))
        return out

    def target_positions(self) -> np.ndarray:
        """(K, 2) positions of the targets now (NaN where inactive)."""
        out = np.full((self.num_targets, 2), np.nan)
        if self._prev is None:
            return out
        s = min(max((self.t - self.grid_step * self.profile.step_period_s) / self.profile.step_period_s, 0.0), 1.0)
        size, cell = self.frame.height, self.profile.cell_size_m
        for k in range(self.num_targets):
            if self._prev[k, 0] >= 0:
                a = np.array(cell_centre(*self._prev[k], size, cell))
                b = np.array(cell_centre(*self._next[k], size, cell))
                out[k] = a + s * (b - a)
        return out

    def set_command(self, i: int, v: float, w: float) -> None:
        self.commands[i] = (float(v), float(w))
        self.commands_received[i] += 1

    # ------------------------------------------------------------------ one control tick
    def advance(self) -> list[tuple[int, int, float, float]]:
        """Apply the commands for one control period; returns the detections (robot, target, x, y) at its end."""
        mj, w, d = self.mujoco, self.world, self.world.data
        p, r = self.profile, self.profile.wheel_radius_m
        before = np.array([pose[:2] for pose in self.poses()])
        for i, (v, om) in enumerate(self.commands):
            left, right = v - om * p.half_track, v + om * p.half_track
            peak = max(abs(left), abs(right))
            if peak > p.wheel_speed_max_mps:
                left, right = left * p.wheel_speed_max_mps / peak, right * p.wheel_speed_max_mps / peak
            left, right = self.ramps[i](left, right, self.dt)
            d.ctrl[w.actuators[i][0]], d.ctrl[w.actuators[i][1]] = left / r, right / r
        wall_tick = np.zeros(self.num_agents, bool)
        robot_tick = np.zeros(self.num_agents, bool)
        h = self.dt / self.nsub
        for _ in range(self.nsub):
            mj.mj_step(w.model, d)
            if d.ncon:
                self._scan_contacts(wall_tick, robot_tick, h)
        self.wall_contacts += wall_tick & ~self._in_wall
        self.robot_contacts += robot_tick & ~self._in_robot
        self._in_wall, self._in_robot = wall_tick, robot_tick
        self.ticks += 1
        self.t = self.ticks * self.dt
        after = np.array([pose[:2] for pose in self.poses()])
        self.distance_m += np.hypot(*(after - before).T)
        if self.t >= (self.grid_step + 1) * p.step_period_s - 1e-9:
            self.grid_step += 1
            self._grid_step(first=False)
        if self.ticks % self.sample_every == 0:
            self._record()
        return self._detect()

    def _scan_contacts(self, wall_tick: np.ndarray, robot_tick: np.ndarray, h: float) -> None:
        con = self.world.data.contact
        geom, dist = con.geom, con.dist
        g_agent, g_wall = self.world.geom_agent, self.world.geom_wall
        a0, a1 = g_agent[geom[:, 0]], g_agent[geom[:, 1]]
        w0, w1 = g_wall[geom[:, 0]], g_wall[geom[:, 1]]
        hit = (w0 | w1) & (dist < 0)
        if hit.any():
            who = np.unique(np.where(w0, a1, a0)[hit])
            who = who[who >= 0]
            wall_tick[who] = True
            self.wall_contact_s[who] += h
        pair = (a0 >= 0) & (a1 >= 0) & (a0 != a1) & (dist < 0)
        if pair.any():
            robot_tick[a0[pair]] = True
            robot_tick[a1[pair]] = True

    def _record(self) -> None:
        for i, (x, y, th) in enumerate(self.poses()):
            self.trajectories[i].append((round(self.t, 4), round(x, 4), round(y, 4), round(th, 4)))

    def _grid_step(self, first: bool) -> None:
        """A grid step's boundary: the robots' cells refresh the known map, beta's spawn, the targets' next cells."""
        env = self.env
        if not first:
            cells = snap_cells(self.frame, self._walls, self.poses(), env.agent_pos[0].numpy())
            env.place_agents(torch.from_numpy(cells).view(1, -1, 2), self.grid_step)
        if not env.alpha and int(env.spawned[0]) == 0:
            target_kernels.detect_and_spawn(env.maps, env.known, env.last_seen, env.episode, env.step_count,
                                            env.agent_pos, env.view_r, env.target_pos, env.found, env.found_by,
                                            env.spawned, env.known_free, env.free_count, env.seed,
                                            float(self.cfg.env.beta_spawn), int(self.cfg.env.beta_min_explored))
            if int(env.spawned[0]):
                self.spawn = {"t": round(self.t, 4), "grid_step": self.grid_step,
                              "cells": env.target_pos[0].numpy().tolist()}
        self._reach = env.view_r[0].numpy().astype(float) * self.profile.cell_size_m   # this grid step's view radii
        self._prev = env.target_pos[0].numpy().copy()
        target_kernels.walk_targets(env.maps, env.episode, env.step_count, env.target_pos, env.seed)
        self._next = env.target_pos[0].numpy().copy()
        self.target_cells.append([None if r < 0 else [int(r), int(c)] for r, c in self._prev])

    def _detect(self) -> list[tuple[int, int, float, float]]:
        q = self.target_positions()
        active = ~np.isnan(q[:, 0])
        if not active.any():
            return []
        cell = self.profile.cell_size_m
        robots = np.array([pose[:2] for pose in self.poses()])                       # (N, 2)
        reach = self._reach                                                          # (N,)
        delta = q[None] - robots[:, None]                                            # (N, K, 2)
        dist = np.hypot(delta[..., 0], delta[..., 1])
        samples = int(math.ceil(float(np.nanmax(np.where(active[None], dist, 0.0))) / cell * LOS_SAMPLES_PER_CELL)) + 2
        s = np.linspace(0.0, 1.0, samples)
        points = robots[:, None, None] + s[None, None, :, None] * np.nan_to_num(delta)[:, :, None]   # (N, K, M, 2)
        rows = self.frame.height - 1 - np.floor(points[..., 1] / cell).astype(np.int64)
        cols = np.floor(points[..., 0] / cell).astype(np.int64)
        inside = (rows >= 0) & (rows < self.frame.height) & (cols >= 0) & (cols < self.frame.width)
        blocked = ~inside | self._walls[rows.clip(0, self.frame.height - 1), cols.clip(0, self.frame.width - 1)]
        seen = active[None] & (dist <= reach[:, None] + 1e-9) & ~blocked.any(axis=2)  # (N, K)
        out = []
        for k in np.flatnonzero(seen.any(axis=0)):
            i = int(np.argmax(seen[:, k]))
            out.append((i, int(k), float(q[k, 0]), float(q[k, 1])))
            self._prev[k] = self._next[k] = -1
            self.env.target_pos[0, k] = -1
            self.found.append({"target": int(k), "robot": i, "t": round(self.t, 4), "grid_step": self.grid_step,
                               "x": round(float(q[k, 0]), 4), "y": round(float(q[k, 1]), 4)})
        return out

    def summary(self) -> dict:
        return {"sim_s": round(self.t, 4), "ticks": self.ticks, "found": len(self.found), "targets": self.num_targets,
                "wall_contacts": self.wall_contacts.tolist(), "wall_contact_s": self.wall_contact_s.round(4).tolist(),
                "robot_contacts": self.robot_contacts.tolist(), "distance_m": self.distance_m.round(4).tolist(),
                "commands_received": list(self.commands_received), "found_targets": self.found,
                "spawn": self.spawn, "trajectories": self.trajectories, "target_cells": self.target_cells}


__all__ = ["SimWorld", "LOS_SAMPLES_PER_CELL"]
