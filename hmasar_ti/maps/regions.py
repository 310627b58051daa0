"""4-connected regions of the free cells of a stack of grids (pure numpy)."""
from __future__ import annotations

import numpy as np

__all__ = ["label_regions"]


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
