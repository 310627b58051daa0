"""The robot check in a physics simulator and ROS bags of evaluated episodes (the `robot` extra).

* `world`   the MuJoCo model of one episode: the true map's walls as boxes (runs of wall cells
            merged), each agent a differential-drive TurtleBot3 body built from its profile.
* `tracker` a closed-loop pose tracker (Kanayama) that turns an exported timed plan
            (`export.trajectory_rows`) into wheel commands, with the wheel ramp of the profile or
            of the TurtleBot3 Gazebo plugin.
* `replay`  the replay of exported episodes in MuJoCo, its per-agent numbers, table, JSON and PNG.
* `bags`    ROS 1 (.bag) and ROS 2 (MCAP / sqlite3) bags of exported episodes, written with rosbags.

`evaluate.py --robot NAME --physics mujoco --export DIR` and `--export-format rosbag|both` drive
them; docs/robot-physics.md has the commands and the measured numbers. mujoco and rosbags are
optional packages (`pip install -e ".[robot]"`); `require` turns their absence into a clear error.
"""
from __future__ import annotations

import importlib

from ..robot import RobotError

EXTRA_HINT = 'pip install -e ".[robot]"'


class PhysicsError(RobotError):
    """The physics check or the bag export cannot run: a missing package or a bad option."""


def require(module: str):
    """Import `module` (mujoco, rosbags...) or raise a PhysicsError that names it and the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        raise PhysicsError(f"this needs the Python package {top!r}, which is not installed ({exc}); "
                           f"install the robot extra: {EXTRA_HINT}") from exc


__all__ = ["PhysicsError", "require", "EXTRA_HINT"]
