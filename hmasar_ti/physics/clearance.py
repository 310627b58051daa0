"""Clearance between a robot's footprint and the walls of the grid, for every pose of a path.

The footprint is the floor projection of the collision geoms of `world`: the chassis box and the
two wheels, each a rectangle in the robot frame (x forward from the axle midpoint, y left). The
walls are the grid's wall cells (squares of side cell_size_m, in the export's map frame). For each
pose the distance from every footprint rectangle to every wall cell within `CELL_REACH` cells of
the robot's cell is the smaller of (a) the distances of the rectangle's corners to the square and
(b) the distances of the square's corners to the rectangle; for two disjoint convex polygons that
is their distance (the nearest points are a vertex and an edge). Overlaps read as 0; the physics
contacts measure those. Vectorised with numpy over the poses, in chunks.
"""
from __future__ import annotations

import numpy as np

from ..robot import RobotProfile

CELL_REACH = 2
CHUNK = 8192


def footprint(profile: RobotProfile) -> list[tuple[float, float, float, float]]:
    """(centre x, centre y, half length, half width) of the chassis and wheel rectangles in the robot frame."""
    p = profile.physics_value
    chassis = (-p("chassis_offset_m"), 0.0, p("chassis_length_m") / 2, p("chassis_width_m") / 2)
    r, half, w = profile.wheel_radius_m, profile.half_track, p("wheel_width_m") / 2
    return [chassis, (0.0, half, r, w), (0.0, -half, r, w)]


def _box_distance(px, py, x0, y0, x1, y1):
    dx = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - py, py - y1), 0.0)
    return np.hypot(dx, dy)


def path_clearance(path: np.ndarray, grid: np.ndarray, cell: float, rects: list) -> np.ndarray:
    """(T,) smallest distance from the footprint `rects` at each pose of `path` ((T, 3) x, y, theta)
    to the wall cells of `grid` near it (inf where there are none within CELL_REACH cells)."""
    grid = np.asarray(grid) != 0
    size = grid.shape[0]
    offsets = np.arange(-CELL_REACH, CELL_REACH + 1)
    dr, dc = [a.ravel() for a in np.meshgrid(offsets, offsets, indexing="ij")]
    out = np.full(len(path), np.inf)
    corners_local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], float)
    for s in range(0, len(path), CHUNK):
        x, y, th = (path[s:s + CHUNK, k] for k in range(3))
        row = size - 1 - np.floor(y / cell).astype(np.int64)
        col = np.floor(x / cell).astype(np.int64)
        rr, cc = row[:, None] + dr, col[:, None] + dc                          # (T, C)
        inside = (rr >= 0) & (rr < size) & (cc >= 0) & (cc < size)
        wall = np.zeros(rr.shape, bool)
        wall[inside] = grid[rr[inside], cc[inside]]
        sx0, sy0 = cc * cell, (size - 1 - rr) * cell
        sx1, sy1 = sx0 + cell, sy0 + cell
        c, sn = np.cos(th)[:, None], np.sin(th)[:, None]
        best = np.full(len(x), np.inf)
        for cx, cy, a, b in rects:
            # (a) the rectangle's corners against the squares
            lx, ly = cx + a * corners_local[:, 0], cy + b * corners_local[:, 1]     # (4,)
            wx = x[:, None] + c * lx - sn * ly                                      # (T, 4)
            wy = y[:, None] + sn * lx + c * ly
            d_a = _box_distance(wx[:, :, None], wy[:, :, None], sx0[:, None], sy0[:, None],
                                sx1[:, None], sy1[:, None]).min(axis=1)              # (T, C)
            # (b) the squares' corners against the rectangle, in the robot frame
            d_b = np.full(rr.shape, np.inf)
            for qx, qy in ((sx0, sy0), (sx1, sy0), (sx0, sy1), (sx1, sy1)):
                ox, oy = qx - x[:, None], qy - y[:, None]
                ux, uy = c * ox + sn * oy, -sn * ox + c * oy
                d_b = np.minimum(d_b, _box_distance(ux, uy, cx - a, cy - b, cx + a, cy + b))
            d = np.where(wall, np.minimum(d_a, d_b), np.inf)
            best = np.minimum(best, d.min(axis=1))
        out[s:s + CHUNK] = best
    return out


__all__ = ["footprint", "path_clearance", "CELL_REACH"]
