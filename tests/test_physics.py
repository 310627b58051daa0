"""The physics check (hmasar_ti/physics): the MuJoCo world, the pose tracker against the unicycle's
analytic motion, wall contacts, the clearance geometry, and the errors for bad input."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import grid

from hmasar_ti.export import cell_centre, leader_waits, team_trajectories, trajectory_rows
from hmasar_ti.physics import PhysicsError, require
from hmasar_ti.robot import PHYSICS_KEYS, RobotError, load_robot

pytest.importorskip("mujoco", reason="mujoco is not installed (the robot extra: pip install -e '.[robot]')")

from hmasar_ti.physics.clearance import footprint, path_clearance  # noqa: E402
from hmasar_ti.physics.replay import Plan, simulate  # noqa: E402
from hmasar_ti.physics.world import wall_rectangles  # noqa: E402

# Tolerances of the tracker against the analytic pose: the servo and the soft contacts leave a few
# millimetres and milliradians; 1 cm and 0.02 rad leave room and still catch a wrong model.
POS_TOL_M = 0.01
HEAD_TOL_RAD = 0.02

ROOM = grid("""
##########
#........#
#........#
#........#
#........#
#........#
#........#
#........#
#........#
##########
""")


@pytest.fixture(scope="module")
def burger():
    return load_robot("turtlebot3_burger")


def test_straight_run_follows_the_analytic_pose(burger):
    cells = [(8, 4), (7, 4), (6, 4), (5, 4), (4, 4)]        # four cells north, no turn
    steps: list = []
    rows = trajectory_rows(cells, 10, burger, "north", "period", steps)
    out = simulate(ROOM, burger, [Plan(rows, steps)])
    a = out["agents"][0]
    assert a.max_pos_err_m < POS_TOL_M and a.max_head_err_rad < HEAD_TOL_RAD
    x, y, th = out["paths"][0][-1]
    gx, gy = cell_centre(4, 4, 10, burger.cell_size_m)
    assert math.hypot(x - gx, y - gy) < POS_TOL_M and abs(th - math.pi / 2) < HEAD_TOL_RAD
    assert a.wall_contacts == 0 and a.steps_completed == a.steps == 4


def test_in_place_turn_follows_the_analytic_heading(burger):
    # a 90 degree left turn in place on the profile's trapezoid, then a hold: rows built from the analytic profile
    dt = burger.control_dt_s
    t_r, peak = burger.segment(math.pi / 2, burger.omega_limit, burger.angular_acceleration_radps2)
    x0, y0 = cell_centre(5, 5, 10, burger.cell_size_m)
    ramp = peak / burger.angular_acceleration_radps2

    def angle(t):
        t = min(max(t, 0.0), t_r)
        a = burger.angular_acceleration_radps2
        if t < ramp:
            return 0.5 * a * t * t
        if t < t_r - ramp:
            return 0.5 * a * ramp * ramp + peak * (t - ramp)
        return math.pi / 2 - 0.5 * a * (t_r - t) ** 2
    n = int(math.ceil((t_r + 1.0) / dt))
    rows = np.array([(k * dt, x0, y0, angle(k * dt), 0.0, (angle((k + 1) * dt) - angle(k * dt)) / dt)
                     for k in range(n)])
    out = simulate(ROOM, burger, [Plan(rows, [])])
    a = out["agents"][0]
    x, y, th = out["paths"][0][-1]
    assert abs(th - math.pi / 2) < HEAD_TOL_RAD
    assert math.hypot(x - x0, y - y0) < POS_TOL_M
    assert a.max_head_err_rad < 0.05      # the lag of the servo during the turn, not only at its end


def test_a_scripted_drive_into_a_wall_registers_contacts(burger):
    rows = trajectory_rows([(5, 5)], 10, burger, "east", "minimal")
    rows = np.repeat(rows[:1], 900, 0)                      # 9 s at the start pose; the script drives 0.84 m to the wall
    out = simulate(ROOM, burger, [Plan(rows, [])], drive=lambda tick, agent, pose: (0.15, 0.15))
    a = out["agents"][0]
    assert a.wall_contacts >= 1 and a.wall_contact_s > 0.5 and a.max_penetration_m > 0
    assert a.min_clearance_m == 0.0 and a.robot_contacts == 0
    assert out["contacts"][0].any()


def test_two_robots_driving_into_each_other_register_a_robot_contact(burger):
    base = trajectory_rows([(5, 3)], 10, burger, "east", "minimal")
    other = trajectory_rows([(5, 6)], 10, burger, "west", "minimal")
    plans = [Plan(np.repeat(base[:1], 400, 0), []), Plan(np.repeat(other[:1], 400, 0), [])]
    out = simulate(ROOM, burger, plans, drive=lambda tick, agent, pose: (0.1, 0.1))
    assert all(a.robot_contacts >= 1 and a.robot_contact_s > 0 for a in out["agents"])


# a follow move: agent 0 turns about to go west while agent 1, east of it, drives straight into its cell
FOLLOW = [[(5, 5), (5, 6)], [(5, 4), (5, 5)], [(5, 3), (5, 4)]]   # cells per env step, agents 0 and 1
FOLLOW_HEADINGS = ["east", "west"]


@pytest.mark.parametrize("wait", [True, False])
def test_a_follower_that_waits_for_its_leader_does_not_touch_it(wait):
    """The grid lets agent 1 enter the cell agent 0 leaves in the same step. Driving at once, its body
    meets agent 0 turning in place (180 degrees); with robot.wait_for_leader it starts as agent 0's
    drive starts and follows a cell behind."""
    robot = load_robot("turtlebot3_burger", {"cell_size_m": 0.30, "step_period_s": 4.0, "wait_for_leader": wait})
    steps: list = []
    plans = team_trajectories(FOLLOW, 10, robot, FOLLOW_HEADINGS, "period", steps)
    out = simulate(ROOM, robot, [Plan(r, s) for r, s in zip(plans, steps)])
    follower = out["agents"][1]
    if wait:
        assert all(a.robot_contacts == 0 and a.wall_contacts == 0 for a in out["agents"])
        assert follower.steps_completed == follower.steps == 2 and follower.max_pos_err_m < POS_TOL_M
    else:
        assert follower.robot_contacts >= 1


def test_leader_waits_follow_the_chain_in_index_order(burger):
    turn = {q: burger.segment(q * math.pi / 2, burger.omega_limit, burger.angular_acceleration_radps2)[0]
            for q in (1, 2)}
    # agent 0 turns 180 degrees west; 1 follows straight into its cell; 2, south of 1, turns 90 degrees
    # into 1's cell; 3 stays
    path = [[(5, 5), (5, 6), (6, 6), (2, 2)], [(5, 4), (5, 5), (5, 6), (2, 2)]]
    waits = leader_waits(path, burger, ["east", "west", "east", "north"])
    assert waits.shape == (1, 4)
    assert waits[0, 0] == 0 and waits[0, 3] == 0
    assert waits[0, 1] == pytest.approx(turn[2])
    assert waits[0, 2] == pytest.approx(turn[2] - turn[1])   # 2 starts turning so as to drive when 1 does
    # a follower turning longer than its leader does not wait
    assert leader_waits([[(5, 5), (5, 6)], [(5, 6), (5, 7)]], burger, ["east", "north"])[0, 1] == 0
    # the periods of a step: the wait then the motion, within the step period
    robot = load_robot("turtlebot3_burger", {"cell_size_m": 0.30, "step_period_s": 4.0})
    steps: list = []
    rows = team_trajectories(FOLLOW, 10, robot, FOLLOW_HEADINGS, "period", steps)
    hold = math.ceil(leader_waits(FOLLOW, robot, FOLLOW_HEADINGS)[0, 1] / robot.control_dt_s - 1e-9)
    assert hold > 0 and (rows[1][:hold, 4:] == 0).all() and rows[1][hold, 4] > 0
    assert [s[2] for s in steps[1]] == [400, 400]          # each step still one period
    unwaited = load_robot("turtlebot3_burger", {"cell_size_m": 0.30, "step_period_s": 4.0, "wait_for_leader": False})
    plain = team_trajectories(FOLLOW, 10, unwaited, FOLLOW_HEADINGS, "period")
    assert plain[1][0, 4] > 0 and np.array_equal(plain[0], rows[0])   # the leader's plan is the same


def test_wall_rectangles_cover_exactly_the_walls_next_to_free_cells():
    g = np.ones((12, 12), np.uint8)
    g[2:10, 2:10] = 0
    g[5, 4:8] = 1
    rects = wall_rectangles(g)
    cover = np.zeros_like(g, dtype=int)
    for r0, c0, r1, c1 in rects:
        cover[r0:r1 + 1, c0:c1 + 1] += 1
    free = np.pad(g == 0, 1)
    near = np.zeros_like(g, bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= free[1 + dr:13 + dr, 1 + dc:13 + dc]
    assert (cover == ((g == 1) & near)).all()               # each such cell once, nothing else
    assert len(rects) < int(((g == 1) & near).sum())        # merged


def test_clearance_in_a_corridor_is_the_half_cell_minus_the_wheels(burger):
    corridor = np.ones((7, 7), np.uint8)
    corridor[1:6, 3] = 0
    x, y = cell_centre(3, 3, 7, burger.cell_size_m)
    rects = footprint(burger)
    north = path_clearance(np.array([[x, y, math.pi / 2]]), corridor, burger.cell_size_m, rects)[0]
    # wheels reach half_track + wheel_width / 2 = 0.089 m sideways, beyond the chassis' 0.070 m
    assert north == pytest.approx(burger.cell_size_m / 2 - (burger.half_track + 0.009), abs=1e-9)
    diagonal = path_clearance(np.array([[x, y, math.pi / 4]]), corridor, burger.cell_size_m, rects)[0]
    assert diagonal < north


def test_bad_physics_key_in_a_profile_is_a_clear_error(tmp_path):
    with open(load_robot("turtlebot3_burger").source) as f:
        text = f.read()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("mass_kg: 1.0", "mass_kg: -1.0"))
    with pytest.raises(RobotError, match=r"mass_kg.*-1\.0"):
        load_robot(str(bad))
    bad.write_text(text.replace("wheel_width_m: 0.018", "wheel_width_m: wide"))
    with pytest.raises(RobotError, match=r"wheel_width_m.*wide"):
        load_robot(str(bad))
    missing = tmp_path / "missing.yaml"
    missing.write_text("\n".join(line for line in text.splitlines() if not line.startswith("chassis_height_m")))
    profile = load_robot(str(missing))                      # fine for the kinematic check
    with pytest.raises(RobotError, match=r"chassis_height_m.*missing\.yaml|missing\.yaml.*chassis_height_m"):
        profile.physics_value("chassis_height_m")
    assert set(PHYSICS_KEYS) - {k for k, _ in profile.physics} == {"chassis_height_m"}


def test_unknown_ramp_engine_and_a_missing_extra_are_clear_errors(burger, monkeypatch):
    from hmasar_ti.physics.report import check_engine
    from hmasar_ti.physics.tracker import check_ramp
    with pytest.raises(PhysicsError, match="wheel ramp 'fast'"):
        check_ramp("fast")
    with pytest.raises(PhysicsError, match="physics engine 'gazebo'"):
        check_engine("gazebo")
    import importlib
    real = importlib.import_module

    def fake(name, *a, **k):
        if name.startswith("mujoco"):
            raise ImportError("No module named 'mujoco'")
        return real(name, *a, **k)
    monkeypatch.setattr(importlib, "import_module", fake)
    with pytest.raises(PhysicsError, match=r"'mujoco'.*robot extra"):
        require("mujoco")


def test_evaluate_physics_prints_the_table_and_writes_json(tmp_path, capsys):
    import evaluate as evaluate_script
    rc = evaluate_script.main(["--policy", "coordinated", "--robot", "turtlebot3_burger", "--physics", "mujoco",
                               "--export", str(tmp_path), "--export-episodes", "1", "--no-progress",
                               "eval.maps=generated:2:5", "eval.episodes=2", "eval.max_steps=12",
                               "eval.scenarios=[alpha]", "eval.agents=[2]"])
    out = capsys.readouterr().out
    assert rc == 0 and "Physics check (MuJoCo)" in out
    data = json.loads((tmp_path / "coordinated_alpha_2a_physics.json").read_text())
    assert data["summary"]["episodes"] == 1 and len(data["episodes"][0]["agents"]) == 2
    assert data["summary"]["max_rms_pos_err_m"] < 0.02
    assert (tmp_path / "coordinated_alpha_2a_ep0000_physics.png").stat().st_size > 0
    rc = evaluate_script.main(["--policy", "coordinated", "--physics", "mujoco", "--physics-ramp", "fast",
                               "--export", str(tmp_path), "--no-progress", "eval.maps=generated:2:5",
                               "eval.episodes=2", "eval.max_steps=12", "eval.scenarios=[alpha]", "eval.agents=[2]"])
    assert rc == 2 and "wheel ramp 'fast'" in capsys.readouterr().err
