"""ROS map_server maps: a .yaml with its image, read as one grid and written from one."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from .mapset import MapError, MapSet, finalize_maps, pad_grids

__all__ = ["load_ros", "save_ros_map", "ROS_KEYS"]

ROS_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


def load_ros(path: Path, map_size: int, largest_region: bool, source: str) -> MapSet:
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
    walls = pad_grids(grid, map_size, what)
    return finalize_maps(walls, None, [path.name], source, largest_region, what)


def save_ros_map(yaml_path: str | os.PathLike, walls: np.ndarray, resolution: float,
                 known: np.ndarray | None = None) -> Path:
    """Write a grid as a ROS map_server map: `yaml_path` and a .pgm beside it (same stem).

    walls: (H, W) 1 = wall, 0 = free, row 0 = top. Pixels: wall 0 (black), free 254
    (white); with `known` ((H, W) int8, -1 unknown) the cells with known == -1 are 205
    (unknown), the others keep their walls value. YAML: mode trinary, negate 0,
    occupied_thresh 0.65, free_thresh 0.196, origin [0, 0, 0] (the lower-left corner of
    the grid; x along columns, y up = decreasing row, see `load_ros`). Both files are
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
