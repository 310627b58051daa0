"""Robot profiles and robot-level feasibility tracking of grid policies (differential-drive bases).

The paper runs HMA-SAR on TurtleBots; here every grid move of a policy is turned into unicycle
commands (v, omega) by `kernels.unicycle` and checked against the limits of a robot profile.

Profiles
--------
`configs/robots/NAME.yaml` holds the physical limits of one base:

    max_linear_velocity_mps        max |v| (m/s)
    max_angular_velocity_radps     max |omega| (rad/s)
    wheel_separation_m             L, distance between the wheels (m)
    wheel_radius_m                 wheel radius (m), for the wheel speeds in rad/s and rpm
    linear_acceleration_mps2       |dv/dt| limit (m/s^2)
    angular_acceleration_radps2    |domega/dt| limit (rad/s^2)
    wheel_speed_max_mps            optional: max rim speed of a wheel (m/s); default
                                   max_linear_velocity_mps (a TurtleBot3's max v *is* its wheels'
                                   top rim speed)

The run settings come from the config's `robot:` section (defaults in configs/default.yaml):
`cell_size_m`, `step_period_s`, `control_dt_s`; `load_robot(name, overrides)` takes any of the keys
above as overrides. A missing or non-positive limit, an unknown key or a non-number is a
`RobotError` (a `ConfigError`) naming the file, the key and the value.

Effective limits. The wheel-speed limit |v| + |omega| * L/2 <= v_wheel_max holds with the v and
omega limits. The robots move either straight or in place, so the planning limits are

    v_limit     = min(max_v, v_wheel_max)
    omega_limit = min(max_omega, v_wheel_max / (L/2))

For the shipped profiles (v_wheel_max = max_v):

    turtlebot3_burger     v: 0.22 m/s (max_v, equal to the wheel limit)
                          omega: wheel-limited, 0.22 / 0.080 = 2.75 rad/s < 2.84 rad/s (2.84 rad/s
                          would need 2.84 * 0.08 = 0.2272 m/s at each wheel); 2.75 rad/s is also
                          the max_rot_vel of the TurtleBot3 Burger navigation (DWA) parameters
    turtlebot3_waffle_pi  v: 0.26 m/s (max_v, equal to the wheel limit)
                          omega: wheel-limited, 0.26 / 0.1435 = 1.8118 rad/s < 1.82 rad/s (1.82 rad/s
                          would need 0.2612 m/s at each wheel)

Minimal step durations at 0.25 m cells (both robots: 2.5 m/s^2, 3.2 rad/s^2):

    Burger     straight 1.2244 s (0.25/0.22 + 0.22/2.5); 90 deg turn 1.4012 s (triangular, peak
               2.242 rad/s: the limit is not reached); 180 deg turn 2.0018 s (pi/2.75 + 2.75/3.2);
               slowest step (180 deg + cell) 3.2261 s
    Waffle Pi  straight 1.0655 s; 90 deg turn 1.4332 s; 180 deg turn 2.3001 s (both trapezoidal at
               1.8118 rad/s); slowest step 3.3656 s

Tracking
--------
`RobotTracker` keeps per-(env, agent) headings and accumulators on the simulator's device and
folds one env step into them with one kernel launch (`update(prev_pos, new_pos, done)`);
`summary()` gives the per-policy numbers: share of feasible steps, mission time (sum over env
steps of the slowest agent's minimal step duration: the team waits for its slowest robot) against
the time at the fixed step period, turns, and the largest end-pose errors of the Euler replay.

`trajectory_rows(positions, map_size, profile)` is the plain-Python export of one agent's timed
trajectory (t, x, y, theta, v, omega) at the control period, in the ROS map frame (origin at the
grid's lower-left corner; cell (row, col) has centre ((col + .5) c, (H - 1 - row + .5) c)).
"""
from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
import yaml

from .config import CONFIG_DIR, DEFAULT_CONFIG, ConfigError

ROBOTS_DIR = CONFIG_DIR / "robots"

