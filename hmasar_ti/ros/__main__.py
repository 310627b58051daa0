"""python -m hmasar_ti.ros team|sim|closed_loop ... (docs/ros-team.md).

    team         the team node: --policy NAME --robots tb3_0,tb3_1 [--scenario alpha|beta]
                 [--checkpoint PATH] [--hybrid | --no-hybrid] [--max-steps T] [--ros 1|2]
    sim          the simulator node: --scenario --agents N --map SOURCE:INDEX --max-steps T --out SIM.json
    closed_loop  both against ROS_MASTER_URI: --policy --scenario --agents --map --max-steps --out RESULT.json

Every command takes --config FILE (repeatable) and trailing key=value overrides of the project's
config. Bad input (an unknown policy, a map that does not load, no master, no /map, a robot
without odometry) ends with `error: ...` on stderr and exit status 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..checkpoint import CheckpointError
from ..config import ConfigError
from ..env import EnvError
from ..maps import MapError
from ..policies import PolicyError
from ..runtime import DeviceError
from . import RosError

ERRORS = (ConfigError, CheckpointError, EnvError, MapError, PolicyError, DeviceError, RosError)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", action="append", default=None, help="YAML config on top of configs/default.yaml")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides, e.g. ros.control_hz=30")


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="python -m hmasar_ti.ros", description=__doc__.split("\n\n")[0])
    sub = top.add_subparsers(dest="command", required=True)
    team = sub.add_parser("team", help="the team node: a policy driving the robots")
    team.add_argument("--policy", required=True, help="a planner (belief, coordinated, ...) or a learned policy (hct)")
    team.add_argument("--robots", required=True, help="robot namespaces, comma-separated (tb3_0,tb3_1)")
    team.add_argument("--scenario", choices=("alpha", "beta"), default=None, help="default: env.scenario")
    team.add_argument("--checkpoint", default=None, help="a learned policy's checkpoint (default: its shipped model)")
    hyb = team.add_mutually_exclusive_group()
    hyb.add_argument("--hybrid", dest="hybrid", action="store_true", default=None,
                     help="wrap the policy in the hybrid decision mechanism (default for learned policies)")
    hyb.add_argument("--no-hybrid", dest="hybrid", action="store_false")
    team.add_argument("--max-steps", type=int, default=None, help="decisions before the team holds (env.max_steps)")
    team.add_argument("--summary", default=None, help="write the team's summary JSON here on shutdown")
    team.add_argument("--ros", choices=("1", "2"), default="1", help="ROS 1 (rospy, run here) or ROS 2 (rclpy)")
    _common(team)
    sim = sub.add_parser("sim", help="the simulator node standing in for Gazebo")
    _episode_args(sim)
    _common(sim)
    loop = sub.add_parser("closed_loop", help="simulator and team against ROS_MASTER_URI, one episode")
    loop.add_argument("--policy", required=True)
    loop.add_argument("--checkpoint", default=None)
    hyb = loop.add_mutually_exclusive_group()
    hyb.add_argument("--hybrid", dest="hybrid", action="store_true", default=None)
    hyb.add_argument("--no-hybrid", dest="hybrid", action="store_false")
    loop.add_argument("--timeout", type=float, default=None, help="wall seconds before the run is stopped as hung")
    _episode_args(loop)
    _common(loop)
    return top


def _episode_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", choices=("alpha", "beta"), required=True)
    p.add_argument("--agents", type=int, required=True)
    p.add_argument("--map", required=True, help="SOURCE:INDEX: a map source (generated:COUNT:SEED, FILE.npz, ...) "
                                                "or validation (eval.maps), and the map's index in it")
    p.add_argument("--max-steps", type=int, required=True, help="decisions of the team (grid steps) at most")
    p.add_argument("--out", required=True, help="the result JSON")


def _config(args, scenario: str | None, agents: int | None):
    import torch

    from ..config import load_config
    from ..evaluation import run_config
    cfg = load_config(args.config, args.overrides)
    cfg = run_config(cfg, scenario or cfg.env.scenario, agents or cfg.env.num_agents)
    if cfg.ros.torch_threads:
        torch.set_num_threads(int(cfg.ros.torch_threads))
    return cfg


def _team(args) -> int:
    from ..robot import robot_from_config
    from .live import resolve_policy
    robots = [r.strip().strip("/") for r in args.robots.split(",") if r.strip().strip("/")]
    if not robots or len(set(robots)) != len(robots):
        raise RosError(f"--robots {args.robots!r}: expected distinct robot namespaces, comma-separated (tb3_0,tb3_1)")
    cfg = _config(args, args.scenario, len(robots))
    if args.max_steps is not None and args.max_steps < 1:
        raise RosError(f"--max-steps {args.max_steps}: expected a positive number of decisions")
    policy = resolve_policy(args.policy, cfg, args.checkpoint, args.hybrid)
    profile = robot_from_config(cfg)
    if args.ros == "2":
        from .rclpy_node import run_team
    else:
        from .rospy_nodes import run_team
    summary = run_team(cfg, policy, robots, profile, args.max_steps)
    if args.summary:
        from ..atomic import atomic_write_text
        atomic_write_text(args.summary, json.dumps(summary) + "\n")
    return 0


def _sim(args) -> int:
    from ..atomic import atomic_write_text
    from ..robot import robot_from_config
    from .closed_loop import load_episode_map
    from .rospy_sim import run_sim
    cfg = _config(args, args.scenario, args.agents)
    maps, index = load_episode_map(cfg, args.map)
    result = run_sim(cfg, maps, index, robot_from_config(cfg), args.max_steps)
    atomic_write_text(args.out, json.dumps(result) + "\n")
    return 0


def _closed_loop(args) -> int:
    from .closed_loop import run_closed_loop
    if args.max_steps < 1 or args.agents < 1:
        raise RosError(f"--max-steps {args.max_steps}, --agents {args.agents}: expected positive numbers")
    r = run_closed_loop(args.policy, args.scenario, args.agents, args.map, args.max_steps, Path(args.out),
                        args.config, args.overrides, args.checkpoint, args.hybrid, args.timeout)
    print(f"{r['policy']} {r['scenario']} {r['agents']} robots, map {r['map']}: found {r['found']}/{r['targets']}, "
          f"steps {r['steps']}, mission {r['mission_time_s']:.1f} s simulated, wall contacts {sum(r['wall_contacts'])}, "
          f"{r['wall_per_sim_s']:.3f} wall s per simulated s; {args.out}")
    return 0


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return {"team": _team, "sim": _sim, "closed_loop": _closed_loop}[args.command](args)
    except ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
