"""Map sets: loading, validating and saving stacks of grid maps.

A map set (`MapSet`) is a stack of M square grids of side `map_size` (uint8,
1 = wall or outside, 0 = free, row 0 = top, column 0 = left), an optional start
cell per map, and one name per map. Grids smaller than `map_size` are padded
with walls at the bottom and on the right; larger ones are refused.

`load_maps(source)` accepts

* ``FILE.npz`` in the format of ``maps/README.md`` (keys ``walls`` bit-packed
  uint8 (N, H, ceil(W/8)), ``shape`` (N, H, W), optional ``start`` int (N, 2)
  and ``name`` str (N,)), optionally with a slice suffix ``FILE.npz:START:STOP``
  (Python slice semantics on the map index, either bound may be empty; a bound
  outside [-N, N] or an empty selection is an error);
* a folder of DungeonMaps PNGs (640x480 px, see `_load_png_folder`);
* a ROS map_server ``.yaml`` with its image (see `_load_ros`);
* ``generated:COUNT:SEED``, the procedural generator of `mapgen`.

Every map is validated: at least one free cell, the free cells form exactly one
4-connected region (or, with ``largest_region=True``, only the largest region
is kept and the start moves to its nearest cell), the start cell lies inside
the grid and on a free cell. Every bad input raises `MapError` naming the
source and, where it applies, the map index and what was expected.
"""
from __future__ import annotations

import os
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from .atomic import atomic_write
from .mapgen import generate_maps

__all__ = ["MapSet", "MapError", "load_maps", "save_maps", "save_ros_map", "generate_maps"]

DUNGEON_PNG_SIZE = (640, 480)      # (width, height) of a DungeonMaps picture
DUNGEON_GRID = (45, 60)            # (rows, cols) of the grid sampled from it
DUNGEON_FREE_RGB = (195, 195, 194)
_COLOR_TOL = 10                    # per-channel tolerance on the free colour
SOURCE_KINDS = "a .npz file (optionally FILE.npz:START:STOP), a folder of DungeonMaps PNGs, " \
               "a ROS map_server .yaml, or generated:COUNT:SEED"


class MapError(ValueError):
    """A map source or one of its maps is not what the loader accepts."""


@dataclass
class MapSet:
    """A stack of M square grid maps.

    walls: (M, S, S) uint8, 1 = wall/outside, 0 = free, C-contiguous.
    start: (M, 2) int16 (row, col) start cell of each map, or None.
    names: one name per map.
    source: the source string the set was loaded from.
    """

    walls: np.ndarray
    start: np.ndarray | None
    names: list
    source: str

    def __post_init__(self) -> None:
        w = np.asarray(self.walls)
        if w.ndim != 3 or w.shape[1] != w.shape[2]:
            raise MapError(f"map set {self.source!r}: walls must have shape (M, S, S), got {w.shape}")
        if w.dtype != np.uint8 or (w.size and w.max() > 1):
            w = (w != 0).astype(np.uint8)
        self.walls = np.ascontiguousarray(w)
        if self.start is not None:
            s = np.asarray(self.start)
            if s.shape != (w.shape[0], 2):
                raise MapError(f"map set {self.source!r}: start must have shape ({w.shape[0]}, 2), got {s.shape}")
            self.start = np.ascontiguousarray(s.astype(np.int16))
        self.names = [str(n) for n in self.names]
        if len(self.names) != w.shape[0]:
            raise MapError(f"map set {self.source!r}: {len(self.names)} names for {w.shape[0]} maps")
        self.source = str(self.source)

    def __len__(self) -> int:
        return int(self.walls.shape[0])

    @property
    def map_size(self) -> int:
        return int(self.walls.shape[1])

    def free_counts(self) -> np.ndarray:
        """(M,) int32: number of free cells of each map."""
        return (self.walls == 0).sum(axis=(1, 2), dtype=np.int64).astype(np.int32)

    def subset(self, index: slice | Sequence[int] | np.ndarray) -> "MapSet":
        """A new MapSet of the maps picked by a slice or an index array (copies)."""
        if isinstance(index, slice):
            idx = np.arange(len(self))[index]
        else:
            idx = np.asarray(index, dtype=np.int64).reshape(-1)
            if idx.size and (idx.min() < -len(self) or idx.max() >= len(self)):
                raise MapError(f"map set {self.source!r}: index out of range for {len(self)} maps")
        return MapSet(walls=self.walls[idx].copy(),
                      start=None if self.start is None else self.start[idx].copy(),
                      names=[self.names[i] for i in idx], source=self.source)

    def __getitem__(self, index) -> "MapSet":
        if isinstance(index, (int, np.integer)):
            index = [int(index)]
        return self.subset(index)


