"""How much of the return does the team critic explain with and without the privileged planes?

Two runs of the same policy on the same episodes, differing only in `algo.critic_privileged`, whose
actors never move (`algo.goal.critic_warmup_iterations` past the run's end): the critic is all that
learns, the rollouts are identical (the critic draws no random numbers), and each iteration's
explained variance, 1 - Var(G - V) / Var(G), is measured on a rollout the critic has not yet fitted.
This script reads the two runs' metrics.csv and writes the comparison as JSON:

    python train.py --config configs/hct_goal.yaml env.scenario=beta train.name=probe_critic_privileged_false \\
        reward.explore_weight=0 reward.view_weight=0 reward.find_reward=1.0 \\
        maps.source=../shared/maps/dungeon_train.npz:0:5413 train.torch_threads=1 train.seed=3 \\
        algo.goal.critic_warmup_iterations=100000 train.total_steps=327680 algo.critic_privileged=false
    # the same with train.name=probe_critic_privileged_true algo.critic_privileged=true
    python benchmarks/critic_information.py runs/probe_critic_privileged_false runs/probe_critic_privileged_true \\
        --out benchmarks/results/critic_information_goal_beta.json
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hmasar_ti.atomic import atomic_write_text  # noqa: E402


def read_run(folder: Path) -> tuple[list[dict], dict]:
    metrics = folder / "metrics.csv"
    if not metrics.is_file():
        raise SystemExit(f"{folder}: no metrics.csv (expected a run folder made by train.py)")
    with open(metrics, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "explained_variance" not in rows[0]:
        raise SystemExit(f"{metrics}: no explained_variance column (expected a PPO-family run)")
    import yaml
    cfg = yaml.safe_load((folder / "config.yaml").read_text())
    return rows, cfg


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("plain", type=Path, help="run folder with algo.critic_privileged: false")
    ap.add_argument("privileged", type=Path, help="run folder with algo.critic_privileged: true")
    ap.add_argument("--block", type=int, default=20, help="iterations per reported block")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    (a, cfg_a), (b, cfg_b) = read_run(args.plain), read_run(args.privileged)
    if cfg_a["algo"]["critic_privileged"] or not cfg_b["algo"]["critic_privileged"]:
        raise SystemExit(f"{args.plain} must have algo.critic_privileged false and {args.privileged} true")
    n = min(len(a), len(b))
    if [r["mean_length"] for r in a[:n]] != [r["mean_length"] for r in b[:n]]:
        raise SystemExit("the two runs' episodes differ (mean_length per iteration): they must share the seed, "
                         "the maps and actors that do not move")
    ev_a = [float(r["explained_variance"]) for r in a[:n]]
    ev_b = [float(r["explained_variance"]) for r in b[:n]]
    blocks = []
    for s in range(0, n, args.block):
        x, y = ev_a[s:s + args.block], ev_b[s:s + args.block]
        blocks.append({"iterations": [int(a[s]["iteration"]), int(a[s + len(x) - 1]["iteration"])],
                       "explained_variance_plain": sum(x) / len(x),
                       "explained_variance_privileged": sum(y) / len(y),
                       "paired_difference": sum(q - p for p, q in zip(x, y)) / len(x)})
    out = {"question": "the share of the return's variance the team critic explains, without and with the "
                       "privileged planes (targets, map), on the same rollouts of actors that do not move",
           "plain": str(args.plain), "privileged": str(args.privileged), "iterations": n,
           "env_steps": int(a[n - 1]["env_steps"]), "blocks": blocks,
           "explained_variance_plain": ev_a, "explained_variance_privileged": ev_b}
    atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    print(f"{'iterations':>12} {'plain':>7} {'privileged':>10} {'paired':>7}")
    for blk in blocks:
        i0, i1 = blk["iterations"]
        print(f"{i0:>5}-{i1:<6} {blk['explained_variance_plain']:7.3f} {blk['explained_variance_privileged']:10.3f} "
              f"{blk['paired_difference']:+7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
