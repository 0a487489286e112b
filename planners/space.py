"""A 2-D OMPL planning space over an occupancy-probability grid.

Two masks, two levels of validity:

* ``free_mask`` (H, W): a cell is free when its centre is at least ``robot_radius`` from the
  centre of every blocked cell (obstacles dilated by a disk: the usual costmap inflation).
* a *state* (x, y) is valid when the four cells around its nearest grid corner are all free,
  i.e. every cell within half a cell (Chebyshev) of the state is free. OMPL checks motions
  every ``resolution`` metres, so every sample's half-cell square overlaps the next one: a
  motion that passes OMPL's check touches free cells only, exactly (not just at the samples).
  The price is at most one cell of extra clearance across a doorway.
"""

from __future__ import annotations

import math

import numpy as np
from ompl import base as ob
from scipy import ndimage

from .paths import supercover_cells

# OMPL samples a segment every `longest valid segment`; stay a hair under one cell.
_CHECK_FRACTION_OF_CELL = 0.99


def _disk_half_widths(radius_cells: float) -> np.ndarray:
    """Row dy = -n..n of the disk of cells whose centre lies closer than the radius: |dx| <= w[dy].

    -1 marks an empty row; the centre row always has w >= 0 (a blocked cell blocks itself).
    """
    n = max(0, math.ceil(radius_cells))
    dy = np.arange(-n, n + 1)
    inside = radius_cells**2 - 1e-9 - dy**2
    w = np.where(inside > 0, np.ceil(np.sqrt(np.maximum(inside, 0.0))) - 1, -1).astype(np.int64)
    w[n] = max(w[n], 0)
    return w


