"""ROS bags of exported episodes (hmasar_ti/physics/bags.py): written and read back with rosbags
for each distro, and the ROS 1 bag played by `rosbag play` against a roscore this test starts."""
from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="rosbags is not installed (the robot extra: pip install -e '.[robot]')")

import evaluate as evaluate_script  # noqa: E402
from hmasar_ti import load_maps  # noqa: E402
from hmasar_ti.export import episode_map  # noqa: E402
from hmasar_ti.physics import PhysicsError  # noqa: E402
from hmasar_ti.physics.bags import BAG_START_S, check_distro  # noqa: E402

SMALL = ["eval.maps=generated:2:5", "eval.episodes=2", "eval.max_steps=8", "eval.scenarios=[beta]", "eval.agents=[2]"]
TAG = "coordinated_beta_2a_ep0000"
ROBOT_TOPICS = ("cmd_vel", "odom", "plan")
TYPES = {"/map": "nav_msgs/msg/OccupancyGrid", "/tf_static": "tf2_msgs/msg/TFMessage", "/tf": "tf2_msgs/msg/TFMessage",
         "/targets": "visualization_msgs/msg/MarkerArray", "/clock": "rosgraph_msgs/msg/Clock",
         **{f"/tb3_{j}/{t}": ty for j in range(2) for t, ty in (("cmd_vel", "geometry_msgs/msg/Twist"),
                                                                 ("odom", "nav_msgs/msg/Odometry"),
                                                                 ("plan", "nav_msgs/msg/Path"))}}


def export(tmp_path: Path, distro: str) -> Path:
    rc = evaluate_script.main(["--policy", "coordinated", "--robot", "turtlebot3_burger", "--export", str(tmp_path),
                               "--export-episodes", "1", "--export-format", "both", "--ros-distro", distro,
                               "--no-progress", *SMALL])
    assert rc == 0
    return tmp_path / (f"{TAG}.bag" if distro == "noetic" else f"{TAG}_{distro}")


def csv_rows(path: Path) -> np.ndarray:
    with open(path) as f:
        return np.array([[float(v) for v in row] for row in list(csv.reader(f))[1:]])


def yaw(q) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


@pytest.fixture(scope="module")
def maps():
    return load_maps("generated:2:5")


@pytest.mark.parametrize("distro", ["jazzy", "humble", "noetic"])
def test_bag_reads_back_with_every_topic_type_count_map_and_pose(tmp_path, maps, distro):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    bag = export(tmp_path, distro)
    if distro == "jazzy":
        assert list(bag.glob("*.mcap")), "jazzy bags are MCAP"
    if distro == "humble":
        assert list(bag.glob("*.db3")), "humble bags are sqlite3"
    rows = [csv_rows(tmp_path / f"{TAG}_agent{j}.csv") for j in range(2)]
    grid = episode_map(maps, 0, 60)
    store = get_typestore(Stores.ROS2_JAZZY if distro != "noetic" else Stores.ROS1_NOETIC)
    with AnyReader([bag], default_typestore=store) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == TYPES
        counts = {t: 0 for t in topics}
        last_odom, first_map, cmds = {}, None, {0: [], 1: []}
        for conn, stamp, raw in reader.messages():
            counts[conn.topic] += 1
            if conn.topic == "/map":
                first_map = reader.deserialize(raw, conn.msgtype)
            elif conn.topic.endswith("/odom"):
                last_odom[conn.topic] = (stamp, reader.deserialize(raw, conn.msgtype))
            elif conn.topic.endswith("/cmd_vel"):
                msg = reader.deserialize(raw, conn.msgtype)
                cmds[int(conn.topic[5])].append((msg.linear.x, msg.angular.z))
    assert counts["/map"] == counts["/tf_static"] == 1
    for j in range(2):
        assert counts[f"/tb3_{j}/plan"] == 1
        assert counts[f"/tb3_{j}/cmd_vel"] == len(rows[j])
        assert np.allclose(np.array(cmds[j]), rows[j][:, 4:6], atol=1e-6)
        stride = 5                                              # ODOM_PERIOD_S / control_dt_s
        assert counts[f"/tb3_{j}/odom"] == len(range(0, len(rows[j]), stride)) + ((len(rows[j]) - 1) % stride != 0)
        stamp, odom = last_odom[f"/tb3_{j}/odom"]
        t, x, y, th = rows[j][-1, :4]
        assert stamp == pytest.approx((BAG_START_S + t) * 1e9, abs=1e5)
        p = odom.pose.pose
        assert (p.position.x, p.position.y) == pytest.approx((x, y), abs=1e-6)
        assert yaw(p.orientation) == pytest.approx(th, abs=1e-6)
    assert counts["/tf"] == counts["/tb3_0/odom"] + counts["/tb3_1/odom"]
    steps = json.loads((tmp_path / f"{TAG}_meta.json").read_text())["steps"]
    assert counts["/targets"] == steps + 1                   # the start and every env step
    m = first_map
    assert (m.info.width, m.info.height, m.info.resolution) == (60, 60, pytest.approx(0.25))
    data = np.asarray(m.data).reshape(60, 60)
    assert (data[::-1] == np.where(grid != 0, 100, 0)).all()  # data row 0 is the grid's bottom row


