"""Agent-steps per second of a full SearchEnv.step (observation and reward included, random
actions) against the memory-write bound: the time to write the same observation bytes into a
preallocated tensor. Prints a markdown table; run: python benchmarks/sim_throughput.py"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import load_maps  # noqa: E402

SHARED = ROOT.parent / "shared" / "maps" / "dungeon_train.npz"


def median_time(fn, repeats: int, inner: int, sync) -> float:
    times = []
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        sync()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--envs", default="64,256,1024,4096")
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20, help="steps per timed repeat")
    parser.add_argument("--scenario", default="alpha")
    args = parser.parse_args()

    source = str(SHARED) if SHARED.is_file() else "generated:512:0"
    cfg = load_config(None, [f"device={args.device}", f"env.num_agents={args.agents}", f"env.scenario={args.scenario}"])
    maps = load_maps(source)
    print(f"# sim_throughput: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"torch threads {torch.get_num_threads()}, device {args.device}, maps {Path(source).name}, "
          f"{args.agents} agents, scenario {args.scenario}")
    print("| E | step ms | agent-steps/s | obs MB | write-bound ms | step / bound |")
    print("|---|---|---|---|---|---|")
    for num_envs in [int(x) for x in args.envs.split(",")]:
        env = SearchEnv(cfg, maps, num_envs, seed=0)
        env.reset()
        dev = env.device
        sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
        pool = [torch.randint(0, 4, (num_envs, args.agents), device=dev) for _ in range(16)]
        counter = [0]

        def one_step():
            counter[0] += 1
            env.step(pool[counter[0] % 16])

        for _ in range(10):
            one_step()
        step_s = median_time(one_step, args.repeats, args.steps, sync)
        target = torch.empty_like(env.obs)
        value = [0.0]

        def write():
            value[0] += 1.0
            target.fill_(value[0])

        write()
        bound_s = median_time(write, args.repeats, args.steps, sync)
        mb = env.obs.numel() * 4 / 1e6
        print(f"| {num_envs} | {step_s * 1e3:.2f} | {num_envs * args.agents / step_s:,.0f} | {mb:.1f} | "
              f"{bound_s * 1e3:.2f} | {bound_s / step_s:.1%} |", flush=True)
        env = target = None  # free this size before the next


if __name__ == "__main__":
    main()
