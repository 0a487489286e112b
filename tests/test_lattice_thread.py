"""Threading a passage barely wider than the robot: the action lattice finds the moves the field's
headings miss, on hand-built geometry with known answers."""

import numpy as np

from upen_pipeline.actions import Action
from upen_pipeline.config import RobotConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.policies import controller as controller_module
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.lattice import thread_passage
from upen_pipeline.sim.geodesic import ClearanceField
from upen_pipeline.sim.robot import Robot

TURN, STEP, RADIUS = np.deg2rad(10.0), 0.25, 0.18


def slot_clearance(half_gap: float):
    """Clearance (m) to two blocks filling 1 <= x <= 2 but for the slot |y| < half_gap."""
    def clearance(points):
        x, y = points[:, 0], points[:, 1]
        dx = np.maximum(np.maximum(1.0 - x, x - 2.0), 0.0)
        dy = np.maximum(half_gap - np.abs(y), 0.0)  # into the block, across the slot
        inside_x = dx == 0.0
        return np.where(inside_x, np.where(np.abs(y) < half_gap, half_gap - np.abs(y), 0.0),
                        np.hypot(dx, np.where(np.abs(y) < half_gap, dy, 0.0)))
    return clearance


def field(points):
    return 5.0 - points[:, 0]  # the target lies east: lower is nearer


def drive(pose, actions):
    """Poses after each forward move, and the final pose, of the exact discrete actions."""
    pose, sweeps = np.array(pose, dtype=float), []
    for action in actions:
        if action == Action.MOVE_FORWARD:
            start = pose[:2].copy()
            pose[:2] += STEP * np.array([np.cos(pose[2]), np.sin(pose[2])])
            sweeps.append(start + np.linspace(0, 1, 26)[:, None] * (pose[:2] - start))
        else:
            pose[2] += TURN if action == Action.TURN_LEFT else -TURN
    return pose, sweeps


def test_the_lattice_threads_a_slot_the_straight_approach_hits():
    clearance = slot_clearance(0.24)  # a 0.48 m slot for a 0.36 m robot: a 12 cm band for its centre
    pose = (0.55, 0.1, 0.0)  # 10 cm off the slot's axis: going straight on hits the corner
    _, straight = drive(pose, [Action.MOVE_FORWARD] * 4)
    assert min(clearance(s).min() for s in straight) < RADIUS
    actions = thread_passage(pose, clearance, field, TURN, STEP, RADIUS, gain_m=1.9, max_moves=8)
    assert actions is not None
    end, sweeps = drive(pose, actions)
    assert end[0] >= 0.55 + 1.9 - 1e-9  # out past the slot's far end
    assert all(clearance(s).min() >= RADIUS - 1e-9 for s in sweeps)


def test_no_sequence_through_a_slot_narrower_than_the_robot():
    assert thread_passage((0.55, 0.0, 0.0), slot_clearance(0.17), field, TURN, STEP, RADIUS,
                          gain_m=1.9, max_moves=8) is None


def test_where_the_map_puts_the_robot_too_near_it_moves_on_without_going_nearer():
    clearance = slot_clearance(0.24)
    pose = (1.2, 0.09, 0.0)  # in the slot, 0.15 m from its side by the map: less than the radius
    assert clearance(np.array([pose[:2]]))[0] < RADIUS
    actions = thread_passage(pose, clearance, field, TURN, STEP, RADIUS, gain_m=1.0, max_moves=8)
    assert actions is not None  # the map is a few cm off where the robot stands: it still gets out
    end, sweeps = drive(pose, actions)
    assert end[0] >= 1.2 + 1.0 - 1e-9
    assert all(clearance(s).min() >= 0.15 - 1e-9 for s in sweeps)  # never nearer than it stood


def test_a_first_move_known_to_be_blocked_is_not_tried_again():
    open_space = lambda points: np.full(len(points), 10.0)  # noqa: E731
    free = thread_passage((0.0, 0.0, 0.0), open_space, field, TURN, STEP, RADIUS, gain_m=0.2)
    assert free == [Action.MOVE_FORWARD]
    around = thread_passage((0.0, 0.0, 0.0), open_space, field, TURN, STEP, RADIUS, gain_m=0.2,
                            tried=lambda yaw: abs(yaw) < 1e-6)
    assert around is not None and around[0] != Action.MOVE_FORWARD and around[-1] == Action.MOVE_FORWARD