# heading codes and limits layout of kernels.unicycle (kept here too so that importing this module
# does not import Taichi; tests check that both agree)
HEADING_NAMES = {"east": 0, "north": 1, "west": 2, "south": 3}
NUM_LIMITS = 12
MAX_REPLAY_TICKS = 4096

PROFILE_KEYS = {
    "max_linear_velocity_mps": "max |v| of the base (m/s)",
    "max_angular_velocity_radps": "max |omega| of the base (rad/s)",
    "wheel_separation_m": "distance between the wheels (m)",
    "wheel_radius_m": "wheel radius (m)",
    "linear_acceleration_mps2": "linear acceleration limit (m/s^2)",
    "angular_acceleration_radps2": "angular acceleration limit (rad/s^2)",
}
OPTIONAL_KEYS = {"wheel_speed_max_mps": "max rim speed of a wheel (m/s)"}
RUN_KEYS = {
    "cell_size_m": "grid cell size (m)",
    "step_period_s": "seconds per env step",
    "control_dt_s": "control period of the replay (s)",
}
TEXT_KEYS = ("name", "description")

TRAJECTORY_COLUMNS = ("t", "x", "y", "theta", "v", "omega")


class RobotError(ConfigError):
    """A robot profile or robot setting is missing, unknown or out of range."""


@dataclass(frozen=True)
class RobotProfile:
    name: str
    max_linear_velocity_mps: float
    max_angular_velocity_radps: float
    wheel_separation_m: float
    wheel_radius_m: float
    linear_acceleration_mps2: float
    angular_acceleration_radps2: float
    wheel_speed_max_mps: float
    cell_size_m: float
    step_period_s: float
    control_dt_s: float
    source: str = ""

    # ------------------------------------------------------------ effective limits
    @property
    def half_track(self) -> float:
        return 0.5 * self.wheel_separation_m

    @property
    def v_limit(self) -> float:
        return min(self.max_linear_velocity_mps, self.wheel_speed_max_mps)

    @property
    def omega_limit(self) -> float:
        return min(self.max_angular_velocity_radps, self.wheel_speed_max_mps / self.half_track)

    def binding(self) -> dict[str, str]:
        """Which limit binds v and omega: 'max_v' / 'max_omega' or 'wheel' (strictly smaller)."""
        v = "wheel" if self.wheel_speed_max_mps < self.max_linear_velocity_mps else "max_v"
        w = "wheel" if self.wheel_speed_max_mps / self.half_track < self.max_angular_velocity_radps else "max_omega"
        return {"v": v, "omega": w}

    # ------------------------------------------------------------ analytic durations
    @staticmethod
    def segment(distance: float, vmax: float, accel: float) -> tuple[float, float]:
        """(minimal time, peak velocity) of a rest-to-rest move over `distance`."""
        if distance <= 0.0:
            return 0.0, 0.0
        if distance * accel >= vmax * vmax:
            return distance / vmax + vmax / accel, vmax
        return 2.0 * math.sqrt(distance / accel), math.sqrt(distance * accel)

    def straight_time(self) -> float:
        return self.segment(self.cell_size_m, self.v_limit, self.linear_acceleration_mps2)[0]

    def turn_time(self, quarter_turns: int) -> float:
        return self.segment(abs(quarter_turns) * math.pi / 2, self.omega_limit, self.angular_acceleration_radps2)[0]

    def step_time(self, quarter_turns: int, moved: bool = True) -> float:
        return (self.turn_time(quarter_turns) + self.straight_time()) if moved else 0.0

    @property
    def worst_step_s(self) -> float:
        """The slowest grid step: a 180 degree turn and one cell."""
        return self.step_time(2)

    # ------------------------------------------------------------ kernel limits
    def limits_vector(self, replay: bool = True) -> list[float]:
        """The `limits` vector of kernels.unicycle (layout L_*)."""
        return [self.v_limit, self.omega_limit, self.linear_acceleration_mps2, self.angular_acceleration_radps2,
                self.half_track, self.cell_size_m, self.step_period_s, self.control_dt_s,
                self.max_linear_velocity_mps, self.max_angular_velocity_radps, self.wheel_speed_max_mps,
                1.0 if replay else 0.0]

    def limits_tensor(self, device: str | torch.device = "cpu", replay: bool = True) -> torch.Tensor:
        return torch.tensor(self.limits_vector(replay), dtype=torch.float32, device=device)

    def describe(self) -> str:
        b = self.binding()
        return (f"{self.name}: v <= {self.v_limit:.4g} m/s ({b['v']}), omega <= {self.omega_limit:.4g} rad/s "
                f"({b['omega']}), straight cell {self.straight_time():.4f} s, 90 deg {self.turn_time(1):.4f} s, "
                f"180 deg {self.turn_time(2):.4f} s, slowest step {self.worst_step_s:.4f} s, "
                f"period {self.step_period_s:g} s")


