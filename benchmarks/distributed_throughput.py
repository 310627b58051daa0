"""HCT training throughput (environment steps/s, all ranks together) with torchrun, 2 ranks x 1 thread,
against one process x 2 threads, in one run: the two set-ups alternate (`--rounds` times each) with the
same global batch (one process: --envs environments; each rank: --envs / 2), config, maps and seed.

Steps/s are those of metrics.csv: env_steps over wall_s (rank 0's rollout + update time), after the
first iteration (warm-up). The load average and the other processes' CPU share are recorded around
every run, since the box may be shared. Run: python benchmarks/distributed_throughput.py"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from bench_maps import training_maps  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


def busy_others(seconds: float = 2.0) -> float:
    """CPU cores kept busy by processes outside this benchmark's process tree, over `seconds` (from /proc)."""
    def sample():
        total = {}
        for pid in os.listdir("/proc"):
            if pid.isdigit():
                try:
                    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
                    total[pid] = (int(f[11]) + int(f[12]), int(f[1]))   # utime + stime, ppid
                except (OSError, IndexError, ValueError):
                    pass
        return total
    a = sample()
    time.sleep(seconds)
    b = sample()
    me = str(os.getpid())
    ticks = sum(b[p][0] - a[p][0] for p in b if p in a and p != me and b[p][1] != int(me))
    return ticks / os.sysconf("SC_CLK_TCK") / seconds


def throughput(run: Path) -> tuple[float, int]:
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    first, last = rows[0], rows[-1]
    steps = int(last["env_steps"]) - int(first["env_steps"])
    return steps / (float(last["wall_s"]) - float(first["wall_s"])), len(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--envs", type=int, default=32, help="global batch: environments of the single process")
    p.add_argument("--rollout", type=int, default=16, help="algo.rollout_steps")
    p.add_argument("--iterations", type=int, default=4, help="iterations per run (the first is warm-up)")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--out", help="write the numbers as JSON here")
    args = p.parse_args()
    source = training_maps()
    common = ["device=cpu", f"maps.source={source}",
              f"algo.rollout_steps={args.rollout}", "train.progress=false", "train.checkpoint_every=100000",
              "train.plot_every=100000", f"train.total_steps={args.iterations * args.envs * args.rollout}"]
    torchrun = shutil.which("torchrun") or str(Path(sys.executable).parent / "torchrun")
    setups = {
        "1 process x 2 threads": ([sys.executable, str(ROOT / "train.py")],
                                  [f"train.num_envs={args.envs}", "train.torch_threads=2"], "2"),
        "2 ranks x 1 thread": ([torchrun, "--standalone", "--nproc_per_node", "2", str(ROOT / "train.py")],
                               [f"train.num_envs={args.envs // 2}", "train.torch_threads=1"], "1"),
    }
    results = {name: [] for name in setups}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, (cmd, extra, threads) in setups.items():
                run = Path(tmp) / f"{r}_{name.split()[0]}"
                others = busy_others()
                load = os.getloadavg()[0]
                env = {**os.environ, "OMP_NUM_THREADS": threads, "TI_CPU_MAX_NUM_THREADS": threads, "MPLBACKEND": "Agg"}
                subprocess.run([*cmd, "--config", str(ROOT / "configs" / "hct.yaml"), "--run-dir", str(run), *common, *extra], check=True, env=env, cwd=ROOT,
                               stdout=subprocess.DEVNULL)
                sps, rows = throughput(run)
                results[name].append({"steps_per_s": sps, "rows": rows, "load_before": load,
                                      "other_busy_cores_before": others, "load_after": os.getloadavg()[0]})
                print(f"round {r} {name}: {sps:.1f} env steps/s ({rows} iterations; before it: load {load:.2f}, "
                      f"other processes busy {others:.2f} cores)", flush=True)
    print(f"\n| set-up | env steps/s (median of {args.rounds} runs) | runs |\n|---|---|---|")
    for name, rs in results.items():
        vals = [x["steps_per_s"] for x in rs]
        print(f"| {name} | {statistics.median(vals):.1f} | {', '.join(f'{v:.1f}' for v in vals)} |")
    if args.out:
        Path(args.out).write_text(json.dumps({"args": vars(args), "maps": source, "results": results}, indent=1))


if __name__ == "__main__":
    main()
