"""SE(2) poses and grid geometry: the base layer every other module (sim included) builds on.

Conventions: metres and radians; a world pose is (x, y, yaw) with yaw counter-clockwise from +x,
wrapped to (-pi, pi] (+-pi both give +pi); a motion delta (dx, dy, dyaw) is expressed in the agent
frame (x forward, y left) of the pose it starts from. Grids index [row, col] = [y, x] of the grid's own
frame, cell (r, c) covering x in [x0 + c*res, x0 + (c+1)*res).

The pose maths is `slam.se2` (one implementation for the product and the SLAM library, which must not
import the product); it is re-exported here under the product's names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.se2 import between, compose, transform_points
from slam.se2 import wrap as wrap_angle

__all__ = ["GridSpec", "between", "compose", "transform_points", "wrap_angle"]


@dataclass(frozen=True)
class GridSpec:
    """A metric grid: lower-left corner `origin_xy`, square cells of `resolution` m, `shape` (rows, cols)."""

    origin_xy: tuple[float, float]
    resolution: float
    shape: tuple[int, int]

    def __post_init__(self):
        if not self.resolution > 0:
            raise ValueError(f"GridSpec.resolution must be > 0, got {self.resolution}")
        if len(self.shape) != 2 or min(self.shape) <= 0:
            raise ValueError(f"GridSpec.shape must be two positive ints, got {self.shape}")
        object.__setattr__(self, "origin_xy", (float(self.origin_xy[0]), float(self.origin_xy[1])))
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))

    @classmethod
    def centered(cls, shape: tuple[int, int], resolution: float, center_xy=(0.0, 0.0)) -> GridSpec:
        """A grid whose cell (H//2, W//2) has its centre exactly at `center_xy` (the egocentric layout)."""
        h, w = shape
        x0 = center_xy[0] - (w // 2 + 0.5) * resolution
        y0 = center_xy[1] - (h // 2 + 0.5) * resolution
        return cls((x0, y0), resolution, (h, w))

    @property
    def extent_xy(self) -> tuple[float, float]:
        return self.shape[1] * self.resolution, self.shape[0] * self.resolution

    @property
    def cell_area(self) -> float:
        return self.resolution**2

    def world_to_continuous(self, xy) -> np.ndarray:
        """World (..., 2) [x, y] -> continuous (..., 2) [row, col]; cell (r, c) spans [r, r+1) x [c, c+1)."""
        p = np.asarray(xy, dtype=float)
        col = (p[..., 0] - self.origin_xy[0]) / self.resolution
        row = (p[..., 1] - self.origin_xy[1]) / self.resolution
        return np.stack([row, col], axis=-1)

    def world_to_cell(self, xy) -> np.ndarray:
        """World (..., 2) [x, y] -> integer cells (..., 2) [row, col] (not clipped)."""
        return np.floor(self.world_to_continuous(xy)).astype(np.int64)

    def cell_to_world(self, rc) -> np.ndarray:
        """Cells (..., 2) [row, col] -> world (..., 2) [x, y] of the cell centres."""
        c = np.asarray(rc, dtype=float)
        x = self.origin_xy[0] + (c[..., 1] + 0.5) * self.resolution
        y = self.origin_xy[1] + (c[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def contains(self, rc) -> np.ndarray:
        c = np.asarray(rc)
        return (c[..., 0] >= 0) & (c[..., 0] < self.shape[0]) & (c[..., 1] >= 0) & (c[..., 1] < self.shape[1])

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (W,) and y (H,) coordinates of the cell centres."""
        xs = self.origin_xy[0] + (np.arange(self.shape[1]) + 0.5) * self.resolution
        ys = self.origin_xy[1] + (np.arange(self.shape[0]) + 0.5) * self.resolution
        return xs, ys