# ------------------------------------------------------------------ regions
def label_regions(free: np.ndarray, labels: bool = True,
                  chunk: int = 512) -> tuple[np.ndarray, np.ndarray | None]:
    """4-connected regions of the free cells of a stack of grids, vectorised.

    free: (M, H, W) bool. Returns (n_regions (M,) int64, labels (M, H, W) int32 or
    None when labels=False); labels are -1 on walls and, on free cells, the row-major
    index (within its map) of the first cell of the cell's region.

    Label propagation: alternately every horizontal and every vertical run of free
    cells takes the minimum label of the run (`minimum.reduceat`), then labels jump
    to their label's label (pointer jumping), until nothing changes. A run carries a
    label across its whole length in one step, so the number of rounds grows with the
    number of turns of a path, not with its length.
    """
    free = np.asarray(free, dtype=bool)
    M, H, W = free.shape
    counts = np.zeros(M, dtype=np.int64)
    out = np.full((M, H, W), -1, dtype=np.int32) if labels else None
    for lo in range(0, M, chunk):
        hi = min(M, lo + chunk)
        counts[lo:hi] = _label_chunk(free[lo:hi], None if out is None else out[lo:hi])
    return counts, out


def _label_chunk(free: np.ndarray, out: np.ndarray | None) -> np.ndarray:
    M, H, W = free.shape
    HW = H * W
    idx = np.flatnonzero(free)                       # row-major flat positions of free cells
    F = idx.size
    if F == 0:
        return np.zeros(M, dtype=np.int64)
    lab = np.arange(F, dtype=np.int64)
    # horizontal runs: break where positions are not consecutive or a row starts
    hstart = np.empty(F, dtype=bool)
    hstart[0] = True
    np.not_equal(np.diff(idx), 1, out=hstart[1:])
    hstart |= (idx % W) == 0
    hs = np.flatnonzero(hstart)
    hid = np.cumsum(hstart) - 1
    # vertical runs: free cells in (map, col, row) order, mapped to row-major rank
    tidx = np.flatnonzero(free.transpose(0, 2, 1))   # positions in (M, W, H) order
    m_t, rem = np.divmod(tidx, HW)
    c_t, r_t = np.divmod(rem, H)
    perm = np.searchsorted(idx, m_t * HW + r_t * W + c_t)
    vstart = np.empty(F, dtype=bool)
    vstart[0] = True
    np.not_equal(np.diff(tidx), 1, out=vstart[1:])
    vstart |= r_t == 0
    vs = np.flatnonzero(vstart)
    vid = np.cumsum(vstart) - 1
    while True:
        old = lab
        lab = np.minimum.reduceat(lab, hs)[hid]
        lv = np.minimum.reduceat(lab[perm], vs)[vid]
        lab = np.empty_like(lv)
        lab[perm] = lv
        lab = lab[lab]
        lab = lab[lab]
        if np.array_equal(lab, old):
            break
    roots = lab == np.arange(F)
    map_of = idx // HW
    counts = np.bincount(map_of[roots], minlength=M).astype(np.int64)
    if out is not None:                               # label = in-map index of the region's first cell
        out.reshape(-1)[idx] = idx[lab] - map_of * HW
    return counts


