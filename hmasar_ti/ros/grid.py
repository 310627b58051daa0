"""The grid of an occupancy map and the metric frame around it: cells, centres, snapping, map data.

ROS's nav_msgs/OccupancyGrid stores row 0 of `data` at the map's origin (its lower-left corner,
y up); the project's grids put row 0 at the top (docs/robot.md, export.FRAME). `GridFrame` turns
between the two: cell (row, col) of an H-row grid has its centre at
(origin_x + (col + 0.5) c, origin_y + (H - 1 - row + 0.5) c). Occupancy values: 100 (>= 50) wall,
0..49 free, -1 unknown; an unknown cell counts as a wall, so no plan runs through it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import RosError

WALL_THRESHOLD = 50


@dataclass(frozen=True)
class GridFrame:
    """An H x W grid of square cells of side `resolution` (m) whose lower-left corner is at (origin_x, origin_y)."""
    height: int
    width: int
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0

    def centre(self, row: int, col: int) -> tuple[float, float]:
        c = self.resolution
        return self.origin_x + (col + 0.5) * c, self.origin_y + (self.height - 1 - row + 0.5) * c

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The cell (row, col) holding the point; outside the grid it lies beyond the index range."""
        c = self.resolution
        return self.height - 1 - math.floor((y - self.origin_y) / c), math.floor((x - self.origin_x) / c)

    def inside(self, row: int, col: int) -> bool:
        return 0 <= row < self.height and 0 <= col < self.width


def grid_from_occupancy(data, width: int, height: int) -> np.ndarray:
    """(height, width) uint8 grid, 1 = wall (occupied or unknown), row 0 the top, from OccupancyGrid data."""
    values = np.asarray(data, dtype=np.int16)
    if values.size != width * height or width <= 0 or height <= 0:
        raise RosError(f"occupancy grid of {width} x {height} cells carries {values.size} values; expected "
                       f"width x height = {width * height} > 0")
    occupied = (values < 0) | (values >= WALL_THRESHOLD)
    return occupied.reshape(height, width)[::-1].astype(np.uint8)


def occupancy_from_grid(grid: np.ndarray) -> list[int]:
    """OccupancyGrid data of a project grid (1 = wall): 100 wall, 0 free, rows bottom first."""
    return np.where(np.asarray(grid)[::-1] != 0, 100, 0).astype(np.int8).ravel().tolist()


def occupancy_from_known(known: np.ndarray) -> list[int]:
    """OccupancyGrid data of a known map (-1 unknown, 0 free, 1 wall): -1, 0 and 100, rows bottom first."""
    k = np.asarray(known)[::-1]
    return np.where(k < 0, -1, np.where(k > 0, 100, 0)).astype(np.int8).ravel().tolist()


def padded(grid: np.ndarray, size: int, what: str) -> np.ndarray:
    """The grid padded with walls to size x size (bottom and right), as SearchEnv pads map sets."""
    h, w = grid.shape
    if h > size or w > size:
        raise RosError(f"{what} is {h} x {w} cells, larger than env.map_size = {size}; raise env.map_size "
                       f"(at most 256) or send a coarser map")
    out = np.ones((size, size), np.uint8)
    out[:h, :w] = grid
    return out


def yaw_of(q) -> float:
    """Yaw of a quaternion message (x, y, z, w fields)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def quaternion_of(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by `yaw` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def snap_cells(frame: GridFrame, walls: np.ndarray, poses, previous=None) -> np.ndarray:
    """(N, 2) int cells of the robots at `poses` [(x, y, theta)]: the cell holding each base point;
    where that is a wall, outside the grid or already taken by an earlier robot, the nearest free
    untaken cell of its 3 x 3 neighbourhood (by distance to the centre), else its previous cell."""
    out = np.zeros((len(poses), 2), np.int64)
    taken: set = set()
    for i, (x, y, _) in enumerate(poses):
        r, c = frame.cell_of(x, y)
        options = sorted(((frame.centre(r + dr, c + dc)[0] - x) ** 2 + (frame.centre(r + dr, c + dc)[1] - y) ** 2,
                          r + dr, c + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1))
        cell = None
        for _, rr, cc in options:
            if frame.inside(rr, cc) and not walls[rr, cc] and (rr, cc) not in taken:
                cell = (rr, cc)
                break
        if cell is None:
            if previous is None:
                raise RosError(f"robot {i} at ({x:.3f}, {y:.3f}) m stands on no free cell of the map or next to one")
            cell = tuple(int(v) for v in previous[i])
        taken.add(cell)
        out[i] = cell
    return out


__all__ = ["GridFrame", "grid_from_occupancy", "occupancy_from_grid", "occupancy_from_known", "padded", "yaw_of",
           "quaternion_of", "snap_cells", "WALL_THRESHOLD"]
