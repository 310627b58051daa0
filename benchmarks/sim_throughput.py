"""Agent-steps per second of a full SearchEnv.step (observation and reward included, random
actions) against the memory-write bound: the time to write the same observation bytes into a
preallocated tensor, their timed repeats interleaved so that their ratio is measured under the same
load. Prints markdown tables; run:

    python benchmarks/sim_throughput.py [--envs 64,256,1024,4096] [--repeats 7]

The bound is the faster of torch's `fill_` with the current thread count and with one thread (on a
box whose cores other jobs keep busy, a two-thread fill can be several times slower than one
thread). The per-task breakdown comes from Taichi's kernel profiler (every offloaded loop of a
kernel is a task); "rest" is the step's wall time outside the tasks: Python, argument passing,
torch ops.
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import load_maps  # noqa: E402
from hmasar_ti.runtime import init_taichi  # noqa: E402
from bench_maps import training_maps  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

# the offloaded tasks of kernels/step.step_envs in its CPU layout, by task index
STEP_TASKS = {1: "rules of docs/rules.md §World, one thread per environment", 2: "next episode indices (serial)",
              3: "masked auto-reset and observation, one thread per environment"}


def random_pool(env, num_agents: int) -> list:
    gen = torch.Generator().manual_seed(0)
    return [torch.randint(0, 4, (env.num_envs, num_agents), generator=gen, dtype=torch.int32).to(env.device)
            for _ in range(16)]


def stepper(env, pool):
    counter = [0]

    def one_step():
        counter[0] += 1
        env.step(pool[counter[0] % len(pool)])
    return one_step


def interleaved_medians(fns: dict, repeats: int, inner: int, sync) -> dict:
    """Median seconds per call of each function, their timed repeats interleaved (same load for all)."""
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            sync()
            t0 = time.perf_counter()
            for _ in range(inner):
                fn()
            sync()
            times[k].append((time.perf_counter() - t0) / inner)
    return {k: statistics.median(v) for k, v in times.items()}


def median_time(fn, repeats: int, inner: int, sync) -> float:
    """Median seconds per call of one function over `repeats` timed runs of `inner` calls."""
    return interleaved_medians({"fn": fn}, repeats, inner, sync)["fn"]


def random_stepper(env, num_agents: int):
    """A function that steps `env` with the pre-drawn random actions of random_pool, in turn, and the pool."""
    pool = random_pool(env, num_agents)
    return stepper(env, pool), pool


def task_breakdown(env, pool, steps: int, sync) -> list[tuple[str, float]]:
    """(task, ms per step) from Taichi's kernel profiler over `steps` steps, then rest and whole."""
    import taichi as ti
    from taichi.lang import impl

    one_step = stepper(env, pool)
    sync()
    ti.sync()
    ti.profiler.clear_kernel_profiler_info()
    t0 = time.perf_counter()
    for _ in range(steps):
        one_step()
    sync()
    ti.sync()
    whole = time.perf_counter() - t0
    totals: dict = defaultdict(float)
    for rec in impl.get_runtime().prog.get_kernel_profiler_records():
        m = re.match(r"(.+)_c\d+_\d+_kernel_(\d+)_(\w+)$", rec.name)
        name = rec.name
        if m:
            kernel, index = m.group(1), int(m.group(2))
            name = f"{kernel} task {index}"
            if kernel == "step_envs" and index in STEP_TASKS:
                name += f": {STEP_TASKS[index]}"
        totals[name] += rec.kernel_time / 1e3
    rows = sorted(((k, v / steps * 1e3) for k, v in totals.items() if v / steps > 5e-6), key=lambda r: -r[1])
    rows.append(("rest (Python, arguments, torch ops)", (whole - sum(totals.values())) / steps * 1e3))
    rows.append(("whole step", whole / steps * 1e3))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="64,256,1024,4096")
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda", "vulkan", "metal"),
                        help="vulkan/metal: Taichi there, the tensors on the CPU, copied at every launch; on a "
                             "software Vulkan device (lavapipe) the figures say nothing about a GPU")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=20, help="steps per timed repeat")
    parser.add_argument("--scenario", default="alpha")
    parser.add_argument("--breakdown", type=int, default=1024, help="E of the per-task breakdown (0: none)")
    args = parser.parse_args()

    init_taichi(args.device, kernel_profiler=bool(args.breakdown))
    source = training_maps()
    cfg = load_config(None, [f"device={args.device}", f"env.num_agents={args.agents}", f"env.scenario={args.scenario}"])
    maps = load_maps(source)
    paths = ("step",)
    print(f"# sim_throughput: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}, torch threads {torch.get_num_threads()}, device {args.device}, "
          f"maps {Path(source).name}, {args.agents} agents, scenario {args.scenario}, median of {args.repeats} "
          f"interleaved repeats of {args.steps} steps")
    head = "| E | " + " | ".join(f"{p} ms" for p in paths)
    head += " |"
    head += " agent-steps/s | obs MB | write bound ms (threads / 1 thread) | " + \
        " | ".join(f"{p} / bound" for p in paths) + " |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    breakdowns = {}
    threads = torch.get_num_threads()
    for num_envs in [int(x) for x in args.envs.split(",")]:
        envs = {p: SearchEnv(cfg, maps, num_envs, seed=0) for p in paths}
        dev = next(iter(envs.values())).device
        sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
        fns = {}
        for p, env in envs.items():
            env.reset()
            pool = random_pool(env, args.agents)
            fns[p] = stepper(env, pool)
            for _ in range(10):
                fns[p]()
        step_s = interleaved_medians(fns, args.repeats, args.steps, sync)
        target = torch.empty_like(next(iter(envs.values())).obs)
        value = [0.0]

        def write():
            value[0] += 1.0
            target.fill_(value[0])

        def write_one_thread():
            torch.set_num_threads(1)
            write()
            torch.set_num_threads(threads)

        write()
        write_one_thread()
        bound = interleaved_medians({"threads": write, "one": write_one_thread}, args.repeats, max(args.steps, 50),
                                    sync)
        bound_s = min(bound.values())
        mb = target.numel() * 4 / 1e6
        row = f"| {num_envs} | " + " | ".join(f"{step_s[p] * 1e3:.2f}" for p in paths)
        row += (f" | {num_envs * args.agents / step_s['step']:,.0f} | {mb:.1f} | {bound_s * 1e3:.2f} "
                f"({bound['threads'] * 1e3:.2f} / {bound['one'] * 1e3:.2f}) | ")
        row += " | ".join(f"{bound_s / step_s[p]:.1%}" for p in paths) + " |"
        print(row, flush=True)
        if num_envs == args.breakdown:
            for p, env in envs.items():
                breakdowns[p] = task_breakdown(env, random_pool(env, args.agents), args.repeats * args.steps, sync)
        envs = target = fns = None  # free this size before the next

    for p, rows in breakdowns.items():
        print(f"\n| {p} step: task (E = {args.breakdown}) | ms per step |")
        print("|---|---|")
        for name, ms in rows:
            print(f"| {name} | {ms:.2f} |")


if __name__ == "__main__":
    main()
