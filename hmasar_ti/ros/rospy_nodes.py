"""The ROS 1 team node (rospy) and the helpers that the simulator node (`rospy_sim`) shares.

Team node `hmasar_team`: subscribes /map (nav_msgs/OccupancyGrid), /<robot>/odom
(nav_msgs/Odometry) and /<robot>/<ros.detections_topic> (geometry_msgs/PoseArray); publishes
/<robot>/cmd_vel (geometry_msgs/Twist), /<robot>/plan (nav_msgs/Path, latched), /targets
(visualization_msgs/MarkerArray: the targets found), ros.known_map_topic (nav_msgs/OccupancyGrid,
latched) and ros.step_topic (std_msgs/UInt32). Logic: `team.TeamRuntime`.

Every wait is bounded and logged: no master (`wait_for_master`), no /map, a robot without
odometry.
"""
from __future__ import annotations

import socket
import time

from . import RosError
from .grid import GridFrame, grid_from_occupancy, occupancy_from_known, quaternion_of, yaw_of
from .team import Publisher, TeamRuntime

RESEND_S = 0.5
LOG_EVERY_S = 5.0
MARKER_SPHERE, MARKER_ADD, MARKER_DELETE = 2, 0, 2


def import_rospy():
    try:
        import rospy
    except ImportError as exc:
        raise RosError(f"ROS 1's rospy cannot be imported ({exc}): apt-get install ros-core python3-rospy "
                       f"python3-geometry-msgs python3-nav-msgs python3-tf2-msgs python3-visualization-msgs, and "
                       f"give the venv Debian's packages (README, Set up)") from exc
    return rospy


def wait_for_master(timeout_s: float, log=print) -> str:
    """The master's URI once it answers; a RosError naming ROS_MASTER_URI after timeout_s seconds."""
    import rosgraph
    uri = rosgraph.get_master_uri()
    deadline = time.monotonic() + float(timeout_s)
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(1.0)
    try:
        while True:
            try:
                rosgraph.Master("/hmasar_probe").getPid()
                return uri
            except Exception as exc:        # refused, unreachable, timed out or not a master
                last = exc
            if time.monotonic() >= deadline:
                raise RosError(f"no ROS master answers at ROS_MASTER_URI = {uri} within {timeout_s:g} s ({last}); "
                               f"start one (roscore -p PORT) and export ROS_MASTER_URI=http://HOST:PORT")
            time.sleep(0.2)
    finally:
        socket.setdefaulttimeout(previous)


def topics_of_type(msgtype: str) -> list[str]:
    import rosgraph
    try:
        return sorted(t for t, ty in rosgraph.Master("/hmasar_probe").getPublishedTopics("") if ty == msgtype)
    except Exception:
        return []


def stamp_of(rospy, t: float):
    return rospy.Time.from_sec(max(float(t), 0.0))


def pose_into(msg_pose, x: float, y: float, theta: float, z: float = 0.0):
    msg_pose.position.x, msg_pose.position.y, msg_pose.position.z = x, y, z
    q = quaternion_of(theta)
    msg_pose.orientation.x, msg_pose.orientation.y, msg_pose.orientation.z, msg_pose.orientation.w = q
    return msg_pose


def occupancy_message(rospy, data, frame: GridFrame, t: float):
    from nav_msgs.msg import OccupancyGrid
    msg = OccupancyGrid()
    msg.header.stamp, msg.header.frame_id = stamp_of(rospy, t), "map"
    msg.info.resolution, msg.info.width, msg.info.height = frame.resolution, frame.width, frame.height
    msg.info.origin.position.x, msg.info.origin.position.y = frame.origin_x, frame.origin_y
    msg.info.origin.orientation.w = 1.0
    msg.data = data
    return msg


def markers(rospy, points, t: float, ns: str, rgb: tuple, size: float):
    """A sphere marker per point (x, y); a point None deletes marker k (a target that left the world)."""
    from visualization_msgs.msg import Marker, MarkerArray
    out = MarkerArray()
    for k, point in enumerate(points):
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp_of(rospy, t), "map"
        m.ns, m.id, m.type, m.action = ns, k, MARKER_SPHERE, MARKER_ADD if point is not None else MARKER_DELETE
        x, y = point if point is not None else (0.0, 0.0)
        pose_into(m.pose, x, y, 0.0, 0.1)
        m.scale.x = m.scale.y = m.scale.z = size
        m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, 1.0)
        out.markers.append(m)
    return out


def _wait(predicate, timeout_s: float, what: str, log) -> bool:
    """Poll `predicate` for at most timeout_s wall seconds, logging what is awaited every LOG_EVERY_S."""
    start = time.monotonic()
    said = start
    while not predicate():
        now = time.monotonic()
        if now - start >= timeout_s:
            return False
        if now - said >= LOG_EVERY_S:
            log(f"waiting for {what} ({now - start:.0f} s of {timeout_s:g} s)")
            said = now
        time.sleep(0.05)
    return True