# ---------------------------------------------------------------- loading
def available_robots() -> list[str]:
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.yaml"))


def _resolve(name_or_path: str | os.PathLike) -> Path:
    text = str(name_or_path)
    path = Path(text)
    if path.suffix in (".yaml", ".yml") or os.sep in text or "/" in text:
        if not path.is_file():
            raise RobotError(f"robot profile file {path} does not exist")
        return path
    path = ROBOTS_DIR / f"{text}.yaml"
    if not path.is_file():
        names = available_robots()
        near = difflib.get_close_matches(text, names, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise RobotError(f"unknown robot profile {text!r}: no file {path} (available: {', '.join(names)}){hint}")
    return path


def _number(where: str, key: str, value: Any, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise RobotError(f"{where}: key {key!r} has value {value!r}; expected a finite number > 0")
    if positive and value <= 0:
        raise RobotError(f"{where}: key {key!r} has value {value!r}; expected a number > 0 "
                         f"({({**PROFILE_KEYS, **OPTIONAL_KEYS, **RUN_KEYS}).get(key, key)})")
    return float(value)


def _run_defaults() -> dict:
    data = yaml.safe_load(DEFAULT_CONFIG.read_text()) or {}
    section = data.get("robot") or {}
    return {k: section[k] for k in RUN_KEYS if k in section}


def _check_keys(where: str, data: Mapping, allowed: set) -> None:
    for key in data:
        if key not in allowed:
            near = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            extra = " (it belongs in the config's robot: section)" if key in RUN_KEYS else ""
            raise RobotError(f"{where}: unknown key {key!r}{extra}{hint}")


def load_robot(name_or_path: str | os.PathLike = "turtlebot3_burger",
               overrides: Mapping[str, Any] | None = None) -> RobotProfile:
    """Load `configs/robots/NAME.yaml` (or a profile file), then apply `overrides` (profile or run keys)."""
    path = _resolve(name_or_path)
    where = f"robot profile {path}"
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RobotError(f"{where} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise RobotError(f"{where} must hold a mapping of keys, got {type(data).__name__}")
    _check_keys(where, data, set(PROFILE_KEYS) | set(OPTIONAL_KEYS) | set(TEXT_KEYS))
    for key in PROFILE_KEYS:
        if key not in data or data[key] is None:
            raise RobotError(f"{where}: missing key {key!r} ({PROFILE_KEYS[key]}); every limit must be given")
    values: dict[str, Any] = {k: _number(where, k, data[k]) for k in PROFILE_KEYS}
    if "wheel_speed_max_mps" in data:
        values["wheel_speed_max_mps"] = _number(where, "wheel_speed_max_mps", data["wheel_speed_max_mps"])
    run = _run_defaults()
    overrides = dict(overrides or {})
    _check_keys(f"robot overrides for {path.stem}", overrides, set(PROFILE_KEYS) | set(OPTIONAL_KEYS) | set(RUN_KEYS))
    for key, value in overrides.items():
        checked = _number(f"robot override for {path.stem}", key, value)
        (run if key in RUN_KEYS else values)[key] = checked
    for key in RUN_KEYS:
        if key not in run:
            raise RobotError(f"robot setting {key!r} ({RUN_KEYS[key]}) is missing from {DEFAULT_CONFIG} "
                             f"and was not given as an override")
        run[key] = _number(f"robot settings ({DEFAULT_CONFIG})", key, run[key])
    values.setdefault("wheel_speed_max_mps", values["max_linear_velocity_mps"])
    profile = RobotProfile(name=str(data.get("name") or path.stem), source=str(path), **values, **run)
    ticks = math.ceil(profile.worst_step_s / profile.control_dt_s)
    if ticks > MAX_REPLAY_TICKS:
        raise RobotError(f"robot {profile.name}: control_dt_s={profile.control_dt_s!r} gives {ticks} control periods "
                         f"for the slowest step ({profile.worst_step_s:.3f} s); the replay allows at most "
                         f"{MAX_REPLAY_TICKS}: raise control_dt_s or lower cell_size_m")
    return profile


def robot_from_config(cfg: Mapping) -> RobotProfile:
    """The profile named by `cfg.robot.profile` with the config's cell size, step period and control period."""
    section = cfg["robot"]
    return load_robot(section["profile"], {k: section[k] for k in RUN_KEYS})


def heading_code(heading: int | str) -> int:
    if isinstance(heading, str):
        if heading not in HEADING_NAMES:
            raise RobotError(f"initial heading {heading!r} is not one of {', '.join(HEADING_NAMES)}")
        return HEADING_NAMES[heading]
    if heading not in (0, 1, 2, 3):
        raise RobotError(f"initial heading {heading!r} is not a code 0..3 (east, north, west, south)")
    return int(heading)


# ---------------------------------------------------------------- tracker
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
    episodes were spread over environments.
    """

    def __init__(self, profile: RobotProfile, num_envs: int, num_agents: int,
                 device: str | torch.device = "cpu", initial_heading: int | str = "north", replay: bool = True,
                 num_episodes: int = 0):
        from .kernels import unicycle as U  # Taichi must be initialised first (runtime.init_taichi)

        self._U = U
        self.profile = profile
        self.device = torch.device(device)
        self.num_envs, self.num_agents = int(num_envs), int(num_agents)
        self.initial_heading = heading_code(initial_heading)
        self.limits = profile.limits_tensor(self.device, replay)
        E, N = self.num_envs, self.num_agents
        self.heading = torch.full((E, N), self.initial_heading, dtype=torch.int32, device=self.device)
        self.out = torch.zeros((E, N, U.NUM_OUT), dtype=torch.float32, device=self.device)
        self.acc = torch.zeros((E, N, 2 * U.NUM_ACC), dtype=torch.float64, device=self.device)
        self.team = torch.zeros((E, 2 * U.NUM_TEAM), dtype=torch.float64, device=self.device)
        self._no_done = torch.zeros(E, dtype=torch.uint8, device=self.device)
        self.num_episodes = P = max(0, int(num_episodes))
        self.ep_acc = torch.zeros((max(P, 1), N, U.NUM_ACC), dtype=torch.float64, device=self.device)
        self.ep_team = torch.zeros((max(P, 1), U.NUM_TEAM), dtype=torch.float64, device=self.device)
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
            ep = self._U._i32(episode)
        self._U.unicycle_track_kernel(self._U._i32(prev_pos), self._U._i32(new_pos), self.heading, done_u8,
                                      self.limits, self.out, self.acc, self.team, ep, self.ep_acc, self.ep_team,
                                      self.initial_heading)
        return self.out

    def episode_summary(self, count: int | None = None) -> dict:
        """Per-policy numbers over the recorded episodes 0..count-1 (default: all P), as `episode_rows`
        and `summarize_episodes` give them; raises RobotError when one of them has not finished."""
        count = self.num_episodes if count is None else int(count)
        if not 0 < count <= self.num_episodes:
            raise RobotError(f"episode_summary: count {count} is not in 1..{self.num_episodes} (the recorded episodes)")
        acc = self.ep_acc[:count].detach().cpu().numpy()
        team = self.ep_team[:count].detach().cpu().numpy()
        missing = np.flatnonzero(team[:, self._U.T_EPISODES] == 0)
        if len(missing):
            raise RobotError(f"episode_summary: episodes {missing[:5].tolist()} have not finished")
        return summarize_episodes(acc, team, self.profile)

    def summary(self) -> dict:
        """Per-policy numbers over completed episodes (or the running ones when none has ended yet)."""
        U = self._U
        acc = self.acc.detach().cpu().numpy()
        team = self.team.detach().cpu().numpy()
        cur, tot = acc[..., :U.NUM_ACC], acc[..., U.NUM_ACC:]
        tcur, ttot = team[:, :U.NUM_TEAM], team[:, U.NUM_TEAM:]
        sums = cur.sum(axis=(0, 1)) + tot.sum(axis=(0, 1))
        maxes = np.maximum(cur.max(axis=(0, 1)), tot.max(axis=(0, 1))) if acc.size else np.zeros(U.NUM_ACC)
        tsum = tcur.sum(axis=0) + ttot.sum(axis=0)

        def share(num: float, den: float) -> float | None:
            return float(num / den) if den > 0 else None

        episodes = float(ttot[:, U.T_EPISODES].sum())
        partial = episodes == 0
        if partial:
            count = float((tcur[:, U.T_STEPS] > 0).sum())
            ep_team, ep_agent = tcur.sum(axis=0), cur.sum(axis=(0, 1))
        else:
            count = episodes
            ep_team, ep_agent = ttot.sum(axis=0), tot.sum(axis=(0, 1))
        per_ep = (lambda x: float(x / count)) if count > 0 else (lambda x: None)
        steps_per_ep = per_ep(ep_team[U.T_STEPS])
        p = self.profile
        return {
            "robot": p.name,
            "step_period_s": p.step_period_s,
            "agent_steps": int(sums[U.A_STEPS]),
            "feasible_share": share(sums[U.A_FEASIBLE], sums[U.A_STEPS]),
            "feasible_share_moves": share(sums[U.A_FEASIBLE_MOVES], sums[U.A_MOVES]),
            "team_feasible_share": share(tsum[U.T_FEASIBLE], tsum[U.T_STEPS]),
            "episodes": int(episodes),
            "partial": partial,
            "steps_per_episode": steps_per_ep,
            "mission_time_s": per_ep(ep_team[U.T_TIME]),
            "mission_time_fixed_s": None if steps_per_ep is None else steps_per_ep * p.step_period_s,
            "agent_busy_time_s": None if count == 0 else float(ep_agent[U.A_DURATION] / (count * self.num_agents)),
            "turns_per_episode": per_ep(ep_agent[U.A_TURNS]),
            "u_turns_per_episode": per_ep(ep_agent[U.A_UTURNS]),
            "turns": int(sums[U.A_TURNS]),
            "slowest_step_s": float(max(tcur[:, U.T_MAX_STEP].max(initial=0.0), ttot[:, U.T_MAX_STEP].max(initial=0.0))),
            "max_wheel_mps": float(maxes[U.A_MAX_WHEEL]),
            "max_wheel_rpm": float(maxes[U.A_MAX_WHEEL] / p.wheel_radius_m * 60.0 / (2.0 * math.pi)),
            "max_pos_err_m": float(maxes[U.A_MAX_POS_ERR]),
            "max_heading_err_rad": float(maxes[U.A_MAX_HEAD_ERR]),
            "jumps": int(sums[U.A_JUMPS]),
        }


# per-episode layouts of kernels.unicycle (A_* agent channels, T_* team channels), for summarize_episodes
_A = dict(steps=0, feasible=1, moves=2, feasible_moves=3, duration=4, turns=5, uturns=6, jumps=7, pos_err=8,
          head_err=9, wheel=10)
_T = dict(steps=0, feasible=1, time=2, max_step=3, episodes=4)


def summarize_episodes(ep_acc: np.ndarray, ep_team: np.ndarray, profile: RobotProfile) -> dict:
    """Per-policy robot numbers from per-episode rows: ep_acc (P, N, NUM_ACC), ep_team (P, NUM_TEAM).

    Keys: feasible_share (feasible agent steps / agent steps, stays included: a stay always fits),
    feasible_share_moves (the same over one-cell moves), team_feasible_share (env steps in which every
    agent's step fits), mission_time_s (mean over episodes of the sum over env steps of the slowest
    agent's minimal step duration: the team waits for its slowest robot), mission_time_period_s (mean
    steps * step period), turns (mean turns per episode, all agents; a 180 degree turn counts once),
    u_turns, moves (mean one-cell moves per episode, all agents), max_pose_error_m and
    max_heading_error_rad (largest end-pose errors of the Euler replay), max_wheel_mps, slowest_step_s,
    and the per-episode lists episode_mission_time_s and episode_turns.
    """
    acc = np.asarray(ep_acc, dtype=np.float64)
    team = np.asarray(ep_team, dtype=np.float64)
    count = len(team)
    p = profile
    if count == 0:
        raise RobotError("summarize_episodes: no episode")
    agent_sum = acc.sum(axis=1)                       # (P, NUM_ACC) over agents
    steps = float(agent_sum[:, _A["steps"]].sum())
    moves = float(agent_sum[:, _A["moves"]].sum())
    team_steps = float(team[:, _T["steps"]].sum())

    def share(num: float, den: float) -> float | None:
        return float(num / den) if den > 0 else None

    return {
        "robot": p.name,
        "step_period_s": p.step_period_s,
        "cell_size_m": p.cell_size_m,
        "episodes": count,
        "agent_steps": int(steps),
        "feasible_share": share(float(agent_sum[:, _A["feasible"]].sum()), steps),
        "feasible_share_moves": share(float(agent_sum[:, _A["feasible_moves"]].sum()), moves),
        "team_feasible_share": share(float(team[:, _T["feasible"]].sum()), team_steps),
        "mission_time_s": float(team[:, _T["time"]].mean()),
        "mission_time_period_s": float(team[:, _T["steps"]].mean() * p.step_period_s),
        "turns": float(agent_sum[:, _A["turns"]].mean()),
        "u_turns": float(agent_sum[:, _A["uturns"]].mean()),
        "moves": float(agent_sum[:, _A["moves"]].mean()),
        "max_pose_error_m": float(acc[..., _A["pos_err"]].max()),
        "max_heading_error_rad": float(acc[..., _A["head_err"]].max()),
        "max_wheel_mps": float(acc[..., _A["wheel"]].max()),
        "slowest_step_s": float(team[:, _T["max_step"]].max()),
        "jumps": int(agent_sum[:, _A["jumps"]].sum()),
        "episode_mission_time_s": [round(float(x), 6) for x in team[:, _T["time"]]],
        "episode_turns": [int(x) for x in agent_sum[:, _A["turns"]]],
    }


# ---------------------------------------------------------------- export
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
                    timing: str = "period") -> np.ndarray:
    """Timed trajectory of one agent for CSV export: an (M, 6) float64 array of TRAJECTORY_COLUMNS.

    positions: (T, 2) integer (row, col) cells, one per env step. Each step is replayed as in the
    kernel (rotate, then one cell; commands at the middle of each control period, clamped, Euler
    integrated from the step's start cell centre and heading). Row j is the pose at t = j * dt and the
    command held over [t, t + dt). timing='period': every step takes max(its periods, step_period /
    dt rounded) periods (the robot idles until the next tick); 'minimal': steps back to back, stays
    take no time. The last row is the final pose with zero command.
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


__all__ = ["RobotError", "RobotProfile", "RobotTracker", "load_robot", "robot_from_config", "available_robots",
           "summarize_episodes", "trajectory_rows", "cell_centre", "heading_code", "TRAJECTORY_COLUMNS", "ROBOTS_DIR"]
