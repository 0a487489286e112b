"""The SLAM front end on rendered box-room trajectories: ICP vs dead reckoning, degenerate and invalid frames,
loop closures."""

import dataclasses
from enum import Enum

import numpy as np
import pytest

from slam import FrontendConfig, IcpConfig, SlamFrontend, se2

FORWARD = ("MOVE_FORWARD", np.array([0.25, 0.0, 0.0]))
LEFT = ("TURN_LEFT", np.array([0.0, 0.0, np.deg2rad(10.0)]))
RIGHT = ("TURN_RIGHT", np.array([0.0, 0.0, -np.deg2rad(10.0)]))
START = np.array([1.0, 3.0, 0.0])


def rectangle(long_side, short_side, extra=()):
    """Counter-clockwise rectangle through the free middle of the room, back to the start."""
    actions = []
    for side in (long_side, short_side, long_side, short_side):
        actions += [FORWARD] * side + [LEFT] * 9
    return actions[:-9] + list(extra)


def drive(rig, scene, actions, config, bias, noise, seed=0, start=START):
    """Run the front end along `actions`; return true, dead-reckoned and estimated poses and the estimates."""
    rng = np.random.default_rng(seed)
    frontend = SlamFrontend(rig.K, config)
    frontend.reset(start, rig.render(scene, start))
    truth, dead, estimates = [start], [start], []
    for name, motion in actions:
        truth.append(se2.compose(truth[-1], motion))
        reading = se2.compose(motion, np.asarray(bias) + rng.normal(0.0, noise))
        dead.append(se2.compose(dead[-1], reading))
        estimates.append(frontend.step(reading, rig.render(scene, truth[-1]), name))
    return np.array(truth), np.array(dead), frontend, estimates


def ate(poses, truth):
    return float(np.sqrt(np.mean(np.sum((poses[:, :2] - truth[:, :2]) ** 2, axis=1))))


ONE_DEGREE = np.deg2rad(1.0)


def noisy_config(sigma_xy=0.03, sigma_yaw=ONE_DEGREE, **kw):
    sig = (sigma_xy, sigma_xy, sigma_yaw)
    return FrontendConfig(
        odometry_sigmas={a: sig for a in ("MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT", "STOP")}, **kw
    )


def test_rendered_trajectory_ate_is_a_quarter_of_dead_reckoning(box_rig, box_room):
    # ~3 cm / 1 deg per step of bias + noise: far worse than the real odometry, on purpose.
    bias, noise = (0.02, -0.01, np.deg2rad(0.7)), (0.01, 0.01, np.deg2rad(0.3))
    truth, dead, frontend, estimates = drive(box_rig, box_room, rectangle(6, 3), noisy_config(), bias, noise)
    assert len(truth) == 46
    online = np.array([START] + [e.pose for e in estimates])
    final = frontend.trajectory()
    assert final.shape == truth.shape
    assert ate(dead, truth) > 0.2
    assert ate(online, truth) <= 0.25 * ate(dead, truth)
    assert ate(final, truth) <= 0.25 * ate(dead, truth)
    assert abs(se2.wrap(final[-1, 2] - truth[-1, 2])) < np.deg2rad(3.0)
    assert sum(e.icp_ok for e in estimates) > len(estimates) // 2
    for e in estimates:
        assert e.pose.shape == (3,) and e.covariance.shape == (3, 3)
        assert np.linalg.eigvalsh(e.covariance)[0] > 0
        assert {"cloud", "icp", "graph", "loop", "total"} <= set(e.timings)


def test_turn_in_place_and_forward_steps_are_recovered(box_rig, box_room):
    actions = [RIGHT] * 9 + [FORWARD] * 4 + [LEFT] * 3
    start = np.array([5.0, 3.5, 0.5])
    truth, _, _, estimates = drive(
        box_rig,
        box_room,
        actions,
        noisy_config(),
        (0.01, 0.01, np.deg2rad(0.5)),
        (0.005, 0.005, np.deg2rad(0.3)),
        start=start,
    )
    poses = np.array([start] + [e.pose for e in estimates])
    for k, e in enumerate(estimates, start=1):
        assert e.icp_ok or e.icp_partial, (k, e.icp_reason)
        step_err = se2.between(se2.between(poses[k - 1], poses[k]), se2.between(truth[k - 1], truth[k]))
        assert abs(step_err[2]) < np.deg2rad(0.3), k
        if e.icp_ok:
            assert np.hypot(step_err[0], step_err[1]) < 0.01, k
    final_err = se2.between(truth[-1], poses[-1])
    assert np.hypot(final_err[0], final_err[1]) < 0.03 and abs(final_err[2]) < np.deg2rad(0.5)


def test_featureless_wall_falls_back_to_odometry(box_rig, featureless_wall):
    start, truth = np.zeros(3), np.array([0.25, 0.0, 0.0])
    reading = np.array([0.25, 0.03, 0.0])  # odometry 3 cm off along the wall
    depth0, depth1 = box_rig.render(featureless_wall, start), box_rig.render(featureless_wall, truth)
    odometry_pose = se2.compose(start, reading)

    strict = SlamFrontend(box_rig.K, noisy_config(use_partial_icp=False))
    strict.reset(start, depth0)
    est = strict.step(reading, depth1, "MOVE_FORWARD")
    assert not est.icp_ok and not est.icp_partial and "degenerate translation" in est.icp_reason
    assert np.allclose(est.pose, odometry_pose, atol=1e-6)

    partial = SlamFrontend(box_rig.K, noisy_config())
    partial.reset(start, depth0)
    est = partial.step(reading, depth1, "MOVE_FORWARD")
    assert not est.icp_ok and est.icp_partial
    assert abs(est.pose[1] - odometry_pose[1]) < 2e-3  # along the wall: odometry
    assert abs(est.pose[0] - truth[0]) < 5e-3 and abs(est.pose[2]) < np.deg2rad(0.2)


