"""The simulated robot: discrete actions, true pose, optional actuation noise, collisions without sliding.

A move is executed along the straight segment from the current position to the (possibly noisy)
target in substeps of `RobotConfig.collision_substep`; the robot stops at the last substep whose
clearance is at least its radius (habitat's ALLOW_SLIDING = False), then takes the heading change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from upen_pipeline.actions import Action
from upen_pipeline.config import RobotConfig
from upen_pipeline.geometry import between, compose
from upen_pipeline.sim.geodesic import ClearanceField
from upen_pipeline.sim.noise import ActuationNoise


@dataclass(frozen=True)
class StepResult:
    """pose: true pose after the step; commanded / true_delta: agent-frame (dx, dy, dyaw) motions."""

    pose: np.ndarray
    commanded: np.ndarray
    true_delta: np.ndarray
    collided: bool


class Robot:
    """A disc of `config.radius` moving over a `ClearanceField`."""

    def __init__(
        self,
        clearance: ClearanceField,
        config: RobotConfig | None = None,
        actuation: ActuationNoise | None = None,
        pose=(0.0, 0.0, 0.0),
    ):
        self.clearance = clearance
        self.config = config or RobotConfig()
        self.actuation = actuation
        self.reset(pose)

    @property
    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def is_free(self, xy) -> np.ndarray:
        """Whether a robot centred at each point (..., 2) touches no obstacle."""
        return self.clearance(xy) >= self.config.radius

    def reset(self, pose) -> None:
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"robot pose must be finite (x, y, yaw), got {pose.tolist()}")
        if not self.is_free(pose[:2]):
            raise ValueError(f"robot pose ({pose[0]:.3f}, {pose[1]:.3f}) collides with the scene")
        self._pose = compose(pose, (0.0, 0.0, 0.0))  # wraps the yaw

    def commanded_delta(self, action: int) -> np.ndarray:
        action = Action(int(action))
        turn = np.deg2rad(self.config.turn_deg)
        return {
            Action.STOP: np.zeros(3),
            Action.MOVE_FORWARD: np.array([self.config.forward_step, 0.0, 0.0]),
            Action.TURN_LEFT: np.array([0.0, 0.0, turn]),
            Action.TURN_RIGHT: np.array([0.0, 0.0, -turn]),
        }[action]

    def step(self, action: int) -> StepResult:
        commanded = self.commanded_delta(action)
        if self.actuation is not None and Action(int(action)) != Action.STOP:
            wanted = self.actuation.noisy_delta(commanded[0], commanded[2])
        else:
            wanted = commanded
        start = self._pose
        target = compose(start, (wanted[0], wanted[1], 0.0))[:2]
        reached, collided = self._sweep(start[:2], target)
        new_pose = np.array([reached[0], reached[1], start[2]])
        new_pose = compose(new_pose, (0.0, 0.0, wanted[2]))  # heading changes even when blocked, as habitat
        self._pose = new_pose
        return StepResult(new_pose.copy(), commanded, between(start, new_pose), collided)

    def _sweep(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
        """Last collision-free substep on the segment a -> b, and whether the segment was cut short."""
        length = float(np.linalg.norm(b - a))
        if length == 0.0:
            return a, False
        n = int(np.ceil(length / self.config.collision_substep))
        points = a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a)
        blocked = np.flatnonzero(~self.is_free(points))
        if len(blocked) == 0:
            return b, False
        k = blocked[0]
        return (points[k - 1] if k > 0 else a), True
