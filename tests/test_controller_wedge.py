"""A robot wedged in a pocket its map does not show feels its way out instead of turning forever."""

import numpy as np
import pytest

from upen_pipeline.actions import Action
from upen_pipeline.config import RobotConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.probe import BlockedMoves, next_heading, openness
from upen_pipeline.sim.geodesic import ClearanceField
from upen_pipeline.sim.robot import Robot

SPEC = GridSpec((0.0, 0.0), 0.05, (100, 100))


def pocket_world() -> ClearanceField:
    """A 5 m room with a 0.5 m wide, 1 m deep channel of low furniture, closed at x = 2.8, open at -x."""
    gt = np.full(SPEC.shape, FREE, dtype=np.uint8)
    gt[[0, -1], :] = gt[:, [0, -1]] = OCCUPIED
    gt[42:56, 56:58] = OCCUPIED  # the closed end
    gt[42:44, 35:56] = gt[54:56, 35:56] = OCCUPIED  # the two sides
    return ClearanceField(gt, SPEC)


START = (2.575, 2.45, 0.0)  # deep in the channel, facing its closed end
TARGET = np.array([4.0, 2.45])  # behind it: the way round is out through the open end


def drive(controller: Controller, robot: Robot, occupied: np.ndarray, target, steps: int):
    for _ in range(steps):
        action = controller.act(occupied, robot.pose, target).action
        if action == Action.STOP:
            return robot.pose, action
        robot.step(action)
        controller.notice_motion(robot.pose)
    return robot.pose, None


def test_a_robot_in_a_pocket_the_map_lacks_gets_out_of_it():
    occupied = np.zeros(SPEC.shape, dtype=bool)  # the map shows nothing of the pocket
    controller = Controller(SPEC, ControllerConfig())
    pose, last = drive(controller, Robot(pocket_world(), RobotConfig(), pose=START), occupied, TARGET, 600)
    assert last == Action.STOP and np.hypot(*(pose[:2] - TARGET)) < 0.2, pose
    assert controller.probes > 0
    # Without feeling for a way, the bumps close the channel and the controller gives up inside it.
    stuck = Controller(SPEC, ControllerConfig())
    stuck.wedged = lambda occupied, pose: False
    pose, last = drive(stuck, Robot(pocket_world(), RobotConfig(), pose=START), occupied, TARGET, 600)
    assert np.hypot(*(pose[:2] - TARGET)) > 1.0 and pose[0] > 1.7, pose


def test_wedged_only_when_the_bumps_close_every_way():
    controller = Controller(SPEC, ControllerConfig())
    occupied = np.zeros(SPEC.shape, dtype=bool)
    pose = np.array([2.5, 2.5, 0.0])
    assert not controller.wedged(occupied, pose)
    ring = np.zeros(SPEC.shape, dtype=bool)
    rr, cc = np.ogrid[: SPEC.shape[0], : SPEC.shape[1]]
    ring[np.abs(np.hypot(rr - 50, cc - 50) - 7) < 1] = True  # obstacles all round at 0.35 m
    assert controller.wedged(ring, pose)
    assert controller.unwedge(occupied, pose) is None  # free to move: nothing to feel for
    first = controller.unwedge(ring, pose)  # (also without a plan) it turns to a heading to try
    assert first in (Action.TURN_LEFT, Action.TURN_RIGHT, Action.MOVE_FORWARD) and controller.probes == 1


def test_the_next_heading_skips_what_was_blocked_from_here_and_prefers_open_ones():
    def clearance(points):  # a 0.5 m wide corridor along x, closed by a wall at x = 3.0
        points = np.asarray(points)
        return np.minimum(3.0 - points[:, 0], 0.25 - np.abs(points[:, 1] - 2.5))

    pose = np.array([2.5, 2.5, 0.0])
    assert openness(clearance, pose[:2], 0.0, 0.18, 0.05) == pytest.approx(0.3)
    assert openness(clearance, pose[:2], np.pi, 0.18, 0.05) == pytest.approx(0.75)
    blocked = BlockedMoves(lifetime=100)
    assert abs(abs(next_heading(pose, clearance, blocked, 0, 0.18, 0.05)) - np.pi) < 1e-6
    blocked.add(0, [2.5, 2.5, np.pi])
    heading = next_heading(pose, clearance, blocked, 1, 0.18, 0.05)
    assert abs(heading) < 1e-6  # the next most open: 0.3 m towards the wall, the sides are closer
    for yaw in np.arange(12) * np.pi / 6:
        blocked.add(2, [2.5, 2.5, yaw])
    next_heading(pose, clearance, blocked, 3, 0.18, 0.05)  # all tried: the tries are forgotten
    assert not blocked.tried(3, pose[:2], np.pi)
