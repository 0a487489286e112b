"""Under actuation noise the controller measures how far its moves land sideways and keeps that much
more room from walls: fewer bumps along a wall; with exact moves nothing changes."""

import numpy as np
import pytest

from upen_pipeline.actions import Action
from upen_pipeline.agent import Agent
from upen_pipeline.config import RobotConfig
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.lateral_drift import LateralDrift
from upen_pipeline.sim.geodesic import ClearanceField
from upen_pipeline.sim.noise import ActuationNoise
from upen_pipeline.sim.robot import Robot

SPEC = GridSpec((0.0, 0.0), 0.05, (60, 170))  # a 3 x 8.5 m room


def test_the_sideways_offset_is_taken_in_the_frame_of_the_move():
    drift = LateralDrift()
    assert drift.rms == 0.0
    drift.add((1.0, 1.0, np.pi / 2), (1.03, 1.25, np.pi / 2))  # facing +y, landed 3 cm to the right
    drift.add((0.0, 0.0, 0.0), (0.25, 0.04, 0.1))  # facing +x, 4 cm to the left (the turn does not count)
    assert drift.moves == 2
    assert drift.rms == pytest.approx(np.sqrt((0.03**2 + 0.04**2) / 2))
    drift.clear()
    assert drift.moves == 0 and drift.rms == 0.0


def room() -> np.ndarray:
    gt = np.full(SPEC.shape, FREE, dtype=np.uint8)
    gt[[0, -1], :] = gt[:, [0, -1]] = OCCUPIED
    return gt


def drive_along_the_wall(drift_margin: float, seed: int | None) -> tuple[int, Controller, bool]:
    """Drive 7.3 m along a wall, 0.4 m from it; (collisions, controller, goal reached)."""
    gt = room()
    occupied = gt == OCCUPIED
    actuation = None if seed is None else ActuationNoise(0.5, seed)
    robot = Robot(ClearanceField(gt, SPEC), RobotConfig(), actuation, pose=(0.5, 0.4, 0.0))
    controller = Controller(SPEC, ControllerConfig(drift_margin=drift_margin))
    target, collisions = np.array([7.8, 0.4]), 0
    for _ in range(120):
        controller.notice_motion(robot.pose, occupied)
        out = controller.act(occupied, robot.pose, target)
        if out.reached:
            return collisions, controller, True
        collisions += robot.step(out.action).collided
    return collisions, controller, False


def test_exact_moves_keep_the_usual_margin():
    collisions, controller, reached = drive_along_the_wall(2.0, seed=None)
    assert reached and collisions == 0
    assert controller.drift.moves > 20 and controller.drift.rms == 0.0
    assert controller.comfort_margin_m == controller.config.comfort_margin


def test_measured_drift_widens_the_room_kept_and_saves_bumps_along_a_wall():
    seeds = range(8)
    plain = [drive_along_the_wall(0.0, s) for s in seeds]
    wary = [drive_along_the_wall(2.0, s) for s in seeds]
    # The LoCoBot at the paper's multiplier: 2 cm right on average, 7.6 cm std sideways per move.
    for _, controller, _ in wary:
        assert 0.05 < controller.drift.rms < 0.11
        assert controller.comfort_margin_m == pytest.approx(0.15 + 2.0 * controller.drift.rms)
    assert all(reached for _, _, reached in plain + wary)
    assert sum(c for c, _, _ in wary) < 0.5 * sum(c for c, _, _ in plain)


def test_round_off_of_a_float32_pose_is_no_drift():
    drift = LateralDrift()
    before = np.array([7.3, 4.1, 0.6])
    after = before + [0.25 * np.cos(0.6), 0.25 * np.sin(0.6), 0.0]
    drift.add(before.astype(np.float32), after.astype(np.float32))
    assert drift.moves == 1 and drift.rms == 0.0


def test_episodes_record_the_drift_the_controller_measured(two_rooms):
    def run(*overrides):
        cfg = two_rooms.config("pointnav", "policy.method=direct", "eval.steps=120", *overrides)
        env = two_rooms.env(cfg, "pointnav")
        episode = two_rooms.pointnav_episode(env)
        return run_episode(cfg, "pointnav", episode, env=env, agent=Agent(cfg, "pointnav"))

    assert run()["lateral_drift_m"] == 0.0
    assert 0.03 < run("noise.actuation=true", "noise.actuation_multiplier=0.5")["lateral_drift_m"] < 0.15


def test_blocked_moves_and_corrections_of_the_estimate_are_no_drift():
    controller = Controller(SPEC, ControllerConfig())
    poses = [(1.0, 1.5, 0.0),
             (1.9, 1.6, 0.0),  # a correction of the estimate, farther than a move goes
             (2.15, 1.65, 0.0),  # a move 5 cm to the left
             (2.15, 1.65, 0.0)]  # blocked
    controller.notice_motion(np.array(poses[0]))
    moves = []
    for after in poses[1:]:
        controller.last_action = Action.MOVE_FORWARD  # what `act` chose before each of these
        controller.notice_motion(np.array(after))
        moves.append(controller.drift.moves)
    assert moves == [0, 1, 1]
    assert controller.drift.rms == pytest.approx(0.05)
