"""The controller's field keeps room from obstacles where there is room, and still passes tight gaps."""

import numpy as np

from upen_pipeline.actions import Action
from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.traversable import (
    clearance_speed,
    free_space,
    geodesic_distance,
    obstacle_distance,
)

RES = 0.05
RADIUS = 0.18 / RES


def downhill(field: np.ndarray, start) -> list[tuple[int, int]]:
    """Cells from `start` walking the field to its minimum (8-neighbour steepest descent)."""
    path, cell = [tuple(start)], np.array(start)
    steps = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])
    while True:
        nxt = cell + steps
        best = nxt[np.argmin(field[nxt[:, 0], nxt[:, 1]])]
        if not field[best[0], best[1]] < field[cell[0], cell[1]]:
            return path
        cell = best
        path.append(tuple(cell))


def pillar_map() -> np.ndarray:
    occupied = np.zeros((80, 120), dtype=bool)
    occupied[[0, -1], :] = occupied[:, [0, -1]] = True
    occupied[34:46, 55:65] = True  # a 0.6 m pillar between start and target
    return occupied


def test_marching_with_clearance_speed_keeps_room_around_a_pillar():
    occupied = pillar_map()
    distance = obstacle_distance(occupied)
    free = free_space(occupied, RADIUS, distance=distance)
    start, target = (40, 15), (40, 105)
    plain = downhill(geodesic_distance(free, target, RES), start)
    speed = clearance_speed(distance, RADIUS, 0.15 / RES)
    careful = downhill(geodesic_distance(free, target, RES, speed), start)
    assert plain[-1] == careful[-1] == target

    def nearest(path):
        return min(distance[r, c] for r, c in path) * RES

    def length(path):
        return sum(np.hypot(*np.subtract(a, b)) for a, b in zip(path, path[1:], strict=False))

    assert nearest(plain) < 0.18 + 0.06  # the shortest path grazes the inflation boundary
    assert nearest(careful) >= 0.18 + 0.12  # the careful one keeps (nearly) the comfort margin
    assert length(careful) < 1.3 * length(plain)


def test_the_controller_still_drives_through_a_gap_it_just_fits():
    spec = GridSpec((0.0, 0.0), RES, (60, 80))
    occupied = np.zeros(spec.shape, dtype=bool)
    occupied[:, 40:42] = True
    occupied[26:35, 40:42] = False  # a 0.45 m door in a wall: 0.225 m of clearance at its centre
    controller = Controller(spec, ControllerConfig())
    pose = np.array([1.0, 1.5, 0.0])
    target = np.array([3.0, 1.5])
    out = controller.act(occupied, pose, target)
    assert out.reachable and out.action in (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT)
    assert controller.waypoint(occupied, pose, target) is not None