def _dilate_disk(blocked: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within `radius_cells` (centre to centre, strictly) of a blocked cell.

    Equals ndimage.binary_dilation with a disk footprint, but a disk is a stack of horizontal
    runs: one cumulative sum gives every run width, so it costs O(H W n) cheap ops (~3x faster on 768 x 768).
    """
    widths = _disk_half_widths(radius_cells)
    n = len(widths) // 2
    h, w = blocked.shape
    padded = np.pad(blocked, n).astype(np.int32)
    csum = np.zeros((padded.shape[0], padded.shape[1] + 1), dtype=np.int32)
    np.cumsum(padded, axis=1, out=csum[:, 1:])
    runs: dict[int, np.ndarray] = {}
    out = np.zeros((h, w), dtype=bool)
    for dy, half in enumerate(widths.tolist()):
        if half < 0:
            continue
        if half not in runs:  # any blocked cell within +-half columns, for every padded row
            runs[half] = (csum[:, n + half + 1 : n + half + 1 + w] - csum[:, n - half : n - half + w]) > 0
        out |= runs[half][dy : dy + h]
    return out


def _corner_validity(free: np.ndarray) -> np.ndarray:
    """(H+1, W+1) grid corners whose four surrounding cells are free; the outer ring is invalid."""
    h, w = free.shape
    corners = np.zeros((h + 1, w + 1), dtype=bool)
    corners[1:h, 1:w] = free[:-1, :-1] & free[:-1, 1:] & free[1:, :-1] & free[1:, 1:]
    return corners


class GridPlanningSpace:
    """OMPL RealVectorStateSpace(2) over a grid with a Python-bool validity checker.

    Parameters
    ----------
    p_occupied : (H, W) P(occupied) per cell, row = y, col = x.
    origin_xy : (x0, y0) of the grid's lower-left corner, metres.
    resolution : cell size, metres.
    robot_radius : metres; obstacles are inflated by it.
    occupied_threshold : a cell is occupied when p_occupied >= this.
    unknown : optional (H, W) bool mask of unobserved cells; it overrides p_occupied there.
    unknown_is_free : True -> unknown cells are free space; False -> they block (and are inflated).
    """

    def __init__(
        self,
        p_occupied: np.ndarray,
        origin_xy,
        resolution: float,
        robot_radius: float,
        occupied_threshold: float = 0.5,
        unknown: np.ndarray | None = None,
        unknown_is_free: bool = True,
    ) -> None:
        p = np.asarray(p_occupied, dtype=np.float64)
        if p.ndim != 2 or p.size == 0:
            raise ValueError(f"p_occupied must be a non-empty 2-D (H, W) array, got shape {p.shape}")
        if np.isnan(p).any():
            raise ValueError(f"p_occupied contains {int(np.isnan(p).sum())} NaN cells")
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0 m, got {resolution}")
        if not robot_radius >= 0:
            raise ValueError(f"robot_radius must be >= 0 m, got {robot_radius}")
        origin = np.asarray(origin_xy, dtype=np.float64).reshape(-1)
        if origin.shape != (2,) or not np.isfinite(origin).all():
            raise ValueError(f"origin_xy must be two finite numbers (x0, y0), got {origin_xy!r}")

        self.origin_xy = (float(origin[0]), float(origin[1]))
        self.resolution = float(resolution)
        self.robot_radius = float(robot_radius)
        self.shape = p.shape

        blocked = p >= occupied_threshold
        if unknown is not None:
            unknown = np.asarray(unknown)
            if unknown.shape != p.shape:
                raise ValueError(f"unknown mask has shape {unknown.shape}, expected {p.shape}")
            unknown = unknown.astype(bool)
            blocked = (blocked & ~unknown) if unknown_is_free else (blocked | unknown)
        self.blocked: np.ndarray = blocked  # before inflation: what blocks a view across the grid
        self.free_mask: np.ndarray = ~_dilate_disk(blocked, self.robot_radius / self.resolution)
        self.corner_valid: np.ndarray = _corner_validity(self.free_mask)
        self._corner_rows = self.corner_valid.tolist()  # nested Python bools: fastest lookup from C++
        self._labels: np.ndarray | None = None

        h, w = self.shape
        x0, y0 = self.origin_xy
        # Upper bounds a hair inside the grid, so int((x - x0) / res) never reaches W.
        eps = 1e-6 * self.resolution
        self.low = (x0, y0)
        self.high = (x0 + w * self.resolution - eps, y0 + h * self.resolution - eps)
        self.space, self.si, self.validity_checker = self.make_space_information(self.low, self.high)

    # ----------------------------------------------------------------- OMPL objects
    def make_space_information(self, low, high, disk_center=None, disk_radius=None):
        """A set-up (space, si, checker) over the box [low, high] of this grid.

        With `disk_center`/`disk_radius`, states outside that disk are also invalid (used to
        grow trees locally around the agent). The box must lie inside the grid.
        """
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        for axis in range(2):
            bounds.setLow(axis, float(low[axis]))
            bounds.setHigh(axis, float(high[axis]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        checker = self._checker(disk_center, disk_radius)
        si.setStateValidityChecker(checker)
        extent = space.getMaximumExtent()
        si.setStateValidityCheckingResolution(
            min(1.0, _CHECK_FRACTION_OF_CELL * self.resolution / extent) if extent > 0 else 1.0
        )
        si.setup()
        return space, si, checker

    def _checker(self, disk_center, disk_radius):
        corners = self._corner_rows
        x0, y0 = self.origin_xy
        res = self.resolution
        if disk_center is None:

            def is_valid(state) -> bool:
                return corners[int((state[1] - y0) / res + 0.5)][int((state[0] - x0) / res + 0.5)]

            return is_valid
        cx, cy = float(disk_center[0]), float(disk_center[1])
        r2 = float(disk_radius) ** 2

        def is_valid_in_disk(state) -> bool:
            x, y = state[0], state[1]
            return (x - cx) ** 2 + (y - cy) ** 2 <= r2 and corners[int((y - y0) / res + 0.5)][
                int((x - x0) / res + 0.5)
            ]

        return is_valid_in_disk

    def state(self, x: float, y: float, si: ob.SpaceInformation | None = None):
        """A new OMPL state at (x, y) (owned by Python; `si` defaults to this space's)."""
        s = (si or self.si).allocState()  # si.allocState is freed by Python, space.allocState leaks
        s[0] = float(x)
        s[1] = float(y)
        return s

    # ----------------------------------------------------------------- queries
    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid in metres."""
        h, w = self.shape
        x0, y0 = self.origin_xy
        return x0, x0 + w * self.resolution, y0, y0 + h * self.resolution

    def contains(self, xy) -> bool:
        x, y = float(xy[0]), float(xy[1])
        x_min, x_max, y_min, y_max = self.extent
        return x_min <= x < x_max and y_min <= y < y_max

    def require_inside(self, xy, name: str) -> np.ndarray:
        """`xy` as a float (2,) array, or ValueError naming `name` when it is off the grid."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1)
        if p.shape != (2,) or not np.isfinite(p).all():
            raise ValueError(f"{name} must be two finite numbers (x, y), got {xy!r}")
        if not self.contains(p):
            x_min, x_max, y_min, y_max = self.extent
            raise ValueError(
                f"{name} ({p[0]:.3f}, {p[1]:.3f}) is outside the grid "
                f"x in [{x_min:.3f}, {x_max:.3f}), y in [{y_min:.3f}, {y_max:.3f})"
            )
        return p

    def corner_index(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) of the grid corner nearest to each point; xy is (2,) or (N, 2)."""
        p = np.asarray(xy, dtype=np.float64)
        x0, y0 = self.origin_xy
        col = np.floor((p[..., 0] - x0) / self.resolution + 0.5).astype(np.int64)
        row = np.floor((p[..., 1] - y0) / self.resolution + 0.5).astype(np.int64)
        return row, col

    def is_valid(self, xy):
        """Whether the planner accepts the state(s): bool for a (2,) point, bool array for (N, 2)."""
        p = np.asarray(xy, dtype=np.float64)
        pts = p.reshape(-1, 2)
        x_min, _, y_min, _ = self.extent
        inside = (
            np.isfinite(pts).all(axis=1)
            & (pts[:, 0] >= self.low[0])
            & (pts[:, 0] <= self.high[0])
            & (pts[:, 1] >= self.low[1])
            & (pts[:, 1] <= self.high[1])
        )
        row, col = self.corner_index(np.where(inside[:, None], pts, [x_min, y_min]))
        ok = inside & self.corner_valid[row, col]
        return bool(ok[0]) if p.ndim == 1 else ok

    def segment_valid(self, a_xy, b_xy) -> bool:
        """Cell-exact check: both ends are valid states and every cell the segment touches is free.

        Any motion OMPL accepts here also passes this check (see the module docstring).
        """
        if not (self.is_valid(a_xy) and self.is_valid(b_xy)):
            return False
        origin = np.asarray(self.origin_xy)
        a_uv = (np.asarray(a_xy, dtype=np.float64) - origin) / self.resolution
        b_uv = (np.asarray(b_xy, dtype=np.float64) - origin) / self.resolution
        cells = supercover_cells(a_uv, b_uv)
        h, w = self.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
        return bool(inside.all() and self.free_mask[cells[:, 0], cells[:, 1]].all())

    def nearest_valid(self, xy, max_radius: float) -> np.ndarray | None:
        """`xy` itself when valid, else the nearest valid grid corner within `max_radius` m.

        Returns None when there is none (e.g. a goal deep inside a wall). ValueError if `xy` is
        outside the grid.
        """
        p = self.require_inside(xy, "point")
        if self.is_valid(p):
            return p.copy()
        if not max_radius >= 0:
            raise ValueError(f"max_radius must be >= 0 m, got {max_radius}")
        n = math.ceil(max_radius / self.resolution) + 1
        row, col = self.corner_index(p)
        r0, c0 = max(0, int(row) - n), max(0, int(col) - n)
        window = self.corner_valid[r0 : int(row) + n + 1, c0 : int(col) + n + 1]
        rr, cc = np.nonzero(window)
        if len(rr) == 0:
            return None
        x0, y0 = self.origin_xy
        cand = np.stack([x0 + (cc + c0) * self.resolution, y0 + (rr + r0) * self.resolution], axis=1)
        dist = np.hypot(cand[:, 0] - p[0], cand[:, 1] - p[1])
        best = int(np.argmin(dist))
        return cand[best] if dist[best] <= max_radius else None

    def maybe_connected(self, a_xy, b_xy, tolerance: float = 0.0) -> bool:
        """False only when no continuous valid path can join `a` to within `tolerance` of `b`.

        Uses 8-connected components of valid corners (a superset of what the planner can reach),
        so it never rules out a reachable goal; it lets callers skip hopeless solves.
        """
        if self._labels is None:
            self._labels, _ = ndimage.label(self.corner_valid, structure=np.ones((3, 3), dtype=bool))
        ra, ca = self.corner_index(a_xy)
        label = self._labels[ra, ca]
        if label == 0:
            return False
        n = math.ceil(tolerance / self.resolution) + 1
        rb, cb = self.corner_index(b_xy)
        r0, c0 = max(0, int(rb) - n), max(0, int(cb) - n)
        window = self._labels[r0 : int(rb) + n + 1, c0 : int(cb) + n + 1]
        rr, cc = np.nonzero(window == label)
        x0, y0 = self.origin_xy
        d = np.hypot(x0 + (cc + c0) * self.resolution - b_xy[0], y0 + (rr + r0) * self.resolution - b_xy[1])
        # a valid corner's half-cell square reaches sqrt(2)/2 cells beyond the corner itself
        return bool((d <= tolerance + self.resolution).any())
