"""Two evaluation rows on the same episodes, compared pair by pair: the difference in SR (and ASC, AFT).

Every policy plays the same episodes (episode i: map i mod M and draws derived from (seed, i), docs/rules.md §World), so
the per-episode difference is paired, and its interval (a cluster bootstrap over maps,
hmasar_ti.intervals.paired_difference) is narrower than two rows' own intervals, which each carry the spread
of the maps' difficulty. Refuses rows that did not play the same maps, seed, seeds and episode count.

run: python benchmarks/paired_difference.py A.json B.json [--row-a K] [--row-b K]
     (evaluate.py --out files; K: which row of the file's results, default 0)
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hmasar_ti.evaluation import EvaluationError  # noqa: E402
from hmasar_ti.intervals import paired_difference  # noqa: E402
from hmasar_ti.results import read_rows  # noqa: E402


def setting(result, row) -> dict:
    """What two rows must share to be paired: the same episodes (docs/rules.md §World: map and draws per episode index)."""
    return {"scenario": result.scenario, "agents": result.agents, "episodes": result.episodes,
            "seeds": result.seeds, "maps": row.get("maps"), "seed": row.get("seed"),
            "max_steps": row.get("max_steps", 250)}


def load_row(path: str, k: int):
    """Row k of an evaluate.py --out file: its RunResult (per-episode success, steps, found; older files'
    success is derived as results.read_rows does) and its raw row (the evaluation setting)."""
    try:
        rows = read_rows(Path(path))
    except EvaluationError as exc:
        raise SystemExit(str(exc))
    if not 0 <= k < len(rows):
        raise SystemExit(f"{path}: row {k} asked for, the file has {len(rows)}")
    return rows[k]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--row-a", type=int, default=0)
    ap.add_argument("--row-b", type=int, default=0)
    args = ap.parse_args(argv)
    (ra, a), (rb, b) = load_row(args.a, args.row_a), load_row(args.b, args.row_b)
    sa, sb = setting(ra, a), setting(rb, b)
    for key in sa:
        if sa[key] != sb[key]:
            raise SystemExit(f"{key} differs: {sa[key]!r} in {args.a}, {sb[key]!r} in {args.b}; "
                             f"a paired comparison needs the same episodes")
    maps = ra.map_of_episode()                                 # the groups the bootstrap resamples
    print(f"{Path(args.a).stem} ({ra.policy}) minus {Path(args.b).stem} ({rb.policy}), {ra.scenario}, "
          f"{ra.agents} agents, {ra.episodes} paired episodes ({ra.seeds} seeds per map), "
          f"95 % interval over maps:")
    for name, field, scale in (("SR", "success", 100.0), ("ASC", "steps", 1.0), ("AFT", "found", 1.0)):
        mean, lo, hi = paired_difference(scale * getattr(ra, field).astype(float),
                                         scale * getattr(rb, field).astype(float), maps)
        print(f"  {name}: {mean:+.2f} [{lo:+.2f}, {hi:+.2f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
