"""Ground projection against depth ray-cast from a small Open3D box scene.

The camera is mounted as in docs/architecture.md.
"""

import numpy as np
import open3d as o3d
import pytest

from upen_pipeline.camera import intrinsics, world_from_camera, world_from_robot
from upen_pipeline.config import MappingConfig, SensorConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.mapping.projection import DepthProjector

SENSOR = SensorConfig()
MAPPING = MappingConfig()

# x0, y0, z0, x1, y1, z1. Box faces sit on multiples of 5 cm, i.e. on egocentric cell centres
# for an agent at the origin, so no face lies on a cell boundary.
FLOOR = (-6, -6, -0.1, 6, 6, 0)
WALL = (2.0, -6, 0, 2.1, 6, 2.5)  # 2 m ahead
TABLE = (1.5, -1.0, 0, 1.7, -0.8, 0.6)  # taller than obstacle_height: occupied
MAT = (1.4, 0.8, 0, 1.6, 1.0, 0.1)  # lower than obstacle_height: free
CEILING = (-6, -6, 2.3, 6, 6, 2.4)  # above ceiling_cut


def make_scene(boxes, pose=(0.0, 0.0, 0.0)):
    """Ray-casting scene of boxes moved rigidly by the SE(2) `pose`."""
    mesh = o3d.geometry.TriangleMesh()
    for x0, y0, z0, x1, y1, z1 in boxes:
        mesh += o3d.geometry.TriangleMesh.create_box(x1 - x0, y1 - y0, z1 - z0).translate((x0, y0, z0))
    mesh.transform(world_from_robot(pose))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


def cast(scene, pose):
    K = intrinsics(SENSOR.width, SENSOR.height, SENSOR.hfov_deg)
    T = world_from_camera(pose, SENSOR.camera_height)
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        o3d.core.Tensor(K), o3d.core.Tensor(np.linalg.inv(T)), SENSOR.width, SENSOR.height
    )
    hits = scene.cast_rays(rays)
    return rays.numpy(), hits["t_hit"].numpy()


def render(scene, pose):
    _, t = cast(scene, pose)
    return np.where(np.isfinite(t), t, 0.0).astype(np.float32)


def ego_cell(projector, x, y):
    return tuple(projector.spec.world_to_cell([x, y]))


@pytest.fixture(scope="module")
def room():
    scene = make_scene([FLOOR, WALL, TABLE, MAT])
    return scene, render(scene, (0.0, 0.0, 0.0))


def test_points_match_ray_hits_in_robot_frame(room):
    scene, depth = room
    rays, t = cast(scene, (0.0, 0.0, 0.0))
    hits = rays[..., :3] + t[..., None] * rays[..., 3:]
    keep = np.isfinite(t) & (t >= MAPPING.proj_min_depth) & (t <= MAPPING.proj_max_depth)
    for backend in ("open3d", "numpy"):
        pts = DepthProjector(SENSOR, MAPPING, backend=backend).points(depth)
        assert pts.shape == (keep.sum(), 3)
        # World frame == robot frame at the origin pose; row-major pixel order in both.
        assert np.max(np.abs(pts - hits[keep])) < 1e-4
    floor = pts[np.abs(pts[:, 2]) < 0.01]
    assert len(floor) > 1000 and np.all(floor[:, 0] >= 1.25 - 1e-3)  # 45 deg down from 1.25 m


def test_classes_of_known_structures(room):
    _, depth = room
    proj = DepthProjector(SENSOR, MAPPING)
    out = proj.project(depth)
    labels = out.probs.argmax(axis=0)
    for y in np.arange(-1.5, 1.55, 0.25):
        assert labels[ego_cell(proj, 2.0, y)] == 1, f"wall at y={y}"
    assert labels[ego_cell(proj, 1.6, -0.9)] == 1  # table top
    assert labels[ego_cell(proj, 1.5, 0.9)] == 2  # low mat counts as floor
    for x in (1.4, 1.6, 1.8, 1.9):
        assert labels[ego_cell(proj, x, 0.0)] == 2, f"floor at x={x}"
    # Only what the depth sees: nothing before the floor comes into view, nothing behind the wall.
    xs, _ = proj.spec.cell_centers()
    seen_x = np.broadcast_to(xs[None, :], out.observed.shape)[out.observed]
    assert seen_x.min() >= 1.25 - 0.05 and seen_x.max() <= 2.0 + 1e-9


