import numpy as np
import open3d as o3d
import pytest

from upen_pipeline.camera import world_from_camera
from upen_pipeline.config import SensorConfig
from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.renderer import DepthRenderer, camera_ray_directions
from upen_pipeline.sim.scene import Scene


def wall_scene(extra_boxes=()) -> Scene:
    """A floor slab (top z = 0) and one tall wall whose near face is the plane x = 2."""
    boxes = [[-1.0, -3.0, -0.1, 3.0, 3.0, 0.0], [2.0, -3.0, 0.0, 2.1, 3.0, 4.0], *extra_boxes]
    kinds = ["floor", "wall"] + ["furniture"] * len(extra_boxes)
    return Scene("wall", np.array(boxes), kinds, np.array(boxes[:1]), ceiling_height=4.0)


def test_wall_at_two_metres_gives_constant_z_depth_and_floor_below():
    sensor = SensorConfig()  # 256 x 256, HFOV 90 deg, camera 1.25 m up
    depth = DepthRenderer(wall_scene(), sensor).render([0.0, 0.0, 0.0])
    assert depth.shape == (256, 256) and depth.dtype == np.float32
    # Centre pixel looks straight at the wall: z-depth = 2 m.
    assert depth[128, 128] == pytest.approx(2.0, abs=1e-5)
    # Left / right edge pixels (u = 0.5, 255.5): the ray leans 0.996 m sideways per metre forward,
    # still inside the 6 m wide wall, and z-depth on a fronto-parallel plane is still 2 m.
    assert depth[128, 0] == pytest.approx(2.0, abs=1e-5)
    assert depth[128, 255] == pytest.approx(2.0, abs=1e-5)
    # Top edge: the ray rises 0.996 m per metre -> hits the wall at 1.25 + 1.99 = 3.24 m < 4 m.
    assert depth[0, 128] == pytest.approx(2.0, abs=1e-5)
    # Bottom row (v = 255.5): the ray drops (255.5 - 128) / 128 m per metre and meets the floor at
    # z-depth 1.25 / (127.5 / 128) = 1.2549 m, before the wall.
    assert depth[255, 128] == pytest.approx(1.25 * 128 / 127.5, abs=1e-5)
    # Rows v <= 207 drop less than 1.25 m over 2 m and see the wall, all at exactly 2 m; row 208 is
    # the first floor row, at 1.25 * 128 / 80.5 m.
    np.testing.assert_allclose(depth[:208], 2.0, atol=1e-5)
    assert depth[208, 128] == pytest.approx(1.25 * 128 / 80.5, abs=1e-5)


def test_yaw_turns_the_view_and_left_is_left():
    sensor = SensorConfig(width=64, height=64)
    ahead_left = [1.0, 0.4, 0.0, 1.2, 0.6, 2.0]  # 1 m ahead of yaw 0, 0.4-0.6 m to its left
    north = [-0.1, 1.0, 0.0, 0.1, 1.2, 2.0]  # straight ahead of yaw 90 deg, out of view at yaw 0
    renderer = DepthRenderer(wall_scene([ahead_left, north]), sensor)
    depth = renderer.render([0.0, 0.0, 0.0])
    near = (depth > 0) & (depth < 1.25)  # the floor is never nearer than 1.27 m in this camera
    assert near.any()
    assert np.all(np.nonzero(near)[1] < 32)  # camera x points right: the robot's left is the image's left
    assert depth[near].min() == pytest.approx(1.0, abs=1e-5)
    depth_north = renderer.render([0.0, 0.0, np.pi / 2])
    assert depth_north[32, 32] == pytest.approx(1.0, abs=1e-5)
    # Facing -x there is no geometry within the view (the floor ends 1 m behind the robot).
    assert np.all(renderer.render([0.0, 0.0, np.pi]) == 0.0)


def test_precomputed_rays_match_create_rays_pinhole():
    scene = load_scene("test:0")
    renderer = DepthRenderer(scene, SensorConfig(width=96, height=80))
    x0, y0, x1, y1 = scene.metadata["rooms"][0]["interior"]
    for yaw in (-2.5, 0.0, 0.7, 3.0):
        pose = [(x0 + x1) / 2, (y0 + y1) / 2, yaw]
        a, b = renderer.render(pose), renderer.render_pinhole(pose)
        assert a.shape == (80, 96)
        np.testing.assert_allclose(a, b, atol=1e-4)


def test_camera_directions_go_through_pixel_centres():
    K = np.array([[2.0, 0.0, 2.0], [0.0, 2.0, 1.0], [0.0, 0.0, 1.0]])
    d = camera_ray_directions(4, 2, K).reshape(2, 4, 3)
    np.testing.assert_allclose(d[0, 0], [(0.5 - 2.0) / 2.0, (0.5 - 1.0) / 2.0, 1.0])
    np.testing.assert_allclose(d[1, 3], [(3.5 - 2.0) / 2.0, (1.5 - 1.0) / 2.0, 1.0])


