"""The map source a benchmark runs on: the paper's training file where ../shared is beside the checkout,
a generated stand-in otherwise. One place for the path, so that every benchmark names the same file.
(Benchmarks on the validation maps use hmasar_ti.maps.resolve_eval_maps instead, as evaluate.py does.)"""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_TRAIN = ROOT.parent / "shared" / "maps" / "dungeon_train.npz"


def training_maps(rows: str = "", fallback: str = "generated:512:0") -> str:
    """`../shared/maps/dungeon_train.npz` (with `rows` such as ':0:5413' appended) if it exists, else `fallback`."""
    return f"{SHARED_TRAIN}{rows}" if SHARED_TRAIN.is_file() else fallback
