"""Is the agent getting anywhere? A sliding window over its last steps, and the places it got stuck at.

Progress is motion or new map: over the last `window` steps the agent either moved `min_motion_m`
(net, from where the window began) or its observed map grew by `min_area_m2`. A look-around turn in
place grows the map, a drive through known rooms to a far goal moves the agent; oscillating between
two goals, or pushing against what the map does not show, does neither. `max_bumps` blocked forward
moves within the window are a stall too, whatever else happened: the way the controller follows is
not there.

The navigator gives up the short-term goal of a stall; `UnreachablePlaces` is how a policy remembers
such goals so that it does not choose one again. `GoalPursuit` catches the stall the window misses:
a robot that keeps moving, and keeps being sent to the same goal, without ever getting nearer it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

UNREACHABLE_RADIUS_M = 0.5  # a goal this close to one the agent got stuck on is not chosen again


@dataclass(frozen=True)
class ProgressConfig:
    window: int  # steps; 0: never report a stall
    min_motion_m: float
    min_area_m2: float
    max_bumps: int

    @classmethod
    def from_policy(cls, policy) -> ProgressConfig:
        """The monitor `PolicyConfig` `policy` configures (its `progress_*` fields)."""
        return cls(policy.progress_window, policy.progress_min_motion_m, policy.progress_min_area_m2,
                   policy.progress_max_bumps)


class ProgressMonitor:
    """Call `update` once per step; it says when the last `window` steps made no progress."""

    def __init__(self, config: ProgressConfig):
        if config.window < 0 or config.max_bumps < 1:
            raise ValueError(f"progress monitor: need window >= 0 and max_bumps >= 1, got {config}")
        self.config = config
        self.reset()

    def reset(self) -> None:
        """A new episode: forget the window and the count of stalls."""
        self.stalls = 0
        self._restart()

    def _restart(self) -> None:
        n = self.config.window + 1  # window steps lie between the first and the last sample
        self._positions: deque = deque(maxlen=n)
        self._areas: deque = deque(maxlen=n)
        self._bumps: deque = deque(maxlen=self.config.window)

    def update(self, position_xy, covered_m2: float, bumped: bool) -> bool:
        """Record this step (the agent's position, its observed area in m^2, whether its last forward
        move was blocked); True when it completes a window without progress. A stall starts a fresh
        window, so one stuck spell is reported once per window, not at every step."""
        if self.config.window == 0:
            return False
        self._positions.append(np.asarray(position_xy, dtype=float)[:2].copy())
        self._areas.append(float(covered_m2))
        self._bumps.append(bool(bumped))
        if not (sum(self._bumps) >= self.config.max_bumps or self._no_progress()):
            return False
        self.stalls += 1
        self._restart()
        return True

    def _no_progress(self) -> bool:
        if len(self._positions) < self._positions.maxlen:
            return False  # not a whole window yet
        moved = float(np.hypot(*(self._positions[-1] - self._positions[0])))
        grew = self._areas[-1] - self._areas[0]
        return moved < self.config.min_motion_m and grew < self.config.min_area_m2


class UnreachablePlaces:
    """Goals the agent could not get to; candidate goals within `radius` of one are not allowed."""

    def __init__(self, radius: float = UNREACHABLE_RADIUS_M):
        self.radius = float(radius)
        self.points: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.points)

    def add(self, xy) -> None:
        self.points.append(np.asarray(xy, dtype=float)[:2].copy())

    def clear(self) -> None:
        self.points = []

    def allows(self, xy) -> np.ndarray:
        """(...,) bool for points (..., 2): True where farther than `radius` from every place."""
        xy = np.asarray(xy, dtype=float)
        keep = np.ones(xy.shape[:-1], dtype=bool)
        for p in self.points:
            keep &= np.hypot(xy[..., 0] - p[0], xy[..., 1] - p[1]) >= self.radius
        return keep


class GoalPursuit:
    """Is the robot getting nearer the goal its replans keep choosing? Call `chosen` at every replan.

    A goal chosen again (within `same_m` of the one pursued) counts a miss when the robot is not
    `min_approach_m` nearer it than at any replan since the goal was first chosen; `max_misses` misses
    in a row mean the goal is unreachable in practice (on an imported floor plan the controller swung
    about below a cabinet's corner for four replans, 90 steps, heading for a frontier in a strip
    narrower than the robot, and the monitor saw motion). max_misses = 0 never gives up.
    """

    def __init__(self, max_misses: int, min_approach_m: float, same_m: float = UNREACHABLE_RADIUS_M):
        self.max_misses, self.min_approach_m = int(max_misses), float(min_approach_m)
        self.same_m = float(same_m)
        self.reset()

    def reset(self) -> None:
        """A new episode: no goal pursued, none given up."""
        self.given_up = 0
        self._forget()

    def _forget(self) -> None:
        self.goal: np.ndarray | None = None
        self.nearest_m, self.misses = np.inf, 0

    def chosen(self, goal_xy, position_xy) -> bool:
        """Record that a replan chose `goal_xy` with the robot at `position_xy`; True: give it up."""
        goal = np.asarray(goal_xy, dtype=float)[:2]
        distance = float(np.hypot(*(goal - np.asarray(position_xy, dtype=float)[:2])))
        if self.goal is None or np.hypot(*(goal - self.goal)) >= self.same_m:
            self.goal, self.nearest_m, self.misses = goal.copy(), distance, 0
            return False
        if distance < self.nearest_m - self.min_approach_m:
            self.nearest_m, self.misses = distance, 0
            return False
        self.misses += 1
        if self.max_misses == 0 or self.misses < self.max_misses:
            return False
        self.given_up += 1
        self._forget()
        return True
