"""The pinhole depth camera: intrinsics and mounting, shared by the renderer, projection and SLAM.

Camera axes follow OpenCV (x right, y down, z forward); the camera sits `height` metres above the
floor at the robot's (x, y), looking along its heading with no pitch. Rays pass through pixel
centres (u + 0.5, v + 0.5) and depth is z-depth in metres, 0 meaning no return.
"""

from __future__ import annotations

import numpy as np

# Robot frame (x forward, y left, z up) <- camera frame (x right, y down, z forward).
R_ROBOT_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def intrinsics(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """3x3 K with square pixels: fx = fy = (W/2) / tan(hfov/2), principal point at the image centre."""
    f = (width / 2.0) / np.tan(np.deg2rad(hfov_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def robot_from_camera(height: float) -> np.ndarray:
    """4x4 transform of camera-frame points into the robot frame (origin on the floor under the robot)."""
    T = np.eye(4)
    T[:3, :3] = R_ROBOT_CAMERA
    T[2, 3] = height
    return T


def world_from_robot(pose) -> np.ndarray:
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


def world_from_camera(pose, height: float) -> np.ndarray:
    """Camera pose in the world for a robot at `pose` = (x, y, yaw)."""
    return world_from_robot(pose) @ robot_from_camera(height)


def nearest_floor_seen(width: int, height: int, hfov_deg: float, camera_height: float) -> float:
    """Distance (m) ahead of the robot of the nearest floor point in view (the lowest pixel row's ray):
    the floor nearer than this is never seen from where the robot stands."""
    K = intrinsics(width, height, hfov_deg)
    lowest = (height - 0.5 - K[1, 2]) / K[1, 1]  # tan of the lowest ray's angle below the axis
    return float(camera_height / lowest)