def test_distribution_formula_and_empty_cells(room):
    _, depth = room
    out = DepthProjector(SENSOR, MAPPING).project(depth)
    n_occ, n_free = out.occupied_counts, out.free_counts
    expected = np.stack([np.ones_like(n_occ), 4 * n_occ, n_free]) / (1.0 + 4 * n_occ + n_free)  # a=1, k=4
    assert out.probs.dtype == np.float32 and out.probs.shape == (3, 160, 160)
    assert np.allclose(out.probs, expected, atol=1e-6)
    assert np.array_equal(out.observed, (n_occ + n_free) > 0)
    assert np.all(out.probs[:, ~out.observed] == np.array([1, 0, 0])[:, None])
    # More evidence -> closer to one-hot: the unknown share falls with the number of points.
    total = n_occ + n_free
    many, few = total >= 20, (total >= 1) & (total <= 2)
    assert out.probs[0][many].max() < 0.05 and out.probs[0][few].min() >= 1 / 9 - 1e-6
    plain = DepthProjector(SENSOR, MAPPING, occupied_weight=1.0).project(depth)
    assert np.allclose(plain.probs, np.stack([np.ones_like(n_occ), n_occ, n_free]) / (1.0 + total), atol=1e-6)


def test_backends_agree(room):
    _, depth = room
    a = DepthProjector(SENSOR, MAPPING, backend="open3d").project(depth)
    b = DepthProjector(SENSOR, MAPPING, backend="numpy").project(depth)
    assert np.array_equal(a.probs, b.probs) and np.array_equal(a.observed, b.observed)


def test_projection_is_egocentric_under_rigid_motion(room):
    _, depth = room
    motion = (1.0, 0.5, np.pi / 2)  # move the whole scene and the agent together
    moved = make_scene([FLOOR, WALL, TABLE, MAT], motion)
    proj = DepthProjector(SENSOR, MAPPING)
    a, b = proj.project(depth), proj.project(render(moved, motion))
    both = a.observed & b.observed
    assert both.sum() >= 0.99 * max(a.observed.sum(), b.observed.sum())
    agree = (a.probs.argmax(0) == b.probs.argmax(0))[both]
    assert agree.mean() > 0.99


def test_ceiling_is_cut(room):
    _, depth = room
    with_ceiling = render(make_scene([FLOOR, WALL, TABLE, MAT, CEILING]), (0.0, 0.0, 0.0))
    assert np.sum(with_ceiling != depth) > 1000  # the ceiling really is in view
    proj = DepthProjector(SENSOR, MAPPING)
    a, b = proj.project(depth), proj.project(with_ceiling)
    assert np.array_equal(a.probs, b.probs)
    no_cut = DepthProjector(SENSOR, MAPPING.model_copy(update={"ceiling_cut": 3.0})).project(with_ceiling)
    assert no_cut.occupied_counts.sum() > a.occupied_counts.sum()


def test_invalid_depth_values(room):
    _, depth = room
    proj = DepthProjector(SENSOR, MAPPING)
    clean = proj.project(depth)
    dirty = depth.copy()
    rng = np.random.default_rng(0)
    bad = rng.random(depth.shape) < 0.2
    dirty[bad] = rng.choice(np.array([np.nan, np.inf, -np.inf, -1.0, 0.0, 7.0], dtype=np.float32), bad.sum())
    reference = np.where(bad, 0.0, depth).astype(np.float32)
    assert np.array_equal(proj.project(dirty).probs, proj.project(reference).probs)
    kept = proj.project(dirty)
    assert kept.occupied_counts.sum() + kept.free_counts.sum() < 0.85 * (
        clean.occupied_counts.sum() + clean.free_counts.sum()
    )
    for value in (np.nan, np.inf, 0.0, -2.0, 9.0):
        empty = proj.project(np.full(depth.shape, value, dtype=np.float32))
        assert not empty.observed.any() and np.all(empty.probs[0] == 1) and np.all(empty.probs[1:] == 0)


def test_bad_depth_input_raises():
    proj = DepthProjector(SENSOR, MAPPING)
    with pytest.raises(ValueError, match=r"depth must have shape \(256, 256\)"):
        proj.project(np.zeros((128, 256), dtype=np.float32))
    with pytest.raises(ValueError, match="depth must have shape"):
        proj.project(np.zeros((256, 256, 1), dtype=np.float32))
    with pytest.raises(ValueError, match="numeric"):
        proj.project(np.full((256, 256), "x"))
    with pytest.raises(ValueError, match="backend"):
        DepthProjector(SENSOR, MAPPING, backend="cuda")