def test_cast_rays_are_the_rotated_pixel_centre_directions():
    sensor = SensorConfig(width=40, height=30, hfov_deg=70.0, camera_height=0.9)
    renderer = DepthRenderer(wall_scene(), sensor)
    pose = [0.3, -0.2, 2.2]
    T = world_from_camera(pose, 0.9)
    rays = renderer.rays(pose)
    expected = camera_ray_directions(40, 30, renderer.K) @ T[:3, :3].T
    np.testing.assert_allclose(rays[..., 3:].reshape(-1, 3), expected, atol=1e-6)
    np.testing.assert_allclose(rays[..., :3].reshape(-1, 3), np.broadcast_to(T[:3, 3], (1200, 3)), atol=1e-6)
    assert rays[0, 0, 5] > 0 and rays[-1, 0, 5] < 0  # image row 0 looks up, the last row down
    # The separable fill also holds for a camera with pitch and roll (any rotation).
    T = np.eye(4)
    T[:3, :3], _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    T[:3, 3] = [1.0, 2.0, 3.0]
    renderer._fill_rays(T)
    expected = camera_ray_directions(40, 30, renderer.K) @ T[:3, :3].T
    np.testing.assert_allclose(renderer._rays[..., 3:].reshape(-1, 3), expected, atol=1e-6)


def test_depth_unprojects_onto_the_mesh():
    scene = load_scene("test:1")
    sensor = SensorConfig(width=128, height=96, hfov_deg=79.0)
    renderer = DepthRenderer(scene, sensor)
    K = renderer.K
    intr = o3d.camera.PinholeCameraIntrinsic(128, 96, K[0, 0], K[1, 1], K[0, 2] - 0.5, K[1, 2] - 0.5)
    interiors = [r["interior"] for r in scene.metadata["rooms"]]
    checked = 0
    for i, (x0, y0, x1, y1) in enumerate(interiors[:3]):
        pose = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.9 * i - 1.0])
        depth = renderer.render(pose)
        extrinsic = np.linalg.inv(world_from_camera(pose, sensor.camera_height))  # world -> camera
        cloud = o3d.geometry.PointCloud.create_from_depth_image(
            o3d.geometry.Image(depth), intr, extrinsic, depth_scale=1.0, depth_trunc=sensor.max_depth
        )
        points = np.asarray(cloud.points, dtype=np.float32)
        assert len(points) == int((depth > 0).sum()) > 0
        dist = renderer.raycasting_scene.compute_distance(o3d.core.Tensor(points)).numpy()
        assert dist.max() < 1e-3
        checked += len(points)
    assert checked > 10000


def test_out_of_range_is_zero():
    sensor = SensorConfig(width=64, height=64, max_depth=1.5, min_depth=1.3)
    depth = DepthRenderer(wall_scene(), sensor).render([0.0, 0.0, 0.0])
    assert depth[32, 32] == 0.0  # the wall at 2 m is beyond max_depth
    assert depth[63, 32] == 0.0  # the nearest floor pixel (1.27 m) is below min_depth
    floor = depth[depth > 0]  # what is left: the floor between 1.3 and 1.5 m
    assert floor.size > 0 and floor.min() >= 1.3 and floor.max() <= 1.5


def test_depth_noise_is_seeded_and_grows_with_depth_squared():
    clean_sensor = SensorConfig(width=64, height=64)
    noisy_sensor = SensorConfig(
        width=64, height=64, depth_noise=True, depth_noise_sigma_at_1m=0.02, depth_dropout=0.1
    )
    scene = wall_scene()
    clean = DepthRenderer(scene, clean_sensor).render([0.0, 0.0, 0.0])
    assert np.array_equal(
        clean, DepthRenderer(scene, clean_sensor, seed=3).render([0.0, 0.0, 0.0])
    )  # off by default
    a = DepthRenderer(scene, noisy_sensor, seed=7).render([0.0, 0.0, 0.0])
    b = DepthRenderer(scene, noisy_sensor, seed=7).render([0.0, 0.0, 0.0])
    c = DepthRenderer(scene, noisy_sensor, seed=8).render([0.0, 0.0, 0.0])
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    wall = np.isclose(clean, 2.0)
    kept = wall & (a > 0)
    dropped = (wall & (a == 0)).sum() / wall.sum()
    assert 0.05 < dropped < 0.15
    sigma = np.std(a[kept] - clean[kept])
    assert sigma == pytest.approx(0.02 * 2.0**2, rel=0.15)


def test_bad_pose_is_rejected():
    renderer = DepthRenderer(wall_scene(), SensorConfig(width=16, height=16))
    with pytest.raises(ValueError, match="pose"):
        renderer.render([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="pose"):
        renderer.render([0.0, 0.0])
