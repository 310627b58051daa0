"""Map sets from a folder of DungeonMaps pictures (640x480 px PNGs, one map each)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .mapset import MapError, MapSet, finalize_maps, pad_grids

__all__ = ["load_png_folder", "png_to_grid", "DUNGEON_PNG_SIZE", "DUNGEON_GRID", "DUNGEON_FREE_RGB"]

DUNGEON_PNG_SIZE = (640, 480)      # (width, height) of a DungeonMaps picture
DUNGEON_GRID = (45, 60)            # (rows, cols) of the grid sampled from it
DUNGEON_FREE_RGB = (195, 195, 194)
_COLOR_TOL = 10                    # per-channel tolerance on the free colour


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


def load_png_folder(folder: Path, map_size: int, largest_region: bool, source: str) -> MapSet:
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
    walls = pad_grids(grids, map_size, what)
    return finalize_maps(walls, start, names, source, largest_region, what)
