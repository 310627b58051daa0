"""Training throughput: environment steps per second of the whole loop and of the update alone,
and the share of the loop spent inside the simulator (SearchEnv.step), for HCT and MAPPO.

    python benchmarks/train_throughput.py [--algos hct mappo] [--iterations 3] [--num-envs 32]
        [--rollout-steps 16] [--threads 1] [--maps ../shared/maps/dungeon_train.npz:0:5413] [--out FILE.json]

One warm-up iteration (Taichi compilation, allocator) is run and not counted. The simulator's time
is measured by wrapping env.step with a clock; on the CPU every call is synchronous, so the clock
sees the whole kernel time (on CUDA the script synchronises around each call, which itself costs
a little). Per step the loop moves nothing between host and device by construction: actions,
rewards, dones and episode statistics stay in device tensors, read once per iteration (the
metrics row). On the CPU host and device are the same memory, so this is not measured here.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.config import CONFIG_DIR  # noqa: E402
from hmasar_ti.trainer import Trainer  # noqa: E402

SHARED = ROOT.parent / "shared" / "maps" / "dungeon_train.npz"


def measure(algo: str, args) -> dict:
    maps = args.maps or (f"{SHARED}:0:5413" if SHARED.is_file() else "generated:256:0")
    cfg = load_config(CONFIG_DIR / f"{algo}.yaml",
                      [f"device={args.device}", f"maps.source={maps}", f"train.num_envs={args.num_envs}",
                       f"algo.rollout_steps={args.rollout_steps}", "train.progress=false",
                       f"train.torch_threads={args.threads}", "train.checkpoint_every=1000000",
                       "train.plot_every=1000000", f"train.name=bench_{algo}"])
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, tmp)
        env = trainer.env
        cuda = env.device.type == "cuda"
        sim = [0.0]
        step = env.step

        def timed_step(actions):
            if cuda:
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            out = step(actions)
            if cuda:
                torch.cuda.synchronize()
            sim[0] += time.perf_counter() - t0
            return out

        env.step = timed_step
        trainer.iterate()  # warm-up
        sim[0] = 0.0
        rollout = update = total = 0.0
        for _ in range(args.iterations):
            t0 = time.perf_counter()
            row = trainer.iterate()
            total += time.perf_counter() - t0
            rollout += row["rollout_s"]
            update += row["update_s"]
        steps = args.iterations * args.num_envs * args.rollout_steps
        return {"algo": algo, "device": str(env.device), "threads": torch.get_num_threads(),
                "num_envs": args.num_envs, "rollout_steps": args.rollout_steps, "agents": cfg.env.num_agents,
                "map_size": cfg.env.map_size, "iterations": args.iterations,
                "loop_steps_per_s": steps / total, "update_steps_per_s": steps / update,
                "rollout_steps_per_s": steps / rollout, "simulator_steps_per_s": steps / sim[0],
                "simulator_share": sim[0] / total, "update_share": update / total,
                "policy_in_rollout_share": (rollout - sim[0]) / total}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", nargs="+", default=["hct", "mappo"])
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--num-envs", type=int, default=32)
    p.add_argument("--rollout-steps", type=int, default=16)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--maps", default=None)
    p.add_argument("--out", default=None, help="write the results as JSON (atomically)")
    args = p.parse_args()
    results = [measure(a, args) for a in args.algos]
    print(f"{'algo':<6} {'device':<6} {'thr':>3} {'loop st/s':>9} {'update st/s':>11} {'sim st/s':>9} "
          f"{'sim share':>9} {'update share':>12}")
    for r in results:
        print(f"{r['algo']:<6} {r['device']:<6} {r['threads']:>3} {r['loop_steps_per_s']:9.1f} "
              f"{r['update_steps_per_s']:11.1f} {r['simulator_steps_per_s']:9.0f} {100 * r['simulator_share']:8.2f}% "
              f"{100 * r['update_share']:11.1f}%")
    if args.out:
        out = Path(args.out)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps({"results": results}, indent=1))
        os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
