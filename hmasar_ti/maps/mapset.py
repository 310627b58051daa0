"""The map-set type and the checks every loader shares.

`MapSet` is a stack of M square grids with an optional start cell and a name per
map; `finalize_maps` validates what a loader read (free cells, one 4-connected
region or the largest one kept, start cells) and `pad_grids` pads smaller grids
with walls to the map size.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .regions import label_regions

__all__ = ["MapError", "MapSet", "finalize_maps", "pad_grids"]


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


def finalize_maps(walls: np.ndarray, start: np.ndarray | None, names: list, source: str,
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


def pad_grids(grids: np.ndarray, map_size: int, what: str, names: Sequence[str] | None = None) -> np.ndarray:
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
