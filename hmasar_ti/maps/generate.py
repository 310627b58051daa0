"""Procedural indoor maps in the style of the DungeonMaps set.

Each map is drawn on a coarse lattice of 4x4-cell units so that every edge
aligns: 3..7 rectangular rooms of 1-3 x 1-3 units (4..12 cells a side, at least
2 units) with at least one unit of wall between them, joined by L-shaped
corridors 2-4 cells wide (mostly 3) that run inside one lattice unit: a minimum
spanning tree over the rooms, plus 1-3 extra corridors that close loops, plus 1-2
corridors that leave a room and end blind (dead ends, unless they happen to run
into another room or corridor). The picture fills rows 0..44 and columns
0..59 of the grid with a wall margin of at least 2 cells (so the outer border is
wall), rows 45.. and columns 60.. are walls. A drawing is kept when its free cells
number 250..1000 (the DungeonMaps set: 242..983, median 609); it is one
4-connected region by construction. The start cell is the centre cell of a
random room.

Map i of seed s is drawn from `numpy.random.Generator(PCG64(SeedSequence([s, i])))`
alone, so it is the same whatever the number of maps asked for.

For map_size < 60 the picture shrinks to rows 0..(3*map_size)//4 - 1 and all
columns, and the room count and free-cell bounds shrink with the lattice area
(map_size >= 16).

The generator returns plain arrays; `hmasar_ti.maps.generate_maps` checks its arguments
and wraps them into a MapSet.
"""
from __future__ import annotations

import numpy as np

__all__ = ["generate_walls", "generate_grid", "FREE_MIN", "FREE_MAX"]

UNIT = 4                 # lattice unit in cells
MARGIN = 2               # wall cells kept on the top/left/right of the picture
FREE_MIN, FREE_MAX = 250, 1000
_FULL_UNITS = 10 * 14    # unit lattice of the 45x60 picture
_MAX_ATTEMPTS = 200


def _layout(map_size: int) -> tuple[int, int, int, int, int, int]:
    """(picture rows, picture cols, unit rows, unit cols, free min, free max)."""
    if map_size >= 60:
        rows, cols = 45, 60
    else:
        rows, cols = (3 * map_size) // 4, map_size
    ur = (rows - MARGIN - 3) // UNIT
    uc = (cols - 2 * MARGIN) // UNIT
    scale = (ur * uc) / _FULL_UNITS
    lo = max(1, int(round(FREE_MIN * scale)))
    hi = max(lo, int(round(FREE_MAX * scale)))
    return rows, cols, ur, uc, lo, hi


