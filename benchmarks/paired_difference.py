"""Two evaluation rows on the same episodes, compared pair by pair: the difference in SR (and ASC, AFT).

Every policy plays the same episodes (episode i: map i mod M and draws derived from (seed, i), SPEC 1), so
the per-episode difference is paired, and its interval (a cluster bootstrap over maps,
hmasar_ti.intervals.paired_difference) is narrower than two rows' own intervals, which each carry the spread
of the maps' difficulty. Refuses rows that did not play the same maps, seed, seeds and episode count.

run: python benchmarks/paired_difference.py A.json B.json [--row-a K] [--row-b K]
     (evaluate.py --out files; K: which row of the file's results, default 0)
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hmasar_ti.intervals import paired_difference  # noqa: E402

SAME = ("scenario", "agents", "episodes", "seeds", "maps", "seed", "max_steps")


def load_row(path: str, k: int) -> dict:
    try:
        rows = json.loads(Path(path).read_text())["results"]
    except (OSError, ValueError, KeyError) as exc:
        raise SystemExit(f"{path}: not an evaluate.py --out file ({exc})")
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
    a, b = load_row(args.a, args.row_a), load_row(args.b, args.row_b)
    for key in SAME:
        if a.get(key) != b.get(key):
            raise SystemExit(f"{key} differs: {a.get(key)!r} in {args.a}, {b.get(key)!r} in {args.b}; "
                             f"a paired comparison needs the same episodes")
    per_seed = a["episodes"] // a["seeds"]
    groups = [i % per_seed for i in range(a["episodes"])]          # the episode index within a seed: its map
    print(f"{Path(args.a).stem} ({a['policy']}) minus {Path(args.b).stem} ({b['policy']}), {a['scenario']}, "
          f"{a['agents']} agents, {a['episodes']} paired episodes ({a['seeds']} seeds per map), "
          f"95 % interval over maps:")
    for name, key, scale in (("SR", "episode_success", 100.0), ("ASC", "episode_steps", 1.0),
                             ("AFT", "episode_found", 1.0)):
        mean, lo, hi = paired_difference([scale * float(v) for v in a[key]], [scale * float(v) for v in b[key]],
                                         groups)
        print(f"  {name}: {mean:+.2f} [{lo:+.2f}, {hi:+.2f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
