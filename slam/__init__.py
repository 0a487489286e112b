"""Noisy-pose front end: depth ICP + GTSAM iSAM2 pose graph, numpy in and out (never imports upen_pipeline).

Only `se2` is imported eagerly: the product's base layer builds on it, and must not pay for importing
Open3D and GTSAM. The rest loads on first use.
"""

from importlib import import_module

from slam import se2

_LAZY = {
    "ANS_ODOMETRY_SIGMAS": "slam.frontend",
    "FrontendConfig": "slam.frontend",
    "SlamEstimate": "slam.frontend",
    "SlamFrontend": "slam.frontend",
    "IcpConfig": "slam.icp",
    "IcpResult": "slam.icp",
    "depth_to_cloud": "slam.icp",
    "register": "slam.icp",
    "PoseGraph": "slam.pose_graph",
}

__all__ = [
    "ANS_ODOMETRY_SIGMAS",
    "FrontendConfig",
    "IcpConfig",
    "IcpResult",
    "PoseGraph",
    "SlamEstimate",
    "SlamFrontend",
    "depth_to_cloud",
    "register",
    "se2",
]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'slam' has no attribute '{name}'")
