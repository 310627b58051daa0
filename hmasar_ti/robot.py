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

Optional keys for the physics check (`hmasar_ti.physics`, `evaluate.py --physics mujoco`; a profile
without them works everywhere else, and the physics check names the missing ones):

    mass_kg                        total mass of the base (kg)
    chassis_length_m               collision box along the heading (m)
    chassis_width_m                collision box across the heading (m)
    chassis_height_m               collision box height (m)
    chassis_offset_m               centre of the collision box behind the wheel axle (m; negative:
                                   ahead of it)
    caster_offset_m                contact point of the (frictionless) caster behind the axle (m)
    wheel_width_m                  width of a wheel (m)
    wheel_torque_max_nm            stall torque of a wheel motor (N m)

The run settings come from the config's `robot:` section (defaults in configs/default.yaml):
`cell_size_m`, `step_period_s`, `control_dt_s` and the switch `wait_for_leader`
(export.team_trajectories); `load_robot(name, overrides)` takes any of the keys above as overrides.
A missing or non-positive limit, an unknown key, a non-number or a switch that is not true or false
is a `RobotError` (a `ConfigError`) naming the file, the key and the value.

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

Tracking (robot_tracker.py)
---------------------------
`RobotTracker` keeps per-(env, agent) headings and accumulators on the simulator's device and
folds one env step into them with one kernel launch (`update(prev_pos, new_pos, done, episode)`);
`summarize_episodes` (through `RobotTracker.episode_summary`) gives the per-policy numbers over
finished episodes: share of feasible steps, mission time (sum over env steps of the slowest
agent's minimal step duration: the team waits for its slowest robot) against the time at the fixed
step period, turns, and the largest end-pose errors of the Euler replay.

The heading codes, the `limits` layout (L_*) and the accumulator channels (A_*, T_*) are those of
`kernels.unicycle`. The timed trajectories of the CSV export are `export.trajectory_rows`.
"""
from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import torch
import yaml

from .config import CONFIG_DIR, DEFAULT_CONFIG, ConfigError
from .kernels.unicycle import (HEADING_NAMES, L_ACC, L_ALPHA, L_CELL, L_DT, L_HALF, L_PERIOD, L_REPLAY, L_V,
                               L_V_CLAMP, L_W, L_W_CLAMP, L_WHEEL_CLAMP, MAX_REPLAY_TICKS, NUM_LIMITS)

ROBOTS_DIR = CONFIG_DIR / "robots"

PROFILE_KEYS = {
    "max_linear_velocity_mps": "max |v| of the base (m/s)",
    "max_angular_velocity_radps": "max |omega| of the base (rad/s)",
    "wheel_separation_m": "distance between the wheels (m)",
    "wheel_radius_m": "wheel radius (m)",
    "linear_acceleration_mps2": "linear acceleration limit (m/s^2)",
    "angular_acceleration_radps2": "angular acceleration limit (rad/s^2)",
}
OPTIONAL_KEYS = {"wheel_speed_max_mps": "max rim speed of a wheel (m/s)"}
PHYSICS_KEYS = {
    "mass_kg": "total mass of the base (kg)",
    "chassis_length_m": "collision box along the heading (m)",
    "chassis_width_m": "collision box across the heading (m)",
    "chassis_height_m": "collision box height (m)",
    "chassis_offset_m": "centre of the collision box behind the wheel axle (m, any sign)",
    "caster_offset_m": "caster contact point behind the wheel axle (m)",
    "wheel_width_m": "width of a wheel (m)",
    "wheel_torque_max_nm": "stall torque of a wheel motor (N m)",
}
SIGNED_KEYS = ("chassis_offset_m",)   # an offset may put the box ahead of the axle
RUN_KEYS = {
    "cell_size_m": "grid cell size (m)",
    "step_period_s": "seconds per env step",
    "control_dt_s": "control period of the replay (s)",
}
SWITCH_KEYS = {
    "wait_for_leader": "a robot entering the cell a teammate leaves in the same step drives once the teammate does",
}
TEXT_KEYS = ("name", "description")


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
    physics: tuple = ()     # (key, value) pairs of the PHYSICS_KEYS the profile gives
    wait_for_leader: bool = True   # SWITCH_KEYS; the team's timed plans (export.team_trajectories)

    def physics_value(self, key: str) -> float:
        """A PHYSICS_KEYS value; a RobotError naming the profile file where it is absent."""
        values = dict(self.physics)
        if key not in values:
            missing = [k for k in PHYSICS_KEYS if k not in values]
            raise RobotError(f"robot profile {self.source or self.name}: the physics check needs key {key!r} "
                             f"({PHYSICS_KEYS[key]}); missing: {', '.join(missing)}")
        return values[key]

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
        vec = [0.0] * NUM_LIMITS
        vec[L_V], vec[L_W] = self.v_limit, self.omega_limit
        vec[L_ACC], vec[L_ALPHA] = self.linear_acceleration_mps2, self.angular_acceleration_radps2
        vec[L_HALF], vec[L_CELL] = self.half_track, self.cell_size_m
        vec[L_PERIOD], vec[L_DT] = self.step_period_s, self.control_dt_s
        vec[L_V_CLAMP], vec[L_W_CLAMP] = self.max_linear_velocity_mps, self.max_angular_velocity_radps
        vec[L_WHEEL_CLAMP] = self.wheel_speed_max_mps
        vec[L_REPLAY] = 1.0 if replay else 0.0
        return vec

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
        raise RobotError(f"{where}: key {key!r} has value {value!r}; expected a finite number"
                         f"{' > 0' if positive else ''}")
    if positive and value <= 0:
        raise RobotError(f"{where}: key {key!r} has value {value!r}; expected a number > 0 "
                         f"({({**PROFILE_KEYS, **OPTIONAL_KEYS, **PHYSICS_KEYS, **RUN_KEYS}).get(key, key)})")
    return float(value)


def _run_defaults() -> dict:
    data = yaml.safe_load(DEFAULT_CONFIG.read_text()) or {}
    section = data.get("robot") or {}
    return {k: section[k] for k in (*RUN_KEYS, *SWITCH_KEYS) if k in section}


def _check_keys(where: str, data: Mapping, allowed: set) -> None:
    for key in data:
        if key not in allowed:
            near = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            extra = " (it belongs in the config's robot: section)" if key in RUN_KEYS or key in SWITCH_KEYS else ""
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
    _check_keys(where, data, set(PROFILE_KEYS) | set(OPTIONAL_KEYS) | set(PHYSICS_KEYS) | set(TEXT_KEYS))
    for key in PROFILE_KEYS:
        if key not in data or data[key] is None:
            raise RobotError(f"{where}: missing key {key!r} ({PROFILE_KEYS[key]}); every limit must be given")
    values: dict[str, Any] = {k: _number(where, k, data[k]) for k in PROFILE_KEYS}
    if "wheel_speed_max_mps" in data:
        values["wheel_speed_max_mps"] = _number(where, "wheel_speed_max_mps", data["wheel_speed_max_mps"])
    physics = tuple((k, _number(where, k, data[k], positive=k not in SIGNED_KEYS)) for k in PHYSICS_KEYS if k in data)
    run = _run_defaults()
    overrides = dict(overrides or {})
    _check_keys(f"robot overrides for {path.stem}", overrides,
                set(PROFILE_KEYS) | set(OPTIONAL_KEYS) | set(RUN_KEYS) | set(SWITCH_KEYS))
    for key, value in overrides.items():
        if key in SWITCH_KEYS:
            run[key] = value
            continue
        checked = _number(f"robot override for {path.stem}", key, value)
        (run if key in RUN_KEYS else values)[key] = checked
    for key in SWITCH_KEYS:
        if not isinstance(run.get(key, True), bool):
            raise RobotError(f"robot setting {key!r} ({SWITCH_KEYS[key]}) has value {run[key]!r}; expected true or false")
    for key in RUN_KEYS:
        if key not in run:
            raise RobotError(f"robot setting {key!r} ({RUN_KEYS[key]}) is missing from {DEFAULT_CONFIG} "
                             f"and was not given as an override")
        run[key] = _number(f"robot settings ({DEFAULT_CONFIG})", key, run[key])
    values.setdefault("wheel_speed_max_mps", values["max_linear_velocity_mps"])
    profile = RobotProfile(name=str(data.get("name") or path.stem), source=str(path), **values, **run,
                           physics=physics)
    ticks = math.ceil(profile.worst_step_s / profile.control_dt_s)
    if ticks > MAX_REPLAY_TICKS:
        raise RobotError(f"robot {profile.name}: control_dt_s={profile.control_dt_s!r} gives {ticks} control periods "
                         f"for the slowest step ({profile.worst_step_s:.3f} s); the replay allows at most "
                         f"{MAX_REPLAY_TICKS}: raise control_dt_s or lower cell_size_m")
    return profile


def robot_from_config(cfg: Mapping) -> RobotProfile:
    """The profile named by `cfg.robot.profile` with the config's cell size, step period and control period."""
    section = cfg["robot"]
    return load_robot(section["profile"], {k: section[k] for k in (*RUN_KEYS, *SWITCH_KEYS) if k in section})


def heading_code(heading: int | str) -> int:
    if isinstance(heading, str):
        if heading not in HEADING_NAMES:
            raise RobotError(f"initial heading {heading!r} is not one of {', '.join(HEADING_NAMES)}")
        return HEADING_NAMES[heading]
    if heading not in HEADING_NAMES.values():
        raise RobotError(f"initial heading {heading!r} is not a code 0..3 (east, north, west, south)")
    return int(heading)


# ---------------------------------------------------------------- tracker


__all__ = ["RobotError", "RobotProfile", "PHYSICS_KEYS", "load_robot", "robot_from_config", "available_robots", "heading_code",
           "ROBOTS_DIR"]
