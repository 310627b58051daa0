"""The team controller, which knows no ROS: robots' poses in, velocity commands and plans out.

`TeamController.update(t, poses)` is called at every control tick with the time and every robot's
base pose (x, y, theta) in the map frame, and returns each robot's command (v, omega). Decisions:

* the first call snaps the poses to cells (`grid.snap_cells`), starts the live episode
  (`live.LiveEpisode`) and asks the policy for every robot's next cell;
* a decision period lasts robot.step_period_s. When it has ended and every robot's base is within
  ros.reach_tolerance_m of its next cell's centre, the next decision runs: the poses snap to cells,
  the episode advances one step (views, position history, observation) and the policy is asked
  again. The late-robot rule is to wait: while a robot is short of its cell the team holds every
  plan at its end, for at most ros.late_wait_s more; then the late robot snaps to the cell it stands
  on and the team plans from there;
* after env.max_steps decisions, or once all K targets were reported found, every robot holds its cell.

Each robot's plan for a period is its row of `export.team_trajectories` (a turn in place to the
move's heading, then one cell at the profile's limits; a robot entering the cell a teammate leaves
waits for the teammate's drive, robot.wait_for_leader), starting from its cell's centre with its
heading rounded to a quarter turn; `physics.tracker.PoseTracker` (Kanayama) turns the plan's row at
the current time and the measured pose into rim speeds, sent as (v, omega).

`TeamRuntime` is the node logic over it that both ROS front-ends share: it collects the map, the
odometry and the detections from the subscriptions' threads, runs a control tick once every
robot's odometry is newer than the last tick, and hands what to publish to a `Publisher`.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..export import team_trajectories
from ..physics.tracker import PoseTracker
from ..robot import RobotProfile
from . import RosError
from .grid import GridFrame, padded, snap_cells
from .live import LiveEpisode


def heading_code_of(yaw: float) -> int:
    """The quarter turn nearest to `yaw`: 0 east, 1 north, 2 west, 3 south (kernels.unicycle's codes)."""
    return int(round(yaw / (math.pi / 2))) % 4


class TeamController:
    """Decisions, plans and commands of one team on one map (see the module doc)."""

    def __init__(self, cfg: Config, policy, walls: np.ndarray, frame: GridFrame, profile: RobotProfile,
                 max_steps: int | None = None, device: str | None = "cpu"):
        self.cfg, self.policy, self.frame, self.profile = cfg, policy, frame, profile
        if abs(frame.resolution - profile.cell_size_m) > 1e-6:
            raise RosError(f"the map's resolution is {frame.resolution:g} m per cell; the team plans in cells of "
                           f"robot.cell_size_m = {profile.cell_size_m:g} m: send a map of that resolution or set "
                           f"robot.cell_size_m={frame.resolution:g}")
        self.walls = padded(np.asarray(walls, np.uint8), int(cfg.env.map_size), "the map")
        self.episode = LiveEpisode(cfg, self.walls, device)
        self.tracker = PoseTracker(profile)
        self.max_steps = int(cfg.env.max_steps if max_steps is None else max_steps)
        self.tolerance = float(cfg.ros.reach_tolerance_m)
        self.late_wait = float(cfg.ros.late_wait_s)
        self.period_start: float | None = None
        self.plans: list[np.ndarray] = []       # per robot: trajectory rows, times absolute
        self.goals = np.zeros((self.episode.num_agents, 2), np.int64)
        self.finished = False
        self.late_periods = 0                   # periods that ended with a robot short of its cell
        self.late_snaps = 0                     # ... and whose wait ran out
        self._late = False
        self.found_positions: list[tuple[float, float]] = []

    @property
    def step(self) -> int:
        """Decisions taken so far minus one: the live episode's step (-1 before the first)."""
        return self.episode.step

    @property
    def cells(self) -> np.ndarray:
        return self.episode.cells

    def update(self, t: float, poses) -> list[tuple[float, float]]:
        """(v, omega) per robot at time t for base poses [(x, y, theta)], deciding first where due."""
        if len(poses) != self.episode.num_agents:
            raise RosError(f"{len(poses)} poses for a team of env.num_agents = {self.episode.num_agents}")
        if self.period_start is None:
            self._decide(t, poses, first=True)
        elif not self.finished and self._due(t, poses):
            self._decide(t, poses, first=False)
        return [self._command(i, t, pose) for i, pose in enumerate(poses)]

    def report_found(self, positions) -> int:
        """Targets reported found at (x, y) positions; returns the team's total."""
        positions = [tuple(p[:2]) for p in positions]
        self.found_positions += positions
        total = self.episode.add_found(len(positions))
        if total >= self.episode.env.num_targets:
            self.finished = True
        return total

    def waypoints(self, i: int) -> list[tuple[float, float, float, float]]:
        """(t, x, y, theta) of robot i's plan: where it starts and where it is to stand at the period's end."""
        rows = self.plans[i]
        return [tuple(rows[0, :4]), tuple(rows[-1, :4])]

    # ------------------------------------------------------------------ internals
    def _due(self, t: float, poses) -> bool:
        elapsed = t - self.period_start
        if elapsed < self.profile.step_period_s - 1e-9:
            return False
        short = [i for i, (x, y, _) in enumerate(poses)
                 if math.hypot(x - self.frame.centre(*self.goals[i])[0], y - self.frame.centre(*self.goals[i])[1])
                 > self.tolerance]
        if not short:
            return True
        if not self._late:
            self._late = True
            self.late_periods += 1
        if elapsed >= self.profile.step_period_s + self.late_wait - 1e-9:
            self.late_snaps += 1
            return True
        return False

    def _decide(self, t: float, poses, first: bool) -> None:
        cells = snap_cells(self.frame, self.walls, poses, None if first else self.episode.cells)
        if first:
            self.episode.start(cells)
            self.policy.reset(self.episode.env)
        else:
            self.episode.advance(cells)
        self._late = False
        if self.episode.found >= self.episode.env.num_targets or self.episode.step >= self.max_steps:
            self.finished = True
        goals = cells.copy() if self.finished else self.episode.next_cells(self.policy)
        self.goals = goals
        self.period_start = t
        self.plans = []
        ox, oy = self.frame.origin_x, self.frame.origin_y
        team = team_trajectories(np.stack([cells, goals]), self.frame.height, self.profile,
                                 [heading_code_of(yaw) for _, _, yaw in poses], timing="period")
        for rows in team:
            rows[:, 0] += t
            rows[:, 1] += ox
            rows[:, 2] += oy
            self.plans.append(rows)

    def _command(self, i: int, t: float, pose) -> tuple[float, float]:
        rows = self.plans[i]
        j = int((t - self.period_start) / self.profile.control_dt_s + 1e-6)
        ref = rows[min(max(j, 0), len(rows) - 1)]
        left, right = self.tracker.command(pose, ref)
        return 0.5 * (left + right), (right - left) / (2.0 * self.profile.half_track)


@dataclass
class Publisher:
    """What a front-end publishes, as callables: cmd(robot, v, omega); plan(robot, waypoints
    [(t, x, y, theta)]); step(k, t); known(t, known (S, S) int8, frame); found(t, [(x, y)])."""
    cmd: object
    plan: object
    step: object
    known: object
    found: object


class TeamRuntime:
    """The node logic of the team (see the module doc); thread-safe."""

    def __init__(self, cfg: Config, policy, robots: list[str], profile: RobotProfile, publisher: Publisher,
                 max_steps: int | None = None, log=print):
        if len(robots) != int(cfg.env.num_agents):
            raise RosError(f"{len(robots)} robots ({', '.join(robots)}) for env.num_agents = {cfg.env.num_agents}")
        self.cfg, self.policy, self.robots, self.profile = cfg, policy, list(robots), profile
        self.out, self.max_steps, self.log = publisher, max_steps, log
        self.controller: TeamController | None = None
        self.poses: dict[str, tuple[float, tuple]] = {}
        self.commands = {r: (0.0, 0.0) for r in self.robots}
        self.last_tick = -math.inf
        self.ticks = 0
        self._lock = threading.Lock()
        self._pending_found: list = []
        self.error: Exception | None = None     # the first failure in a subscription's thread, for the node to raise

    def missing_odometry(self) -> list[str]:
        return [r for r in self.robots if r not in self.poses]

    def on_map(self, walls: np.ndarray, frame: GridFrame) -> None:
        with self._lock:
            if self.controller is None and self.error is None:
                try:
                    self.controller = TeamController(self.cfg, self.policy, walls, frame, self.profile,
                                                     self.max_steps)
                except Exception as exc:     # raised again in the node's main thread
                    self.error = exc
                    return
                self.log(f"map of {frame.height} x {frame.width} cells at {frame.resolution:g} m received")

    def on_detections(self, robot: str, positions) -> None:
        with self._lock:
            if positions:
                self.log(f"{robot} found {len(positions)} target(s) at "
                         + ", ".join(f"({x:.2f}, {y:.2f})" for x, y in positions))
                self._pending_found += list(positions)

    def on_odom(self, robot: str, stamp: float, pose) -> None:
        with self._lock:
            if stamp <= self.last_tick:
                if self.controller is not None and self.ticks:
                    self.out.cmd(robot, *self.commands[robot])   # a repeated sample: the command went astray
                return
            self.poses[robot] = (stamp, tuple(pose))
            if self.controller is None or self.error is not None or any(
                    self.poses.get(r, (-math.inf,))[0] <= self.last_tick for r in self.robots):
                return
            try:
                self._tick(max(self.poses[r][0] for r in self.robots))
            except Exception as exc:         # raised again in the node's main thread
                self.error = exc

    def _tick(self, t: float) -> None:
        c = self.controller
        if self._pending_found:
            found, self._pending_found = self._pending_found, []
            c.report_found(found)
            self.out.found(t, list(c.found_positions))
        before = c.step
        commands = c.update(t, [self.poses[r][1] for r in self.robots])
        self.last_tick = t
        self.ticks += 1
        if c.step != before:
            self.out.step(c.step, t)
            self.out.known(t, c.episode.known, c.frame)
            for i, r in enumerate(self.robots):
                self.out.plan(r, c.waypoints(i))
        for r, (v, w) in zip(self.robots, commands):
            self.commands[r] = (v, w)
            self.out.cmd(r, v, w)

    def summary(self) -> dict:
        c = self.controller
        if c is None:
            return {"decisions": 0}
        return {"decisions": c.step + 1, "found": c.episode.found, "late_periods": c.late_periods,
                "late_snaps": c.late_snaps, "control_ticks": self.ticks, "policy": getattr(c.policy, "name", "")}


__all__ = ["TeamController", "TeamRuntime", "Publisher", "heading_code_of"]
