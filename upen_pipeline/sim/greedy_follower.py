"""The solvability check of episode generation: can a greedy follower of the geodesic field, with the
real robot's actions and collisions, reach the goal? (habitat's and the authors' generator reject an
episode it cannot solve.)"""

from __future__ import annotations

import math

import numpy as np

from upen_pipeline.actions import Action
from upen_pipeline.config import Config
from upen_pipeline.geometry import wrap_angle
from upen_pipeline.sim.geodesic import SceneGeometry
from upen_pipeline.sim.robot import Robot


def greedy_follower(
    geometry: SceneGeometry,
    start_pose,
    goal_xy,
    config: Config | None = None,
    max_steps: int = 500,
    stop_radius: float = 0.15,
    lookahead: float = 0.5,
) -> list[Action] | None:
    """Noise-free discrete actions that take the robot from `start_pose` to `goal_xy`, ending in STOP.

    Each step aims at the cell within `lookahead` m, reachable in a straight collision-free line, that
    is geodesically closest to the goal; it turns while more than 0.55 turn off that bearing (more than
    half a turn, so it cannot flip-flop), else moves forward, and STOPs within `stop_radius` m
    (geodesic). None when it fails (step budget, or blocked three times in a row).
    """
    config = config or Config()
    nav, spec = geometry.navigable, geometry.spec
    robot = Robot(geometry.clearance, config.robot, pose=start_pose)
    field = nav.distance_field(goal_xy)
    turn_threshold = 0.55 * np.deg2rad(config.robot.turn_deg)
    k = int(np.ceil(lookahead / spec.resolution))
    offsets = np.stack(np.mgrid[-k : k + 1, -k : k + 1], axis=-1).reshape(-1, 2)
    offsets = offsets[np.linalg.norm(offsets, axis=-1) * spec.resolution <= lookahead]
    goal = np.asarray(goal_xy, dtype=float)
    actions: list[Action] = []
    blocked = 0
    for _ in range(max_steps):
        pose = robot.pose
        if nav.distance_from_field(field, pose[:2]) <= stop_radius:
            actions.append(Action.STOP)
            return actions
        target = _pursuit_target(robot, field, spec, pose, offsets, goal)
        if target is None:
            return None
        error = wrap_angle(math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])
        if error > turn_threshold:
            action = Action.TURN_LEFT
        elif error < -turn_threshold:
            action = Action.TURN_RIGHT
        else:
            action = Action.MOVE_FORWARD
        result = robot.step(action)
        actions.append(action)
        blocked = blocked + 1 if result.collided and np.linalg.norm(result.true_delta[:2]) < 0.01 else 0
        if blocked >= 3:
            return None
    return None


def _pursuit_target(robot: Robot, field, spec, pose, offsets, goal, margins=(0.1, 0.05, 0.0)):
    """The lowest-field cell of the lookahead disc that a straight move reaches (the goal if in sight).

    Cells and segments with `margin` m of spare clearance are preferred, trying each margin in turn,
    so the pursuit point stays off walls and door jambs that a 10-degree heading error would hit.
    """
    reach = np.abs(offsets).max() * spec.resolution
    near = np.linalg.norm(goal - pose[:2]) <= reach
    if near and robot.is_free(_segment(pose[:2], goal, spec.resolution / 2)).all():
        return goal
    cells = spec.world_to_cell(pose[:2]) + offsets
    cells = cells[spec.contains(cells)]
    values = field[cells[:, 0], cells[:, 1]]
    order = [i for i in np.argsort(values, kind="stable") if np.isfinite(values[i])]
    centres = spec.cell_to_world(cells[order]) if order else np.zeros((0, 2))
    if len(centres) == 0:
        return None
    spare = robot.clearance(centres) - robot.config.radius
    for margin in margins:
        for centre in centres[spare >= margin][:50]:
            seg = _segment(pose[:2], centre, spec.resolution / 2)
            if (robot.clearance(seg[1:]) - robot.config.radius >= margin).all():
                return centre
    return None


def _segment(a, b, step: float) -> np.ndarray:
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
    return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)