def run_team(cfg, policy, robots: list[str], profile, max_steps: int | None = None, log=None) -> dict:
    """The rospy team node until shutdown (SIGINT); returns `TeamRuntime.summary()`."""
    rospy = import_rospy()
    from geometry_msgs.msg import PoseArray, PoseStamped, Twist
    from nav_msgs.msg import OccupancyGrid, Odometry, Path
    from std_msgs.msg import UInt32
    from visualization_msgs.msg import MarkerArray
    ros = cfg.ros
    wait_for_master(ros.master_timeout_s)
    rospy.init_node("hmasar_team")
    log = log or rospy.loginfo
    cmd_pub = {r: rospy.Publisher(f"/{r}/cmd_vel", Twist, queue_size=10, tcp_nodelay=True) for r in robots}
    plan_pub = {r: rospy.Publisher(f"/{r}/plan", Path, queue_size=1, latch=True) for r in robots}
    step_pub = rospy.Publisher(ros.step_topic, UInt32, queue_size=10, latch=True, tcp_nodelay=True)
    known_pub = rospy.Publisher(ros.known_map_topic, OccupancyGrid, queue_size=1, latch=True)
    found_pub = rospy.Publisher("/targets", MarkerArray, queue_size=1, latch=True)

    def cmd(robot, v, w):
        msg = Twist()
        msg.linear.x, msg.angular.z = v, w
        cmd_pub[robot].publish(msg)

    def plan(robot, waypoints):
        msg = Path()
        msg.header.stamp, msg.header.frame_id = stamp_of(rospy, waypoints[0][0]), "map"
        for t, x, y, th in waypoints:
            p = PoseStamped()
            p.header.stamp, p.header.frame_id = stamp_of(rospy, t), "map"
            pose_into(p.pose, x, y, th)
            msg.poses.append(p)
        plan_pub[robot].publish(msg)

    def known(t, grid, frame):
        known_pub.publish(occupancy_message(rospy, occupancy_from_known(grid[:frame.height, :frame.width]), frame, t))

    runtime = TeamRuntime(cfg, policy, robots, profile, Publisher(
        cmd=cmd, plan=plan, step=lambda k, t: step_pub.publish(UInt32(k)), known=known,
        found=lambda t, pts: found_pub.publish(markers(rospy, pts, t, "found", (0.5, 0.5, 0.5),
                                                       0.6 * profile.cell_size_m))),
        max_steps=max_steps, log=log)

    def on_map(msg):
        i = msg.info
        frame = GridFrame(int(i.height), int(i.width), float(i.resolution), float(i.origin.position.x),
                          float(i.origin.position.y))
        runtime.on_map(grid_from_occupancy(msg.data, i.width, i.height), frame)

    def on_odom(robot):
        def handle(msg):
            p = msg.pose.pose
            runtime.on_odom(robot, msg.header.stamp.to_sec(), (p.position.x, p.position.y, yaw_of(p.orientation)))
        return handle

    def on_found(robot):
        return lambda msg: runtime.on_detections(robot, [(p.position.x, p.position.y) for p in msg.poses])

    rospy.Subscriber("/map", OccupancyGrid, on_map, queue_size=1)
    for r in robots:
        rospy.Subscriber(f"/{r}/odom", Odometry, on_odom(r), queue_size=10, tcp_nodelay=True)
        rospy.Subscriber(f"/{r}/{ros.detections_topic}", PoseArray, on_found(r), queue_size=50)
    if not _wait(lambda: runtime.controller is not None or runtime.error or rospy.is_shutdown(), ros.map_timeout_s,
                 "the map on /map (nav_msgs/OccupancyGrid)", log):
        others = [t for t in topics_of_type("nav_msgs/OccupancyGrid") if t not in ("/map", ros.known_map_topic)]
        raise RosError(f"no map on /map (nav_msgs/OccupancyGrid) within ros.map_timeout_s = {ros.map_timeout_s:g} s; "
                       f"other OccupancyGrid topics: {', '.join(others) or 'none'} (start a map_server or the "
                       f"simulator node)")
    if runtime.error:
        raise runtime.error
    if not _wait(lambda: not runtime.missing_odometry() or rospy.is_shutdown(), ros.odom_timeout_s,
                 "odometry of " + ", ".join(f"/{r}/odom" for r in robots), log):
        silent = runtime.missing_odometry()
        odom = topics_of_type("nav_msgs/Odometry")
        raise RosError(f"no odometry from robot(s) {', '.join(silent)} on {', '.join(f'/{r}/odom' for r in silent)} "
                       f"within ros.odom_timeout_s = {ros.odom_timeout_s:g} s; odometry is published on: "
                       f"{', '.join(odom) or 'no topic'} (check --robots)")
    log(f"team of {', '.join(robots)} running policy {getattr(policy, 'name', policy)}")
    try:
        while not rospy.is_shutdown() and runtime.error is None:
            time.sleep(0.1)
    except KeyboardInterrupt:       # rospy's SIGINT handler shuts the node down, then Python's raises this
        pass
    if runtime.error:
        rospy.signal_shutdown("the team failed")
        raise runtime.error
    return runtime.summary()


__all__ = ["run_team", "wait_for_master", "import_rospy", "topics_of_type", "occupancy_message", "markers", "pose_into",
           "stamp_of", "RESEND_S"]
