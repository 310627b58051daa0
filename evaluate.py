"""Evaluate policies headless: `python evaluate.py --policy frontier,rescue,coordinated [key=value ...]`.

Runs every scenario of eval.scenarios and team size of eval.agents for each policy on eval.episodes
maps of eval.maps (episode i on map i), prints one table per (scenario, agents) laid out like the
paper's Tables I and II (SR, ASC, VSC, AFT, VFT), and with --out writes the results as JSON; with
several team sizes it also plots SR and ASC against the number of agents (Figs. 8 and 9). See
hmasar_ti/evaluation.py for the loop, hmasar_ti/tables.py for the tables, hmasar_ti/results.py for
the results files and plots, and hmasar_ti/policies/ for the policies.

--robot NAME (a profile of configs/robots/ or a profile YAML) adds per policy a robot-level
table: the share of feasible steps, the mission time in seconds (minimal step durations, and at the
fixed robot.step_period_s), turns and the largest end-pose error of the replay (kernels/unicycle.py).
--render-belief (with --render K) adds the target belief of docs/rules.md §Belief to the renders as a heat map.
--export DIR writes, for the first K episodes (--export-episodes K, else --render K, else 1), each
agent's timed trajectory (t, x, y, theta, v, omega) as CSV and the true map as a ROS map_server
.yaml + .pgm pair (hmasar_ti/export.py); --export-format rosbag|both writes a ROS bag per episode
instead / as well (--ros-distro noetic: a ROS 1 .bag; humble: rosbag2 sqlite3; jazzy: rosbag2 MCAP;
hmasar_ti/physics/bags.py).
--physics mujoco (with --export DIR) replays the exported episodes in MuJoCo: each agent a
TurtleBot3 body of the --robot profile driven by a pose tracker along the exported plan; prints a
table of tracking errors, wall and robot contacts, clearance and steps completed in the period, and
writes <tag>_physics.json and a PNG of planned against simulated paths (hmasar_ti/physics/,
docs/robot-physics.md).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hmasar_ti.config import CONFIG_DIR, ConfigError, load_config
from hmasar_ti.env import EnvError
from hmasar_ti.evaluation import EvaluationError, evaluate, evaluate_tables
from hmasar_ti.maps import MapError
from hmasar_ti.policies import POLICIES, PolicyError
from hmasar_ti.results import plot_agents, read_json, tables_from_files, write_json
from hmasar_ti.runtime import DeviceError
from hmasar_ti.tables import format_paper_tables, format_tables


def _errors() -> tuple:
    errors = [ConfigError, EnvError, EvaluationError, MapError, PolicyError, DeviceError]
    try:
        from hmasar_ti.checkpoint import CheckpointError
        errors.append(CheckpointError)
    except ImportError:
        pass
    return tuple(errors)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=str(CONFIG_DIR / "eval.yaml"),
                   help="YAML config (default configs/eval.yaml: the paper's protocol)")
    p.add_argument("--tables", action="store_true",
                   help="Tables I and II: every shipped learned model (without and with the hybrid mechanism), "
                        "frontier, rescue and coordinated, 2 agents, the paper's rows beside ours")
    p.add_argument("--seeds", type=int, default=1, metavar="K",
                   help="play every episode K times (eval.seed, eval.seed + 1, ...); intervals resample maps")
    p.add_argument("--policy",
                   help=f"policy name(s), comma-separated: planners {', '.join(sorted(POLICIES))}, "
                        f"or a learned one (hct, happo, ...: its shipped model in models/, or --checkpoint; "
                        f"hct_scratch, happo_scratch, ...: the same algorithm trained from scratch)")
    p.add_argument("--checkpoint", help="checkpoint of the learned policies named in --policy")
    p.add_argument("--hybrid", action=argparse.BooleanOptionalAction, default=None,
                   help="wrap the policies in the hybrid decision mechanism (default: learned policies only)")
    p.add_argument("--out", help="write the results to this JSON file")
    p.add_argument("--render", type=int, default=0, metavar="K",
                   help="save a GIF and a final-frame PNG of the first K episodes of every run")
    p.add_argument("--render-dir", help="folder of the renders (default: <out stem>_renders or renders/)")
    p.add_argument("--render-belief", action="store_true",
                   help="draw the target belief (docs/rules.md §Belief, the belief planner's) as a heat map layer in the renders")
    p.add_argument("--robot", metavar="NAME",
                   help="robot-level feasibility with this profile (configs/robots/NAME.yaml, e.g. "
                        "turtlebot3_burger, or a profile YAML path); cell size and step period from robot.*")
    p.add_argument("--export", metavar="DIR",
                   help="write the timed trajectories (CSV) and ROS maps (.yaml + .pgm) of the first episodes")
    p.add_argument("--export-episodes", type=int, metavar="K",
                   help="episodes to export per run (default: --render K, else 1)")
    p.add_argument("--export-timing", choices=("period", "minimal"), default="period",
                   help="period: env step k starts at k * robot.step_period_s for every agent (default); "
                        "minimal: each agent's steps back to back")
    p.add_argument("--export-format", choices=("csv", "rosbag", "both"), default="csv",
                   help="csv: trajectories + map_server map (default); rosbag: a ROS bag per episode; both")
    p.add_argument("--ros-distro", default="jazzy", metavar="DISTRO",
                   help="bag flavour: noetic (ROS 1 .bag), humble (rosbag2 sqlite3) or jazzy (rosbag2 MCAP, default)")
    p.add_argument("--cmd-vel-stamped", action="store_true", help="bags: cmd_vel as TwistStamped, not Twist")
    p.add_argument("--physics", metavar="ENGINE",
                   help="replay the exported episodes in a physics simulator: mujoco (needs --export DIR)")
    p.add_argument("--physics-ramp", default="profile", metavar="RAMP",
                   help="wheel ramp of the physics replay: profile (the profile's acceleration at the control "
                        "rate, default), gazebo (the TurtleBot3 Gazebo plugin: 30 Hz, 1.0 m/s^2) or none")
    p.add_argument("--plot", help="path prefix of the SR/ASC-against-agents plots (default: the --out stem, "
                                  "else eval); written with several eval.agents")
    p.add_argument("--replot", nargs="+", metavar="JSON",
                   help="draw the SR/ASC-against-agents plots again from results files that --out wrote (several "
                        "files are drawn together, e.g. one per scenario), to --plot PREFIX; evaluates nothing")
    p.add_argument("--tables-from", nargs="+", metavar="JSON",
                   help="print Tables I and II from results files that --out wrote (one per model, say), each "
                        "(policy, scenario) from one file and a scenario's rows from one setting; evaluates nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("overrides", nargs="*", help="dotted.key=value overrides, e.g. eval.agents=[2,3,4,5]")
    args = p.parse_intermixed_args(argv)   # overrides may come before and after the options
    if args.replot:
        if args.tables or args.policy or not args.plot:
            p.error("--replot JSON... draws plots from files: give --plot PREFIX, and neither --policy nor --tables")
        try:
            results = [r for path in args.replot for r in read_json(path)]
        except EvaluationError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        written = plot_agents(results, args.plot)
        if not written:
            print("error: no scenario in these files has results for two or more team sizes", file=sys.stderr)
            return 2
        for path in written:
            print(f"wrote {path}")
        return 0
    if args.tables_from:
        if args.tables or args.policy or args.replot:
            p.error("--tables-from JSON... prints the tables from files: give neither --policy, --tables nor --replot")
        try:
            print(format_paper_tables(tables_from_files(args.tables_from)))
        except EvaluationError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    if bool(args.tables) == bool(args.policy):
        p.error("give --policy NAME[,NAME...] or --tables (not both)")
    if args.tables:
        ignored = [flag for flag, given in (("--checkpoint", args.checkpoint), ("--hybrid/--no-hybrid", args.hybrid is not None),
                                            ("--render", args.render), ("--robot", args.robot), ("--export", args.export),
                                            ("--plot", args.plot)) if given]
        if ignored:
            p.error(f"--tables runs every shipped model with and without the hybrid mechanism and takes none of "
                    f"{', '.join(ignored)}; run those with --policy")
    if args.seeds < 1:
        p.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.render < 0:
        p.error(f"--render must be >= 0, got {args.render}")
    if args.render_belief and not args.render:
        p.error("--render-belief needs --render K")
    if args.export_episodes is not None and args.export_episodes < 1:
        p.error(f"--export-episodes must be >= 1, got {args.export_episodes}")
    if args.export_episodes is not None and not args.export:
        p.error("--export-episodes needs --export DIR")
    if (args.physics or args.export_format != "csv") and not args.export:
        p.error("--physics and --export-format rosbag|both write into the export folder: give --export DIR")
    if args.tables and (args.physics or args.export_format != "csv"):
        p.error("--tables takes neither --physics nor --export-format; run those with --policy")
    t0 = time.perf_counter()
    physics_runs: list = []
    try:
        cfg = load_config(args.config, args.overrides)
        out = Path(args.out) if args.out else None
        render_dir = args.render_dir or (out.with_name(out.stem + "_renders") if out else Path("renders"))
        if args.tables:
            results, missing = evaluate_tables(cfg, progress=not args.no_progress, seeds=args.seeds,
                                               notice=lambda msg: print(msg, file=sys.stderr))
            wall = time.perf_counter() - t0
            print(format_paper_tables(results, missing))
            print(f"\nwall time {wall:.1f} s (including start-up and kernel compilation)")
            if out:
                write_json(results, out, cfg, {"wall_s": round(wall, 2), "left_out": missing,
                                                "argv": sys.argv[1:] if argv is None else argv})
                print(f"wrote {out}")
            return 0
        results = evaluate(cfg, args.policy.split(","), checkpoint=args.checkpoint, hybrid=args.hybrid,
                           progress=not args.no_progress, render=args.render, render_dir=render_dir,
                           notice=lambda msg: print(msg, file=sys.stderr), robot=args.robot,
                           export_dir=args.export, export_episodes=args.export_episodes,
                           export_timing=args.export_timing, seeds=args.seeds, render_belief=args.render_belief,
                           export_format=args.export_format, ros_distro=args.ros_distro,
                           cmd_vel_stamped=args.cmd_vel_stamped, physics=args.physics,
                           physics_ramp=args.physics_ramp, physics_report=physics_runs.append)
    except _errors() as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    print(format_tables(results, cfg))
    if physics_runs:
        from hmasar_ti.physics.report import format_physics
        print()
        print(format_physics(physics_runs))
        for run in physics_runs:
            print(f"wrote {run['file']}")
    print(f"\nwall time {wall:.1f} s (including start-up and kernel compilation)")
    if out:
        write_json(results, out, cfg, {"wall_s": round(wall, 2), "argv": sys.argv[1:] if argv is None else argv})
        print(f"wrote {out}")
    if len({r.agents for r in results}) > 1:
        prefix = args.plot or (str(out.with_suffix("")) if out else "eval")
        for path in plot_agents(results, prefix):
            print(f"wrote {path}")
    if args.render:
        print(f"renders in {render_dir}")
    if args.export:
        print(f"trajectories and maps in {args.export}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