def test_project_to_map_bins_points_in_map_cells(room):
    _, depth = room
    proj = DepthProjector(SENSOR, MAPPING)
    ego = proj.project(depth)
    same = proj.project_to_map(depth, (0.0, 0.0, 0.0), proj.spec)  # the ego grid is a map at the origin
    full = np.zeros_like(ego.probs)
    full[0] = 1.0
    full[:, same.rows, same.cols] = same.probs
    assert np.array_equal(full, ego.probs)
    assert (
        same.rows.stop - same.rows.start < 160 and same.cols.stop - same.cols.start < 160
    )  # only the touched part
    # A moved scene seen from the moved pose lands on the same world cells as the original.
    motion = (1.0, 0.5, np.pi / 2)
    spec = GridSpec.centered((200, 200), 0.05)
    moved = proj.project_to_map(render(make_scene([FLOOR, WALL, TABLE, MAT], motion), motion), motion, spec)
    r, c = spec.world_to_cell([motion[0], motion[1] + 2.0])  # the wall face, 2 m ahead (+y)
    assert moved.occupied_counts[r - moved.rows.start, c - moved.cols.start] > 100
    empty = proj.project_to_map(np.zeros_like(depth), motion, spec)
    assert empty.probs.shape == (3, 0, 0) and not empty.observed.any()
    with pytest.raises(ValueError, match="pose"):
        proj.project_to_map(depth, (0.0, np.inf, 0.0), spec)


def test_face_on_a_cell_edge_goes_to_the_obstacle_cell(room):
    _, depth = room
    spec = GridSpec((-4.0, -4.0), 0.05, (160, 160))  # cell edges at multiples of 5 cm: the wall face x = 2.0
    front, inside = spec.world_to_cell([1.975, 0.0])[1], spec.world_to_cell([2.025, 0.0])[1]
    counts = {}
    for push in (0.0, 1e-3):
        out = DepthProjector(SENSOR, MAPPING, surface_push=push).project_to_map(depth, (0.0, 0.0, 0.0), spec)
        full = np.zeros(spec.shape, dtype=np.int64)
        full[out.rows, out.cols] = out.occupied_counts
        counts[push] = full[:, front].sum(), full[:, inside].sum()
    assert counts[1e-3][0] == 0 and counts[1e-3][1] > 10000  # pushed: all in the wall's cell
    assert counts[0.0][0] > 0  # the float ties that the push resolves really occur


@pytest.mark.parametrize("direct", [True, False])
def test_turning_in_place_builds_a_correct_map(direct):
    """Projection + fusion + metrics together: a 360 deg turn maps the room around the agent.

    direct: points binned straight into map cells (project_to_map + fuse_window); otherwise the ego
    grid is resampled into the map (project + update), which blurs edges by up to half a cell.
    """
    from upen_pipeline.eval.metrics import map_accuracy
    from upen_pipeline.mapping.fusion import ObservedMap

    walls = [
        (2.0, -6, 0, 2.1, 6, 2.5),
        (-2.1, -6, 0, -2.0, 6, 2.5),
        (-6, 1.8, 0, 6, 1.9, 2.5),
        (-6, -1.9, 0, 6, -1.8, 2.5),
    ]
    boxes = [FLOOR, *walls, TABLE, MAT]
    scene = make_scene(boxes)
    spec = GridSpec.centered((120, 120), MAPPING.resolution)
    projector = DepthProjector(SENSOR, MAPPING)
    fused = ObservedMap(spec, MAPPING)
    for yaw in np.radians(np.arange(0, 360, 10)):
        pose = (0.1, -0.05, yaw)
        if direct:
            out = projector.project_to_map(render(scene, pose), pose, spec)
            fused.fuse_window(out.rows, out.cols, out.probs, out.observed)
        else:
            out = projector.project(render(scene, pose))
            fused.update(out.probs, out.observed, pose)
    # Ground truth: occupied where an obstacle's footprint covers the cell centre, else free.
    xs, ys = spec.cell_centers()
    X, Y = np.meshgrid(xs, ys)
    gt = np.full(spec.shape, 2, dtype=np.int64)
    for x0, y0, _, x1, y1, z1 in boxes[1:]:
        if z1 > MAPPING.obstacle_height:
            gt[(X >= x0 - 1e-9) & (X <= x1 + 1e-9) & (Y >= y0 - 1e-9) & (Y <= y1 + 1e-9)] = 1
    classes = fused.classes()
    classified = np.count_nonzero(classes)
    assert classified > 0.95 * fused.observed.sum() > 0.95 * 3000
    accuracy = map_accuracy(classes, gt, 1.0) / classified
    assert accuracy > (0.998 if direct else 0.98)
    # Every wall face is seen and mapped occupied somewhere along its length.
    for x0, y0, _, x1, y1, _ in walls:
        face = (gt == 1) & (X >= x0 - 0.05) & (X <= x1 + 0.05) & (Y >= y0 - 0.05) & (Y <= y1 + 0.05)
        assert np.count_nonzero(classes[face] == 1) > 20
