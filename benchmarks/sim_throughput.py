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


def random_stepper(env, num_agents: int):
    """A function that steps `env` with one of 16 pre-drawn random action tensors, in turn."""
    pool = [torch.randint(0, 4, (env.num_envs, num_agents), device=env.device, dtype=torch.int32) for _ in range(16)]
    counter = [0]

    def one_step():
        counter[0] += 1
        env.step(pool[counter[0] % 16])
    return one_step, pool


def kernel_breakdown(env, pool, steps: int, sync) -> list[tuple[str, float, int]]:
    """Wall time per Taichi kernel inside `steps` env steps (ms per step, calls per step), found by
    wrapping the kernels that env.step looks up on the kernel modules; the rest is Python and torch."""
    from collections import defaultdict

    from kernels import episode, movement, observation, paths, reward, targets, timestamps, visibility

    totals: dict = defaultdict(float)
    calls: dict = defaultdict(int)
    patched = []
    for mod in (episode, movement, observation, paths, reward, targets, timestamps, visibility):
        for name in dir(mod):
            fn = getattr(mod, name)
            if callable(fn) and hasattr(fn, "_primal"):
                def timed(*args, _fn=fn, _name=f"{mod.__name__.split('.')[-1]}.{name}"):
                    sync()
                    t0 = time.perf_counter()
                    _fn(*args)
                    sync()
                    totals[_name] += time.perf_counter() - t0
                    calls[_name] += 1
                setattr(mod, name, timed)
                patched.append((mod, name, fn))
    try:
        sync()
        t0 = time.perf_counter()
        for i in range(steps):
            env.step(pool[i % len(pool)])
        sync()
        whole = time.perf_counter() - t0
    finally:
        for mod, name, fn in patched:
            setattr(mod, name, fn)
    rows = sorted(((k, v / steps * 1e3, calls[k] / steps) for k, v in totals.items()), key=lambda r: -r[1])
    rows.append(("rest (Python, torch ops)", (whole - sum(totals.values())) / steps * 1e3, 0))
    rows.append(("whole step", whole / steps * 1e3, 0))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--envs", default="64,256,1024,4096")
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20, help="steps per timed repeat")
    parser.add_argument("--scenario", default="alpha")
    parser.add_argument("--breakdown", type=int, default=1024, help="E of the per-kernel breakdown (0: none)")
    args = parser.parse_args()

    source = str(SHARED) if SHARED.is_file() else "generated:512:0"
    cfg = load_config(None, [f"device={args.device}", f"env.num_agents={args.agents}", f"env.scenario={args.scenario}"])
    maps = load_maps(source)
    print(f"# sim_throughput: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"torch threads {torch.get_num_threads()}, device {args.device}, maps {Path(source).name}, "
          f"{args.agents} agents, scenario {args.scenario}")
    print("| E | step ms | agent-steps/s | obs MB | write-bound ms | step / bound |")
    print("|---|---|---|---|---|---|")
    breakdown = None
    for num_envs in [int(x) for x in args.envs.split(",")]:
        env = SearchEnv(cfg, maps, num_envs, seed=0)
        env.reset()
        dev = env.device
        sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
        one_step, pool = random_stepper(env, args.agents)
        for _ in range(10):
            one_step()
        step_s = median_time(one_step, args.repeats, args.steps, sync)
        target = torch.empty_like(env.obs)
        value = [0.0]

        def write():
            value[0] += 1.0
            target.fill_(value[0])

        write()
        bound_s = median_time(write, args.repeats, max(args.steps, 50), sync)  # short: more reps
        mb = env.obs.numel() * 4 / 1e6
        print(f"| {num_envs} | {step_s * 1e3:.2f} | {num_envs * args.agents / step_s:,.0f} | {mb:.1f} | "
              f"{bound_s * 1e3:.2f} | {bound_s / step_s:.1%} |", flush=True)
        if num_envs == args.breakdown:
            breakdown = kernel_breakdown(env, pool, args.repeats * args.steps, sync)
        env = target = None  # free this size before the next

    if breakdown:
        print(f"\n| kernel (E = {args.breakdown}) | ms per step | launches per step |")
        print("|---|---|---|")
        for name, ms, n in breakdown:
            print(f"| {name} | {ms:.2f} | {n:.2f} |" if n else f"| {name} | {ms:.2f} | |")


if __name__ == "__main__":
    main()
