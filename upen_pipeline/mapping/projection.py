"""Depth image -> points in the robot frame -> egocentric 3-class grid (ground projection).

Only what the depth actually sees is used (as in the paper): floor points make free cells, points
above `obstacle_height` make occupied cells; nothing is ray-traced between the camera and a hit.

Per-cell distribution from n_occ occupied and n_free free points (classes 0 unknown, 1 occupied,
2 free), with a pseudo-count `a` of "unknown" evidence and a weight `k` on obstacle points:

    p = (a, k * n_occ, n_free) / (a + k * n_occ + n_free)          (a = 1, k = 4 by default)

The unknown share a / (a + k n_occ + n_free) shrinks as points accumulate: a single-class cell tends
to one-hot, a mixed cell to its weighted point ratio. Cells with no point are exactly (1, 0, 0).
k > 1 because the two kinds of evidence are not symmetric: an obstacle point proves the column is
blocked, while floor points under a table edge only prove the floor is visible there. Measured on
five procedural scenes (8 viewpoints x 18 headings each, direct binning): k = 4 raised map accuracy
from 98.1 to 98.7 % and mean IoU from 91.4 to 94.2 % (k = 1 loses most under tables).

Depth below `proj_min_depth` (0.5 m, the authors' cut) gives no free evidence: floor points that near
(a lower or tilted camera sees them; this one sees the floor from 1.25 m on) and returns of the robot's
own body or of sensor noise must not carve free cells. Near returns between `obstacle_height` and
`ceiling_cut` still mark obstacles (`proj_near_obstacles`): a start facing a wall 0.3 m away must
have that wall in its map, or every planner drives into it.

Obstacle hits are binned `surface_push` (1 mm) further along their horizontal ray direction: a hit
lies on the obstacle's surface, and when that face lies exactly on a cell edge (box scenes snapped
to 5 cm, a map grid aligned with them) the tie must go to the obstacle's cell, not the free cell in
front of it. 1 mm shifts nothing else measurably.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from upen_pipeline.camera import intrinsics, robot_from_camera
from upen_pipeline.config import MappingConfig, SensorConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import UNKNOWN
from upen_pipeline.mapping.grid import ego_spec


@dataclass(frozen=True)
class Projection:
    """One frame's ground projection on a grid window: the whole egocentric grid, or a map window."""

    probs: np.ndarray  # (3, h, w) float32 class distributions, (1, 0, 0) where no point fell
    observed: np.ndarray  # (h, w) bool: cells that received at least one point
    occupied_counts: np.ndarray  # (h, w) int: points above obstacle_height per cell
    free_counts: np.ndarray  # (h, w) int: floor-level points per cell
    rows: slice  # where (h, w) sits in its grid: the full ego grid, or the map window touched
    cols: slice


EgoProjection = Projection  # `project` result: rows / cols span the whole egocentric grid