def test_unknown_distro_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(PhysicsError, match="ROS distro 'kinetic'"):
        check_distro("kinetic")
    rc = evaluate_script.main(["--policy", "coordinated", "--export", str(tmp_path), "--export-format", "rosbag",
                               "--ros-distro", "kinetic", "--no-progress", *SMALL])
    assert rc == 2 and "ROS distro 'kinetic' is not one of noetic, humble, jazzy" in capsys.readouterr().err


SYSTEM_PYTHON = "/usr/bin/python3"
# A rospy subscriber for Debian's system python3. It takes the raw message (rospy.AnyMsg), so that it
# needs no geometry_msgs Python package: a geometry_msgs/Twist is six little-endian float64s.
LISTENER = """
import struct, sys
import rospy
topic, count = sys.argv[1], int(sys.argv[2])
got = []
def on_message(msg):
    if len(got) < count:
        got.append(struct.unpack("<6d", msg._buff))
        print(" ".join(repr(v) for v in got[-1]), flush=True)
    if len(got) >= count:
        rospy.signal_shutdown("enough")
rospy.init_node("hmasar_listener", anonymous=True, disable_signals=True)
rospy.Subscriber(topic, rospy.AnyMsg, on_message)
rospy.spin()
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ros_env(tmp_path: Path, port: int) -> dict:
    """The environment of Debian's ROS 1 tools: the system python3, not this venv."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    venv = os.environ.get("VIRTUAL_ENV")
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if not venv or not p.startswith(venv))
    env.update(ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(tmp_path / "ros"),
               ROS_LOG_DIR=str(tmp_path / "ros" / "log"))
    return env


def test_ros1_bag_plays_into_a_subscriber(tmp_path):
    for tool in ("roscore", "rosbag", "rostopic"):
        if shutil.which(tool) is None:
            pytest.skip(f"ROS 1 is not installed: no {tool!r} on PATH (apt-get install ros-core python3-rospy "
                        f"python3-rosbag)")
    if subprocess.run([SYSTEM_PYTHON, "-c", "import rospy"], capture_output=True).returncode != 0:
        pytest.skip(f"ROS 1 is not installed: {SYSTEM_PYTHON} cannot import rospy (apt-get install python3-rospy)")
    bag = export(tmp_path, "noetic")
    rows = csv_rows(tmp_path / f"{TAG}_agent0.csv")
    port = free_port()
    env = ros_env(tmp_path, port)
    procs = []

    def start(*cmd, **kw):
        p = subprocess.Popen(list(cmd), env=env, start_new_session=True, **kw)
        procs.append(p)
        return p
    try:
        start("roscore", "-p", str(port), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + 30
        while subprocess.run(["rostopic", "list"], env=env, capture_output=True).returncode != 0:
            assert time.time() < deadline, "roscore did not come up in 30 s"
            time.sleep(0.5)
        count = 20
        script = tmp_path / "listen.py"
        script.write_text(LISTENER)
        listen = start(SYSTEM_PYTHON, str(script), "/tb3_0/cmd_vel", str(count), stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, text=True)
        time.sleep(3.0)                                          # the subscriber registers before the bag plays
        play = subprocess.run(["rosbag", "play", "-q", "-r", "20", str(bag), "--topics", "/tb3_0/cmd_vel"],
                              env=env, capture_output=True, text=True, timeout=120)
        assert play.returncode == 0, play.stderr
        out, err = listen.communicate(timeout=30)
        lines = [ln for ln in out.splitlines() if ln.strip()]
        assert len(lines) == count, (out, err)
        got = np.array([[float(v) for v in ln.split()] for ln in lines])   # linear x y z, angular x y z
        assert (got[:, [1, 2, 3, 4]] == 0).all()
        sent = rows[:, 4:6]
        # a subscriber may miss the first messages while its connection forms: what it got is a contiguous
        # run of the bag's commands, in order
        runs = [k for k in range(len(sent) - count + 1) if np.allclose(sent[k:k + count], got[:, [0, 5]], atol=1e-9)]
        assert runs, "the received commands are not a run of the bag's"
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
