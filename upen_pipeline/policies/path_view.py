"""What the camera sees of the floor while the robot drives a path: the cells a path would observe.

Driving over a cell teaches the robot nothing about it: the camera never sees the floor nearer than
`near_m` (1.25 m with the default sensor) ahead and maps it up to the projection's `far_m` (3 m of
z-depth), within `hfov_deg` of the heading: a trapezoid ahead of each pose. So the cells worth
scoring for a candidate path are those in view from the poses along it, facing the way it goes, up
to the first cell that blocks the view.
Rays are cast on the planner's occupancy (observed obstacles, bumps, the prediction's walls and
void all block), so uncertainty behind a wall or inside furniture does not count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners import resample
from upen_pipeline.geometry import GridSpec


@dataclass(frozen=True)
class PathView:
    near_m: float = 1.25  # nearest floor in view (camera.nearest_floor_seen)
    far_m: float = 3.0  # farthest floor mapped (mapping.proj_max_depth)
    hfov_deg: float = 90.0
    pose_every_m: float = 0.5  # poses along the path the view is taken from
    rays: int = 46  # across the field of view: 2 deg apart, 0.1 m at 3 m

    def cells(self, path: np.ndarray, blocking: np.ndarray, spec: GridSpec) -> np.ndarray:
        """Flat indices (into `blocking`, shape `spec.shape`) of the floor cells in view from the path,
        each once, sorted. `blocking` (h, w) bool: cells the view does not pass."""
        return np.flatnonzero(self._seen_masks([path], blocking, spec)[0])

    def means(self, values: np.ndarray, paths: list, blocking: np.ndarray, spec: GridSpec) -> list[float]:
        """Per path, the mean of `values` (h, w) over the cells in view from it (0 when none is)."""
        return self._over_view(np.mean, values, paths, blocking, spec)

    def sums(self, values: np.ndarray, paths: list, blocking: np.ndarray, spec: GridSpec) -> list[float]:
        """Per path, the sum of `values` (h, w) over the cells in view from it, each cell once."""
        return self._over_view(np.sum, values, paths, blocking, spec)

    def _over_view(self, reduce, values, paths, blocking, spec) -> list[float]:
        flat = values.ravel()
        return [float(reduce(flat[m])) if m.any() else 0.0 for m in self._seen_masks(paths, blocking, spec)]

    def _seen_masks(self, paths: list, blocking: np.ndarray, spec: GridSpec) -> list[np.ndarray]:
        """Per path, a flat bool mask of the cells in view. Branches of one tree share their trunk:
        each distinct pose is cast once."""
        poses, owner = [], []
        for i, path in enumerate(paths):
            path = np.asarray(path, dtype=float)
            if len(path) < 2:
                continue
            points = resample(path, self.pose_every_m)
            step = np.diff(points, axis=0)
            poses.append(np.column_stack([points[:-1], np.arctan2(step[:, 1], step[:, 0])]))
            owner.append(np.full(len(step), i))
        h, w = spec.shape
        masks = [np.zeros(h * w, dtype=bool) for _ in paths]
        if not poses:
            return masks
        poses, owner = np.concatenate(poses), np.concatenate(owner)
        _, first, which = np.unique(poses, axis=0, return_index=True, return_inverse=True)
        seen = self._cast(poses[first], blocking, spec)  # (U, R, S) flat cell or -1
        for i, pose_index in zip(owner, which.ravel(), strict=True):
            cells = seen[pose_index]
            masks[i][cells[cells >= 0]] = True
        return masks

    def _cast(self, poses: np.ndarray, blocking: np.ndarray, spec: GridSpec) -> np.ndarray:
        """(U, R, S) flat indices of the floor cells each ray sample of each pose sees, -1 where it sees
        none (nearer than `near_m`, past the first blocking cell, off the grid)."""
        half = np.deg2rad(self.hfov_deg) / 2.0
        offsets = np.linspace(-half, half, self.rays)
        angles = poses[:, 2:3] + offsets[None, :]  # (U, R)
        # Depth is z-depth: the floor is seen between near_m and far_m straight ahead, so a ray at
        # angle a off the heading sees it from near_m / cos(a) to far_m / cos(a).
        ranges = np.arange(0.0, self.far_m / np.cos(half) + 1e-9, spec.resolution / 2.0)  # half a cell
        ahead = np.cos(offsets)[:, None] * ranges[None, :]  # (R, S) distance along the heading
        directions = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (U, R, 2)
        points = poses[:, None, None, :2] + directions[:, :, None, :] * ranges[:, None]
        rc = spec.world_to_cell(points)  # (U, R, S, 2)
        rows, cols = rc[..., 0], rc[..., 1]
        h, w = spec.shape
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        flat = np.where(inside, rows * w + cols, 0)
        stops = blocking.ravel()[flat] | ~inside
        # Samples before the first stop along each ray (argmax finds it; a ray without one sees to far_m).
        first = np.where(stops.any(axis=-1), stops.argmax(axis=-1), len(ranges))
        visible = (np.arange(len(ranges)) < first[..., None]) & (ahead >= self.near_m) & (ahead <= self.far_m)
        return np.where(visible, flat, -1)
