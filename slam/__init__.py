"""Noisy-pose front end: depth ICP + GTSAM iSAM2 pose graph, numpy in and out (never imports upen_pipeline)."""

from slam import se2
from slam.frontend import ANS_ODOMETRY_SIGMAS, SlamConfig, SlamEstimate, SlamFrontend
from slam.icp import IcpConfig, IcpResult, depth_to_cloud, register
from slam.pose_graph import PoseGraph

__all__ = [
    "ANS_ODOMETRY_SIGMAS",
    "IcpConfig",
    "IcpResult",
    "PoseGraph",
    "SlamConfig",
    "SlamEstimate",
    "SlamFrontend",
    "depth_to_cloud",
    "register",
    "se2",
]
