"""ICP on depth frames ray-cast from a box room: known SE(2) offsets, information, degeneracy, gating."""

import numpy as np
import open3d as o3d
import pytest

from slam import se2
from slam.icp import (
    IcpConfig,
    conditioning,
    depth_to_cloud,
    planar_information,
    point_to_plane_information,
    register,
)


def clouds(rig, scene, pose_a, pose_b, **kw):
    """(source, target) clouds: the frame at pose_b registered against the one at pose_a."""
    kw = {"max_depth": 10.0, **kw}
    return (
        depth_to_cloud(rig.render(scene, pose_b), rig.K, rig.camera_height, **kw),
        depth_to_cloud(rig.render(scene, pose_a), rig.K, rig.camera_height, **kw),
    )


@pytest.mark.parametrize("stride", [1, 2])
def test_cloud_points_lie_on_the_rendered_surfaces(box_rig, box_room, stride):
    pose = np.array([2.0, 3.0, 0.3])
    depth = box_rig.render(box_room, pose)
    cloud = depth_to_cloud(
        depth, box_rig.K, box_rig.camera_height, voxel=1e-4, floor_height=None, max_depth=20.0, stride=stride
    )
    pts = np.asarray(cloud.points)
    assert len(pts) > 5000 // stride**2
    T = se2.to_matrix3d(pose)
    world = pts @ T[:3, :3].T + T[:3, 3]
    dist = box_room.compute_distance(o3d.core.Tensor(world.astype(np.float32))).numpy()
    assert dist.max() < 1e-3  # the half-pixel shift is right; without it points miss by ~1 cm


def test_cloud_drops_floor_invalid_and_far_points(box_rig, box_room):
    depth = box_rig.render(box_room, np.array([2.0, 3.0, 0.3]))
    depth[:10] = np.nan
    depth[10:20] = np.inf
    cloud = depth_to_cloud(depth, box_rig.K, box_rig.camera_height, max_depth=4.0, voxel=0.05)
    pts = np.asarray(cloud.points)
    assert pts[:, 2].min() >= 0.05
    assert np.linalg.norm(pts[:, :2], axis=1).max() < 4.0 * np.sqrt(2) + 0.1
    assert cloud.has_normals() and np.all(np.isfinite(pts))


@pytest.mark.parametrize("method", ["generalized", "point_to_plane"])
def test_recovers_known_offset(box_rig, box_room, method):
    pose_a = np.array([2.0, 3.2, 0.2])
    truth = np.array([0.20, -0.05, np.deg2rad(6.0)])
    source, target = clouds(box_rig, box_room, pose_a, se2.compose(pose_a, truth))
    init = se2.compose(truth, np.array([0.03, -0.02, np.deg2rad(1.0)]))  # odometry-like error
    result = register(source, target, init, IcpConfig(method=method))
    err = se2.between(truth, result.delta)
    assert result.ok, result.reason
    assert np.hypot(err[0], err[1]) < 0.01 and abs(err[2]) < np.deg2rad(0.5)
    info = result.information
    assert info.shape == (3, 3) and np.allclose(info, info.T)
    assert np.linalg.eigvalsh(info)[0] > 0
    sigmas = np.sqrt(np.diag(result.covariance))
    assert np.all(sigmas < 0.02)  # a well-constrained scene gives a tight measurement
    assert result.fitness > 0.8 and result.num_correspondences > 500


def test_recovers_pure_rotation(box_rig, box_room):
    pose_a = np.array([5.0, 3.5, 2.5])
    truth = np.array([0.0, 0.0, np.deg2rad(-10.0)])
    source, target = clouds(box_rig, box_room, pose_a, se2.compose(pose_a, truth))
    result = register(source, target, np.array([0.01, 0.01, np.deg2rad(-9.0)]), IcpConfig())
    err = se2.between(truth, result.delta)
    assert result.ok, result.reason
    assert np.hypot(err[0], err[1]) < 0.01 and abs(err[2]) < np.deg2rad(0.5)


def test_featureless_wall_is_degenerate_along_the_wall(box_rig, featureless_wall):
    pose_a = np.array([0.0, 0.0, 0.0])
    truth = np.array([0.05, 0.10, 0.0])
    source, target = clouds(box_rig, featureless_wall, pose_a, se2.compose(pose_a, truth))
    init = np.array([0.05, 0.13, 0.0])  # odometry 3 cm off along the wall
    result = register(source, target, init, IcpConfig())
    assert not result.ok
    assert "degenerate translation" in result.reason
    assert abs(result.weakest_direction[1]) > 0.95  # the unconstrained direction is y (along the wall)
    assert result.eigenvalue_ratios[0] < 1e-3
    # As a partial measurement it keeps the odometry guess along the wall and ICP across it.
    assert result.partial
    assert abs(result.delta[1] - init[1]) < 2e-3
    assert abs(result.delta[0] - truth[0]) < 5e-3 and abs(result.delta[2]) < np.deg2rad(0.3)


