"""Where a curriculum run stands: E, the windowed reward R of eqs. 3-4, the success rate, targets
found and episode length against environment steps, over every stage so far, with the stage
boundaries marked; prints the stage reached, iterations, steps and training hours, and the success
rate of the last 100 iterations. Reads only the run's metrics.csv.

    python benchmarks/curriculum_progress.py runs/hct_scratch_alpha \
        --out benchmarks/results/hct_scratch_alpha_progress.png

The iteration column must run 1, 2, 3, ... without a gap or a repeat (a resumed run truncates its
metrics to the checkpoint it resumed from): anything else is reported as an error.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
from pathlib import Path

COLUMNS = ("iteration", "env_steps", "wall_s", "E", "window_R", "success_rate", "mean_found", "mean_length")


def read_metrics(run: Path) -> dict[str, list[float]]:
    path = run / "metrics.csv"
    if not path.is_file():
        raise SystemExit(f"error: {path} does not exist (a run folder with metrics.csv is expected)")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"error: {path} holds no iteration")
    missing = [c for c in COLUMNS if c not in rows[0]]
    if missing:
        raise SystemExit(f"error: {path} lacks the columns {missing}")
    out = {c: [float(r[c]) if r[c] not in ("", None) else float("nan") for r in rows] for c in COLUMNS}
    its = [int(i) for i in out["iteration"]]
    bad = [k for k, it in enumerate(its) if it != k + 1]
    if bad:
        k = bad[0]
        raise SystemExit(f"error: {path}: row {k + 2} has iteration {its[k]}, expected {k + 1} "
                         f"(a gap or a repeat in the iteration sequence)")
    return out


def stage_starts(E: list[float]) -> list[int]:
    """Row indices where E changes (the first row included)."""
    return [0] + [k for k in range(1, len(E)) if E[k] != E[k - 1]]


def summary(m: dict[str, list[float]], last: int = 100) -> dict:
    n = len(m["iteration"])
    tail = m["success_rate"][-last:]
    starts = stage_starts(m["E"])
    return {"iterations": n, "env_steps": int(m["env_steps"][-1]), "hours": m["wall_s"][-1] / 3600.0,
            "E": int(m["E"][-1]), "stages": len(starts), "stage_iterations": n - starts[-1],
            "success_last": 100.0 * sum(tail) / len(tail), "last": len(tail)}


def plot(m: dict[str, list[float]], title: str, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x = [s / 1e6 for s in m["env_steps"]]
    panels = (("E", "curriculum E (episode step limit)"), ("window_R", "windowed reward R (eqs. 3-4)"),
              ("success_rate", "success rate"), ("mean_found", "targets found per episode"),
              ("mean_length", "episode length (steps)"))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4))
    starts = stage_starts(m["E"])
    for ax, (key, label) in zip(axes, panels):
        ax.plot(x, m[key], lw=0.8)
        for k in starts[1:]:
            ax.axvline(x[k], color="0.8", lw=0.6, zorder=0)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("environment steps (M)")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="run folder with metrics.csv")
    parser.add_argument("--out", type=Path, help="PNG to write")
    args = parser.parse_args(argv)
    m = read_metrics(args.run)
    s = summary(m)
    line = (f"{args.run.name}: stage {s['stages']} (E = {s['E']}, {s['stage_iterations']} iterations in it), "
            f"{s['iterations']} iterations, {s['env_steps']:,} env steps, {s['hours']:.1f} h of training; "
            f"success rate of the last {s['last']} iterations {s['success_last']:.1f} %")
    print(line)
    if args.out:
        plot(m, line.split(";")[0], args.out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
