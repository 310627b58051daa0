"""The 20x20 learning check of tests/test_trainer.py over several seeds: HCT trained for the same budget
(40 iterations of 32 environments x 16 steps) with the settings from before the training-cost issue and
with the new defaults; the learned policy's success rate on 64 maps it never saw (128 episodes), beside
random play. `agent_critic` is the new defaults with the per-agent critic (HAPPO's V(o_i)) instead of
configs/hct.yaml's team critic, the measurement behind that default.

    python benchmarks/learn_small.py [--seeds 0 1 2] [--settings before defaults agent_critic] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import torch  # noqa: E402

from test_trainer import room_maps, small_cfg, success_rate  # noqa: E402  (the test's own maps and metric)

from hmasar_ti.policies import load_learned, make_policy  # noqa: E402
from hmasar_ti.trainer import Trainer  # noqa: E402

BEFORE = ["train.precision=fp32", "algo.minibatch_size=0", "algo.micro_batch=0", "algo.critic_input=agent",
          "curriculum.window=0", "train.tune_allocator=false"]
SETTINGS = {"before": BEFORE, "defaults": [], "agent_critic": ["algo.critic_input=agent"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--settings", nargs="+", choices=sorted(SETTINGS), default=["before", "defaults"])
    p.add_argument("--out", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    results = []
    for name in args.settings:
        extra = SETTINGS[name]
        for seed in args.seeds:
            cfg = small_cfg("hct", "train.total_steps=20480", "curriculum.patience=6", f"train.seed={seed}",
                            "train.torch_threads=1", *extra)
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                trainer = Trainer(cfg, tmp, maps=room_maps(64, 0))
                trainer.run()
                train_s = time.perf_counter() - t0
                policy = load_learned("hct", Path(tmp) / "last.pt", cfg)
                sr = success_rate(cfg, room_maps(64, 1), policy)
            rand = success_rate(cfg, room_maps(64, 1), make_policy("random", cfg))
            results.append({"setting": name, "seed": seed, "success_rate": sr, "random": rand,
                            "train_s": train_s, "curriculum_E": trainer.curriculum.e})
            print(f"{name:<12} seed {seed}: success {sr:.3f} (random {rand:.3f}), E={trainer.curriculum.e}, "
                  f"{train_s:.0f} s", flush=True)
    for name in args.settings:
        rows = [r for r in results if r["setting"] == name]
        print(f"{name:<12} mean success {statistics.mean(r['success_rate'] for r in rows):.3f} over seeds "
              f"{[r['seed'] for r in rows]}, median train time {statistics.median(r['train_s'] for r in rows):.0f} s")
    if args.out:
        out = Path(args.out)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps({"results": results}, indent=1))
        os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