@pytest.mark.parametrize("bad", ["zeros", "nan"])
def test_invalid_depth_frames_do_not_crash(box_rig, box_room, bad):
    frontend = SlamFrontend(box_rig.K, noisy_config())
    frontend.reset(START, box_rig.render(box_room, START))
    truth = [START]
    for _ in range(3):
        truth.append(se2.compose(truth[-1], FORWARD[1]))
    reading = np.array([0.26, 0.01, 0.01])
    invalid = np.zeros((256, 256), np.float32) if bad == "zeros" else np.full((256, 256), np.nan, np.float32)
    est = frontend.step(reading, invalid, "MOVE_FORWARD")
    assert not est.icp_ok and "too few points" in est.icp_reason
    assert np.allclose(est.pose, se2.compose(START, reading), atol=1e-6)
    half = box_rig.render(box_room, truth[2])
    half[::2] = np.nan  # partly invalid frames are fine
    est = frontend.step(reading, half, "MOVE_FORWARD")
    # ICP against the last valid frame (two steps back) pulls the pose back onto the truth.
    assert est.icp_ok, est.icp_reason
    assert np.linalg.norm(est.pose[:2] - truth[2][:2]) < 0.01
    est = frontend.step(FORWARD[1], box_rig.render(box_room, truth[3]), "MOVE_FORWARD")
    assert est.icp_ok and np.all(np.isfinite(frontend.trajectory()))


def test_loop_closure_corrects_drift_on_revisit(box_rig, box_room):
    # Frame-to-frame ICP off (no cloud ever has 10^9 points): only odometry and loop closures remain.
    config = noisy_config(0.01, np.deg2rad(0.3), icp=IcpConfig(min_points=10**9))
    actions = rectangle(8, 4, extra=[LEFT] * 9 + [FORWARD] * 6)
    bias, noise = (0.004, 0.0, np.deg2rad(0.15)), (0.002, 0.002, np.deg2rad(0.05))
    truth, dead, frontend, estimates = drive(box_rig, box_room, actions, config, bias, noise, seed=1)
    closed = [k for k, e in enumerate(estimates, start=1) if e.loop_closed]
    assert closed, "no loop closure on an exact revisit"
    first = estimates[closed[0] - 1]
    assert first.correction_m > 0.02 and first.correction.shape == (3,)
    final = frontend.trajectory()
    assert np.linalg.norm(final[-1, :2] - truth[-1, :2]) < 0.5 * np.linalg.norm(dead[-1, :2] - truth[-1, :2])
    keyframes = frontend.keyframes()
    assert keyframes[0][0] == 0 and all(np.allclose(p, final[i]) for i, p in keyframes)
    assert not any(e.icp_ok for e in estimates)


@pytest.mark.parametrize("register_to", ["frame", "keyframe"])
def test_both_icp_references_track_the_rendered_trajectory(box_rig, box_room, register_to):
    bias, noise = (0.02, -0.01, np.deg2rad(0.7)), (0.01, 0.01, np.deg2rad(0.3))
    config = dataclasses.replace(noisy_config(), register_to=register_to)
    truth, dead, frontend, estimates = drive(box_rig, box_room, rectangle(6, 3), config, bias, noise)
    online = np.array([START] + [e.pose for e in estimates])
    assert ate(online, truth) <= 0.25 * ate(dead, truth)
    last_keyframe = frontend.keyframes()[-1][0]
    expected = last_keyframe if register_to == "keyframe" else len(estimates)
    assert frontend._reference.index == expected  # what the next frame will be registered to
    with pytest.raises(ValueError, match="register_to"):
        FrontendConfig(register_to="map")


def test_action_names_and_bad_inputs(box_rig):
    class Action(Enum):
        STOP = 0
        MOVE_FORWARD = 1

    frontend = SlamFrontend(box_rig.K)
    forward = frontend.odometry_covariance("MOVE_FORWARD")
    assert np.allclose(frontend.odometry_covariance(1), forward)
    assert np.allclose(frontend.odometry_covariance(Action.MOVE_FORWARD), forward)
    assert np.allclose(frontend.odometry_covariance("turn_left"), frontend.odometry_covariance(2))
    assert frontend.odometry_covariance(None).shape == (3, 3)
    with pytest.raises(ValueError, match="action"):
        frontend.odometry_covariance("JUMP")
    with pytest.raises(ValueError, match="odometry_delta"):
        frontend.step([0.25, np.nan, 0.0], np.zeros((8, 8)))
    with pytest.raises(ValueError, match="depth"):
        frontend.step([0.25, 0.0, 0.0], np.zeros((8, 8, 1)))
    with pytest.raises(ValueError, match="does not match K"):
        frontend.step([0.25, 0.0, 0.0], np.zeros((64, 64)))
    with pytest.raises(ValueError, match="K"):
        SlamFrontend(np.eye(2))
    with pytest.raises(ValueError, match="odometry_sigmas"):
        FrontendConfig(default_odometry_sigmas=(0.01, 0.0, 0.01))
    assert dataclasses.replace(FrontendConfig(), voxel=0.05).voxel == 0.05
    assert box_rig.camera_height == FrontendConfig().camera_height