def _finalize(walls: np.ndarray, start: np.ndarray | None, names: list, source: str,
              largest_region: bool, what: str) -> MapSet:
    """Validate free cells, connectivity and starts; optionally keep the largest region."""
    walls = np.ascontiguousarray(walls, dtype=np.uint8)
    M, H, W = walls.shape

    def tag(i: int) -> str:
        return f"map {i} ({names[i]!r}) of {what}"

    free = walls == 0
    nfree = free.sum(axis=(1, 2))
    empty = np.flatnonzero(nfree == 0)
    if empty.size:
        raise MapError(f"{tag(int(empty[0]))} has no free cell (all {H}x{W} cells are walls); "
                       f"every map needs at least one free cell ({empty.size} such map(s) in all)")
    if start is not None:
        start = np.asarray(start).astype(np.int64)
        bad = np.flatnonzero((start[:, 0] < 0) | (start[:, 0] >= H) | (start[:, 1] < 0) | (start[:, 1] >= W))
        if bad.size:
            i = int(bad[0])
            raise MapError(f"{tag(i)}: start cell ({start[i, 0]}, {start[i, 1]}) lies outside the "
                           f"{H}x{W} grid; expected 0 <= row < {H} and 0 <= col < {W}")
        on_wall = np.flatnonzero(walls[np.arange(M), start[:, 0], start[:, 1]] != 0)
        if on_wall.size:
            i = int(on_wall[0])
            raise MapError(f"{tag(i)}: start cell ({start[i, 0]}, {start[i, 1]}) is a wall; "
                           f"expected a free cell ({on_wall.size} such map(s) in all)")
    counts, _ = label_regions(free, labels=False)
    multi = np.flatnonzero(counts > 1)
    if multi.size:
        _, labels = label_regions(free[multi])      # labels of the maps with several regions only
    if multi.size and not largest_region:
        i = int(multi[0])
        sizes = np.sort(np.bincount(labels[0][labels[0] >= 0]))[::-1]
        sizes = sizes[sizes > 0]
        shown = ", ".join(str(s) for s in sizes[:5]) + (", ..." if sizes.size > 5 else "")
        raise MapError(f"{tag(i)} has {int(counts[i])} separate 4-connected free regions "
                       f"(sizes {shown}); expected one ({multi.size} map(s) in all have several). "
                       f"Set `maps.largest_region: true` to keep only the largest region of each map")
    if multi.size:
        walls = walls.copy()
        if start is not None:
            start = start.copy()
        for k, i in enumerate(multi):
            lab = labels[k]
            sizes = np.bincount(lab[lab >= 0])
            keep = int(np.argmax(sizes))              # ties: the region met first in row-major order
            drop = (lab >= 0) & (lab != keep)
            walls[i][drop] = 1
            if start is not None and lab[start[i, 0], start[i, 1]] != keep:
                rr, cc = np.nonzero(lab == keep)
                d2 = (rr - start[i, 0]) ** 2 + (cc - start[i, 1]) ** 2
                k = int(np.argmin(d2))                # ties: first in row-major order
                start[i] = (rr[k], cc[k])
    return MapSet(walls=walls, start=None if start is None else start.astype(np.int16),
                  names=list(names), source=source)


def _pad(grids: np.ndarray, map_size: int, what: str, names: Sequence[str] | None = None) -> np.ndarray:
    """Pad (M, H, W) grids with walls to (M, map_size, map_size); larger is an error."""
    M, H, W = grids.shape
    if H > map_size or W > map_size:
        who = f"{what}" if names is None or M != 1 else f"{what} ({names[0]!r})"
        raise MapError(f"{who}: maps are {H}x{W} cells, larger than map_size {map_size}x{map_size}; "
                       f"raise env.map_size or crop the maps")
    if H == map_size and W == map_size:
        return np.ascontiguousarray(grids, dtype=np.uint8)
    out = np.ones((M, map_size, map_size), dtype=np.uint8)
    out[:, :H, :W] = grids
    return out


# --------------------------------------------------------------------- npz
_NPZ_SLICE = re.compile(r"^(?P<file>.*\.npz):(?P<start>[+-]?\d*):(?P<stop>[+-]?\d*)$", re.IGNORECASE)