def generate_grid(rng: np.random.Generator, map_size: int = 60) -> tuple[np.ndarray, tuple[int, int]]:
    """One (map_size, map_size) uint8 grid and its start cell, drawn from `rng`."""
    rows, cols, ur, uc, lo, hi = _layout(map_size)
    scale = (ur * uc) / _FULL_UNITS
    for _ in range(_MAX_ATTEMPTS):
        units = np.zeros((ur, uc), dtype=bool)        # room units, for overlap tests
        free = np.zeros((rows, cols), dtype=bool)
        rooms: list[tuple[int, int, int, int]] = []     # (r0, c0, h, w) in units
        n_rooms = max(1, int(round(rng.integers(3, 8) * min(1.0, scale ** 0.5))))
        for _r in range(n_rooms):
            for _try in range(30):
                h = int(rng.integers(1, min(3, ur) + 1))
                w = int(rng.integers(1, min(3, uc) + 1))
                if h * w < 2 and ur * uc >= 4:
                    continue
                r0 = int(rng.integers(0, ur - h + 1))
                c0 = int(rng.integers(0, uc - w + 1))
                if units[max(0, r0 - 1):r0 + h + 1, max(0, c0 - 1):c0 + w + 1].any():
                    continue
                units[r0:r0 + h, c0:c0 + w] = True
                rooms.append((r0, c0, h, w))
                break
        if not rooms:
            continue

        def cell(u: int) -> int:
            return MARGIN + UNIT * u

        for r0, c0, h, w in rooms:
            free[cell(r0):cell(r0 + h), cell(c0):cell(c0 + w)] = True

        def attach(room: tuple[int, int, int, int]) -> tuple[int, int]:
            r0, c0, h, w = room
            return r0 + int(rng.integers(0, h)), c0 + int(rng.integers(0, w))

        def corridor(a: tuple[int, int], b: tuple[int, int]) -> None:
            wd = int(rng.choice((2, 3, 3, 3, 4)))
            off = int(rng.integers(0, UNIT - wd + 1))
            if rng.random() < 0.5:          # horizontal first: along row a[0], then column b[1]
                corner = (a[0], b[1])
            else:                           # vertical first: along column a[1], then row b[0]
                corner = (b[0], a[1])
            for p, q in ((a, corner), (corner, b)):
                ra, rb = sorted((p[0], q[0]))
                ca, cb = sorted((p[1], q[1]))
                free[cell(ra) + off:cell(rb) + off + wd, cell(ca) + off:cell(cb) + off + wd] = True

        # minimum spanning tree over room centres (Prim, Manhattan distance in units)
        centres = np.array([(r0 + h / 2.0, c0 + w / 2.0) for r0, c0, h, w in rooms])
        n = len(rooms)
        dist = np.abs(centres[:, None, :] - centres[None, :, :]).sum(-1)
        in_tree = np.zeros(n, dtype=bool)
        in_tree[0] = True
        tree_edges = set()
        for _k in range(n - 1):
            d = np.where(in_tree[:, None] & ~in_tree[None, :], dist, np.inf)
            i, j = np.unravel_index(int(np.argmin(d)), d.shape)
            in_tree[j] = True
            tree_edges.add((min(i, j), max(i, j)))
            corridor(attach(rooms[i]), attach(rooms[j]))
        # extra corridors that close loops: among the shortest non-tree pairs
        if n >= 3:
            others = sorted((dist[i, j], i, j) for i in range(n) for j in range(i + 1, n)
                            if (i, j) not in tree_edges)
            for _k in range(int(rng.integers(1, 4))):
                if not others:
                    break
                pick = int(rng.integers(0, min(3, len(others))))
                _, i, j = others.pop(pick)
                corridor(attach(rooms[i]), attach(rooms[j]))
        # dead ends: corridors that leave a room and stop
        for _k in range(int(rng.integers(1, 3))):
            room = rooms[int(rng.integers(0, n))]
            a = attach(room)
            r0, c0, h, w = room
            side = int(rng.integers(0, 4))
            length = int(rng.integers(2, 5))
            if side == 0:
                b = (max(0, r0 - length), a[1])
            elif side == 1:
                b = (min(ur - 1, r0 + h - 1 + length), a[1])
            elif side == 2:
                b = (a[0], max(0, c0 - length))
            else:
                b = (a[0], min(uc - 1, c0 + w - 1 + length))
            corridor(a, b)
        nfree = int(free.sum())
        if not lo <= nfree <= hi:
            continue
        grid = np.ones((map_size, map_size), dtype=np.uint8)
        grid[:rows, :cols] = ~free
        r0, c0, h, w = rooms[int(rng.integers(0, n))]
        start = (cell(r0) + (h * UNIT) // 2, cell(c0) + (w * UNIT) // 2)
        return grid, start
    raise RuntimeError(f"map generator found no map with {lo}..{hi} free cells in {_MAX_ATTEMPTS} attempts")


def generate_walls(count: int, seed: int, map_size: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """`count` procedural maps from `seed`: walls (count, map_size, map_size) uint8 and start
    cells (count, 2) int16; count >= 1, seed >= 0 and map_size >= 16 are the caller's to check."""
    walls = np.empty((count, map_size, map_size), dtype=np.uint8)
    start = np.empty((count, 2), dtype=np.int16)
    for i in range(count):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, i])))
        walls[i], start[i] = generate_grid(rng, map_size)
    return walls, start
