"""Depth images of a `Scene` by ray casting with Open3D's `RaycastingScene`.

Rays go through pixel centres (u + 0.5, v + 0.5) with camera-frame directions K^-1 [u+0.5, v+0.5, 1];
their z component is 1, so the hit distance Open3D returns is already z-depth. The camera-frame
directions are computed once; a frame rotates them into the world (a tiled copy and one add, as they
are separable in pixel column and row), casts, and clips to the sensor range.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from upen_pipeline.camera import intrinsics, world_from_camera
from upen_pipeline.config import SensorConfig
from upen_pipeline.sim.scene import Scene


def camera_ray_directions(width: int, height: int, K: np.ndarray) -> np.ndarray:
    """(H*W, 3) camera-frame ray directions through pixel centres, with z = 1 (row-major pixels)."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.stack([x, y, np.ones_like(x)], axis=-1).reshape(-1, 3)


def add_depth_noise(
    depth: np.ndarray,
    sigma_at_1m: float,
    dropout: float,
    rng: np.random.Generator,
    min_depth: float = 0.0,
    max_depth: float = np.inf,
) -> np.ndarray:
    """Redwood-style noise: Gaussian with sigma = sigma_at_1m * depth^2, plus random dropouts to 0.

    Pixels without a return stay 0; values pushed outside [min_depth, max_depth] (or to <= 0) become 0.
    """
    valid = depth > 0
    noisy = (
        depth + rng.standard_normal(depth.shape, dtype=np.float32) * np.float32(sigma_at_1m) * depth * depth
    )
    out_of_range = (noisy <= 0) | (noisy < min_depth) | (noisy > max_depth)
    noisy[(rng.random(depth.shape) < dropout) | ~valid | out_of_range] = 0.0
    return noisy.astype(np.float32, copy=False)


class DepthRenderer:
    """z-depth (H, W) float32 images of `scene` for robot poses (x, y, yaw); 0 = no return."""

    def __init__(self, scene: Scene, sensor: SensorConfig, seed: int | None = None):
        self.scene, self.sensor = scene, sensor
        self.K = intrinsics(sensor.width, sensor.height, sensor.hfov_deg)
        vertices, triangles = scene.mesh_arrays()
        self._raycast = o3d.t.geometry.RaycastingScene()
        self._raycast.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)),
        )
        self.num_triangles = len(triangles)
        # Camera-frame directions are (x(u), y(v), 1): separable in the pixel column and row.
        self._x_of_u = (np.arange(sensor.width) + 0.5 - self.K[0, 2]) / self.K[0, 0]
        self._y_of_v = (np.arange(sensor.height) + 0.5 - self.K[1, 2]) / self.K[1, 1]
        self._rays = np.empty((sensor.height, sensor.width, 6), dtype=np.float32)
        self._rays_tensor = o3d.core.Tensor.from_numpy(self._rays)  # shares memory with self._rays
        self.rng = np.random.default_rng(seed)

    @property
    def raycasting_scene(self) -> o3d.t.geometry.RaycastingScene:
        return self._raycast

    def camera_pose(self, pose) -> np.ndarray:
        """4x4 world_from_camera for a robot at `pose`."""
        return world_from_camera(np.asarray(pose, dtype=float), self.sensor.camera_height)

    def render(self, pose) -> np.ndarray:
        """Depth (H, W) float32 for a robot at world pose (x, y, yaw)."""
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"render pose must be three finite numbers (x, y, yaw), got {pose.tolist()}")
        self._fill_rays(self.camera_pose(pose))
        depth = self._to_depth(self._raycast.cast_rays(self._rays_tensor)["t_hit"])
        s = self.sensor
        if s.depth_noise:
            depth = add_depth_noise(
                depth, s.depth_noise_sigma_at_1m, s.depth_dropout, self.rng, s.min_depth, s.max_depth
            )
        return depth

    def _to_depth(self, t_hit: o3d.core.Tensor) -> np.ndarray:
        """Hit distances -> (H, W) depth, 0 where nothing was hit or the hit is out of range."""
        depth = t_hit.numpy().reshape(self.sensor.height, self.sensor.width).copy()
        depth[~np.isfinite(depth) | (depth < self.sensor.min_depth) | (depth > self.sensor.max_depth)] = 0.0
        return depth

    def _fill_rays(self, T: np.ndarray) -> None:
        """rays[v, u] = (origin, R @ (x(u), y(v), 1)) for the camera pose T.

        R @ d = (R[:, 0] x(u) + R[:, 2]) + R[:, 1] y(v): the per-column part is tiled over the rows in
        one contiguous copy, then the per-row part is added to the components it touches (only z for
        a level camera). About 0.1 ms for 256 x 256, against 0.5 ms for `create_rays_pinhole` and
        0.5 ms (or tens of ms through a multithreaded BLAS on busy cores) for a (H*W, 3) @ R.T product.
        """
        R, t = T[:3, :3], T[:3, 3]
        h, w = self.sensor.height, self.sensor.width
        per_column = np.empty((w, 6), dtype=np.float32)
        per_column[:, :3] = t
        per_column[:, 3:] = self._x_of_u[:, None] * R[:, 0] + R[:, 2]
        np.copyto(self._rays.reshape(h, w * 6), per_column.reshape(1, w * 6))
        for k in range(3):
            if R[k, 1] != 0.0:
                self._rays[:, :, 3 + k] += (self._y_of_v * R[k, 1]).astype(np.float32)[:, None]

    def rays(self, pose) -> np.ndarray:
        """(H, W, 6) world rays (origin, direction with camera-z = 1) that `render` casts for `pose`."""
        self._fill_rays(self.camera_pose(pose))
        return self._rays.copy()

    def render_pinhole(self, pose) -> np.ndarray:
        """The same depth through Open3D's `create_rays_pinhole` (kept to cross-check and time `render`)."""
        T = self.camera_pose(pose)
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            o3d.core.Tensor(self.K), o3d.core.Tensor(np.linalg.inv(T)), self.sensor.width, self.sensor.height
        )
        return self._to_depth(self._raycast.cast_rays(rays)["t_hit"])
