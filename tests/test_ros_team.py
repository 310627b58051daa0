"""The live ROS team (hmasar_ti/ros): the controller without ROS (snapping, the late-robot rule, a
policy's cell becoming a command, detections), the simulated world, and the closed loop against a
roscore this test starts on a free port, with the bad inputs (no master, no map, a robot without
odometry, an unknown policy). The ROS tests skip, saying why, where ROS 1 is absent."""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import hmasar_ti.ros  # noqa: F401  (registers the ros.* checks)
from hmasar_ti import load_config, load_maps
from hmasar_ti.evaluation import run_config
from hmasar_ti.policies import PolicyError
from hmasar_ti.robot import robot_from_config
from hmasar_ti.ros import RosError
from hmasar_ti.ros.__main__ import main as ros_main
from hmasar_ti.ros.grid import GridFrame, grid_from_occupancy, occupancy_from_grid, snap_cells
from hmasar_ti.ros.live import resolve_policy
from hmasar_ti.ros.team import TeamController, heading_code_of

ROOT = Path(__file__).resolve().parents[1]
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
DT = 0.05


def open_room(size: int = 16) -> np.ndarray:
    """A square room: walls on the border and one wall cell at (5, 5)."""
    g = np.zeros((size, size), np.uint8)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = 1
    g[5, 5] = 1
    return g


class Scripted:
    """A policy that always sends the same actions (the Policy interface: reset(env), act(env))."""
    name = "scripted"

    def __init__(self, actions):
        self.actions = torch.tensor([actions], dtype=torch.int32)

    def reset(self, env):
        self.env = env

    def act(self, env):
        return self.actions


@pytest.fixture(scope="module")
def cfg():
    torch.set_num_threads(1)
    return run_config(load_config(None, ["device=cpu", "env.map_size=16"]), "alpha", 2)


@pytest.fixture(scope="module")
def profile(cfg):
    return robot_from_config(cfg)


def controller(cfg, profile, actions, grid=None):
    grid = open_room() if grid is None else grid
    frame = GridFrame(grid.shape[0], grid.shape[1], profile.cell_size_m)
    return TeamController(cfg, Scripted(actions), grid, frame, profile, max_steps=10), frame


def drive(tc, poses, t0: float, seconds: float):
    """Unicycle kinematics under the controller's commands for `seconds`; returns (poses, t, commands seen)."""
    t, seen = t0, []
    for _ in range(int(round(seconds / DT))):
        cmds = tc.update(t, poses)
        seen.append(cmds)
        poses = [(x + v * math.cos(th) * DT, y + v * math.sin(th) * DT, th + w * DT)
                 for (x, y, th), (v, w) in zip(poses, cmds)]
        t += DT
    return poses, t, seen


# ---------------------------------------------------------------------------- without ROS
def test_poses_snap_to_cells_walls_and_teammates_moved_aside():
    grid = open_room()
    f = GridFrame(16, 16, 0.25)
    assert f.centre(3, 4) == (1.125, (16 - 1 - 3 + 0.5) * 0.25)
    assert f.cell_of(*f.centre(3, 4)) == (3, 4)
    x, y = f.centre(3, 4)
    # a base near the corner of its cell still lies in it; one on the wall (5, 5) goes to the nearest free cell
    wx, wy = f.centre(5, 5)
    cells = snap_cells(f, grid, [(x + 0.12, y - 0.12, 0.0), (wx + 0.1, wy, 0.0)])
    assert cells.tolist() == [[3, 4], [5, 6]]
    # two robots in one cell: the second takes the free neighbour nearest to its base
    cells = snap_cells(f, grid, [(x, y, 0.0), (x, y + 0.1, 0.0)])
    assert cells.tolist() == [[3, 4], [2, 4]]
    with pytest.raises(RosError, match="stands on no free cell"):
        snap_cells(f, grid, [(-5.0, -5.0, 0.0)])
    assert snap_cells(f, grid, [(-5.0, -5.0, 0.0)], previous=np.array([[7, 7]])).tolist() == [[7, 7]]


def test_occupancy_data_round_trip_and_unknown_counts_as_wall():
    grid = open_room()
    assert (grid_from_occupancy(occupancy_from_grid(grid), 16, 16) == grid).all()
    data = np.array(occupancy_from_grid(grid)).reshape(16, 16)
    assert (data[0] == 100).all() and data[::-1][3, 4] == 0        # data row 0 is the bottom row
    data[::-1][3, 4] = -1
    assert grid_from_occupancy(data.ravel(), 16, 16)[3, 4] == 1
    with pytest.raises(RosError, match="carries 10 values"):
        grid_from_occupancy([0] * 10, 4, 4)


