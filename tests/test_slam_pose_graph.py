"""SE(2) helpers and the iSAM2 pose graph on synthetic trajectories with known answers."""

import gtsam
import numpy as np
import pytest

from slam import se2
from slam.pose_graph import PoseGraph


def pose2(v):
    return gtsam.Pose2(*map(float, v))


def test_se2_matches_gtsam_pose2():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        c = pose2(a).compose(pose2(b))
        d = pose2(a).between(pose2(b))
        assert np.allclose(se2.compose(a, b), [c.x(), c.y(), c.theta()])
        assert np.allclose(se2.between(a, b), [d.x(), d.y(), d.theta()])
        assert np.allclose(se2.compose(a, se2.between(a, b))[:2], b[:2])
        assert np.allclose(se2.adjoint(a), pose2(a).AdjointMap())
        assert np.allclose(se2.from_matrix(se2.to_matrix(a)), [a[0], a[1], se2.wrap(a[2])])
        assert np.allclose(se2.compose(a, se2.inverse(a)), 0, atol=1e-12)
    assert se2.wrap(np.pi) == pytest.approx(np.pi) and se2.wrap(-np.pi) == pytest.approx(np.pi)
    # An agent-frame forward step from a pose facing +y moves along +y.
    assert np.allclose(se2.compose([1.0, 2.0, np.pi / 2], [0.25, 0.0, 0.0]), [1.0, 2.25, np.pi / 2])


def square(sides=4, steps=10, step=0.5):
    """True poses and agent-frame motions of a closed square, turning 90 deg in place at each corner."""
    motions = []
    for _ in range(sides):
        motions += [np.array([step, 0.0, 0.0])] * steps + [np.array([0.0, 0.0, np.pi / 2])]
    poses = [np.zeros(3)]
    for m in motions:
        poses.append(se2.compose(poses[-1], m))
    return np.array(poses), motions


def ate(estimate, truth):
    return float(np.sqrt(np.mean(np.sum((estimate[:, :2] - truth[:, :2]) ** 2, axis=1))))


def test_loop_closure_reduces_ate_of_noisy_square():
    truth, motions = square()
    rng = np.random.default_rng(3)
    odo_sigma = np.array([0.02, 0.02, np.deg2rad(1.5)])
    bias = np.array([0.01, 0.005, np.deg2rad(1.0)])
    readings = [se2.compose(m, bias + rng.normal(0, odo_sigma)) for m in motions]

    def run(with_loop):
        graph = PoseGraph(truth[0])
        for k, r in enumerate(readings, start=1):
            graph.add_odometry(k, r, np.diag(odo_sigma**2))
            graph.update()
        if with_loop:  # the last pose is back at the start: a scan match says so, precisely
            n = len(truth) - 1
            graph.add_loop_closure(0, n, se2.between(truth[0], truth[n]), np.diag([1e4, 1e4, 1e5]))
            graph.add_loop_closure(5, n - 35, se2.between(truth[5], truth[n - 35]), np.diag([1e4, 1e4, 1e5]))
            graph.update(extra_iterations=2)
        return graph.trajectory()

    dead_reckoning, closed = run(False), run(True)
    assert ate(dead_reckoning, truth) > 0.3
    assert ate(closed, truth) < 0.35 * ate(dead_reckoning, truth)
    assert np.linalg.norm(closed[-1, :2] - truth[-1, :2]) < 0.05


def test_exact_odometry_composes_and_uncertainty_grows():
    truth, motions = square(sides=2, steps=5)
    graph = PoseGraph(truth[0])
    cov = np.diag([0.01**2, 0.01**2, 0.01**2])
    for k, m in enumerate(motions, start=1):
        graph.add_odometry(k, m, cov)
        graph.update()
    traj = graph.trajectory()
    assert traj.shape == (len(truth), 3) and len(graph) == len(truth)
    assert np.allclose(traj[:, :2], truth[:, :2], atol=1e-9)
    assert np.allclose(se2.wrap(traj[:, 2] - truth[:, 2]), 0, atol=1e-9)
    assert np.allclose(graph.estimate(3), truth[3])
    traces = [np.trace(graph.covariance(k)) for k in range(len(truth))]
    assert np.all(np.diff(traces) > 0)
    assert np.linalg.eigvalsh(graph.covariance(len(truth) - 1))[0] > 0


