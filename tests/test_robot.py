"""Robot profiles: shipped values, which limit binds, settings from the config, and clear errors."""
from __future__ import annotations

import math

import pytest

from hmasar_ti import robot as R
from hmasar_ti.config import ConfigError, load_config
from hmasar_ti.robot import RobotError, load_robot, robot_from_config

BURGER = dict(max_linear_velocity_mps=0.22, max_angular_velocity_radps=2.84, wheel_separation_m=0.160,
              wheel_radius_m=0.033, linear_acceleration_mps2=2.5, angular_acceleration_radps2=3.2)


def write_profile(tmp_path, text: str):
    path = tmp_path / "bot.yaml"
    path.write_text(text)
    return path


def profile_text(**changes) -> str:
    values = {**BURGER, **changes}
    return "".join(f"{k}: {v}\n" for k, v in values.items() if v is not ...)


def test_shipped_profiles_and_binding_limits():
    assert {"turtlebot3_burger", "turtlebot3_waffle_pi"} <= set(R.available_robots())
    b = load_robot("turtlebot3_burger")
    assert (b.max_linear_velocity_mps, b.max_angular_velocity_radps, b.wheel_separation_m) == (0.22, 2.84, 0.160)
    assert (b.wheel_radius_m, b.linear_acceleration_mps2, b.angular_acceleration_radps2) == (0.033, 2.5, 3.2)
    assert b.wheel_speed_max_mps == 0.22
    # Burger: 2.84 rad/s in place needs 2.84 * 0.08 = 0.2272 m/s > 0.22 m/s at each wheel: the wheels bind
    assert 2.84 * 0.08 > 0.22
    assert b.binding() == {"v": "max_v", "omega": "wheel"}
    assert b.v_limit == 0.22 and b.omega_limit == pytest.approx(2.75)
    w = load_robot("turtlebot3_waffle_pi")
    assert (w.max_linear_velocity_mps, w.max_angular_velocity_radps, w.wheel_separation_m) == (0.26, 1.82, 0.287)
    # Waffle Pi: 1.82 * 0.1435 = 0.2612 m/s > 0.26 m/s: the wheels bind too, barely (1.8118 rad/s)
    assert w.binding() == {"v": "max_v", "omega": "wheel"}
    assert w.omega_limit == pytest.approx(0.26 / 0.1435) and w.omega_limit == pytest.approx(1.8118, abs=1e-4)
    assert "wheel" in b.describe()


def test_analytic_step_durations():
    b = load_robot("turtlebot3_burger")
    assert b.straight_time() == pytest.approx(0.25 / 0.22 + 0.22 / 2.5) == pytest.approx(1.2244, abs=1e-4)
    assert b.turn_time(1) == pytest.approx(2 * math.sqrt(math.pi / 2 / 3.2))           # triangular
    assert b.turn_time(2) == pytest.approx(math.pi / 2.75 + 2.75 / 3.2)                # trapezoid, wheel-limited
    assert b.worst_step_s == pytest.approx(3.2261, abs=1e-4)
    w = load_robot("turtlebot3_waffle_pi")
    assert w.worst_step_s == pytest.approx(3.3656, abs=1e-4)
    # the default step period fits the slowest step of both shipped robots
    period = load_config().robot.step_period_s
    assert b.step_period_s == period and max(b.worst_step_s, w.worst_step_s) <= period


def test_settings_from_config_and_overrides():
    cfg = load_config(None, ["robot.profile=turtlebot3_waffle_pi", "robot.cell_size_m=0.5", "robot.step_period_s=4"])
    p = robot_from_config(cfg)
    assert p.name == "turtlebot3_waffle_pi" and p.cell_size_m == 0.5 and p.step_period_s == 4.0
    assert p.control_dt_s == 0.01
    vec = p.limits_vector()
    assert len(vec) == R.NUM_LIMITS and vec[0] == 0.26 and vec[5] == 0.5
    slow = load_robot("turtlebot3_burger", {"wheel_speed_max_mps": 0.2})
    assert slow.binding() == {"v": "wheel", "omega": "wheel"} and slow.v_limit == 0.2
    assert slow.omega_limit == pytest.approx(2.5)


def test_profile_file_path(tmp_path):
    p = load_robot(write_profile(tmp_path, profile_text(name="my_bot")))
    assert p.name == "my_bot" and p.source.endswith("bot.yaml")


def test_missing_limit_is_an_error(tmp_path):
    path = write_profile(tmp_path, profile_text(max_angular_velocity_radps=...))
    with pytest.raises(RobotError, match=r"bot\.yaml: missing key 'max_angular_velocity_radps'"):
        load_robot(path)
    path = write_profile(tmp_path, profile_text(linear_acceleration_mps2=""))   # "key:" with no value
    with pytest.raises(RobotError, match="missing key 'linear_acceleration_mps2'"):
        load_robot(path)


