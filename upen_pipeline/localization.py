"""Where the agent thinks it is, in its map frame (the episode's start pose is the origin).

`gt`: the true pose (the noise-free setting, or an oracle); `odometry`: dead reckoning of the
reported motion (the paper's noisy setting, done with correct agent-frame composition); `slam`:
ICP between depth frames plus a GTSAM pose graph (slam/).
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.camera import intrinsics
from upen_pipeline.config import Config
from upen_pipeline.geometry import compose


class GroundTruthPose:
    name = "gt"

    def reset(self) -> np.ndarray:
        self.pose = np.zeros(3)
        return self.pose

    def first_frame(self, depth) -> None:
        """The depth seen at the start pose (SLAM registers the next frame against it)."""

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

    def first_frame(self, depth) -> None:
        """Dead reckoning has no use for depth."""

    def update(self, odometry, depth, action, gt_pose) -> np.ndarray:
        self.pose = compose(self.pose, odometry)
        return self.pose


class SlamPose:
    """The slam/ front end; also reports loop closures so the maps can be re-anchored."""

    name = "slam"

    def __init__(self, config: Config):
        from slam import SlamFrontend

        s = config.sensor
        self.frontend = SlamFrontend(intrinsics(s.width, s.height, s.hfov_deg), slam_config(config))
        self.last = None

    def reset(self) -> np.ndarray:
        self.frontend.reset(np.zeros(3))
        self.pose, self.last = np.zeros(3), None
        return self.pose

    def first_frame(self, depth) -> None:
        self.frontend.reset(np.zeros(3), depth)

    def update(self, odometry, depth, action, gt_pose) -> np.ndarray:
        self.last = self.frontend.step(np.asarray(odometry, dtype=float), depth, action)
        self.pose = np.asarray(self.last.pose, dtype=float)
        return self.pose

    def at_keyframe(self) -> bool:
        """Whether the latest frame became a keyframe (the first frame always does)."""
        return True if self.last is None else bool(self.last.keyframe)

    def loop_closed(self) -> bool:
        return self.last is not None and bool(self.last.loop_closed)

    def trajectory(self) -> np.ndarray:
        """(N, 3) every step's pose as the pose graph now estimates it (step 0 first)."""
        return self.frontend.trajectory()


def slam_config(config: Config):
    """The slam/ library's parameters from the pipeline config (slam/ never reads our config)."""
    from dataclasses import replace

    from slam import IcpConfig, SlamConfig

    c = config.slam
    return SlamConfig(
        camera_height=config.sensor.camera_height,
        max_depth=min(6.0, config.sensor.max_depth),
        voxel=c.voxel,
        icp=replace(IcpConfig(), min_fitness=c.min_fitness),
        keyframe_distance=c.keyframe_distance,
        keyframe_angle=np.deg2rad(c.keyframe_angle_deg),
        loop_radius=c.loop_radius,
        register_to=c.register_to,
    )


def get_localization(config: Config):
    mode = config.slam.mode
    if mode == "gt":
        return GroundTruthPose()
    if mode == "odometry":
        return DeadReckoning()
    return SlamPose(config)
