"""Map sets as npz files in the format of maps/README.md: loading (whole or a slice of the
map index) and saving.

Keys: ``walls`` bit-packed uint8 (N, H, ceil(W/8)), ``shape`` (N, H, W), optional
``start`` int (N, 2) and ``name`` str (N,).
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from .mapset import MapError, MapSet, finalize_maps, pad_grids

__all__ = ["load_npz", "save_maps"]


def load_npz(path: Path, sl: tuple[int | None, int | None] | None, map_size: int,
              largest_region: bool, source: str) -> MapSet:
    what = f"map file {str(path)!r}"
    if not path.is_file():
        raise MapError(f"{what} does not exist (or is not a file)")
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise MapError(f"{what} holds a single array, not an npz archive; expected keys walls, shape, start, name")
        with data:
            files = set(data.files)
            for key in ("walls", "shape"):
                if key not in files:
                    raise MapError(f"{what} has no key {key!r}; expected keys walls, shape, start, name "
                                   f"(found {sorted(files)})")
            packed = data["walls"]
            shape = data["shape"]
            start = data["start"] if "start" in files else None
            name = data["name"] if "name" in files else None
    except MapError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError, RuntimeError, zipfile.LargeZipFile) as exc:
        raise MapError(f"{what} is not a readable npz file (truncated or corrupt?): "
                       f"{type(exc).__name__}: {exc}") from exc
    if shape.shape != (3,) or not np.issubdtype(shape.dtype, np.integer):
        raise MapError(f"{what}: key 'shape' must be 3 integers (N, H, W), got dtype {shape.dtype} shape {shape.shape}")
    N, H, W = (int(v) for v in shape)
    if N < 1 or H < 1 or W < 1:
        raise MapError(f"{what}: key 'shape' = ({N}, {H}, {W}); expected N, H, W >= 1")
    exp = (N, H, (W + 7) // 8)
    if packed.dtype != np.uint8 or packed.shape != exp:
        raise MapError(f"{what}: key 'walls' must be uint8 of shape {exp} (bit-packed (N, H, W) = {(N, H, W)}), "
                       f"got dtype {packed.dtype} shape {packed.shape}")
    if start is not None and (start.shape != (N, 2) or not np.issubdtype(start.dtype, np.integer)):
        raise MapError(f"{what}: key 'start' must be integer of shape ({N}, 2), "
                       f"got dtype {start.dtype} shape {start.shape}")
    if name is not None and (name.shape != (N,) or name.dtype.kind not in "US"):
        raise MapError(f"{what}: key 'name' must be strings of shape ({N},), got dtype {name.dtype} shape {name.shape}")
    if H > map_size or W > map_size:
        raise MapError(f"{what}: maps are {H}x{W} cells, larger than map_size {map_size}x{map_size}; "
                       f"raise env.map_size or crop the maps")
    idx = np.arange(N)
    if sl is not None:
        a, b = sl
        for bound in (a, b):
            if bound is not None and not -N <= bound <= N:
                raise MapError(f"{what}: slice {_fmt_slice(sl)} is out of range for its {N} maps "
                               f"(bounds must lie in [-{N}, {N}])")
        idx = idx[a:b]
        if idx.size == 0:
            raise MapError(f"{what}: slice {_fmt_slice(sl)} selects no map of its {N}")
        packed = packed[idx]
        start = None if start is None else start[idx]
        name = None if name is None else name[idx]
    grids = np.unpackbits(packed, axis=-1, count=W).astype(np.uint8, copy=False)
    if name is not None:
        names = [str(n) for n in name]
    else:
        names = [f"{path.name}:{i}" for i in idx]
    walls = pad_grids(grids, map_size, what)
    if sl is not None:
        what = f"{what} slice {_fmt_slice(sl)}"
    return finalize_maps(walls, start, names, source, largest_region, what)


def _fmt_slice(sl: tuple[int | None, int | None]) -> str:
    a, b = sl
    return f"{'' if a is None else a}:{'' if b is None else b}"


def save_maps(path: str | os.PathLike, maps: MapSet) -> None:
    """Write `maps` as a compressed npz in the format of maps/README.md, atomically.

    Keys: walls uint8 (N, S, ceil(S/8)) bit-packed, shape int64 (N, S, S),
    start int16 (N, 2) (left out when maps.start is None), name str (N,).
    The file is written to a temporary name beside `path`, then renamed over it.
    """
    path = Path(path)
    walls = np.ascontiguousarray(maps.walls, dtype=np.uint8)
    arrays = {
        "walls": np.packbits(walls != 0, axis=-1),
        "shape": np.asarray(walls.shape, dtype=np.int64),
        "name": np.asarray([str(n) for n in maps.names], dtype=str).reshape(len(maps.names)),
    }
    if maps.start is not None:
        arrays["start"] = np.asarray(maps.start, dtype=np.int16)
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