def test_heading_codes():
    assert [heading_code_of(a) for a in (0.1, math.pi / 2 - 0.2, math.pi, -math.pi / 2 + 0.3)] == [0, 1, 2, 3]


def test_the_policy_cell_becomes_a_turn_then_a_move_and_the_next_decision(cfg, profile):
    tc, f = controller(cfg, profile, [RIGHT, UP])
    start = [(*f.centre(8, 8), math.pi / 2), (*f.centre(8, 3), math.pi / 2)]     # both facing north
    cmds = tc.update(0.0, start)
    assert tc.step == 0 and tc.goals.tolist() == [[8, 9], [7, 3]]
    path = [tuple(w[1:3]) for w in tc.waypoints(0)]
    assert path == [pytest.approx(f.centre(8, 8)), pytest.approx(f.centre(8, 9), abs=1e-3)]
    poses, t, seen = drive(tc, start, DT, 0.4)
    # robot 0 turns clockwise in place first (east from north); robot 1 drives straight ahead
    assert all(c[0][1] < 0 and abs(c[0][0]) < 0.05 for c in seen[2:])
    assert all(c[1][0] > 0 and abs(c[1][1]) < 0.2 for c in seen[2:])
    poses, t, _ = drive(tc, poses, t, profile.step_period_s - 0.4)
    assert tc.step == 1, "the period ended with both robots on their cells: the next decision ran"
    assert tc.cells.tolist() == [[8, 9], [7, 3]] and tc.late_periods == 0
    for (x, y, _), cell in zip(poses, ([8, 9], [7, 3])):
        assert math.hypot(x - f.centre(*cell)[0], y - f.centre(*cell)[1]) < cfg.ros.reach_tolerance_m


def test_a_move_into_a_wall_or_a_teammate_is_blocked(cfg, profile):
    tc, f = controller(cfg, profile, [DOWN, LEFT])
    tc.update(0.0, [(*f.centre(4, 5), math.pi / 2), (*f.centre(6, 6), math.pi / 2)])
    assert tc.goals.tolist() == [[4, 5], [6, 5]]       # (5, 5) is a wall: robot 0 stays
    tc, f = controller(cfg, profile, [RIGHT, UP])
    tc.update(0.0, [(*f.centre(8, 8), math.pi / 2), (*f.centre(9, 9), math.pi / 2)])
    assert tc.goals.tolist() == [[8, 9], [9, 9]]       # robot 1 would step onto robot 0's new cell


def test_a_late_robot_is_waited_for_then_snapped_where_it_stands(cfg, profile):
    tc, f = controller(cfg, profile, [RIGHT, RIGHT])
    stuck = [(*f.centre(8, 8), math.pi / 2), (*f.centre(10, 3), math.pi / 2)]
    tc.update(0.0, stuck)
    period, wait = profile.step_period_s, cfg.ros.late_wait_s
    for t in (period, period + 0.5 * wait, period + wait - 0.1):
        cmds = tc.update(t, stuck)
        assert tc.step == 0, f"t = {t}: the robots are short of their cells, the team waits"
        assert any(abs(v) + abs(w) > 0 for v, w in cmds), "the plans still drive them on"
    assert tc.late_periods == 1
    tc.update(period + wait, stuck)
    assert tc.step == 1 and tc.late_snaps == 1
    assert tc.cells.tolist() == [[8, 8], [10, 3]], "snapped to the cells they stand on"
    # a robot that arrives during the wait: the decision runs as soon as it is there
    tc2, _ = controller(cfg, profile, [RIGHT, RIGHT])
    tc2.update(0.0, stuck)
    there = [(*f.centre(8, 9), 0.0), (*f.centre(10, 4), 0.0)]
    tc2.update(period + 0.1, stuck)
    tc2.update(period + 0.2, there)
    assert tc2.step == 1 and tc2.late_periods == 1 and tc2.late_snaps == 0


def test_views_fill_the_known_map_and_found_targets_end_the_episode(cfg, profile):
    tc, f = controller(cfg, profile, [RIGHT, UP])
    pose = [(*f.centre(8, 8), math.pi / 2), (*f.centre(8, 3), math.pi / 2)]
    tc.update(0.0, pose)
    known = tc.episode.known
    assert known[8, 8] == 0 and known[5, 5] == 1 and (known[:16, :16] >= 0).sum() > 40
    assert tc.episode.env.last_seen[0, 8, 8] == 0
    assert tc.report_found([(1.0, 1.0)] * 5) == 5 and not tc.finished
    assert tc.report_found([(1.0, 2.0)] * 3) == cfg.env.num_targets and tc.finished
    goals = [tc.waypoints(i)[-1][1:] for i in range(2)]
    cmds = tc.update(profile.step_period_s + cfg.ros.late_wait_s, goals)
    assert tc.step == 0, "a finished team takes no more decisions"
    assert all(abs(v) + abs(w) < 1e-6 for v, w in cmds), "and holds its robots where their last moves ended"


