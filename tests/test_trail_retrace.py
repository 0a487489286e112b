"""A stalled robot drives back the way it came: the trail of its places, loops cut out, driven exactly."""

import numpy as np

from upen_pipeline.actions import Action
from upen_pipeline.config import RobotConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.trail import Trail
from upen_pipeline.sim.geodesic import ClearanceField
from upen_pipeline.sim.robot import Robot

SPEC = GridSpec((0.0, 0.0), 0.05, (80, 80))


def room(wall_rows=None) -> ClearanceField:
    """A 4 m square room; `wall_rows` (a slice) adds a wall across it."""
    gt = np.full(SPEC.shape, FREE, dtype=np.uint8)
    gt[[0, -1], :] = gt[:, [0, -1]] = OCCUPIED
    if wall_rows is not None:
        gt[wall_rows, :] = OCCUPIED
    return ClearanceField(gt, SPEC)


def trail_of(*places) -> Trail:
    trail = Trail()
    for xy in places:
        trail.add(xy)
    return trail


def test_the_way_back_goes_nearest_first_until_far_enough():
    trail = trail_of(*[(0.25 * i, 0.0) for i in range(7)])  # 0 .. 1.5 m along x
    back = trail.way_back(0.6)
    assert np.allclose(back, [(1.25, 0.0), (1.0, 0.0), (0.75, 0.0)])
    assert len(trail.way_back(10.0)) == 6  # a short trail: all of it
    assert trail_of((1.0, 1.0)).way_back(1.0) == [] and Trail().way_back(1.0) == []


def test_the_way_back_cuts_out_back_and_forth():
    a, b, c, d = (0.0, 0.0), (0.25, 0.0), (0.5, 0.0), (0.5, 0.25)
    trail = trail_of(a, b, c, d, c, d, c)  # it went to and fro between c and d, and stands at c
    assert np.allclose(trail.way_back(1.0), [b, a])


def drive_actions(robot: Robot, controller: Controller, actions) -> None:
    for action in actions:
        robot.step(action)
        controller.notice_motion(robot.pose)


def test_a_robot_drives_its_trail_back_exactly():
    controller = Controller(SPEC, ControllerConfig())
    robot = Robot(room(), RobotConfig(), pose=(1.0, 1.0, 0.0))
    controller.notice_motion(robot.pose)
    quarter = round(np.pi / 2 / controller.config.turn_rad)
    drive_actions(robot, controller, [Action.MOVE_FORWARD] * 4 + [Action.TURN_LEFT] * quarter
                  + [Action.MOVE_FORWARD] * 3)  # to (2, 1), then up to (2, 1.75)
    assert np.allclose(robot.pose[:2], (2.0, 1.75), atol=1e-6)
    controller.retrace(1.0)
    assert controller.retracing and controller.retraces == 1
    for _ in range(60):
        action = controller.retrace_step(robot.pose)
        if action is None:
            break
        drive_actions(robot, controller, [action])
    # Back to the first place at least 1 m (straight line) away, on the very track it drove.
    assert not controller.retracing and np.allclose(robot.pose[:2], (1.25, 1.0), atol=1e-6)
    assert controller.retraces_given_up == 0  # driven to its end


def test_a_blocked_move_on_the_way_back_gives_the_retrace_up():
    controller = Controller(SPEC, ControllerConfig())
    for x in (1.0, 1.25, 1.5, 1.75, 2.0):  # a trail through where a wall now stands
        controller.notice_motion(np.array([x, 2.0, 0.0]))
    robot = Robot(room(wall_rows=slice(38, 42)), RobotConfig(), pose=(2.0, 1.5, np.pi / 2))
    controller.last_pose = robot.pose.copy()
    controller.trail.add(robot.pose)
    controller.retrace(1.0)
    for _ in range(30):
        action = controller.retrace_step(robot.pose)
        if action is None:
            break
        drive_actions(robot, controller, [action])
    assert not controller.retracing and controller.retraces == 1 and controller.retraces_given_up == 1
    assert robot.pose[1] < 1.9  # it stopped at the wall instead of pushing on