def _cells(x: np.ndarray, y: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """Integer (row, col) of points from their coordinate columns (world_to_cell without (M, 2) copies)."""
    row = np.floor((y - spec.origin_xy[1]) / spec.resolution).astype(np.intp)
    col = np.floor((x - spec.origin_xy[0]) / spec.resolution).astype(np.intp)
    return row, col


class DepthProjector:
    """Ground-projects depth frames of one camera into egocentric class grids or map windows.

    Parameters
    ----------
    sensor, mapping : the camera and the projection / grid settings.
    shape : egocentric grid shape (default `mapping.crop_shape`).
    unknown_pseudocount, occupied_weight : `a` and `k` in the formula of the module docstring.
    backend : "open3d" (PointCloud.create_from_depth_image) or "numpy" (precomputed rays); same result.
    surface_push : metres an obstacle hit is moved away from the camera before binning (tie-break).
    """

    def __init__(
        self,
        sensor: SensorConfig,
        mapping: MappingConfig,
        shape: tuple[int, int] | None = None,
        unknown_pseudocount: float = 1.0,
        occupied_weight: float = 4.0,
        backend: str = "open3d",
        surface_push: float = 1e-3,
    ):
        if backend not in ("open3d", "numpy"):
            raise ValueError(f"backend must be 'open3d' or 'numpy', got {backend!r}")
        if not unknown_pseudocount > 0:
            raise ValueError(f"unknown_pseudocount must be > 0, got {unknown_pseudocount}")
        if not occupied_weight > 0:
            raise ValueError(f"occupied_weight must be > 0, got {occupied_weight}")
        if not 0 <= surface_push < mapping.resolution / 2:
            raise ValueError(f"surface_push must be in [0, resolution / 2), got {surface_push}")
        self.sensor, self.mapping, self.backend = sensor, mapping, backend
        self.spec = ego_spec(tuple(shape or mapping.crop_shape), mapping.resolution)
        self.unknown_pseudocount, self.occupied_weight = float(unknown_pseudocount), float(occupied_weight)
        self.surface_push = float(surface_push)
        K = intrinsics(sensor.width, sensor.height, sensor.hfov_deg)
        self.robot_from_camera = robot_from_camera(sensor.camera_height)
        # Open3D unprojects with (u - cx); the renderer's rays go through pixel centres u + 0.5.
        self._o3d_intrinsic = o3d.camera.PinholeCameraIntrinsic(
            sensor.width, sensor.height, K[0, 0], K[1, 1], K[0, 2] - 0.5, K[1, 2] - 0.5
        )
        self._o3d_extrinsic = np.linalg.inv(self.robot_from_camera)  # "world" = robot frame
        u = (np.arange(sensor.width) + 0.5 - K[0, 2]) / K[0, 0]
        v = (np.arange(sensor.height) + 0.5 - K[1, 2]) / K[1, 1]
        # Robot-frame point per unit depth: x = d, y = -u d, z = h - v d (camera x right, y down).
        self._ray_left = np.broadcast_to(-u[None, :], (sensor.height, sensor.width)).reshape(-1).copy()
        self._ray_down = np.broadcast_to(v[:, None], (sensor.height, sensor.width)).reshape(-1).copy()

    def valid_depth(self, depth, min_depth: float | None = None) -> np.ndarray:
        """Depth (H, W) float32, 0 wherever outside [min_depth, proj_max_depth] (NaN, inf, <= 0 too);
        `min_depth` defaults to `proj_min_depth`."""
        depth = np.asarray(depth)
        expected = (self.sensor.height, self.sensor.width)
        if depth.shape != expected:
            raise ValueError(f"depth must have shape {expected} (H, W), got {depth.shape}")
        if not np.issubdtype(depth.dtype, np.number):
            raise ValueError(f"depth must be numeric, got dtype {depth.dtype}")
        d = depth.astype(np.float32)
        with np.errstate(invalid="ignore"):
            keep = (
                np.isfinite(d)
                & (d > 0)
                & (d >= (self.mapping.proj_min_depth if min_depth is None else min_depth))
                & (d <= self.mapping.proj_max_depth)
            )
        return np.where(keep, d, np.float32(0.0))

    def points(self, depth, min_depth: float | None = None) -> np.ndarray:
        """Robot-frame (M, 3) points of the valid pixels (depth within [min_depth, proj_max_depth])."""
        d = self.valid_depth(depth, min_depth)
        if self.backend == "open3d":
            cloud = o3d.geometry.PointCloud.create_from_depth_image(
                o3d.geometry.Image(d),
                self._o3d_intrinsic,
                self._o3d_extrinsic,
                depth_scale=1.0,
                depth_trunc=np.inf,
            )
            return np.asarray(cloud.points)
        flat = d.reshape(-1)
        idx = np.flatnonzero(flat)
        z = flat[idx].astype(np.float64)
        return np.stack(
            [z, self._ray_left[idx] * z, self.sensor.camera_height - self._ray_down[idx] * z], axis=-1
        )

    def project(self, depth) -> Projection:
        """Depth (H, W) in metres -> egocentric class grid (`self.spec`); all-invalid gives all unknown."""
        x, y, is_occ, usable = self._binning_points(depth)
        row, col = _cells(x, y, self.spec)
        h, w = self.spec.shape
        return self._bin(row, col, is_occ, usable, slice(0, h), slice(0, w))

    def project_to_map(self, depth, pose, spec: GridSpec) -> Projection:
        """Depth taken at map-frame `pose` -> class grid on the window of `spec` that its points touch.

        Bins the points straight into the map cells: no egocentric grid, so no resampling blur when
        the agent is not axis-aligned with the map (use with `ObservedMap.fuse_window`). A frame
        without usable points gives an empty window.
        """
        pose = np.asarray(pose, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be three finite numbers (x, y, yaw), got {pose!r}")
        x, y, is_occ, usable = self._binning_points(depth)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        x, y = pose[0] + c * x - s * y, pose[1] + s * x + c * y
        row, col = _cells(x, y, spec)
        H, W = spec.shape
        inside = usable & (row >= 0) & (row < H) & (col >= 0) & (col < W)
        if not inside.any():
            return self._bin(row, col, is_occ, inside, slice(0, 0), slice(0, 0))
        r0, r1 = int(row[inside].min()), int(row[inside].max()) + 1
        c0, c1 = int(col[inside].min()), int(col[inside].max()) + 1
        return self._bin(row, col, is_occ, inside, slice(r0, r1), slice(c0, c1))

    def _binning_points(self, depth):
        """Robot-frame x, y (obstacle hits pushed by `surface_push`), occupied flag, usable flag (below
        the ceiling cut; nearer than `proj_min_depth` only as an obstacle)."""
        m = self.mapping
        pts = self.points(depth, 0.0 if m.proj_near_obstacles else None)
        x, y, height = pts[:, 0], pts[:, 1], pts[:, 2]
        is_occ = height > m.obstacle_height
        usable = height < m.ceiling_cut
        if m.proj_near_obstacles:
            usable &= is_occ | (x >= m.proj_min_depth)  # a level camera: robot-frame x is the z-depth
        if self.surface_push > 0:
            # The camera is above the robot origin, so a hit's horizontal ray direction is its (x, y).
            scale = 1.0 + (self.surface_push * is_occ) / np.maximum(np.hypot(x, y), 1e-9)
            x, y = x * scale, y * scale
        return x, y, is_occ, usable

    def _bin(self, row, col, is_occ, usable, rows: slice, cols: slice) -> Projection:
        """Count occupied / free points per cell of the window [rows, cols]; counts -> distributions."""
        h, w = rows.stop - rows.start, cols.stop - cols.start
        row, col = row - rows.start, col - cols.start
        keep = usable & (row >= 0) & (row < h) & (col >= 0) & (col < w)
        pairs = 2 * (row * w + col) + is_occ  # one bincount over (cell, class) pairs
        counts = np.bincount(pairs[keep], minlength=2 * h * w).reshape(h, w, 2)
        n_free, n_occ = counts[..., 0], counts[..., 1]
        a = np.float32(self.unknown_pseudocount)
        occ = n_occ.astype(np.float32) * np.float32(self.occupied_weight)
        free = n_free.astype(np.float32)
        inv_total = 1.0 / (a + occ + free)
        probs = np.stack([a * inv_total, occ * inv_total, free * inv_total])
        observed = (n_occ + n_free) > 0
        probs[UNKNOWN, ~observed] = 1.0  # exactly, whatever a * (1 / a) rounds to
        return Projection(probs, observed, n_occ, n_free, rows, cols)