def _load_npz(path: Path, sl: tuple[int | None, int | None] | None, map_size: int,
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
    walls = _pad(grids, map_size, what)
    if sl is not None:
        what = f"{what} slice {_fmt_slice(sl)}"
    return _finalize(walls, start, names, source, largest_region, what)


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


# --------------------------------------------------------------- PNG folder
def _sample_positions() -> tuple[np.ndarray, np.ndarray]:
    rows, cols = DUNGEON_GRID
    width, height = DUNGEON_PNG_SIZE
    i = np.arange(rows)
    j = np.arange(cols)
    ys = ((2 * i + 1) * height) // (2 * rows)      # floor((i + 0.5) * 480 / 45)
    xs = ((2 * j + 1) * width) // (2 * cols)       # floor((j + 0.5) * 640 / 60)
    return ys, xs


def png_to_grid(rgb: np.ndarray, what: str = "picture") -> tuple[np.ndarray, tuple[int, int] | None]:
    """Convert one DungeonMaps picture (480, 640, 3) uint8 to a (60, 60) grid and its start cell.

    Cell (i, j) of a 45x60 grid takes the pixel at y = floor((i + 0.5) * 480 / 45),
    x = floor((j + 0.5) * 640 / 60). A pixel within 10 per channel of
    (195, 195, 194) is free; a yellow pixel (R > 150, G > 150, B < 100) is the start
    marker and free too; anything else is wall. The 45x60 grid fills rows 0..44 of a
    60x60 grid; rows 45..59 and the outer border are walls. Start = the mean (row, col)
    of the yellow cells, rounded half to even (`np.rint`): a 16x16 marker on the
    16-px lattice covers 1 or 2 cells per axis, and of 2 cells this picks the even
    index, which reproduces the `start` of dungeon_train.npz for all 5663 maps.
    None when no pixel sampled is yellow.
    """
    width, height = DUNGEON_PNG_SIZE
    if rgb.shape[:2] != (height, width):
        raise MapError(f"{what} is {rgb.shape[1]}x{rgb.shape[0]} px; expected a {width}x{height} DungeonMaps picture")
    ys, xs = _sample_positions()
    px = rgb[np.ix_(ys, xs)][..., :3].astype(np.int16)          # (45, 60, 3)
    is_free = (np.abs(px - np.asarray(DUNGEON_FREE_RGB, np.int16)) <= _COLOR_TOL).all(-1)
    yellow = (px[..., 0] > 150) & (px[..., 1] > 150) & (px[..., 2] < 100)
    grid = np.ones((60, 60), dtype=np.uint8)
    rows, cols = DUNGEON_GRID
    grid[:rows, :cols] = ~(is_free | yellow)
    grid[0, :] = 1
    grid[-1, :] = 1
    grid[:, 0] = 1
    grid[:, -1] = 1
    if not yellow.any():
        return grid, None
    yr, yc = np.nonzero(yellow)
    return grid, (int(np.rint(yr.mean())), int(np.rint(yc.mean())))


def _load_png_folder(folder: Path, map_size: int, largest_region: bool, source: str) -> MapSet:
    from PIL import Image, UnidentifiedImageError

    what = f"PNG folder {str(folder)!r}"
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() == ".png")
    if not files:
        raise MapError(f"{what} holds no .png file; expected DungeonMaps pictures (640x480 px)")
    grids = np.empty((len(files), 60, 60), dtype=np.uint8)
    starts: list = []
    for k, f in enumerate(files):
        try:
            with Image.open(f) as im:
                rgb = np.asarray(im.convert("RGB"))
        except (OSError, UnidentifiedImageError, ValueError) as exc:
            raise MapError(f"picture {str(f)!r} in {what} cannot be read: {type(exc).__name__}: {exc}") from exc
        grids[k], st = png_to_grid(rgb, what=f"picture {str(f)!r}")
        starts.append(st)
    have = [s is not None for s in starts]
    if any(have) and not all(have):
        k = have.index(False)
        raise MapError(f"picture {str(files[k])!r} (map {k}) in {what} has no yellow start marker "
                       f"while others have one; expected one in every picture or in none")
    start = np.asarray(starts, dtype=np.int64) if all(have) else None
    names = [f.name for f in files]
    walls = _pad(grids, map_size, what)
    return _finalize(walls, start, names, source, largest_region, what)


# --------------------------------------------------------------------- ROS
ROS_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