def test_the_runtime_ticks_once_every_robot_reported_and_answers_a_repeated_sample(cfg, profile):
    from hmasar_ti.ros.team import Publisher, TeamRuntime
    sent = []
    out = Publisher(cmd=lambda r, v, w: sent.append((r, v, w)), plan=lambda r, wp: None, step=lambda k, t: None,
                    known=lambda t, k, f: None, found=lambda t, pts: None)
    rt = TeamRuntime(cfg, Scripted([RIGHT, UP]), ["tb3_0", "tb3_1"], profile, out, log=lambda text: None)
    f = GridFrame(16, 16, profile.cell_size_m)
    a, b = (*f.centre(8, 8), math.pi / 2), (*f.centre(8, 3), math.pi / 2)
    rt.on_odom("tb3_0", 0.0, a)                # before the map: kept, no command
    rt.on_map(open_room(), f)
    assert sent == [] and rt.missing_odometry() == ["tb3_1"]
    rt.on_odom("tb3_1", 0.0, b)
    assert [r for r, _, _ in sent] == ["tb3_0", "tb3_1"] and rt.controller.step == 0
    rt.on_odom("tb3_0", 0.0, a)                # the same sample again: its command went astray, send it again
    assert len(sent) == 3 and sent[2] == sent[0]
    rt.on_odom("tb3_0", 0.05, a)
    assert len(sent) == 3, "no tick until every robot has a newer sample"
    rt.on_odom("tb3_1", 0.05, b)
    assert len(sent) == 5 and rt.ticks == 2 and rt.error is None


def test_a_map_larger_than_the_grid_is_the_runtime_error(cfg, profile):
    from hmasar_ti.ros.team import Publisher, TeamRuntime
    out = Publisher(*(lambda *a: None for _ in range(5)))
    rt = TeamRuntime(cfg, Scripted([0, 0]), ["tb3_0", "tb3_1"], profile, out, log=lambda text: None)
    rt.on_map(np.zeros((20, 20), np.uint8), GridFrame(20, 20, profile.cell_size_m))
    assert rt.controller is None and isinstance(rt.error, RosError) and "larger than env.map_size = 16" in str(rt.error)


def test_a_map_of_another_resolution_is_refused(cfg, profile):
    grid = open_room()
    with pytest.raises(RosError, match="resolution is 0.05 m"):
        TeamController(cfg, Scripted([0, 0]), grid, GridFrame(16, 16, 0.05), profile)


def test_unknown_policy_is_a_clear_error(cfg, capsys):
    with pytest.raises(PolicyError, match="unknown policy 'nosuch'"):
        resolve_policy("nosuch", cfg)
    rc = ros_main(["closed_loop", "--policy", "nosuch", "--scenario", "alpha", "--agents", "2", "--map",
                   "generated:2:5:0", "--max-steps", "5", "--out", "unused.json"])
    assert rc == 2 and "unknown policy 'nosuch'; expected a planner" in capsys.readouterr().err
    rc = ros_main(["closed_loop", "--policy", "coordinated", "--scenario", "alpha", "--agents", "2", "--map",
                   "generated:2:5:7", "--max-steps", "5", "--out", "unused.json"])
    assert rc == 2 and "map index 7 is outside the 2 maps" in capsys.readouterr().err


def test_a_privileged_bound_cannot_drive_a_live_team(cfg):
    with pytest.raises(PolicyError, match="'oracle_bound' reads the simulator's true target positions"):
        resolve_policy("oracle_bound", cfg)


def test_the_shipped_learned_team_plans_with_and_without_the_hybrid(profile):
    cfg = run_config(load_config(None, ["device=cpu"]), "beta", 2)
    frame = GridFrame(16, 16, profile.cell_size_m)       # padded with walls to env.map_size = 60
    for hybrid, name in ((None, "hct+hybrid"), (False, "hct")):
        policy = resolve_policy("hct", cfg, hybrid=hybrid)
        assert policy.name == name
        tc = TeamController(cfg, policy, open_room(), frame, profile)
        tc.update(0.0, [(*frame.centre(8, 8), 0.0), (*frame.centre(3, 3), 0.0)])
        steps = np.abs(tc.goals - tc.cells).sum(axis=1)
        assert set(steps.tolist()) <= {0, 1}, "each robot's next cell is its own or a 4-neighbour"


