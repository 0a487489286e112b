"""Where the agent thinks it is, in its map frame (the episode's start pose is the origin).

`gt`: the true pose (the noise-free setting, or an oracle); `odometry`: dead reckoning of the
reported motion (the paper's noisy setting, done with correct agent-frame composition); `slam`:
ICP between depth frames plus a GTSAM pose graph (slam/).
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.config import Config
from upen_pipeline.geometry import compose


class GroundTruthPose:
    name = "gt"

    def reset(self) -> np.ndarray:
        self.pose = np.zeros(3)
        return self.pose

    def update(self, odometry, depth, action, gt_pose) -> np.ndarray:
        if gt_pose is None:
            raise ValueError("slam.mode 'gt' needs the true pose from the environment each step")
        self.pose = np.asarray(gt_pose, dtype=float)
        return self.pose


class DeadReckoning:
    name = "odometry"

    def reset(self) -> np.ndarray:
        self.pose = np.zeros(3)
        return self.pose

    def update(self, odometry, depth, action, gt_pose) -> np.ndarray:
        self.pose = compose(self.pose, odometry)
        return self.pose


class SlamPose:
    """The slam/ front end; also reports loop closures so the maps can be re-anchored."""

    name = "slam"

    def __init__(self, config: Config):
        from slam import SlamFrontend, frontend_config

        self.frontend = SlamFrontend(frontend_config(config))
        self.last = None

    def reset(self) -> np.ndarray:
        self.frontend.reset(np.zeros(3))
        self.pose = np.zeros(3)
        return self.pose

    def update(self, odometry, depth, action, gt_pose) -> np.ndarray:
        self.last = self.frontend.step(np.asarray(odometry, dtype=float), depth, action)
        self.pose = np.asarray(self.last.pose, dtype=float)
        return self.pose


def get_localization(config: Config):
    mode = config.slam.mode
    if mode == "gt":
        return GroundTruthPose()
    if mode == "odometry":
        return DeadReckoning()
    return SlamPose(config)
