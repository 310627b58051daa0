"""Success rate against environment steps for training runs that continue one another (a warm start's
DAgger runs, then HCT from it) and for from-scratch runs, with the validation points measured on their
checkpoints, plus the warm start's imitation accuracy.

    python benchmarks/learning_curves.py --out benchmarks/results/learning_curves_alpha.png \
        --chain "warm start: imitate, then HCT" runs/imitate_alpha:512000 runs/imitate2_alpha runs/hct_ft_alpha \
        --chain "HCT from scratch" runs/curve_new \
        --point "warm start: imitate, then HCT" 512000 benchmarks/results/imitate_alpha_nohybrid.json \
        --accuracy benchmarks/results/imitation_accuracy_alpha.json 1228800

A chain is a list of run folders (each RUN[:STEPS], STEPS: the env steps of the checkpoint the next run
started from; the rest of that run's rows are left out), laid end to end on one step axis; a first part
@STEPS starts the chain at that step (a branch off another chain). The training
curve is the learner's own success rate: `probe_success_rate` (learner-alone environments) in an
imitation run, `success_rate` in an on-policy run (its episodes are as long as the curriculum's E then,
printed beside the curve where E < 250). A point is the network-alone SR of an evaluate.py JSON (its
first result) at the given env step of its chain, with its 95 % interval.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

FULL_EPISODE = 250    # the rules' episode length (docs/rules.md §World): the curriculum's E_max

def read_rows(run: Path) -> list[dict]:
    path = run / "metrics.csv"
    if not path.is_file():
        raise SystemExit(f"error: {path} does not exist (a run folder with metrics.csv is expected)")
    with open(path) as f:
        return list(csv.DictReader(f))


def chain_curves(parts: list[str]) -> list[dict]:
    """One segment per run: x (env steps from the chain's start), y (success), accuracy, E."""
    offset, segments = 0, []
    for part in parts:
        if part.startswith("@"):            # @STEPS: the chain starts where another one left off
            offset = int(part[1:])
            continue
        run, _, cut = part.partition(":")
        rows = read_rows(Path(run))
        stop = int(cut) if cut else None
        rows = [r for r in rows if stop is None or int(r["env_steps"]) <= stop]
        if not rows:
            raise SystemExit(f"error: {run} has no metrics rows up to env step {cut}")
        imitation = "probe_success_rate" in rows[0]
        key = "probe_success_rate" if imitation else "success_rate"
        seg = {"run": run, "imitation": imitation, "x": [], "y": [], "acc": [], "E": []}
        for r in rows:
            # an on-policy run's training episodes are E steps long: below the full episode its success
            # rate says nothing about the network on 250-step episodes, so only full-episode stages are drawn
            if r.get(key, "") == "" or (not imitation and int(r["E"]) < FULL_EPISODE):
                seg["short_E"] = int(r["E"])
                seg.setdefault("short_x", []).append(offset + int(r["env_steps"]))
                continue
            seg["x"].append(offset + int(r["env_steps"]))
            seg["y"].append(100.0 * float(r[key]))
            seg["acc"].append(float(r["probe_set_accuracy"]) if imitation and r.get("probe_set_accuracy") else None)
            seg["E"].append(int(r["E"]))
        segments.append(seg)
        offset += stop if stop is not None else int(rows[-1]["env_steps"])
    return segments


def smooth(values: list[float], window: int) -> list[float]:
    out, acc = [], []
    for v in values:
        acc.append(v)
        if len(acc) > window:
            acc.pop(0)
        out.append(sum(acc) / len(acc))
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--chain", nargs="+", action="append", default=[], metavar=("LABEL", "RUN"))
    p.add_argument("--point", nargs=3, action="append", default=[], metavar=("LABEL", "STEPS", "JSON"))
    p.add_argument("--accuracy", nargs=2, action="append", default=[], metavar=("JSON", "STEPS"),
                   help="benchmarks/imitation_accuracy.py output at env step STEPS of the first chain")
    p.add_argument("--smooth", type=int, default=10, help="moving average over this many iterations")
    p.add_argument("--title", default="")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chains = {c[0]: chain_curves(c[1:]) for c in args.chain if len(c) > 1}
    if not chains:
        p.error("give at least one --chain LABEL RUN [RUN ...]")
    fig, (ax, ax_acc) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (label, segments) in enumerate(chains.items()):
        colour = colours[i % len(colours)]
        for j, seg in enumerate(segments):
            style = "--" if seg["imitation"] else "-"
            name = (f"{label}: {'learner-alone probes (training maps)' if seg['imitation'] else 'training episodes'}"
                    if j == 0 else None)
            if seg["x"]:
                ax.plot(seg["x"], smooth(seg["y"], args.smooth), style, color=colour, lw=1.4, label=name)
            if seg.get("short_x"):       # the stages below E_max: where they ran, not a success rate
                xs = seg["short_x"]
                ax.plot([xs[0], xs[-1]], [1, 1], ":", color=colour, lw=2,
                        label=f"{label}: training at E={seg['short_E']} (no comparable success rate)")
            acc = [(x, a) for x, a in zip(seg["x"], seg["acc"]) if a is not None]
            if acc:
                first = not any(s["acc"] and any(a is not None for a in s["acc"]) for s in segments[:j])
                ax_acc.plot([x for x, _ in acc], smooth([100 * a for _, a in acc], args.smooth), style,
                            color=colour, lw=1.2,
                            label=f"{label}: learner's own states, training maps" if first else None)
    placed = []   # steps of the points labelled so far: a label near another one moves aside
    near_steps = 0.04 * max((int(x) for _, x, _ in args.point), default=0)
    for label, steps, path in args.point:
        if label not in chains:
            p.error(f"--point {label!r}: no --chain has that label (labels: {', '.join(chains)})")
        colour = colours[list(chains).index(label) % len(colours)]
        res = json.loads(Path(path).read_text())["results"][0]
        lo, hi = res["SR_ci"]
        ax.errorbar([int(steps)], [res["SR"]], yerr=[[res["SR"] - lo], [hi - res["SR"]]], fmt="o", color=colour,
                    capsize=3, ms=5)
        near = sum(abs(int(steps) - other) < near_steps for other in placed)
        placed.append(int(steps))
        ax.annotate(f"{res['SR']:.1f}", (int(steps), res["SR"]), textcoords="offset points",
                    xytext=(5, 4 - 11 * near) if near % 2 == 0 else (-26, -14), fontsize=8, color=colour)
    for path, steps in args.accuracy:
        res = json.loads(Path(path).read_text())
        for who, marker in (("learner_acts", "s"), ("teacher_acts", "^")):
            if who in res:
                ax_acc.plot([int(steps)], [100 * res[who]["set_accuracy"]], marker, color="black", ms=6,
                            label=f"validation maps, {who.replace('_', ' ')}' states")
    ax.set_ylabel("success rate (%), network alone")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(args.title or "success rate against environment steps", fontsize=10)
    ax_acc.set_ylabel("imitation set accuracy (%)")
    ax_acc.set_xlabel("environment steps")
    ax_acc.grid(alpha=0.3)
    if ax_acc.lines:
        ax_acc.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
