"""The ROS 1 simulator node `hmasar_sim` (rospy), standing in for Gazebo and the TurtleBot3 drivers.

Publishes /clock (rosgraph_msgs/Clock), /map (nav_msgs/OccupancyGrid, latched), /tf_static
(latched: <robot>/base_footprint -> <robot>/base_link), /tf (map -> <robot>/odom, the identity,
and <robot>/odom -> <robot>/base_footprint, the true pose), /<robot>/odom (nav_msgs/Odometry),
/<robot>/<ros.detections_topic> (geometry_msgs/PoseArray: the targets it found, once each) and
/sim/targets (visualization_msgs/MarkerArray: the true targets, green); takes /<robot>/cmd_vel
(geometry_msgs/Twist) and ros.step_topic (std_msgs/UInt32, the team's decisions).

Lockstep: at every control tick it publishes the clock, the tf and the odometry, then waits for
one command per robot, re-sending the tick every RESEND_S of wall time while one is missing, for
at most ros.command_timeout_s (ros.startup_timeout_s before the team's first commands): a robot
that misses it keeps its last command (logged); no robot answering is an error. Then the world
(`sim.SimWorld`) advances one tick. The episode ends when every target is found, when the team
has taken --max-steps decisions, or (a team that stopped deciding) after
max_steps x (step period + ros.late_wait_s) + SLACK_S simulated seconds.
"""
from __future__ import annotations

import threading
import time

from . import RosError
from .grid import occupancy_from_grid, quaternion_of
from .rospy_nodes import RESEND_S, import_rospy, markers, occupancy_message, pose_into, stamp_of, wait_for_master
from .sim import SimWorld

SLACK_S = 60.0
BASE_LINK_Z_M = 0.010


