"""Where the floor is missing: depth rays below the horizon that returned nothing.

A pixel below the horizon looks at a known point of the floor plane. When its ray returns nothing,
nothing lies along it, so there is no floor there: the outside of a building seen through a gap in
its outer wall (a window, a scan's missing wall), a stairwell. The projection makes no cell of such a
ray, so without this the gap's far side stays unknown for ever: a frontier no visit resolves, and
floor the prediction may call free. A cell counts as floorless once `MIN_MISSES` rays missed it and no
depth point ever fell in it (points always win), so the lone dropout pixels of noisy depth mark
nothing. Only the floor the projection maps is judged ([proj_min_depth, proj_max_depth] ahead).
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.camera import intrinsics
from upen_pipeline.config import MappingConfig, SensorConfig
from upen_pipeline.geometry import GridSpec

MIN_MISSES = 3  # rays without a return a cell needs: a dropout pixel is one ray


class FloorGaps:
    """Per map cell, the rays that met the floor plane there without a return (`add` per frame)."""

    def __init__(self, spec: GridSpec, sensor: SensorConfig, mapping: MappingConfig):
        self.spec = spec
        self.misses = np.zeros(spec.shape, dtype=np.uint16)
        # A sensor that drops near returns (`min_depth` > 0) makes a wall right ahead look like a
        # miss: with it, no ray is judged.
        self.enabled = sensor.min_depth == 0.0
        K = intrinsics(sensor.width, sensor.height, sensor.hfov_deg)
        u = (np.arange(sensor.width) + 0.5 - K[0, 2]) / K[0, 0]
        v = (np.arange(sensor.height) + 0.5 - K[1, 2]) / K[1, 1]
        down = np.broadcast_to(v[:, None], (sensor.height, sensor.width)).reshape(-1)
        left = np.broadcast_to(-u[None, :], (sensor.height, sensor.width)).reshape(-1)
        with np.errstate(divide="ignore"):  # robot-frame x of each pixel's floor point
            ahead = np.where(down > 0, sensor.camera_height / down, np.inf)
        mapped = (ahead >= mapping.proj_min_depth) & (ahead <= mapping.proj_max_depth)
        self._pixels = np.flatnonzero(mapped)
        self._x, self._y = ahead[mapped], left[mapped] * ahead[mapped]

    def add(self, depth: np.ndarray, pose) -> tuple[slice, slice] | None:
        """Count the frame's floor rays without a return (depth 0 or not finite) at map-frame `pose`;
        the window of the cells it counted in (None: none)."""
        if not self.enabled:
            return None
        d = np.asarray(depth).reshape(-1)[self._pixels]
        miss = ~(np.isfinite(d) & (d > 0))
        if not miss.any():
            return None
        c, s = np.cos(pose[2]), np.sin(pose[2])
        x, y = self._x[miss], self._y[miss]
        rc = self.spec.world_to_cell(np.stack([pose[0] + c * x - s * y, pose[1] + s * x + c * y], axis=-1))
        H, W = self.spec.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < H) & (rc[:, 1] >= 0) & (rc[:, 1] < W)
        if not inside.any():
            return None
        rc = rc[inside]
        r0, c0 = rc.min(axis=0)
        r1, c1 = rc.max(axis=0) + 1
        counts = np.bincount((rc[:, 0] - r0) * (c1 - c0) + (rc[:, 1] - c0), minlength=(r1 - r0) * (c1 - c0))
        window = (slice(int(r0), int(r1)), slice(int(c0), int(c1)))
        total = self.misses[window] + counts.reshape(r1 - r0, c1 - c0)
        self.misses[window] = np.minimum(total, np.iinfo(np.uint16).max)
        return window

    def floorless(self, window, observed: np.ndarray) -> np.ndarray:
        """(h, w) bool over `window`: enough misses and no depth point (`observed`, the window's mask)."""
        return (self.misses[window] >= MIN_MISSES) & ~observed
