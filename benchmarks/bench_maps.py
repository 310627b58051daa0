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


def load_episode_maps(source: str, map_size: int, episodes: int):
    """The map set `source` of a benchmark that plays episode i on map i (`--maps`, `--episodes`): a clear
    SystemExit naming the option where it cannot be read or holds fewer maps than episodes."""
    from hmasar_ti.maps import MapError, load_maps
    try:
        maps = load_maps(source, int(map_size))
    except MapError as exc:
        raise SystemExit(f"--maps {source!r}: {exc}")
    if len(maps) < episodes:
        raise SystemExit(f"--maps {source!r} holds {len(maps)} maps; --episodes {episodes} needs as many")
    return maps
