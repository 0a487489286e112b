import numpy as np
import pytest

from upen_pipeline.actions import Action
from upen_pipeline.config import RobotConfig
from upen_pipeline.sim.geodesic import ClearanceField
from upen_pipeline.sim.noise import ActuationNoise
from upen_pipeline.sim.robot import Robot
from upen_pipeline.sim.scene import Scene

RADIUS, SUBSTEP = 0.18, 0.01


def room_scene(width=6.0, depth=4.0, inner=(), walls=True, t=0.1, h=2.5):
    """A floor [0, width] x [0, depth] with outer walls (faces on the floor's edges) and extra wall boxes."""
    floor = [0.0, 0.0, -0.05, width, depth, 0.0]
    outer = [(-t, -t, width + t, 0), (-t, depth, width + t, depth + t)]
    outer += [(-t, 0, 0, depth), (width, 0, width + t, depth)]
    rects = (outer if walls else []) + list(inner)
    boxes = [floor] + [[x0, y0, 0.0, x1, y1, h] for x0, y0, x1, y1 in rects]
    return Scene("room", np.array(boxes), ["floor"] + ["wall"] * len(rects), np.array([floor]), h)


@pytest.fixture(scope="module")
def room():
    return ClearanceField.from_scene(room_scene(), 0.025, 0.25, 2.25)


@pytest.mark.parametrize("start_x", [1.0, 1.07, 1.13])
@pytest.mark.parametrize("yaw", [0.0, 0.35])
def test_driving_into_a_wall_stops_at_the_radius(room, start_x, yaw):
    robot = Robot(room, RobotConfig(), pose=(start_x, 2.0, yaw))
    results = [robot.step(Action.MOVE_FORWARD) for _ in range(30)]
    xs = np.array([r.pose[0] for r in results])
    ys = np.array([r.pose[1] for r in results])
    gap = np.minimum(6.0 - xs, 4.0 - ys)  # distance to the nearest wall face it drives at
    assert gap.min() >= RADIUS - SUBSTEP  # never closer than the radius (less one substep)
    assert gap[-1] <= RADIUS + 0.025 + SUBSTEP + 1e-9  # ...and it does reach the wall
    assert results[-1].collided and not results[0].collided
    assert np.linalg.norm(results[-1].true_delta[:2]) < 1e-9  # blocked: no sliding along the wall


def test_a_thin_wall_is_never_tunnelled():
    thin = ClearanceField.from_scene(room_scene(inner=[(3.0, 0.0, 3.1, 4.0)]), 0.025, 0.25, 2.25)
    cfg = RobotConfig(forward_step=0.5)  # steps longer than the wall is thick
    robot = Robot(thin, cfg, ActuationNoise(0.5, seed=0), pose=(2.0, 2.0, 0.0))
    for _ in range(20):
        assert robot.step(Action.MOVE_FORWARD).pose[0] < 3.0 - RADIUS + SUBSTEP


def test_turning_in_place_never_collides_in_open_space(room):
    robot = Robot(room, RobotConfig(), pose=(3.0, 2.0, 0.4))
    for action in [Action.TURN_LEFT] * 36 + [Action.TURN_RIGHT] * 36:
        r = robot.step(action)
        assert not r.collided
    np.testing.assert_allclose(robot.pose, [3.0, 2.0, 0.4], atol=1e-9)
    noisy = Robot(room, RobotConfig(), ActuationNoise(0.5, seed=1), pose=(3.0, 2.0, 0.0))
    assert not any(noisy.step(a).collided for a in [Action.TURN_LEFT, Action.TURN_RIGHT] * 50)


def test_motion_is_in_the_agent_frame(room):
    robot = Robot(room, RobotConfig(), pose=(3.0, 1.0, np.pi / 2))
    r = robot.step(Action.MOVE_FORWARD)
    np.testing.assert_allclose(r.pose, [3.0, 1.25, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(r.commanded, [0.25, 0.0, 0.0])
    np.testing.assert_allclose(r.true_delta, [0.25, 0.0, 0.0], atol=1e-12)
    r = robot.step(Action.TURN_RIGHT)
    np.testing.assert_allclose(r.pose[2], np.pi / 2 - np.deg2rad(10.0))
    r = robot.step(Action.STOP)
    assert not r.collided and not r.true_delta.any()


def test_leaving_the_floor_is_a_collision():
    no_walls = ClearanceField.from_scene(room_scene(walls=False), 0.025, 0.25, 2.25)
    robot = Robot(no_walls, RobotConfig(), pose=(1.0, 2.0, np.pi))
    results = [robot.step(Action.MOVE_FORWARD) for _ in range(10)]
    assert results[-1].collided
    assert robot.pose[0] >= RADIUS - SUBSTEP


def test_actuation_noise_changes_the_true_motion_deterministically(room):
    def run(seed):
        robot = Robot(room, RobotConfig(), ActuationNoise(0.5, seed=seed), pose=(1.0, 2.0, 0.0))
        return np.array([robot.step(Action.MOVE_FORWARD).true_delta for _ in range(5)])

    a, b = run(3), run(3)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, [0.25, 0.0, 0.0])


def test_bad_start_poses_are_rejected(room):
    with pytest.raises(ValueError, match="collides"):
        Robot(room, RobotConfig(), pose=(0.05, 2.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        Robot(room, RobotConfig(), pose=(np.nan, 2.0, 0.0))
    with pytest.raises(ValueError):
        Robot(room, RobotConfig(), pose=(3.0, 2.0, 0.0)).step(7)