def test_precise_icp_factor_overrides_poor_odometry():
    start, odometry, icp = np.array([1.0, 2.0, 0.5]), np.array([0.30, 0.05, 0.05]), np.array([0.25, 0.0, 0.0])
    odo_cov, icp_info = np.diag([0.05**2, 0.05**2, 0.05**2]), np.diag([1e6, 1e6, 1e7])
    # Started from the scan-matched pose, one update lands on the ICP measurement.
    graph = PoseGraph(start)
    graph.add_odometry(1, odometry, odo_cov, initial_guess=se2.compose(start, icp))
    graph.add_icp(0, 1, icp, icp_info)
    assert np.allclose(se2.between(graph.estimate(0), graph.estimate(1)), icp, atol=1e-4)
    # Started from odometry, the robust kernel down-weights the ICP factor until relinearised.
    graph = PoseGraph(start)
    graph.add_odometry(1, odometry, odo_cov)
    graph.add_icp(0, 1, icp, icp_info)
    graph.update()
    assert not np.allclose(se2.between(graph.estimate(0), graph.estimate(1)), icp, atol=1e-3)
    graph.update(extra_iterations=2)
    assert np.allclose(se2.between(graph.estimate(0), graph.estimate(1)), icp, atol=1e-4)


def test_robust_kernel_limits_a_gross_outlier_loop_closure():
    truth, motions = square(sides=1, steps=20, step=0.25)

    def final_error(threshold):
        graph = PoseGraph(truth[0], robust_threshold=threshold)
        for k, m in enumerate(motions, start=1):
            graph.add_odometry(k, m, np.diag([0.01**2, 0.01**2, 0.005**2]))
        wrong = se2.compose(se2.between(truth[0], truth[-1]), np.array([2.0, -1.5, 0.0]))  # 2.5 m off
        graph.add_loop_closure(0, len(truth) - 1, wrong, np.diag([1e4, 1e4, 1e4]))
        graph.update(extra_iterations=3)
        return np.linalg.norm(graph.estimate(len(truth) - 1)[:2] - truth[-1, :2])

    assert final_error(1e9) > 1.0  # effectively Gaussian: the outlier drags the trajectory
    assert final_error(1.345) < 0.25 * final_error(1e9)


def test_relative_covariance_accounts_for_correlation():
    graph = PoseGraph(np.zeros(3), prior_sigmas=(1e-6, 1e-6, 1e-6))
    step_cov = np.diag([0.02**2, 0.01**2, 0.03**2])
    for k in (1, 2, 3):
        graph.add_odometry(k, np.array([0.5, 0.0, 0.2]), step_cov)
    # With the first pose fixed, between(0, k) is as uncertain as pose k itself...
    assert np.allclose(graph.relative_covariance(0, 3), graph.covariance(3), rtol=1e-4, atol=1e-9)
    # ...and between two consecutive poses is exactly one odometry step.
    assert np.allclose(graph.relative_covariance(2, 3), step_cov, rtol=1e-4, atol=1e-9)


def test_bad_inputs_raise_clear_errors():
    graph = PoseGraph()
    with pytest.raises(ValueError, match="next pose 1"):
        graph.add_odometry(2, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="positive definite"):
        graph.add_odometry(1, np.zeros(3), np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="delta"):
        graph.add_odometry(1, np.array([np.nan, 0, 0]), np.eye(3))
    graph.add_odometry(1, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="outside"):
        graph.add_icp(0, 5, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="robust_kernel"):
        PoseGraph(robust_kernel="tukeyish")
    assert PoseGraph(robust_kernel="cauchy").estimate(0).shape == (3,)
