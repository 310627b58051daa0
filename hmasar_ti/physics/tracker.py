"""Closed-loop pose tracking of a timed plan: a Kanayama controller and a wheel-speed ramp.

The plan is `export.trajectory_rows`: row j holds the reference pose (x_r, y_r, theta_r) at
t = j * dt and the reference command (v_r, omega_r) held over [t, t + dt). At each control period
the tracker reads the base pose (x, y, theta), takes the error in the robot frame

    e_x = cos(theta) dx + sin(theta) dy,   e_y = -sin(theta) dx + cos(theta) dy,
    e_th = wrap(theta_r - theta)

and commands (Kanayama et al., 1990, with a heading term that also acts when v_r = 0, since half
of a grid step is a turn in place where the original law has no heading feedback):

    v     = v_r cos(e_th) + k_x e_x
    omega = omega_r + v_r (k_y e_y + k_th sin(e_th)) + k_w sin(e_th)

then clamps |v| and |omega| to the profile's limits and turns (v, omega) into rim speeds
v -+ omega L/2, scaled down together (keeping the curvature) where one exceeds
wheel_speed_max_mps. The rim speeds then go through the wheel ramp:

    "profile"  |d rim speed / dt| <= linear_acceleration_mps2, updated every control period
    "gazebo"   the TurtleBot3 Gazebo plugin (gazebo_ros_diff_drive): 1.0 m/s^2, updated at 30 Hz
               and held in between
    "none"     no ramp (the servo's torque limit is the only bound)

and the wheel velocity actuators get rim speed / wheel radius (rad/s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..robot import RobotProfile

RAMPS = {
    "profile": None,             # rate and acceleration from the profile (see `WheelRamp.for_profile`)
    "gazebo": (30.0, 1.0),       # TurtleBot3 Gazebo plugin: updateRate 30 Hz, wheelAcceleration 1.0 m/s^2
    "none": (0.0, math.inf),
}


@dataclass(frozen=True)
class Gains:
    """Kanayama gains: k_x (1/s), k_y (1/m^2), k_th (1/m), and the stationary heading gain k_w (1/s)."""
    k_x: float = 4.0
    k_y: float = 200.0
    k_th: float = 28.0
    k_w: float = 6.0


def check_ramp(ramp: str) -> str:
    if ramp not in RAMPS:
        from . import PhysicsError
        raise PhysicsError(f"wheel ramp {ramp!r} is not one of {', '.join(RAMPS)}")
    return ramp


def wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


class WheelRamp:
    """Rate-limited rim speeds (m/s) of one robot's two wheels."""

    def __init__(self, accel_mps2: float, update_hz: float):
        self.accel = accel_mps2
        self.period = 1.0 / update_hz if update_hz > 0 else 0.0
        self.left = self.right = 0.0
        self.since = math.inf   # seconds since the last update: the first call updates

    @classmethod
    def for_profile(cls, profile: RobotProfile, ramp: str) -> "WheelRamp":
        check_ramp(ramp)
        if ramp == "profile":
            return cls(profile.linear_acceleration_mps2, 1.0 / profile.control_dt_s)
        hz, acc = RAMPS[ramp]
        return cls(acc, hz)

    def __call__(self, left: float, right: float, dt: float) -> tuple[float, float]:
        """The held rim speeds after `dt` seconds with targets (left, right)."""
        self.since += dt
        if self.period == 0.0 or self.since >= self.period - 1e-9:
            step = self.accel * (self.since if math.isfinite(self.since) and self.period else dt)
            self.left += min(max(left - self.left, -step), step)
            self.right += min(max(right - self.right, -step), step)
            self.since = 0.0
        return self.left, self.right


class PoseTracker:
    """The Kanayama law and limits of one robot; `command` gives the wheel rim speeds' targets."""

    def __init__(self, profile: RobotProfile, gains: Gains = Gains()):
        self.p = profile
        self.g = gains

    def command(self, pose: tuple[float, float, float], ref: tuple) -> tuple[float, float]:
        """(left, right) rim speed targets (m/s) for base pose (x, y, theta) and plan row
        ref = (t, x_r, y_r, theta_r, v_r, omega_r)."""
        x, y, th = pose
        _, xr, yr, thr, vr, wr = ref
        c, s = math.cos(th), math.sin(th)
        dx, dy = xr - x, yr - y
        ex, ey = c * dx + s * dy, -s * dx + c * dy
        eth = wrap(thr - th)
        g, p = self.g, self.p
        v = vr * math.cos(eth) + g.k_x * ex
        w = wr + vr * (g.k_y * ey + g.k_th * math.sin(eth)) + g.k_w * math.sin(eth)
        v = min(max(v, -p.max_linear_velocity_mps), p.max_linear_velocity_mps)
        w = min(max(w, -p.max_angular_velocity_radps), p.max_angular_velocity_radps)
        half = p.half_track
        left, right = v - w * half, v + w * half
        peak = max(abs(left), abs(right))
        if peak > p.wheel_speed_max_mps:
            scale = p.wheel_speed_max_mps / peak
            left, right = left * scale, right * scale
        return left, right


__all__ = ["Gains", "PoseTracker", "WheelRamp", "RAMPS", "check_ramp", "wrap"]
