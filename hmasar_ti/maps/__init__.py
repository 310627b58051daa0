"""Map sets: loading, validating and saving stacks of grid maps, and the map sets a run uses.

A map set (`MapSet`) is a stack of M square grids of side `map_size` (uint8,
1 = wall or outside, 0 = free, row 0 = top, column 0 = left), an optional start
cell per map, and one name per map. Grids smaller than `map_size` are padded
with walls at the bottom and on the right; larger ones are refused.

`load_maps(source)` accepts

* ``FILE.npz`` in the format of ``maps/README.md`` (keys ``walls`` bit-packed
  uint8 (N, H, ceil(W/8)), ``shape`` (N, H, W), optional ``start`` int (N, 2)
  and ``name`` str (N,)), optionally with a slice suffix ``FILE.npz:START:STOP``
  (Python slice semantics on the map index, either bound may be empty; a bound
  outside [-N, N] or an empty selection is an error); see `npz`;
* a folder of DungeonMaps PNGs (640x480 px, see `png_folder.load_png_folder`);
* a ROS map_server ``.yaml`` with its image (see `ros.load_ros`);
* ``generated:COUNT:SEED``, the procedural generator of `generate`.

Every map is validated (`mapset.finalize_maps`): at least one free cell, the free
cells form exactly one 4-connected region (`regions.label_regions`; or, with
``largest_region=True``, only the largest region is kept and the start moves to
its nearest cell), the start cell lies inside the grid and on a free cell. Every
bad input raises `MapError` naming the source and, where it applies, the map
index and what was expected.

The map sets of a run: `resolve_training_maps(cfg)` (maps.source, or
train.fallback_maps with a notice where it names an absent file) and
`resolve_eval_maps(cfg)` (eval.maps; eval.fallback_maps only stands in for the
shipped default). A relative path in either follows `hmasar_ti.config.resolve_path`:
as given where it exists from the working directory, else from the repo root.
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from ..config import DEFAULT_CONFIG, Config, resolve_path
from .generate import generate_walls
from .mapset import MapError, MapSet, finalize_maps
from .npz import load_npz, save_maps
from .png_folder import load_png_folder, png_to_grid
from .regions import label_regions
from .ros import load_ros, save_ros_map

__all__ = ["MapSet", "MapError", "load_maps", "save_maps", "save_ros_map", "generate_maps", "label_regions",
           "png_to_grid", "split_source", "shipped_eval_maps", "resolve_eval_maps", "resolve_training_maps"]

SOURCE_KINDS = "a .npz file (optionally FILE.npz:START:STOP), a folder of DungeonMaps PNGs, " \
               "a ROS map_server .yaml, or generated:COUNT:SEED"
# FILE.npz:START:STOP; "slice" is the whole ":START:STOP" suffix
NPZ_SLICE = re.compile(r"^(?P<file>.*\.npz)(?P<slice>:(?P<start>[+-]?\d*):(?P<stop>[+-]?\d*))$", re.IGNORECASE)


def generate_maps(count: int, seed: int, map_size: int = 60) -> MapSet:
    """`count` procedural maps from `seed` as a MapSet (names generated:SEED:INDEX); the generator
    is `hmasar_ti.maps.generate`."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise MapError(f"generate_maps: count = {count!r}; expected a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise MapError(f"generate_maps: seed = {seed!r}; expected a non-negative integer")
    if isinstance(map_size, bool) or not isinstance(map_size, (int, np.integer)) or map_size < 16:
        raise MapError(f"generate_maps: map_size = {map_size!r}; the generator needs map_size >= 16")
    count, seed, map_size = int(count), int(seed), int(map_size)
    walls, start = generate_walls(count, seed, map_size)
    return MapSet(walls=walls, start=start, names=[f"generated:{seed}:{i}" for i in range(count)],
                  source=f"generated:{count}:{seed}")


def _generated_field(src: str, name: str, text: str, minimum: int) -> int:
    """COUNT or SEED of generated:COUNT:SEED, an integer >= minimum, else a MapError naming it."""
    try:
        value = int(text)
    except ValueError:
        raise MapError(f"map source {src!r}: {name} {text!r} is not an integer; "
                       f"expected generated:COUNT:SEED with {name} >= {minimum}") from None
    if value < minimum:
        raise MapError(f"map source {src!r}: {name} {value} is below {minimum}; "
                       f"expected generated:COUNT:SEED with {name} >= {minimum}")
    return value