def run_sim(cfg, maps, index: int, profile, max_steps: int, log=None) -> dict:
    """Run one episode of the simulator node; returns its result (see `closed_loop.RESULT_KEYS`)."""
    rospy = import_rospy()
    from geometry_msgs.msg import Pose, PoseArray, TransformStamped, Twist
    from nav_msgs.msg import OccupancyGrid, Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import UInt32
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray
    ros = cfg.ros
    world = SimWorld(cfg, maps, index, profile, ros.control_hz, ros.wheel_ramp, ros.trajectory_hz)
    n = world.num_agents
    robots = [f"tb3_{i}" for i in range(n)]
    wait_for_master(ros.master_timeout_s)
    rospy.init_node("hmasar_sim")
    log = log or rospy.loginfo
    warn = rospy.logwarn
    clock_pub = rospy.Publisher("/clock", Clock, queue_size=10)
    tf_pub = rospy.Publisher("/tf", TFMessage, queue_size=10)
    static_pub = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
    map_pub = rospy.Publisher("/map", OccupancyGrid, queue_size=1, latch=True)
    odom_pub = [rospy.Publisher(f"/{r}/odom", Odometry, queue_size=10, tcp_nodelay=True) for r in robots]
    # not latched: a find is an event, and a team that connects later must not count it again
    found_pub = [rospy.Publisher(f"/{r}/{ros.detections_topic}", PoseArray, queue_size=10) for r in robots]
    truth_pub = rospy.Publisher("/sim/targets", MarkerArray, queue_size=1)
    cond = threading.Condition()
    team_step = [-1]

    def on_cmd(i):
        def handle(msg):
            with cond:
                world.set_command(i, msg.linear.x, msg.angular.z)
                cond.notify_all()
        return handle

    def on_step(msg):
        with cond:
            team_step[0] = max(team_step[0], int(msg.data))
            cond.notify_all()

    for i, r in enumerate(robots):
        rospy.Subscriber(f"/{r}/cmd_vel", Twist, on_cmd(i), queue_size=10, tcp_nodelay=True)
    rospy.Subscriber(ros.step_topic, UInt32, on_step, queue_size=10, tcp_nodelay=True)

    def transform(t, parent, child, x=0.0, y=0.0, th=0.0, z=0.0):
        msg = TransformStamped()
        msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp_of(rospy, t), parent, child
        msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = x, y, z
        r = msg.transform.rotation
        r.x, r.y, r.z, r.w = quaternion_of(th)
        return msg

    def publish_tick():
        t = world.t
        stamp = stamp_of(rospy, t)
        clock_pub.publish(Clock(clock=stamp))
        poses, speeds = world.poses(), world.velocities()
        tf = TFMessage()
        for i, r in enumerate(robots):
            x, y, th = poses[i]
            tf.transforms += [transform(t, "map", f"{r}/odom"), transform(t, f"{r}/odom", f"{r}/base_footprint", x, y, th)]
        tf_pub.publish(tf)
        for i, r in enumerate(robots):
            msg = Odometry()
            msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, f"{r}/odom", f"{r}/base_footprint"
            pose_into(msg.pose.pose, *poses[i])
            msg.twist.twist.linear.x, msg.twist.twist.angular.z = speeds[i]
            odom_pub[i].publish(msg)

    map_pub.publish(occupancy_message(rospy, occupancy_from_grid(world.grid), world.frame, 0.0))
    static_pub.publish(TFMessage(transforms=[transform(0.0, f"{r}/base_footprint", f"{r}/base_link", z=BASE_LINK_Z_M)
                                             for r in robots]))
    period = profile.step_period_s
    limit_s = max_steps * (period + float(ros.late_wait_s)) + SLACK_S
    steps_at_find: list[int] = []
    missed: set = set()
    end, wall0 = None, None
    while end is None:
        if rospy.is_shutdown():
            raise RosError("the simulator node was shut down before the episode ended")
        with cond:
            counts = list(world.commands_received)
        publish_tick()
        first = wall0 is None
        limit = float(ros.startup_timeout_s if first else ros.command_timeout_s)
        start = said = resent = time.monotonic()
        with cond:
            while any(world.commands_received[i] <= counts[i] for i in range(n)) and not rospy.is_shutdown():
                now = time.monotonic()
                if now - start >= limit:
                    break
                if now - resent >= RESEND_S:
                    publish_tick()
                    resent = now
                if first and now - said >= 10.0:
                    log(f"waiting for the team's commands on {', '.join(f'/{r}/cmd_vel' for r in robots)} "
                        f"({now - start:.0f} s of ros.startup_timeout_s = {limit:g} s)")
                    said = now
                cond.wait(0.02)
            missing = [robots[i] for i in range(n) if world.commands_received[i] <= counts[i]]
            step_now = team_step[0]
        if rospy.is_shutdown():
            raise RosError("the simulator node was shut down before the episode ended")
        if len(missing) == n:
            what = "ros.startup_timeout_s" if first else "ros.command_timeout_s"
            raise RosError(f"no velocity command on {', '.join(f'/{r}/cmd_vel' for r in robots)} within {what} = "
                           f"{limit:g} s (simulated t = {world.t:.2f} s): is the team node running for robots "
                           f"{', '.join(robots)}?")
        for r in set(missing) - missed:
            warn(f"{r}: no command within ros.command_timeout_s at t = {world.t:.2f} s; it keeps its last one")
        missed |= set(missing)
        if first:
            wall0 = time.perf_counter()
            log(f"the team answers; episode running ({n} robots, {world.num_targets} targets)")
        detections = world.advance()
        for entry in world.found[len(world.found) - len(detections):]:
            entry["team_step"] = step_now + 1      # the move under way when it was found, as the grid counts it
            steps_at_find.append(step_now + 1)
        for i, k, x, y in detections:
            msg = PoseArray()
            msg.header.stamp, msg.header.frame_id = stamp_of(rospy, world.t), "map"
            msg.poses.append(pose_into(Pose(), x, y, 0.0))
            found_pub[i].publish(msg)
            log(f"{robots[i]} found target {k} at ({x:.2f}, {y:.2f}) m, t = {world.t:.2f} s")
        if world.ticks % world.sample_every == 0:
            q = world.target_positions()
            truth_pub.publish(markers(rospy, [tuple(p) if p[0] == p[0] else None for p in q], world.t, "targets",
                                      (0.1, 0.8, 0.2), 0.6 * profile.cell_size_m))
        if len(world.found) >= world.num_targets:
            end = "all targets found"
        elif step_now >= max_steps:
            end = "step limit"
        elif world.t >= limit_s:
            end = "simulated-time limit (the team stopped deciding)"
    wall_s = time.perf_counter() - wall0
    success = len(world.found) >= world.num_targets
    summary = world.summary()
    return {"robots": robots, "end": end, "success": success, "steps": steps_at_find[-1] if success else max_steps,
            "mission_time_s": world.found[-1]["t"] if success else round(world.t, 4), "wall_s": round(wall_s, 3),
            "wall_per_sim_s": round(wall_s / world.t, 5) if world.t else None, "team_steps": team_step[0],
            "robots_missing_commands": sorted(missed), **summary}


__all__ = ["run_sim", "SLACK_S"]