@pytest.mark.parametrize("key,value", [("max_linear_velocity_mps", 0), ("wheel_separation_m", -0.16),
                                       ("angular_acceleration_radps2", -3.2), ("wheel_speed_max_mps", 0.0)])
def test_non_positive_limit_is_an_error(tmp_path, key, value):
    path = write_profile(tmp_path, profile_text(**{key: value}))
    with pytest.raises(RobotError) as info:
        load_robot(path)
    msg = str(info.value)
    assert str(path) in msg and f"'{key}'" in msg and f"value {value!r}" in msg and "> 0" in msg


def test_other_profile_errors(tmp_path):
    with pytest.raises(RobotError, match="expected a finite number"):
        load_robot(write_profile(tmp_path, profile_text(max_linear_velocity_mps="fast")))
    with pytest.raises(RobotError, match="expected a finite number"):
        load_robot(write_profile(tmp_path, profile_text(max_linear_velocity_mps="true")))
    with pytest.raises(RobotError, match=r"unknown key 'max_linear_velocity'.*did you mean 'max_linear_velocity_mps'"):
        load_robot(write_profile(tmp_path, profile_text() + "max_linear_velocity: 1\n"))
    with pytest.raises(RobotError, match=r"unknown key 'step_period_s' \(it belongs in the config's robot: section\)"):
        load_robot(write_profile(tmp_path, profile_text() + "step_period_s: 2\n"))
    with pytest.raises(RobotError, match=r"unknown robot profile 'turtlebot3_burgr'.*did you mean 'turtlebot3_burger'"):
        load_robot("turtlebot3_burgr")
    with pytest.raises(RobotError, match="does not exist"):
        load_robot(tmp_path / "none.yaml")
    with pytest.raises(RobotError, match=r"override.*'step_period_s' has value -1"):
        load_robot("turtlebot3_burger", {"step_period_s": -1})
    with pytest.raises(RobotError, match=r"unknown key 'period'"):
        load_robot("turtlebot3_burger", {"period": 1.0})
    with pytest.raises(RobotError, match=r"control_dt_s=0\.0001 gives 32262 control periods"):
        load_robot("turtlebot3_burger", {"control_dt_s": 0.0001})
    with pytest.raises(RobotError, match="initial heading 'up'"):
        R.heading_code("up")
    with pytest.raises(RobotError, match=r"'wait_for_leader' .* has value 'yes'; expected true or false"):
        load_robot("turtlebot3_burger", {"wait_for_leader": "yes"})
    with pytest.raises(RobotError, match=r"unknown key 'wait_for_leader' \(it belongs in the config's robot: section\)"):
        load_robot(write_profile(tmp_path, profile_text() + "wait_for_leader: true\n"))
    assert issubclass(RobotError, ConfigError)


def test_config_validators():
    with pytest.raises(ConfigError, match=r"'robot.cell_size_m' has value 0.0.*expected a number > 0"):
        load_config(None, ["robot.cell_size_m=0"])
    with pytest.raises(ConfigError, match=r"'robot.control_dt_s' has value 2.0"):
        load_config(None, ["robot.control_dt_s=2"])
    with pytest.raises(ConfigError, match="robot.profile"):
        load_config(None, ["robot.profile="])


def test_limits_vector_and_headings_follow_the_kernel():
    from hmasar_ti.kernels import unicycle as U
    assert [U.ACTION_TO_HEADING[a] for a in range(4)] == [1, 3, 2, 0]
    assert [R.heading_code(h) for h in ("east", "north", "west", "south")] == \
        [U.HEADING_EAST, U.HEADING_NORTH, U.HEADING_WEST, U.HEADING_SOUTH]
    b = load_robot("turtlebot3_burger")
    vec = b.limits_vector(replay=False)
    assert len(vec) == U.NUM_LIMITS
    assert vec[U.L_V] == b.v_limit and vec[U.L_W] == b.omega_limit and vec[U.L_HALF] == 0.08
    assert (vec[U.L_ACC], vec[U.L_ALPHA], vec[U.L_CELL]) == (2.5, 3.2, 0.25)
    assert (vec[U.L_PERIOD], vec[U.L_DT]) == (b.step_period_s, b.control_dt_s)
    assert vec[U.L_V_CLAMP] == 0.22 and vec[U.L_W_CLAMP] == 2.84 and vec[U.L_WHEEL_CLAMP] == 0.22
    assert vec[U.L_REPLAY] == 0.0 and b.limits_vector()[U.L_REPLAY] == 1.0
