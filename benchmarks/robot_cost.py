"""Cost of the robot-level check per env step (kernels/unicycle.py through RobotTracker.update) beside
the simulator step (SearchEnv.step), at E environments and N agents. Prints a markdown table.

The tracker is fed recorded steps of the frontier planner (mostly one-cell moves with turns, as in
an evaluation), so the Euler replay runs its real number of control periods (123 to 323 per move at
dt = 0.01 s). Rows: the env step with random actions (as benchmarks/sim_throughput.py), the
frontier planner's act + step, the tracker update with the replay and without it (analytic timing
only), and the evaluator's glue per step (the copy of the positions and the new cells from the
actions). Each number is the median of --repeats timed runs of --steps steps.

run: python benchmarks/robot_cost.py [--envs 1024] [--agents 2] [--device cpu]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.evaluation import robot_profile  # noqa: E402
from hmasar_ti.maps import resolve_eval_maps  # noqa: E402
from hmasar_ti.policies import make_policy  # noqa: E402
from hmasar_ti.robot_tracker import RobotTracker, moved_cells  # noqa: E402
from sim_throughput import median_time, random_stepper  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


def median_ms(fn, repeats: int, inner: int, sync) -> float:
    return median_time(fn, repeats, inner, sync) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--robot", default="turtlebot3_burger")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=16, help="steps per timed repeat")
    args = parser.parse_args()

    cfg = load_config(None, [f"device={args.device}", f"env.num_agents={args.agents}", "env.collision=forbid"])
    maps = resolve_eval_maps(cfg)  # eval.maps, the validation maps (their fallback, with a notice, without ../shared)
    source = maps.source
    E, N = args.envs, args.agents
    env = SearchEnv(cfg, maps, E, seed=0, keep_final_obs=False, history_len=int(cfg.hybrid.window))
    env.reset()
    dev = env.device
    sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
    profile = robot_profile(cfg, args.robot)
    print(f"# robot_cost: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch threads "
          f"{torch.get_num_threads()}, device {args.device}, maps {Path(source.split(':')[0]).name}, E={E}, N={N}, "
          f"robot {profile.name} (dt {profile.control_dt_s} s), median of {args.repeats} x {args.steps} steps")

    # the simulator step with random actions
    sim_step, pool = random_stepper(env, N)
    for _ in range(5):
        sim_step()
    sim_ms = median_ms(sim_step, args.repeats, args.steps, sync)

    # the frontier planner's steps: timed, and recorded as (prev, new, done) for the tracker
    policy = make_policy("frontier", cfg)
    env.reset()
    policy.reset(env)
    prev = torch.zeros_like(env.agent_pos)
    new_buf = torch.zeros_like(env.agent_pos)
    recorded = []

    def plan_step(record: bool = False):
        actions = policy.act(env)
        prev.copy_(env.agent_pos)
        _, _, done, info = env.step(actions)
        if record:
            recorded.append((prev.clone(), moved_cells(prev, actions, info.collided), done.clone()))

    for _ in range(32):
        plan_step(record=True)
    plan_ms = median_ms(plan_step, args.repeats, args.steps, sync)
    moved = torch.stack([(r[1] != r[0]).any(-1) for r in recorded]).float().mean().item()

    rows = [("SearchEnv.step, random actions", sim_ms), ("frontier act + SearchEnv.step", plan_ms)]
    for replay in (True, False):
        tracker = RobotTracker(profile, E, N, dev, replay=replay, num_episodes=E)
        j = [0]

        def update():
            p, q, d = recorded[j[0] % len(recorded)]
            j[0] += 1
            tracker.update(p, q, d, env.episode)

        for _ in range(5):
            update()
        rows.append((f"RobotTracker.update, replay {'on (dt 0.01 s)' if replay else 'off'}",
                     median_ms(update, args.repeats, args.steps, sync)))
    acts = pool[0]
    collided = torch.zeros((E, N), dtype=torch.bool, device=dev)

    def glue():
        prev.copy_(env.agent_pos)
        moved_cells(prev, acts, collided, new_buf)

    rows.append(("evaluator glue (position copy, moved_cells launch)", median_ms(glue, args.repeats, args.steps, sync)))
    print(f"# share of agent steps that move in the recorded frontier steps: {100 * moved:.1f} %")
    print("| per env step | ms | / SearchEnv.step | / frontier act + step |")
    print("|---|---|---|---|")
    for name, ms in rows:
        print(f"| {name} | {ms:.3f} | {ms / sim_ms:.3f} | {ms / plan_ms:.3f} |")


if __name__ == "__main__":
    main()
