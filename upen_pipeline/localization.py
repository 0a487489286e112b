"""Where the agent thinks it is, in its map frame (the episode's start pose is the origin).

`gt`: the true pose (the noise-free setting, or an oracle): the `gt_pose` the caller passes, else
habitat's GPS + compass observations; `odometry`: dead reckoning of the reported motion (the paper's
noisy setting, done with correct agent-frame composition); `slam`: ICP between depth frames plus a
GTSAM pose graph (slam/). Every `update` takes the step's observations (a mapping of arrays).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from upen_pipeline.camera import intrinsics
from upen_pipeline.config import Config
from upen_pipeline.geometry import compose, wrap_angle


def pose_from_observations(observations: Mapping) -> np.ndarray:
    """(x, y, yaw) from habitat's `gps` (x, y in the start frame) and `compass` (heading vs the start)."""
    for key, size in (("gps", 2), ("compass", 1)):
        if key not in observations:
            raise ValueError(f"slam.mode 'gt' needs gt_pose or the '{key}' observation "
                             "(sensor.pose_observation)")
        if np.size(observations[key]) != size:
            raise ValueError(f"observation '{key}' must hold {size} number(s), got shape "
                             f"{np.shape(observations[key])}")
    x, y = np.asarray(observations["gps"], dtype=float).reshape(2)
    return np.array([x, y, wrap_angle(float(np.asarray(observations["compass"]).reshape(1)[0]))])


def reported_odometry(observations: Mapping) -> np.ndarray:
    if "odometry" not in observations:
        raise ValueError("observations have no 'odometry' (the reported motion of the last action)")
    return np.asarray(observations["odometry"], dtype=float)


class GroundTruthPose:
    name = "gt"

    def reset(self) -> np.ndarray:
        self.pose = np.zeros(3)
        return self.pose

    def first_frame(self, depth) -> None:
        """The depth seen at the start pose (SLAM registers the next frame against it)."""

    def update(self, observations: Mapping, depth, action, gt_pose=None) -> np.ndarray:
        """`gt_pose` when given (the evaluation passes it), else the gps + compass observations."""
        if gt_pose is None:
            self.pose = pose_from_observations(observations)
        else:
            self.pose = np.asarray(gt_pose, dtype=float)
        return self.pose


class DeadReckoning:
    name = "odometry"

    def reset(self) -> np.ndarray:
        self.pose = np.zeros(3)
        return self.pose

    def first_frame(self, depth) -> None:
        """Dead reckoning has no use for depth."""

    def update(self, observations: Mapping, depth, action, gt_pose=None) -> np.ndarray:
        self.pose = compose(self.pose, reported_odometry(observations))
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

    def update(self, observations: Mapping, depth, action, gt_pose=None) -> np.ndarray:
        self.last = self.frontend.step(reported_odometry(observations), depth, action)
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

    from slam import FrontendConfig, IcpConfig

    c = config.slam
    return FrontendConfig(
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
