"""ROS bags of exported episodes, written with rosbags (no ROS install needed).

`export_bags(run_cfg, maps, result, count, out_dir, profile, distro)` writes, for episodes
0..count-1 (TAG and frame as in `export`), one bag per episode:

    noetic   TAG_ep<i>.bag                 ROS 1 bag (rosbag 2.0 format)
    humble   TAG_ep<i>_humble/             rosbag2 folder, sqlite3 storage (.db3, Humble's default)
    jazzy    TAG_ep<i>_jazzy/              rosbag2 folder, MCAP storage (Jazzy's default)

rosbags writes rosbag2 metadata version 8 (its oldest); Humble's reader takes the fields it knows.
Only the ROS 1 bag has been played here (Debian's ros_comm); the ROS 2 bags are read back with
rosbags only.

Topics (robot namespaces tb3_0, tb3_1, ...; stamps are BAG_START_S + the plan's time):

    /map            nav_msgs/OccupancyGrid   once; latched (ROS 1) / transient-local (ROS 2); the
                                             grid's rows flipped so that data row 0 is the bottom
                                             row (map_server's origin, the lower-left corner);
                                             wall 100, free 0, resolution robot.cell_size_m
    /tf_static      tf2_msgs/TFMessage       once, latched: tb3_i/base_footprint -> tb3_i/base_link
                                             (TurtleBot3's 0.010 m joint)
    /tf             tf2_msgs/TFMessage       every odometry sample: map -> tb3_i/odom (identity: the
                                             replay's odometry does not drift) and tb3_i/odom ->
                                             tb3_i/base_footprint (the plan's pose)
    /tb3_i/cmd_vel  geometry_msgs/Twist      every row of the trajectory (robot.control_dt_s), the
                                             command held from its stamp (TwistStamped with stamped)
    /tb3_i/odom     nav_msgs/Odometry        every `odom_period_s` and the last row: the plan's
                                             pose and command
    /tb3_i/plan     nav_msgs/Path            once: the cell centres of the episode, each stamped
                                             with the plan's arrival time
    /targets        visualization_msgs/MarkerArray  every env step: a sphere per target, green
                                             while active, grey once found, deleted before it
                                             appears (beta)
    /clock          rosgraph_msgs/Clock      every odometry sample
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..export import cell_centre, episode_map, team_trajectories
from ..robot import RobotProfile
from . import PhysicsError, require

DISTROS = {"noetic": "ros1_noetic", "humble": "ros2_humble", "jazzy": "ros2_jazzy"}
BAG_START_S = 1.0          # ROS 1 reads a zero stamp as "no time"
ODOM_PERIOD_S = 0.05       # 20 Hz, a little below the TurtleBot3's 30 Hz odometry
BASE_LINK_Z_M = 0.010
NUMERIC = {"float64": np.float64, "float32": np.float32, "int8": np.int8, "uint8": np.uint8, "int16": np.int16,
           "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
           "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "octet": np.uint8}


def check_distro(distro: str) -> str:
    if distro not in DISTROS:
        raise PhysicsError(f"ROS distro {distro!r} is not one of {', '.join(DISTROS)}")
    return distro


class Messages:
    """Message construction for one typestore, every field not given set to its default."""

    def __init__(self, distro: str):
        typesys = require("rosbags.typesys")
        self.ros1 = distro == "noetic"
        self.store = typesys.get_typestore(typesys.Stores(DISTROS[distro]))
        if "tf2_msgs/msg/TFMessage" not in self.store.types:
            # rosbags' ROS 1 store lacks tf2_msgs; its definition is one line (tf2_msgs/TFMessage.msg)
            self.store.register(typesys.get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                           "tf2_msgs/msg/TFMessage"))

    def _default(self, spec):
        kind, detail = spec
        kind = int(kind)
        if kind == 1:                                    # a base type
            name = detail[0]
            return "" if name == "string" else (False if name == "bool" else NUMERIC[name](0).item())
        if kind == 2:                                    # a message
            return self.make(detail)
        sub, length = detail
        if int(sub[0]) == 1 and sub[1][0] in NUMERIC:
            return np.zeros(length if kind == 3 else 0, NUMERIC[sub[1][0]])
        return [self._default(sub) for _ in range(length if kind == 3 else 0)]

    def make(self, name: str, **values):
        full = name if "/msg/" in name else name.replace("/", "/msg/")
        fields = self.store.fielddefs[full][1]
        known = {f for f, _ in fields}
        unknown = set(values) - known
        if unknown:
            raise KeyError(f"{full} has no field(s) {sorted(unknown)}")
        args = {f: values[f] if f in values else self._default(spec) for f, spec in fields}
        return self.store.types[full](**args)

    def time(self, t: float):
        sec = int(math.floor(t))
        return self.make("builtin_interfaces/Time", sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)

    def header(self, t: float, frame: str):
        return self.make("std_msgs/Header", stamp=self.time(t), frame_id=frame)

    def pose(self, x: float, y: float, theta: float, z: float = 0.0):
        return self.make("geometry_msgs/Pose", position=self.make("geometry_msgs/Point", x=x, y=y, z=z),
                         orientation=self.quaternion(theta))

    def quaternion(self, theta: float):
        return self.make("geometry_msgs/Quaternion", z=math.sin(theta / 2), w=math.cos(theta / 2))

    def transform(self, t: float, parent: str, child: str, x=0.0, y=0.0, theta=0.0, z=0.0):
        tr = self.make("geometry_msgs/Transform", translation=self.make("geometry_msgs/Vector3", x=x, y=y, z=z),
                       rotation=self.quaternion(theta))
        return self.make("geometry_msgs/TransformStamped", header=self.header(t, parent), child_frame_id=child,
                         transform=tr)

    def twist(self, v: float, w: float):
        return self.make("geometry_msgs/Twist", linear=self.make("geometry_msgs/Vector3", x=v),
                         angular=self.make("geometry_msgs/Vector3", z=w))


def occupancy_grid(msgs: Messages, grid: np.ndarray, cell: float, t: float):
    """The map as nav_msgs/OccupancyGrid: data row 0 = the grid's bottom row (map_server's origin)."""
    grid = np.asarray(grid)
    h, w = grid.shape
    data = np.where(grid[::-1] != 0, 100, 0).astype(np.int8).ravel()
    info = msgs.make("nav_msgs/MapMetaData", map_load_time=msgs.time(t), resolution=float(cell), width=w, height=h,
                     origin=msgs.pose(0.0, 0.0, 0.0))
    return msgs.make("nav_msgs/OccupancyGrid", header=msgs.header(t, "map"), info=info, data=data)


def target_tracks(run_cfg, maps, result, count: int) -> list[np.ndarray]:
    """Per episode, the (steps + 1, K, 2) target cells at every step (-1 = not present), from a replay
    of the logged actions in environments that hold finished episodes (as the renderer does)."""
    from ..env import SearchEnv
    env = SearchEnv(run_cfg, maps, count, seed=run_cfg.eval.seed, device=run_cfg.device, keep_final_obs=False,
                    history_len=int(run_cfg.hybrid.window), hold_finished=True)
    env.reset()
    states = [env.target_pos.cpu().numpy().copy()]
    actions = result.actions.to(env.device)
    for t in range(int(max(result.steps[:count]))):
        env.step(actions[:count, t].contiguous())
        states.append(env.target_pos.cpu().numpy().copy())
    tracks = np.stack(states, 1)
    return [tracks[i, :int(result.steps[i]) + 1] for i in range(count)]


def _target_markers(msgs: Messages, track: np.ndarray, k: int, t: float, size: int, cell: float, last: list):
    markers = []
    for j in range(track.shape[1]):
        r, c = track[k, j]
        if r >= 0:
            last[j] = (int(r), int(c))
        found = r < 0 and last[j] is not None
        x, y = cell_centre(*(last[j] or (0, 0)), size, cell)
        colour = msgs.make("std_msgs/ColorRGBA", r=0.5 if found else 0.1, g=0.5 if found else 0.8,
                           b=0.5 if found else 0.2, a=1.0)
        markers.append(msgs.make("visualization_msgs/Marker", header=msgs.header(t, "map"), ns="targets", id=j,
                                 type=2, action=0 if last[j] is not None else 2, pose=msgs.pose(x, y, 0.0, 0.1),
                                 scale=msgs.make("geometry_msgs/Vector3", x=0.6 * cell, y=0.6 * cell, z=0.6 * cell),
                                 color=colour))
    return msgs.make("visualization_msgs/MarkerArray", markers=markers)


def episode_messages(msgs: Messages, grid: np.ndarray, cells: np.ndarray, targets: np.ndarray | None,
                     profile: RobotProfile, timing: str = "period", stamped: bool = False,
                     odom_period_s: float = ODOM_PERIOD_S):
    """(topics {name: (msgtype, latched)}, messages [(t seconds, topic, message)]) of one episode."""
    size, cell, t0 = grid.shape[0], profile.cell_size_m, BAG_START_S
    stride = max(1, round(odom_period_s / profile.control_dt_s))
    names = [f"tb3_{j}" for j in range(cells.shape[1])]
    cmd_type = "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
    topics = {"/map": ("nav_msgs/msg/OccupancyGrid", True), "/tf_static": ("tf2_msgs/msg/TFMessage", True),
              "/tf": ("tf2_msgs/msg/TFMessage", False), "/targets": ("visualization_msgs/msg/MarkerArray", False),
              "/clock": ("rosgraph_msgs/msg/Clock", False)}
    for n in names:
        topics.update({f"/{n}/cmd_vel": (cmd_type, False), f"/{n}/odom": ("nav_msgs/msg/Odometry", False),
                       f"/{n}/plan": ("nav_msgs/msg/Path", True)})
    out = [(t0, "/map", occupancy_grid(msgs, grid, cell, t0)),
           (t0, "/tf_static", msgs.make("tf2_msgs/TFMessage", transforms=[
               msgs.transform(t0, f"{n}/base_footprint", f"{n}/base_link", z=BASE_LINK_Z_M) for n in names]))]
    clock_rows = None
    step_starts = None
    team_steps: list = []
    team_rows = team_trajectories(cells, size, profile, timing=timing, steps_out=team_steps)
    for j, n in enumerate(names):
        rows, steps = team_rows[j], team_steps[j]
        if step_starts is None:
            step_starts = [s[0] * profile.control_dt_s for s in steps] + [rows[-1, 0]]
        poses = [msgs.make("geometry_msgs/PoseStamped", header=msgs.header(t0, "map"), pose=msgs.pose(*rows[0, 1:4]))]
        for start, motion, _, tx, ty, tth in steps:
            when = t0 + (start + motion) * profile.control_dt_s
            poses.append(msgs.make("geometry_msgs/PoseStamped", header=msgs.header(when, "map"),
                                   pose=msgs.pose(tx, ty, tth)))
        out.append((t0, f"/{n}/plan", msgs.make("nav_msgs/Path", header=msgs.header(t0, "map"), poses=poses)))
        for k, (t, x, y, th, v, w) in enumerate(rows):
            ts = t0 + t
            cmd = msgs.twist(v, w)
            if stamped:
                cmd = msgs.make("geometry_msgs/TwistStamped", header=msgs.header(ts, f"{n}/base_link"), twist=cmd)
            out.append((ts, f"/{n}/cmd_vel", cmd))
            if k % stride and k != len(rows) - 1:
                continue
            odom = msgs.make("nav_msgs/Odometry", header=msgs.header(ts, f"{n}/odom"),
                             child_frame_id=f"{n}/base_footprint",
                             pose=msgs.make("geometry_msgs/PoseWithCovariance", pose=msgs.pose(x, y, th)),
                             twist=msgs.make("geometry_msgs/TwistWithCovariance", twist=msgs.twist(v, w)))
            out.append((ts, f"/{n}/odom", odom))
            out.append((ts, "/tf", msgs.make("tf2_msgs/TFMessage", transforms=[
                msgs.transform(ts, "map", f"{n}/odom"), msgs.transform(ts, f"{n}/odom", f"{n}/base_footprint", x, y, th)])))
        if clock_rows is None or len(rows) > len(clock_rows):
            clock_rows = rows
    for k in range(0, len(clock_rows), stride):
        ts = t0 + clock_rows[k, 0]
        out.append((ts, "/clock", msgs.make("rosgraph_msgs/Clock", clock=msgs.time(ts))))
    if targets is not None:
        last: list = [None] * targets.shape[1]
        for k in range(len(targets)):
            ts = t0 + step_starts[min(k, len(step_starts) - 1)]
            out.append((ts, "/targets", _target_markers(msgs, targets, k, ts, size, cell, last)))
    out.sort(key=lambda m: m[0])
    return topics, out


def write_bag(path: Path, distro: str, topics: dict, messages: list) -> Path:
    """Write `messages` [(t seconds, topic, message)] into a bag for `distro` at `path` (a .bag file
    for noetic, a rosbag2 folder otherwise), through a temporary name beside it."""
    check_distro(distro)
    path = Path(path)
    msgs = Messages(distro)
    store = msgs.store
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    target = tmp / path.name
    try:
        if distro == "noetic":
            from rosbags.rosbag1 import Writer
            with Writer(target) as writer:
                conns = {t: writer.add_connection(t, ty, typestore=store, latching=1 if latched else None)
                         for t, (ty, latched) in topics.items()}
                for t, topic, msg in messages:
                    writer.write(conns[topic], int(round(t * 1e9)), store.serialize_ros1(msg, topics[topic][0]))
        else:
            from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
            from rosbags.rosbag2 import StoragePlugin, Writer
            zero = QosTime(0, 0)

            def qos(latched: bool, depth: int):
                return [Qos(QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE,
                            QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE, zero, zero,
                            QosLiveliness.AUTOMATIC, zero, False)]
            plugin = StoragePlugin.SQLITE3 if distro == "humble" else StoragePlugin.MCAP
            with Writer(target, version=8, storage_plugin=plugin) as writer:
                conns = {t: writer.add_connection(t, ty, typestore=store,
                                                  offered_qos_profiles=qos(latched, 1 if latched else 100))
                         for t, (ty, latched) in topics.items()}
                for t, topic, msg in messages:
                    writer.write(conns[topic], int(round(t * 1e9)), store.serialize_cdr(msg, topics[topic][0]))
        if path.is_dir():
            shutil.rmtree(path)
        os.replace(target, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def bag_path(out_dir: Path, stem: str, distro: str) -> Path:
    return Path(out_dir) / (f"{stem}.bag" if distro == "noetic" else f"{stem}_{distro}")


def export_bags(run_cfg, maps, result, count: int, out_dir, profile: RobotProfile, distro: str = "jazzy",
                timing: str = "period", stamped: bool = False) -> list[Path]:
    """One bag per episode 0..count-1 of `result` (see the module doc); returns the paths."""
    check_distro(distro)
    require("rosbags")
    count = min(int(count), result.episodes)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    size = int(run_cfg.env.map_size)
    cells = result.positions[:count].cpu().numpy()
    tracks = target_tracks(run_cfg, maps, result, count) if result.actions is not None else [None] * count
    tag = f"{result.policy}_{result.scenario}_{result.agents}a".replace("+", "-")
    msgs = Messages(distro)
    written = []
    for i in range(count):
        path = cells[i, :int(result.steps[i]) + 1]
        topics, messages = episode_messages(msgs, episode_map(maps, i, size), path, tracks[i], profile, timing, stamped)
        written.append(write_bag(bag_path(out_dir, f"{tag}_ep{i:04d}", distro), distro, topics, messages))
    return written


__all__ = ["export_bags", "episode_messages", "write_bag", "occupancy_grid", "target_tracks", "bag_path",
           "check_distro", "Messages", "DISTROS", "BAG_START_S"]
