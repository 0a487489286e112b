"""Fixtures shared by test files (tests never import each other).

SLAM: `box_rig` ray-casts z-depth of box worlds with Open3D for a level 256 x 256, 90 deg camera
`camera_height` above the floor (OpenCV axes, rays through pixel centres), the product's camera
convention re-implemented here so that the SLAM tests do not depend on the product. `box_room`,
`featureless_wall` and `corridor` are the worlds the SLAM tests drive through.
"""

from __future__ import annotations

import numpy as np
import pytest

# (x0, y0, z0, x1, y1, z1) in metres, floor top at z = 0.
BOX_ROOM = [
    (0, 0, -0.1, 8, 6, 0),  # floor slab
    (-0.1, -0.1, 0, 8.1, 0, 2.5),
    (-0.1, 6, 0, 8.1, 6.1, 2.5),
    (-0.1, 0, 0, 0, 6, 2.5),
    (8, 0, 0, 8.1, 6, 2.5),
    (4, 0, 0, 4.1, 2.5, 2.5),  # partition wall
    (1, 4.5, 0, 2.2, 5.3, 0.8),
    (6, 1, 0, 7, 2, 1.2),
    (5.5, 4.5, 0, 6.0, 5.0, 1.6),
    (2.5, 1.0, 0, 3.0, 1.4, 0.5),
]
FEATURELESS_WALL = [(-20, -20, -0.1, 20, 20, 0), (3.0, -20, 0, 3.1, 20, 4.0)]  # one large wall facing +x
CORRIDOR = [(-60, -5, -0.1, 60, 5, 0), (-60, 1.0, 0, 60, 1.1, 2.5), (-60, -1.1, 0, 60, -1.0, 2.5)]


class BoxRig:
    """A depth camera over worlds of axis-aligned boxes: `scene(boxes)`, then `render(scene, pose)`."""

    def __init__(self, width: int = 256, height: int = 256, hfov_deg: float = 90.0, camera_height=1.25):
        f = (width / 2) / np.tan(np.deg2rad(hfov_deg) / 2)
        self.K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
        self.width, self.height, self.camera_height = width, height, camera_height

    @staticmethod
    def scene(boxes):
        """An Open3D RaycastingScene of the boxes."""
        import open3d as o3d  # only the tests that render pay for importing Open3D

        def box(x0, y0, z0, x1, y1, z1):
            return o3d.geometry.TriangleMesh.create_box(x1 - x0, y1 - y0, z1 - z0).translate((x0, y0, z0))

        mesh = box(*boxes[0])
        for b in boxes[1:]:
            mesh += box(*b)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        return scene

    def world_from_camera(self, pose) -> np.ndarray:
        """4x4 pose of the camera (x right, y down, z forward) of a robot at (x, y, yaw)."""
        x, y, yaw = pose
        T = np.eye(4)
        T[:3, 0] = [np.sin(yaw), -np.cos(yaw), 0]
        T[:3, 1] = [0, 0, -1]
        T[:3, 2] = [np.cos(yaw), np.sin(yaw), 0]
        T[:3, 3] = [x, y, self.camera_height]
        return T

    def render(self, scene, pose) -> np.ndarray:
        """(H, W) float32 z-depth for a robot at `pose`; 0 where nothing is hit."""
        import open3d as o3d

        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            o3d.core.Tensor(self.K),
            o3d.core.Tensor(np.linalg.inv(self.world_from_camera(pose))),
            self.width,
            self.height,
        )
        depth = scene.cast_rays(rays)["t_hit"].numpy().astype(np.float32)  # ray dirs have z_cam = 1
        depth[~np.isfinite(depth)] = 0.0
        return depth


@pytest.fixture(scope="session")
def box_rig() -> BoxRig:
    return BoxRig()


@pytest.fixture(scope="session")
def box_room(box_rig):
    """An 8 m x 6 m room with a partition wall and four pieces of furniture."""
    return box_rig.scene(BOX_ROOM)


@pytest.fixture(scope="session")
def featureless_wall(box_rig):
    """A floor and one large wall at x = 3 facing the camera: translation along it is unobservable."""
    return box_rig.scene(FEATURELESS_WALL)


@pytest.fixture(scope="session")
def corridor(box_rig):
    """A straight 120 m corridor along x, 2 m wide: translation along it is unobservable."""
    return box_rig.scene(CORRIDOR)


# -- the whole pipeline on a small hand-made scene -------------------------------------------------
class TwoRooms:
    """Two rooms side by side joined by a 0.9 m door, with a table in the right room; small sensor
    and map settings so that an episode takes seconds."""

    small = ["sensor.width=64", "sensor.height=64", "mapping.global_shape=[320,320]", "eval.snapshots=[40]",
             "eval.curve_every=20"]
    start = (1.5, 2.5, 0.0)

    def __init__(self, w=8.0, d=5.0, t=0.1, h=2.6):
        from upen_pipeline.sim.scene import Scene

        floor = [0.0, 0.0, -0.05, w, d, 0.0]
        rects = [(-t, -t, w + t, 0), (-t, d, w + t, d + t), (-t, 0, 0, d), (w, 0, w + t, d),
                 (3.95, 0, 4.05, 2.05), (3.95, 2.95, 4.05, d)]
        boxes = [floor] + [[x0, y0, 0.0, x1, y1, h] for x0, y0, x1, y1 in rects]
        boxes += [[6.0, 3.5, 0.0, 6.8, 4.3, 0.75], [-t, -t, h, w + t, d + t, h + 0.1]]
        kinds = ["floor"] + ["wall"] * 6 + ["furniture", "ceiling"]
        scene = Scene("two-rooms", np.array(boxes), kinds, np.array([floor]), h, num_rooms=2)
        self.scenes = {"two-rooms": scene}

    def config(self, task: str = "explore", *extra):
        from upen_pipeline.config import load_config

        return load_config(task, self.small + list(extra))

    @staticmethod
    def ensemble(cfg, members: int = 4):
        """A real ensemble with random weights: exercises the plumbing without the shipped file."""
        from upen_pipeline.mapping.predictor import Architecture, Ensemble, init_model, pack_members

        arch = Architecture(base_channels=8, downsample=2, crop_shape=tuple(cfg.mapping.crop_shape))
        return Ensemble(pack_members([init_model(arch, seed=s) for s in range(members)]), threads=1)

    def env(self, cfg, task: str = "explore"):
        from upen_pipeline.sim.env import UpenEnv

        return UpenEnv(cfg, task, scenes=self.scenes)

    def explore_episode(self):
        from upen_pipeline.sim.episodes import ExploreEpisode

        return ExploreEpisode("0", "two-rooms", self.start)

    def pointnav_episode(self, env, goal=(6.5, 1.5)):
        from upen_pipeline.sim.episodes import PointNavEpisode

        env.reset(options={"scene": "two-rooms"})
        d0 = env.ground_truth().navigable.geodesic_distance(self.start[:2], goal)
        euclid = float(np.hypot(goal[0] - self.start[0], goal[1] - self.start[1]))
        return PointNavEpisode("0", "two-rooms", self.start, goal, d0, euclid, d0 / euclid, "easy")


@pytest.fixture(scope="session")
def two_rooms() -> TwoRooms:
    return TwoRooms()


@pytest.fixture(scope="session")
def small_room() -> TwoRooms:
    """One room of 3 x 3 m (the dividing wall and the table lie beyond it)."""
    return TwoRooms(w=3.0, d=3.0)
