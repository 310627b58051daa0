"""The evaluation's hooks into the physics check and the bag export (`evaluation.evaluate`).

`check_options` refuses bad options before any simulation: an unknown export format, ROS distro,
physics engine or wheel ramp, physics or bags without an export folder, a missing package of the
robot extra, a profile without the physics keys. `after_export` runs, for one evaluated run, the
bag export (`bags.export_bags`) and the physics replay (`report.physics_run`).
"""
from __future__ import annotations

from pathlib import Path

from ..robot import PHYSICS_KEYS, RobotProfile
from . import PhysicsError, require

EXPORT_FORMATS = ("csv", "rosbag", "both")


def check_options(export_dir, export_format: str, ros_distro: str, physics: str | None, ramp: str,
                  profile: RobotProfile | None) -> None:
    from .bags import check_distro
    from .report import check_engine
    from .tracker import check_ramp
    if export_format not in EXPORT_FORMATS:
        raise PhysicsError(f"export format {export_format!r} is not one of {', '.join(EXPORT_FORMATS)}")
    check_distro(ros_distro)
    if export_format != "csv":
        if export_dir is None:
            raise PhysicsError(f"export format {export_format!r} needs an export folder (--export DIR)")
        require("rosbags")
    if physics is not None:
        check_engine(physics)
        check_ramp(ramp)
        if export_dir is None:
            raise PhysicsError("the physics check writes into the export folder: give --export DIR")
        require("mujoco")
        if profile is not None:
            for key in PHYSICS_KEYS:
                profile.physics_value(key)


def after_export(run_cfg, maps, res, count: int, out_dir: Path, profile: RobotProfile, timing: str,
                 export_format: str, distro: str, stamped: bool, physics: str | None, ramp: str,
                 report, notice) -> None:
    if export_format in ("rosbag", "both"):
        from .bags import export_bags
        export_bags(run_cfg, maps, res, count, out_dir, profile, distro=distro, timing=timing, stamped=stamped)
    if physics is not None:
        from .report import physics_run
        out = physics_run(run_cfg, maps, res, count, profile, out_dir, ramp=ramp, timing=timing, engine=physics,
                          notice=notice)
        if report is not None:
            report(out)


__all__ = ["check_options", "after_export", "EXPORT_FORMATS"]