def test_corridor_is_degenerate_along_its_axis(box_rig, corridor):
    truth = np.array([0.25, 0.0, 0.0])
    source, target = clouds(box_rig, corridor, np.zeros(3), truth, max_depth=6.0)
    result = register(source, target, np.array([0.22, 0.01, 0.0]), IcpConfig())
    assert not result.ok and "degenerate translation" in result.reason
    assert abs(result.weakest_direction[0]) > 0.95  # unconstrained: forward, along the corridor


def test_gate_rejects_disagreement_with_odometry(box_rig, box_room):
    pose_a = np.array([2.0, 3.2, 0.2])
    truth = np.array([0.25, 0.0, 0.0])
    source, target = clouds(box_rig, box_room, pose_a, se2.compose(pose_a, truth))
    odometry = np.array([0.33, 0.0, 0.0])  # 8 cm off, but claimed accurate to 5 mm
    tight = IcpConfig(gate_min_sigmas=(0.005, 0.005, np.deg2rad(0.2)))
    result = register(source, target, odometry, tight, odometry_covariance=np.diag([1e-6, 1e-6, 1e-6]))
    assert not result.ok and "disagrees" in result.reason
    assert abs(result.delta[0] - truth[0]) < 0.01  # ICP itself was right; only the gate refused it
    relaxed = register(source, target, odometry, tight, odometry_covariance=np.diag([0.05**2, 0.05**2, 1e-3]))
    assert relaxed.ok, relaxed.reason


def test_too_few_points_is_reported(box_rig, box_room):
    K, height = box_rig.K, box_rig.camera_height
    empty = depth_to_cloud(np.zeros((256, 256), np.float32), K, height)
    full = depth_to_cloud(box_rig.render(box_room, np.array([2.0, 3.0, 0.0])), K, height)
    assert len(empty.points) == 0
    result = register(empty, full, np.array([0.25, 0.0, 0.0]))
    assert not result.ok and "too few points" in result.reason
    assert np.allclose(result.delta, [0.25, 0.0, 0.0])


def test_information_is_the_right_perturbation_gauss_newton_hessian():
    """J^T J of point-to-plane residuals under T*exp(xi), by finite differences, in (rot, trans) order."""
    rng = np.random.default_rng(0)
    src = rng.uniform(-2, 2, (40, 3))
    normals = rng.normal(size=(40, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    T = se2.to_matrix3d(np.array([0.4, -0.3, 0.5]))
    T[:3, 3] += [0.0, 0.0, 0.1]
    tgt = src @ T[:3, :3].T + T[:3, 3]

    def residuals(xi):
        w, v = xi[:3], xi[3:]
        theta = np.linalg.norm(w)
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        R = (
            np.eye(3) + (np.sin(theta) / theta) * W + ((1 - np.cos(theta)) / theta**2) * W @ W
            if theta
            else np.eye(3)
        )
        moved = (src @ R.T + v) @ T[:3, :3].T + T[:3, 3]  # T * exp(xi) * p
        return np.sum(normals * (moved - tgt), axis=1)

    eps = 1e-6
    J = np.stack([(residuals(eps * e) - residuals(-eps * e)) / (2 * eps) for e in np.eye(6)], axis=1)
    assert np.allclose(point_to_plane_information(tgt, normals, T), J.T @ J, rtol=1e-5, atol=1e-6)


def test_planar_information_marginalises_out_of_plane_dofs():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6))
    info6 = A @ A.T + 6 * np.eye(6)
    prior = (0.1, 0.2, 0.3)
    full = info6.copy()
    full[[0, 1, 5], [0, 1, 5]] += 1.0 / np.square(prior)
    full[[3, 4, 2], [3, 4, 2]] += 1e-4
    expected = np.linalg.inv(np.linalg.inv(full)[np.ix_([3, 4, 2], [3, 4, 2])])
    assert np.allclose(planar_information(info6, prior), expected)
    cond = conditioning(np.diag([4.0, 1e-6, 9.0]), lever_arm=1.0)
    assert cond.ratios[0] < 1e-6 and abs(cond.vectors[1, 0]) == pytest.approx(1.0)


def test_bad_inputs_raise_clear_errors(box_rig, box_room):
    K, height = box_rig.K, box_rig.camera_height
    with pytest.raises(ValueError, match="depth"):
        depth_to_cloud(np.zeros((4, 4, 3)), K, height)
    with pytest.raises(ValueError, match="K"):
        depth_to_cloud(np.zeros((4, 4)), np.eye(2), height)
    with pytest.raises(ValueError, match="method"):
        IcpConfig(method="ndt")
    cloud = depth_to_cloud(box_rig.render(box_room, np.array([2.0, 3.0, 0.0])), K, height)
    with pytest.raises(ValueError, match="init_delta"):
        register(cloud, cloud, np.array([0.0, np.nan, 0.0]))
