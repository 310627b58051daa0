"""Cost of the target belief (kernels/belief.py) and the belief planner (kernels/belief_search.py) per env
step beside the simulator step (SearchEnv.step), at E environments and N agents. Prints a markdown table.

The state is a live one: the belief planner steers E episodes for --warmup steps first (so the
belief is tracking: alpha targets exist from the start; in beta the update is nearly free before
the spawn), then each row is timed on that state: the env step (with the belief planner's actions of the last warm-up step),
the belief update alone (one launch: diffusion, observations, normalisation), the belief planner's
goal assignment alone (N BFS + the greedy assignment), the whole `belief` act (update + assignment)
and the `coordinated` act for comparison. Each number is the median of --repeats timed runs of
--steps calls, the rows taking turns within each repeat.

run: python benchmarks/belief_cost.py [--envs 1024] [--agents 2] [--scenario alpha] [--device cpu]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import resolve_eval_maps  # noqa: E402
from hmasar_ti.policies import make_policy  # noqa: E402
from sim_throughput import median_time  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--scenario", default="alpha", choices=("alpha", "beta"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=8, help="calls per timed repeat")
    parser.add_argument("--warmup", type=int, default=40, help="belief-planner steps before timing")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (Taichi keeps its own pool)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    cfg = load_config(None, [f"device={args.device}", f"env.num_agents={args.agents}", "env.collision=forbid",
                             f"env.scenario={args.scenario}", "env.max_steps=250"])
    maps = resolve_eval_maps(cfg)  # eval.maps, the validation maps (their fallback, with a notice, without ../shared)
    source = maps.source
    E, N = args.envs, args.agents
    env = SearchEnv(cfg, maps, E, seed=0, keep_final_obs=False, history_len=int(cfg.hybrid.window))
    env.reset()
    sync = (lambda: torch.cuda.synchronize()) if env.device.type == "cuda" else (lambda: None)
    print(f"# belief_cost: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch threads "
          f"{torch.get_num_threads()}, device {args.device}, maps {Path(source.split(':')[0]).name}, E={E}, N={N}, "
          f"scenario {args.scenario}, median of {args.repeats} x {args.steps} calls after {args.warmup} steps")

    policy = make_policy("belief", cfg)
    policy.reset(env)
    coordinated = make_policy("coordinated", cfg)
    coordinated.reset(env)
    for _ in range(args.warmup):
        env.step(policy.act(env))
    tracking = (policy.tracker.state[:, 1] == 1).float().mean().item()
    actions = policy.act(env).clone()
    active = policy.active(env)

    def step():
        env.step(actions)

    def assign():
        policy.assign(env, policy.belief, active)

    rows = [("SearchEnv.step", step),
            ("belief update (kernels/belief.py, 1 launch)", lambda: policy.tracker.update(env, active)),
            ("belief goal assignment (kernels/belief_search.py)", assign),
            ("belief act = update + assignment", lambda: policy.act(env)),
            ("coordinated act (kernels/coordination.py)", lambda: coordinated.act(env))]
    # the rows take turns within every repeat, so that the load of a shared machine weighs on all alike
    for _, fn in rows:   # compile (or load from the offline cache) before timing
        fn()
    times = {name: [] for name, _ in rows}
    for _ in range(args.repeats):
        for name, fn in rows:
            times[name].append(median_time(fn, 1, args.steps, sync) * 1e3)
    sim = statistics.median(times["SearchEnv.step"])
    print(f"# environments whose belief is tracking when timed: {100 * tracking:.1f} %")
    print("| per env step | ms | / SearchEnv.step |")
    print("|---|---|---|")
    for name, _ in rows:
        t = statistics.median(times[name])
        print(f"| {name} | {t:.2f} | {t / sim:.3f} |")


if __name__ == "__main__":
    main()