def load_maps(source: str | os.PathLike, map_size: int = 60, largest_region: bool = False) -> MapSet:
    """Load and validate a map set; see the module docstring for the accepted sources."""
    if isinstance(map_size, bool) or not isinstance(map_size, (int, np.integer)) or map_size < 1:
        raise MapError(f"map source {str(source)!r}: map_size = {map_size!r}; expected a positive integer")
    map_size = int(map_size)
    src = os.fspath(source)
    if not isinstance(src, str):
        src = os.fsdecode(src)
    if src.startswith("generated:"):
        parts = src.split(":")
        if len(parts) != 3:
            raise MapError(f"map source {src!r}: expected generated:COUNT:SEED")
        count = _generated_field(src, "COUNT", parts[1], 1)
        seed = _generated_field(src, "SEED", parts[2], 0)
        ms = generate_maps(count, seed, map_size)
        return finalize_maps(ms.walls, ms.start, ms.names, src, largest_region, f"map source {src!r}")
    m = NPZ_SLICE.match(src)
    if m and not Path(src).exists():
        a = int(m["start"]) if m["start"] not in ("", "+", "-") else None
        b = int(m["stop"]) if m["stop"] not in ("", "+", "-") else None
        return load_npz(Path(m["file"]), (a, b), map_size, largest_region, src)
    path = Path(src)
    suffix = path.suffix.lower()
    if path.is_dir():
        return load_png_folder(path, map_size, largest_region, src)
    if not path.exists():
        raise MapError(f"map source {src!r} does not exist; expected {SOURCE_KINDS}")
    if suffix == ".npz":
        return load_npz(path, None, map_size, largest_region, src)
    if suffix in (".yaml", ".yml"):
        return load_ros(path, map_size, largest_region, src)
    raise MapError(f"map source {src!r} is of an unknown kind (suffix {suffix or 'none'!r}); expected {SOURCE_KINDS}")


# -------------------------------------------------------------- the map sets of a run
def split_source(text: str) -> tuple[Path, str]:
    """(file path, slice suffix) of a file source: a trailing ``:START:STOP`` after ``.npz`` is the
    slice unless the whole text names a file; the path follows `resolve_path` (a relative path as
    given where it exists from the working directory, else from the repo root)."""
    m = NPZ_SLICE.match(text)
    file_part, suffix = (m["file"], m["slice"]) if m and not resolve_path(text).exists() else (text, "")
    return resolve_path(file_part), suffix


def _located(source: str) -> str:
    """A source with its file path resolved (generated:COUNT:SEED as given)."""
    if source.startswith("generated:"):
        return source
    path, suffix = split_source(source)
    return f"{path}{suffix}"


def shipped_eval_maps() -> str:
    """eval.maps as configs/default.yaml ships it: the one source that may fall back."""
    return str(yaml.safe_load(DEFAULT_CONFIG.read_text())["eval"]["maps"])


def resolve_eval_maps(cfg: Config, notice: Callable[[str], None] = print) -> MapSet:
    """The evaluation map set: eval.maps. Where that file does not exist, eval.fallback_maps is used
    with a notice only if eval.maps is the shipped default (a checkout without ../shared); a source
    the user named (on the command line or in a config) that does not exist is a MapError naming the
    path, never a silent change of workload."""
    source = cfg.eval.maps
    size, largest = cfg.env.map_size, cfg.maps.largest_region
    if not source.startswith("generated:"):
        path, suffix = split_source(source)
        if not path.exists():
            if source != shipped_eval_maps():
                raise MapError(f"eval.maps = {source!r}: map file {path} does not exist (eval.fallback_maps "
                               f"only stands in for the shipped default {shipped_eval_maps()!r})")
            fallback = cfg.eval.fallback_maps
            if not fallback:
                raise MapError(f"eval.maps = {source!r}: {path} does not exist (and eval.fallback_maps is "
                               f"empty)")
            notice(f"notice: eval.maps {source!r} is absent ({path}); evaluating on eval.fallback_maps "
                   f"{fallback!r} instead")
            return load_maps(_located(fallback), size, largest)
        source = f"{path}{suffix}"
    return load_maps(source, size, largest)


def _notice_stderr(message: str) -> None:
    print(message, file=sys.stderr)


def resolve_training_maps(cfg: Config, notice: Callable[[str], None] = _notice_stderr) -> MapSet:
    """The training map set: maps.source, or train.fallback_maps with a notice when maps.source names
    a file that is absent; with train.fallback_maps empty, the absent file is load_maps' MapError."""
    source = cfg.maps.source
    if not source.startswith("generated:"):
        path, suffix = split_source(source)
        if path.exists():
            source = f"{path}{suffix}"
        elif cfg.train.fallback_maps:
            notice(f"notice: maps.source {source!r} is absent; training on train.fallback_maps "
                   f"{cfg.train.fallback_maps!r} instead")
            source = _located(cfg.train.fallback_maps)
    return load_maps(source, cfg.env.map_size, cfg.maps.largest_region)