def test_the_controller_drives_mujoco_robots_onto_their_cells(profile):
    pytest.importorskip("mujoco", reason="mujoco is not installed (the robot extra: pip install -e '.[robot]')")
    from hmasar_ti.ros.sim import SimWorld
    cfg = run_config(load_config(None, ["device=cpu"]), "alpha", 2)
    sim = SimWorld(cfg, load_maps("generated:2:5"), 1, profile, cfg.ros.control_hz)
    tc = TeamController(cfg, resolve_policy("coordinated", cfg), sim.grid, sim.frame, profile, max_steps=6)
    start = sim.poses()
    while tc.step < 6 and sim.t < 60:
        for i, (v, w) in enumerate(tc.update(sim.t, sim.poses())):
            sim.set_command(i, v, w)
        sim.advance()
    assert tc.step == 6 and tc.late_snaps == 0
    assert all(math.hypot(a[0] - b[0], a[1] - b[1]) > 0.2 for a, b in zip(start, sim.poses()))
    assert sim.wall_contacts.sum() == 0 and sim.commands_received == [sim.ticks] * 2


def test_readme_and_ci_give_the_venv_debians_rospy():
    line = ("if [ -d /usr/lib/python3/dist-packages/rospy ]; then echo /usr/lib/python3/dist-packages > "
            "\"$(python -c 'import site; print(site.getsitepackages()[0])')/ros1_system.pth\"; fi")
    assert line in (ROOT / "README.md").read_text() and line in (ROOT / ".ci" / "run").read_text()
    assert "python3-nav-msgs" in (ROOT / ".ci" / "run").read_text()


def room_world(cfg, profile, scenario="alpha"):
    from hmasar_ti.maps import MapSet
    from hmasar_ti.ros.sim import SimWorld
    pytest.importorskip("mujoco", reason="mujoco is not installed (the robot extra: pip install -e '.[robot]')")
    grid = open_room()
    grid[2:12, 9] = 1                                     # a wall across the room, open below row 11
    maps = MapSet(walls=grid[None], start=np.array([[8, 4]]), names=["room"], source="room")
    return SimWorld(run_config(cfg, scenario, 2), maps, 0, profile, cfg.ros.control_hz)


def test_detection_needs_range_and_line_of_sight(cfg, profile):
    sim = room_world(cfg, profile)
    robots = sim.env.agent_pos[0].numpy()
    radius = sim.env.view_r[0].numpy()
    r0, c0 = robots[0]
    near = (r0, c0 + 2) if c0 + 2 < 9 else (r0, c0 - 2)              # in the open, 2 cells away
    behind = (r0, 10)                                               # across the wall
    far = (14, 14) if abs(14 - r0) + abs(14 - c0) > radius.max() + 1 else (1, 14)
    cells = np.array([near, behind, far, near, (-1, -1), (-1, -1)])
    sim._prev, sim._next = cells.copy(), cells.copy()
    found = {k for _, k, _, _ in sim._detect()}
    assert 0 in found and 3 in found, "a target 2 cells away in the open is found"
    assert 1 not in found and 2 not in found, "behind a wall or out of range it is not"
    assert sim._detect() == [], "a found target has left the world"


def test_beta_targets_appear_only_once_enough_is_known(cfg, profile):
    sim = room_world(cfg, profile, "beta")
    assert sim.spawn is None and np.isnan(sim.target_positions()).all()
    sim.env.known_free.fill_(10_000)                      # as if the team had seen the whole map
    sim.grid_step += 1
    sim._grid_step(first=False)
    assert sim.spawn is not None and sim.spawn["grid_step"] == 1
    cells = np.array(sim.spawn["cells"])
    assert (cells >= 0).all() and not sim.grid[cells[:, 0], cells[:, 1]].any(), "on free cells"
    assert not np.isnan(sim.target_positions()).any()


def test_rclpy_node_absent_is_a_clear_error(capsys):
    try:
        import rclpy  # noqa: F401
        pytest.skip("rclpy is installed here: the ROS 2 node would start")
    except ImportError:
        pass
    rc = ros_main(["team", "--policy", "coordinated", "--robots", "tb3_0,tb3_1", "--ros", "2", "device=cpu"])
    assert rc == 2 and "ROS 2's rclpy and its message packages cannot be imported" in capsys.readouterr().err


