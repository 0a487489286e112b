"""Feeling the way out of a wedge: which heading to try next when the map leaves the robot no way.

Among furniture the map can lack what stops the robot (low or thin parts the camera never sees this
close), and the bump marks that stand in for it are guesses a square in front of the robot. A few of
them around a robot that stands in a tight spot close every way out, although the world has one. The
controller then tries headings in turn: the forward moves that were blocked from about here are the
only sure knowledge, so each heading is tried once, the most open of the rest first.
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.geometry import wrap_angle

HEADINGS = 12  # headings tried, every 30 degrees
SAME_PLACE_M = 0.15  # a blocked move from this near counts as tried from here
SAME_HEADING_RAD = np.deg2rad(20.0)
RAY_M = 0.75  # how far ahead a heading's openness is looked at


class BlockedMoves:
    """Forward moves that did not move the robot: (step, x, y, yaw) each, kept for `lifetime` steps."""

    def __init__(self, lifetime: int):
        self.lifetime = lifetime
        self._moves: list[tuple[int, float, float, float]] = []

    def clear(self) -> None:
        self._moves = []

    def add(self, step: int, pose) -> None:
        self._moves.append((step, float(pose[0]), float(pose[1]), float(pose[2])))

    def tried(self, step: int, xy, yaw: float) -> bool:
        """Whether a forward move at `yaw` was blocked from near `xy` recently."""
        self._moves = [m for m in self._moves if step - m[0] < self.lifetime]
        return any(np.hypot(x - xy[0], y - xy[1]) < SAME_PLACE_M
                   and abs(wrap_angle(yaw - h)) < SAME_HEADING_RAD for _, x, y, h in self._moves)


def openness(clearance_m, xy, yaw: float, robot_radius: float, step_m: float) -> float:
    """How far (m, up to RAY_M) the robot can go along `yaw` on the map: until the clearance, a function
    of (k, 2) points, falls below the robot radius or below what it is where the robot stands (a move
    out of a tight spot must not go nearer to what is known to be there)."""
    distances = np.arange(step_m, RAY_M + 1e-9, step_m)
    points = np.asarray(xy, dtype=float) + distances[:, None] * [np.cos(yaw), np.sin(yaw)]
    floor = min(robot_radius, float(clearance_m(np.asarray(xy, dtype=float)[None])[0]))
    ok = clearance_m(points) >= floor - 1e-9
    return float(distances[np.argmin(ok)] - step_m) if not ok.all() else float(distances[-1])


def next_heading(pose, clearance_m, blocked: BlockedMoves, step: int, robot_radius: float,
                 step_m: float) -> float:
    """The heading to try: the most open one not tried from here (the nearest turn among equals); when
    every heading has been tried, the tries are forgotten (the map and the robot's place have moved on)."""
    headings = wrap_angle(pose[2] + np.arange(HEADINGS) * 2 * np.pi / HEADINGS)
    untried = [h for h in headings if not blocked.tried(step, pose[:2], h)]
    if not untried:
        blocked.clear()
        untried = list(headings)
    scores = [(openness(clearance_m, pose[:2], h, robot_radius, step_m), -abs(wrap_angle(h - pose[2])))
              for h in untried]
    return float(untried[max(range(len(untried)), key=lambda i: scores[i])])