def _load_ros(path: Path, map_size: int, largest_region: bool, source: str) -> MapSet:
    """Load a ROS map_server map (.yaml + image) as one grid.

    Pixels are averaged over their colour channels (alpha ignored); p = (255 - v) / 255,
    or v / 255 with negate: 1. mode trinary (default) and scale: p > occupied_thresh is a
    wall, p < free_thresh is free, anything between (unknown, or a partial occupancy in
    scale mode) is a wall. mode raw: v (after negate) is the occupancy in percent; free
    where v / 100 < free_thresh, wall otherwise.

    Grid convention: grid row r = image row r (row 0 = top of the picture = the largest
    world y), col c = image column c. The world frame of map_server has its origin at the
    lower-left corner of the image: cell (r, c) has its centre at
    x = origin_x + (c + 0.5) * resolution, y = origin_y + (H - 1 - r + 0.5) * resolution,
    H the image height in pixels (yaw ignored). The padding rows/cols added to reach
    map_size lie below/right of the image.
    """
    import yaml
    from PIL import Image, UnidentifiedImageError

    what = f"ROS map {str(path)!r}"
    if not path.is_file():
        raise MapError(f"{what} does not exist (or is not a file)")
    try:
        meta = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError, OSError) as exc:
        raise MapError(f"{what} is not readable YAML: {exc}") from exc
    if not isinstance(meta, dict):
        raise MapError(f"{what} must hold a mapping with keys {', '.join(ROS_KEYS)}; got {type(meta).__name__}")
    missing = [k for k in ROS_KEYS if k not in meta]
    if missing:
        raise MapError(f"{what} lacks key(s) {', '.join(missing)}; expected keys {', '.join(ROS_KEYS)} (mode optional)")
    mode = str(meta.get("mode", "trinary")).lower()
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(f"{what}: mode {meta.get('mode')!r}; expected trinary, scale or raw")

    def number(key: str, lo: float, hi: float, open_lo: bool = False) -> float:
        v = meta[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo < v if open_lo else lo <= v) or v > hi:
            raise MapError(f"{what}: {key} = {v!r}; expected a number in {'(' if open_lo else '['}{lo}, {hi}]")
        return float(v)

    number("resolution", 0.0, float("inf"), open_lo=True)
    occ_th = number("occupied_thresh", 0.0, 1.0)
    free_th = number("free_thresh", 0.0, 1.0)
    if free_th > occ_th:
        raise MapError(f"{what}: free_thresh {free_th} > occupied_thresh {occ_th}; expected free_thresh <= occupied_thresh")
    negate = meta["negate"]
    if negate not in (0, 1, True, False):
        raise MapError(f"{what}: negate = {negate!r}; expected 0 or 1")
    origin = meta["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) not in (2, 3) or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in origin):
        raise MapError(f"{what}: origin = {origin!r}; expected [x, y, yaw]")
    image = Path(str(meta["image"]))
    if not image.is_absolute():
        image = path.parent / image
    if not image.is_file():
        raise MapError(f"{what}: its image {str(image)!r} does not exist")
    try:
        with Image.open(image) as im:
            arr = np.asarray(im)
            im_mode = im.mode
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise MapError(f"image {str(image)!r} of {what} cannot be read: {type(exc).__name__}: {exc}") from exc
    if arr.ndim == 3:
        chans = 3 if arr.shape[2] >= 3 else 1                   # RGB(A) -> RGB, LA -> L
        v = arr[..., :chans].astype(np.float64).mean(-1)
    elif arr.ndim == 2:
        v = arr.astype(np.float64)
        if im_mode.startswith("I") and v.size and v.max() > 255:   # 16-bit PGM
            v = v * (255.0 / 65535.0)
        elif im_mode == "1":
            v = v * 255.0
    else:
        raise MapError(f"image {str(image)!r} of {what} has shape {arr.shape}; expected a 2-D picture")
    if negate:
        v = 255.0 - v
    if mode == "raw":
        free = v / 100.0 < free_th
    else:
        p = (255.0 - v) / 255.0
        free = p < free_th                  # p > occupied_thresh: wall; between: unknown -> wall
    grid = (~free).astype(np.uint8)[None]
    walls = _pad(grid, map_size, what)
    return _finalize(walls, None, [path.name], source, largest_region, what)


def save_ros_map(yaml_path: str | os.PathLike, walls: np.ndarray, resolution: float,
                 known: np.ndarray | None = None) -> Path:
    """Write a grid as a ROS map_server map: `yaml_path` and a .pgm beside it (same stem).

    walls: (H, W) 1 = wall, 0 = free, row 0 = top. Pixels: wall 0 (black), free 254
    (white); with `known` ((H, W) int8, -1 unknown) the cells with known == -1 are 205
    (unknown), the others keep their walls value. YAML: mode trinary, negate 0,
    occupied_thresh 0.65, free_thresh 0.196, origin [0, 0, 0] (the lower-left corner of
    the grid; x along columns, y up = decreasing row, see `_load_ros`). Both files are
    written atomically. `load_maps(yaml_path)` returns the grid (unknown as wall).
    Returns the yaml path.
    """
    from PIL import Image

    yaml_path = Path(yaml_path)
    w = np.asarray(walls)
    if w.ndim != 2 or w.size == 0:
        raise MapError(f"save_ros_map {str(yaml_path)!r}: walls must be a non-empty (H, W) grid, got shape {w.shape}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.floating)) or not resolution > 0:
        raise MapError(f"save_ros_map {str(yaml_path)!r}: resolution = {resolution!r}; expected a positive number")
    img = np.where(w != 0, 0, 254).astype(np.uint8)
    if known is not None:
        k = np.asarray(known)
        if k.shape != w.shape:
            raise MapError(f"save_ros_map {str(yaml_path)!r}: known has shape {k.shape}; expected {w.shape} like walls")
        img[k < 0] = 205
    pgm = yaml_path.with_suffix(".pgm")
    text = (f"image: {pgm.name}\n"
            f"mode: trinary\n"
            f"resolution: {float(resolution)!r}\n"
            f"origin: [0.0, 0.0, 0.0]\n"
            f"negate: 0\n"
            f"occupied_thresh: 0.65\n"
            f"free_thresh: 0.196\n")
    atomic_write(pgm, lambda f: Image.fromarray(img, mode="L").save(f, format="PPM"))
    atomic_write(yaml_path, lambda f: f.write(text.encode()))
    return yaml_path


# -------------------------------------------------------------------- entry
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
        try:
            count = int(parts[1])
        except ValueError:
            raise MapError(f"map source {src!r}: COUNT {parts[1]!r} is not an integer; "
                           f"expected generated:COUNT:SEED with COUNT >= 1") from None
        if count < 1:
            raise MapError(f"map source {src!r}: COUNT {count} is not positive; "
                           f"expected generated:COUNT:SEED with COUNT >= 1")
        try:
            seed = int(parts[2])
        except ValueError:
            raise MapError(f"map source {src!r}: SEED {parts[2]!r} is not an integer; "
                           f"expected generated:COUNT:SEED with SEED >= 0") from None
        if seed < 0:
            raise MapError(f"map source {src!r}: SEED {seed} is negative; expected SEED >= 0")
        ms = generate_maps(count, seed, map_size)
        return _finalize(ms.walls, ms.start, ms.names, src, largest_region, f"map source {src!r}")
    m = _NPZ_SLICE.match(src)
    if m and not Path(src).exists():
        a = int(m["start"]) if m["start"] not in ("", "+", "-") else None
        b = int(m["stop"]) if m["stop"] not in ("", "+", "-") else None
        return _load_npz(Path(m["file"]), (a, b), map_size, largest_region, src)
    path = Path(src)
    suffix = path.suffix.lower()
    if path.is_dir():
        return _load_png_folder(path, map_size, largest_region, src)
    if not path.exists():
        raise MapError(f"map source {src!r} does not exist; expected {SOURCE_KINDS}")
    if suffix == ".npz":
        return _load_npz(path, None, map_size, largest_region, src)
    if suffix in (".yaml", ".yml"):
        return _load_ros(path, map_size, largest_region, src)
    raise MapError(f"map source {src!r} is of an unknown kind (suffix {suffix or 'none'!r}); expected {SOURCE_KINDS}")
