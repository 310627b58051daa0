"""A live ROS team: any policy of `hmasar_ti.policies` driving robots that report their own poses,
and a MuJoCo simulator node that stands in for Gazebo (docs/ros-team.md).

* `grid`        the occupancy grid's frame: cells, centres, snapping, OccupancyGrid data.
* `live`        one live episode's SearchEnv state (known map, last-seen steps, found targets)
                written from the robots' cells, and the policy asked for their next cells.
* `team`        the team controller, which knows no ROS: decisions every robot.step_period_s, the
                late-robot rule, waypoints and velocity commands from physics.tracker.
* `sim`         the simulated world, which knows no ROS: the MuJoCo robots of physics.world, the
                targets' random walk moved smoothly between cells, detection by range and line of
                sight, beta's spawn rule, wall contacts.
* `rospy_nodes` the ROS 1 team node (run and tested here) and the message helpers.
* `rospy_sim`   the ROS 1 simulator node, standing in for Gazebo and the TurtleBot3 drivers.
* `rclpy_node`  the ROS 2 team node of the same shape (written against rclpy's API, not run here).
* `closed_loop` one episode against the master in ROS_MASTER_URI: simulator and team as two
                processes, the result JSON and its picture.

`python -m hmasar_ti.ros team|sim|closed_loop ...` runs them; the `ros:` section of
configs/default.yaml holds their settings.
"""
from __future__ import annotations

from ..robot import RobotError


class RosError(RobotError):
    """A live-team input is unusable (map, robot name, topic, master) or a bounded wait ran out."""


__all__ = ["RosError"]