# ---------------------------------------------------------------------------- against ROS 1
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ros_env(tmp_path: Path, port: int) -> dict:
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOSTNAME="127.0.0.1",
               ROS_HOME=str(tmp_path / "ros"), ROS_LOG_DIR=str(tmp_path / "ros" / "log"), MPLBACKEND="Agg")
    env.setdefault("TI_OFFLINE_CACHE_FILE_PATH", str(ROOT / ".ti_cache"))
    return env


def need_ros1():
    if shutil.which("roscore") is None:
        pytest.skip("ROS 1 is not installed: no 'roscore' on PATH (apt-get install ros-core python3-rospy)")
    probe = subprocess.run([sys.executable, "-c", "import rospy, geometry_msgs.msg, nav_msgs.msg, tf2_msgs.msg, "
                            "visualization_msgs.msg"], capture_output=True, text=True)
    if probe.returncode != 0:
        why = (probe.stderr.strip().splitlines() or ["import failed"])[-1]
        pytest.skip(f"this Python cannot import rospy and the message packages ({why}): apt-get install python3-rospy python3-geometry-msgs python3-nav-msgs python3-tf2-msgs "
                    f"python3-visualization-msgs and the venv's .pth of /usr/lib/python3/dist-packages (README)")


@pytest.fixture(scope="module")
def roscore(tmp_path_factory):
    need_ros1()
    tmp = tmp_path_factory.mktemp("roscore")
    port = free_port()
    env = ros_env(tmp, port)
    proc = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 30
        while subprocess.run(["rostopic", "list"], env=env, capture_output=True).returncode != 0:
            assert time.time() < deadline, "roscore did not come up in 30 s"
            time.sleep(0.5)
        yield env
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def ros_command(env, *args, timeout=240):
    return subprocess.run([sys.executable, "-m", "hmasar_ti.ros", *args], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_no_master_is_a_clear_error_within_a_bounded_time(tmp_path):
    need_ros1()
    env = ros_env(tmp_path, free_port())
    start = time.time()
    r = ros_command(env, "closed_loop", "--policy", "coordinated", "--scenario", "alpha", "--agents", "2", "--map",
                    "generated:2:5:0", "--max-steps", "5", "--out", str(tmp_path / "r.json"), "ros.master_timeout_s=2")
    assert r.returncode == 2, r.stderr
    assert f"no ROS master answers at ROS_MASTER_URI = {env['ROS_MASTER_URI']} within 2 s" in r.stderr
    assert time.time() - start < 60 and not (tmp_path / "r.json").exists()


def test_a_map_that_never_arrives_is_a_bounded_wait(roscore):
    r = ros_command(roscore, "team", "--policy", "belief", "--robots", "tb3_0,tb3_1", "ros.map_timeout_s=3")
    assert r.returncode == 2 and "no map on /map (nav_msgs/OccupancyGrid) within ros.map_timeout_s = 3 s" in r.stderr


def test_a_robot_without_odometry_is_named(roscore, tmp_path):
    sim = subprocess.Popen([sys.executable, "-m", "hmasar_ti.ros", "sim", "--scenario", "alpha", "--agents", "1",
                            "--map", "generated:2:5:0", "--max-steps", "3", "--out", str(tmp_path / "s.json"),
                            "ros.startup_timeout_s=120"], env=roscore, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True, cwd=ROOT)
    try:
        r = ros_command(roscore, "team", "--policy", "belief", "--robots", "tb3_0,tb3_7", "ros.map_timeout_s=60",
                        "ros.odom_timeout_s=5")
    finally:
        os.killpg(sim.pid, signal.SIGINT)
        sim.wait(timeout=30)
    assert r.returncode == 2, r.stderr
    assert "no odometry from robot(s) tb3_7 on /tb3_7/odom" in r.stderr and "/tb3_0/odom" in r.stderr


def test_closed_loop_episode_moves_the_robots_and_finds_targets(roscore, tmp_path):
    out = tmp_path / "loop.json"
    r = ros_command(roscore, "closed_loop", "--policy", "coordinated", "--scenario", "alpha", "--agents", "2",
                    "--map", "generated:4:5:1", "--max-steps", "15", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    assert res["team"]["decisions"] >= 15 and res["team_steps"] == 15 and res["steps"] == 15
    ticks = res["ticks"]
    assert res["commands_received"] == [ticks + 1] * 2 or min(res["commands_received"]) >= ticks, "lockstep commands"
    assert min(res["distance_m"]) > 2.0, "both robots drove"
    assert res["found"] >= 1 and all(f["team_step"] >= 1 for f in res["found_targets"])
    assert res["sim_s"] >= 15 * 3.5 and res["wall_per_sim_s"] > 0
    assert len(res["trajectories"]) == 2 and len(res["trajectories"][0]) > 100
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert not out.with_suffix(".sim.json").exists()
