"""The ROS 2 team node (rclpy), of the same shape as the ROS 1 node in `rospy_nodes`.

Written against rclpy's documented API (Node.create_publisher / create_subscription, QoSProfile,
spin_once); ROS 2 cannot be installed on the machines this project is tested on, so this node has
not been run (docs/ros-team.md). Topics and logic are those of `rospy_nodes.run_team`
(`team.TeamRuntime`); /map, the plans, the known map and /targets use transient-local durability,
the ROS 2 counterpart of a latched ROS 1 topic. ROS 2 has no master: discovery is peer to peer,
so the bounded waits are those for /map and for every robot's odometry.
"""
from __future__ import annotations

import time

from . import RosError
from .grid import GridFrame, grid_from_occupancy, occupancy_from_known, quaternion_of, yaw_of
from .rospy_nodes import LOG_EVERY_S, MARKER_ADD, MARKER_SPHERE
from .team import Publisher, TeamRuntime


def _stamp(t: float):
    from builtin_interfaces.msg import Time
    t = max(float(t), 0.0)
    sec = int(t)
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def _seconds(stamp) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _pose(p, x: float, y: float, theta: float, z: float = 0.0):
    p.position.x, p.position.y, p.position.z = float(x), float(y), float(z)
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = quaternion_of(theta)
    return p


def run_team(cfg, policy, robots: list[str], profile, max_steps: int | None = None, log=None) -> dict:
    """The rclpy team node until shutdown (Ctrl-C); returns `TeamRuntime.summary()`."""
    try:
        import rclpy
        from geometry_msgs.msg import PoseArray, PoseStamped, Twist
        from nav_msgs.msg import OccupancyGrid, Odometry, Path
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import UInt32
        from visualization_msgs.msg import Marker, MarkerArray
    except ImportError as exc:
        raise RosError(f"ROS 2's rclpy and its message packages cannot be imported ({exc}): source a ROS 2 "
                       f"installation (Humble or later) or run the ROS 1 node (--ros 1)") from exc
    ros = cfg.ros
    rclpy.init()
    node = rclpy.create_node("hmasar_team")
    log = log or (lambda text: node.get_logger().info(text))
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    cmd_pub = {r: node.create_publisher(Twist, f"/{r}/cmd_vel", 10) for r in robots}
    plan_pub = {r: node.create_publisher(Path, f"/{r}/plan", latched) for r in robots}
    step_pub = node.create_publisher(UInt32, ros.step_topic, latched)
    known_pub = node.create_publisher(OccupancyGrid, ros.known_map_topic, latched)
    found_pub = node.create_publisher(MarkerArray, "/targets", latched)

    def cmd(robot, v, w):
        msg = Twist()
        msg.linear.x, msg.angular.z = float(v), float(w)
        cmd_pub[robot].publish(msg)

    def plan(robot, waypoints):
        msg = Path()
        msg.header.stamp, msg.header.frame_id = _stamp(waypoints[0][0]), "map"
        for t, x, y, th in waypoints:
            p = PoseStamped()
            p.header.stamp, p.header.frame_id = _stamp(t), "map"
            _pose(p.pose, x, y, th)
            msg.poses.append(p)
        plan_pub[robot].publish(msg)

    def known(t, grid, frame):
        msg = OccupancyGrid()
        msg.header.stamp, msg.header.frame_id = _stamp(t), "map"
        msg.info.resolution, msg.info.width, msg.info.height = float(frame.resolution), frame.width, frame.height
        msg.info.origin.position.x, msg.info.origin.position.y = frame.origin_x, frame.origin_y
        msg.info.origin.orientation.w = 1.0
        msg.data = occupancy_from_known(grid[:frame.height, :frame.width])
        known_pub.publish(msg)

    def found(t, points):
        out = MarkerArray()
        for k, (x, y) in enumerate(points):
            m = Marker()
            m.header.stamp, m.header.frame_id = _stamp(t), "map"
            m.ns, m.id, m.type, m.action = "found", k, MARKER_SPHERE, MARKER_ADD
            _pose(m.pose, x, y, 0.0, 0.1)
            m.scale.x = m.scale.y = m.scale.z = 0.6 * profile.cell_size_m
            m.color.r, m.color.g, m.color.b, m.color.a = 0.5, 0.5, 0.5, 1.0
            out.markers.append(m)
        found_pub.publish(out)

    runtime = TeamRuntime(cfg, policy, robots, profile, Publisher(
        cmd=cmd, plan=plan, step=lambda k, t: step_pub.publish(UInt32(data=int(k))), known=known, found=found),
        max_steps=max_steps, log=log)

    def on_map(msg):
        i = msg.info
        frame = GridFrame(int(i.height), int(i.width), float(i.resolution), float(i.origin.position.x),
                          float(i.origin.position.y))
        runtime.on_map(grid_from_occupancy(msg.data, i.width, i.height), frame)

    def on_odom(robot):
        def handle(msg):
            p = msg.pose.pose
            runtime.on_odom(robot, _seconds(msg.header.stamp), (p.position.x, p.position.y, yaw_of(p.orientation)))
        return handle

    def on_found(robot):
        return lambda msg: runtime.on_detections(robot, [(p.position.x, p.position.y) for p in msg.poses])

    node.create_subscription(OccupancyGrid, "/map", on_map, latched)
    for r in robots:
        node.create_subscription(Odometry, f"/{r}/odom", on_odom(r), 10)
        node.create_subscription(PoseArray, f"/{r}/{ros.detections_topic}", on_found(r), 50)

    def wait(predicate, timeout_s: float, what: str) -> bool:
        start = said = time.monotonic()
        while not predicate():
            rclpy.spin_once(node, timeout_sec=0.05)
            now = time.monotonic()
            if now - start >= timeout_s:
                return False
            if now - said >= LOG_EVERY_S:
                log(f"waiting for {what} ({now - start:.0f} s of {timeout_s:g} s)")
                said = now
        return True

    try:
        if not wait(lambda: runtime.controller is not None or runtime.error, ros.map_timeout_s, "the map on /map"):
            raise RosError(f"no map on /map (nav_msgs/msg/OccupancyGrid) within ros.map_timeout_s = "
                           f"{ros.map_timeout_s:g} s (start a map_server or a simulator)")
        if runtime.error:
            raise runtime.error
        if not wait(lambda: not runtime.missing_odometry(), ros.odom_timeout_s, "every robot's odometry"):
            silent = runtime.missing_odometry()
            odom = sorted(name for name, types in node.get_topic_names_and_types() if "nav_msgs/msg/Odometry" in types)
            raise RosError(f"no odometry from robot(s) {', '.join(silent)} within ros.odom_timeout_s = "
                           f"{ros.odom_timeout_s:g} s; odometry is published on: {', '.join(odom) or 'no topic'}")
        log(f"team of {', '.join(robots)} running policy {getattr(policy, 'name', policy)}")
        while rclpy.ok() and runtime.error is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        if runtime.error:
            raise runtime.error
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return runtime.summary()


__all__ = ["run_team"]