SPEC = GridSpec((0.0, 0.0), 0.05, (80, 100))  # 5 x 4 m


def walled_room() -> np.ndarray:
    """A room with a 1 m thick wall across it at x = 2..3 m, with a 0.5 m doorway at y = 1.75..2.25 m."""
    gt = np.full(SPEC.shape, FREE, dtype=np.uint8)
    gt[[0, -1], :] = gt[:, [0, -1]] = OCCUPIED
    gt[:, 40:60] = OCCUPIED
    gt[35:45, 40:60] = FREE
    return gt


def run_controller(gt: np.ndarray, steps: int = 250) -> tuple[np.ndarray, Controller]:
    occupied = gt == OCCUPIED
    controller = Controller(SPEC, ControllerConfig())
    # Beside the doorway, 0.3 m short of the wall: the field's way in grazes the doorway's corner.
    robot = Robot(ClearanceField(gt, SPEC), RobotConfig(), pose=(1.7, 1.45, np.deg2rad(3.0)))
    controller.notice_motion(robot.pose, occupied)
    target = np.array([4.0, 2.0])
    for _ in range(steps):
        out = controller.act(occupied, robot.pose, target)
        if out.reached:
            break
        robot.step(out.action)
        controller.notice_motion(robot.pose, occupied)
    return robot.pose, controller


def test_the_controller_threads_a_doorway_barely_wider_than_the_robot(monkeypatch):
    pose, controller = run_controller(walled_room())
    assert pose[0] > 3.0 and controller.threads >= 1  # through the doorway, by the lattice
    monkeypatch.setattr(controller_module, "THREAD_MOVES", 0)  # no lattice: the field's headings alone
    stuck, _ = run_controller(walled_room())
    assert stuck[0] < 2.0  # it bumps into the doorway's corner, and the bump marks close the doorway


def test_a_bump_the_map_explains_is_marked_only_when_no_way_past_it_is_found():
    occupied = np.zeros(SPEC.shape, bool)
    occupied[:, 25] = True  # a wall 0.2 m ahead of the robot at (1.0, 2.0) facing +x: touching it
    c = Controller(SPEC, ControllerConfig())
    pose = np.array([1.025, 2.025, 0.0])
    c.notice_motion(pose, occupied)
    c.last_action = Action.MOVE_FORWARD
    assert c.notice_motion(pose, occupied) and not c.bumps.any()  # blocked by the wall on the map
    c.act(occupied, pose, np.array([3.0, 2.0]))  # behind the wall: no field, no way past
    assert c.bumps.any() and c.threads == 0
    fresh = Controller(SPEC, ControllerConfig())
    fresh.notice_motion(pose, occupied)
    fresh.last_action = Action.MOVE_FORWARD
    assert fresh.notice_motion(pose, np.zeros(SPEC.shape, bool)) and fresh.bumps.any()  # unexplained: at once


def test_a_searched_move_that_lands_off_course_is_searched_again_from_where_it_landed(monkeypatch):
    def drive(push_m: float):
        """The doorway run, the first searched action landing `push_m` to the side (actuation noise)."""
        gt = walled_room()
        occupied, controller = gt == OCCUPIED, Controller(SPEC, ControllerConfig())
        robot = Robot(ClearanceField(gt, SPEC), RobotConfig(), pose=(1.7, 1.45, np.deg2rad(3.0)))
        controller.notice_motion(robot.pose, occupied)
        pushed, bumps_after = False, 0
        for _ in range(250):
            out = controller.act(occupied, robot.pose, np.array([4.0, 2.0]))
            if out.reached:
                break
            collided = robot.step(out.action).collided
            if pushed:
                bumps_after += int(collided)
            elif controller.threads:
                robot.reset(robot.pose + np.array([0.0, push_m, 0.0]))
                pushed = True
            controller.notice_motion(robot.pose, occupied)
        return robot.pose, bumps_after, controller

    pose, bumps, controller = drive(0.08)
    assert controller.rethreads >= 1 and bumps == 0 and pose[0] > 3.0  # searched anew: through, no bump
    monkeypatch.setattr(controller_module, "OFF_COURSE_M", np.inf)  # the old moves, driven as searched
    _, open_loop_bumps, _ = drive(0.08)
    assert open_loop_bumps >= 1
