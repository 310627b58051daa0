"""Step cost of the TorchRL adapter (hmasar_ti.adapters.torchrl) over a bare SearchEnv.step, same E, maps,
seed and random actions. The adapter is timed through `step_and_maybe_reset`, the call TorchRL's rollout
and collectors make per step (the step, step_mdp and the partial reset of finished environments).
Prints a markdown row per E; run: python benchmarks/torchrl_overhead.py --envs 1024"""
from __future__ import annotations

import argparse
import json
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
from hmasar_ti.adapters.torchrl import SearchTorchRLEnv  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import load_maps  # noqa: E402
from bench_maps import training_maps  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


def timed(fn, steps: int, sync) -> float:
    sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    sync()
    return (time.perf_counter() - t0) / steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--envs", default="1024")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=7, help="timed runs of each (medians reported), interleaved")
    p.add_argument("--steps", type=int, default=20, help="steps per timed run")
    p.add_argument("--threads", type=int, default=0, help="torch and Taichi CPU threads (0: their defaults)")
    p.add_argument("--out", help="write the numbers as JSON here")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
        os.environ["TI_CPU_MAX_NUM_THREADS"] = str(args.threads)   # read by ti.init (SearchEnv's first use)
    source = training_maps()
    cfg = load_config(None, [f"device={args.device}", f"env.num_agents={args.agents}"])
    maps = load_maps(source)
    load = os.getloadavg()
    print(f"# torchrl_overhead: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch threads "
          f"{torch.get_num_threads()}, device {args.device}, maps {Path(source).name}, {args.agents} agents, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print("| E | bare SearchEnv.step ms | TorchRL step_and_maybe_reset ms | overhead ms | overhead % |")
    print("|---|---|---|---|---|")
    results = []
    for E in [int(x) for x in args.envs.split(",")]:
        bare = SearchEnv(cfg, maps, E, seed=0, device=args.device)
        bare.reset()
        wrapped = SearchTorchRLEnv(cfg, maps, E, seed=0, device=args.device)
        dev = bare.device
        sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
        pool = [torch.randint(0, 4, (E, args.agents), device=dev) for _ in range(16)]
        k = [0]

        def bare_step():
            k[0] += 1
            bare.step(pool[k[0] % 16])

        state = {"td": wrapped.reset()}

        def wrapped_step():
            k[0] += 1
            td = state["td"]
            td.set(("agents", "action"), pool[k[0] % 16])
            _, state["td"] = wrapped.step_and_maybe_reset(td)

        for _ in range(10):
            bare_step()
            wrapped_step()
        t_bare, t_wrap = [], []
        for _ in range(args.repeats):
            t_bare.append(timed(bare_step, args.steps, sync))
            t_wrap.append(timed(wrapped_step, args.steps, sync))
        mb, mw = statistics.median(t_bare) * 1e3, statistics.median(t_wrap) * 1e3
        print(f"| {E} | {mb:.2f} | {mw:.2f} | {mw - mb:.2f} | {100 * (mw - mb) / mb:.1f}% |")
        results.append({"E": E, "bare_ms": mb, "torchrl_ms": mw, "bare_runs_ms": [t * 1e3 for t in t_bare],
                        "torchrl_runs_ms": [t * 1e3 for t in t_wrap]})
        del bare, wrapped
    if args.out:
        Path(args.out).write_text(json.dumps({"load_average": load, "threads": torch.get_num_threads(),
                                              "results": results}, indent=1))


if __name__ == "__main__":
    main()
