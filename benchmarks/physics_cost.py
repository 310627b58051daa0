"""The physics check (MuJoCo) over cell sizes and robot profiles: contacts, clearance, tracking errors,
steps completed in the period, and the wall time per simulated second.

For each profile and cell size it runs `evaluate()` of the policy on the first --episodes maps of
eval.maps (default configs/eval.yaml: the validation maps) with --physics mujoco, exporting
--episodes episodes, and prints one row per run (hmasar_ti.physics.report.format_physics); with
--out it writes the summaries as JSON. Cell sizes above 0.25 m run with robot.step_period_s =
--period-large (the slowest step of both profiles at 0.35 m, a 180 degree turn and a cell, is
3.75 s, beyond the default 3.5 s).

run: python benchmarks/physics_cost.py [--policy coordinated] [--episodes 5] [--scenarios alpha]
     [--cells 0.25,0.30,0.35] [--robots turtlebot3_burger,turtlebot3_waffle_pi] [--ramp profile]
     [--no-wait-for-leader] [--out benchmarks/results/physics_cost.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.atomic import atomic_write_text  # noqa: E402
from hmasar_ti.config import CONFIG_DIR  # noqa: E402
from hmasar_ti.evaluation import evaluate  # noqa: E402
from hmasar_ti.physics.report import format_physics  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="coordinated")
    p.add_argument("--hybrid", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--scenarios", default="alpha")
    p.add_argument("--cells", default="0.25,0.30,0.35")
    p.add_argument("--robots", default="turtlebot3_burger,turtlebot3_waffle_pi")
    p.add_argument("--ramp", default="profile")
    p.add_argument("--period-large", type=float, default=4.0)
    p.add_argument("--wait-for-leader", action=argparse.BooleanOptionalAction, default=True,
                   help="robot.wait_for_leader (default on): a follower waits for its leader's drive")
    p.add_argument("--out")
    args = p.parse_args(argv)
    runs = []
    t0 = time.perf_counter()
    for robot in args.robots.split(","):
        for cell in (float(c) for c in args.cells.split(",")):
            period = 3.5 if cell <= 0.25 else args.period_large
            cfg = load_config(CONFIG_DIR / "eval.yaml", [f"eval.episodes={args.episodes}",
                                                         f"eval.num_envs={args.episodes}",
                                                         f"eval.scenarios=[{args.scenarios}]", "eval.agents=[2]",
                                                         f"robot.cell_size_m={cell}", f"robot.step_period_s={period}",
                                                         f"robot.wait_for_leader={str(args.wait_for_leader).lower()}"])
            with tempfile.TemporaryDirectory() as tmp:
                evaluate(cfg, [args.policy], hybrid=args.hybrid, progress=False, robot=robot, export_dir=tmp,
                         export_episodes=args.episodes, export_format="csv", physics="mujoco",
                         physics_ramp=args.ramp, physics_report=runs.append, notice=lambda m: None)
            runs[-1]["step_period_s"] = period
            runs[-1]["wait_for_leader"] = args.wait_for_leader
            print(format_physics(runs[-1:]).splitlines()[-1], flush=True)
    print(format_physics(runs))
    wall = time.perf_counter() - t0
    print(f"\nwall time {wall:.0f} s on {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    if args.out:
        for r in runs:
            r.pop("file", None)
        atomic_write_text(args.out, json.dumps({"argv": sys.argv[1:] if argv is None else argv, "wall_s": wall,
                                                "runs": runs}, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
