"""The agent's observations, checked once where they enter (`Agent.act`): every later stage may trust them.

What is checked is what a sensor or a caller can get wrong in a way the pipeline would otherwise
turn into a silent error far away (a transposed depth image, metres for millimetres, a dropped key):

* `depth`: (H, W) or (H, W, 1) numbers matching `sensor.height` x `sensor.width`; returned as
  float32 (H, W, 1). NaN / inf / 0 pixels are allowed: they are invalid pixels (no return).
* `odometry` (required after the first step): three finite numbers (dx, dy, dyaw) that one action can
  produce: |dx|, |dy| <= ODOMETRY_STEPS x `robot.forward_step`, |dyaw| <= pi.
* `pointgoal` (point-goal only): two (or three) finite numbers, the goal in the start frame.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from upen_pipeline.config import Config

ODOMETRY_STEPS = 10.0  # forward steps one reported motion may span: generous for noise, tiny next to 1e6 m


def checked_observations(observations: Mapping, config: Config, task: str, first_step: bool) -> dict:
    """A copy of `observations` with `depth` as float32 (H, W, 1), or a one-line ValueError naming the
    observation and what is wrong with it."""
    if not isinstance(observations, Mapping):
        raise ValueError(f"observations must be a mapping of name -> array, got "
                         f"{type(observations).__name__}")
    out = dict(observations)
    out["depth"] = _checked_depth(_require(observations, "depth"), config)
    if "odometry" in observations or not first_step:
        out["odometry"] = _checked_odometry(_require(observations, "odometry"), config)
    if task == "pointnav":
        out["pointgoal"] = _checked_pointgoal(_require(observations, "pointgoal"))
    return out


def _require(observations: Mapping, name: str):
    if name not in observations or observations[name] is None:
        raise ValueError(f"observation '{name}' is missing")
    return observations[name]


def _numbers(value, name: str) -> np.ndarray:
    array = np.asarray(value)
    if not (np.issubdtype(array.dtype, np.number) and not np.issubdtype(array.dtype, np.complexfloating)):
        raise ValueError(f"observation '{name}' must hold real numbers, got dtype {array.dtype}")
    return array


def _checked_depth(value, config: Config) -> np.ndarray:
    depth = _numbers(value, "depth")
    expected = (config.sensor.height, config.sensor.width)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.shape != expected:
        raise ValueError(f"observation 'depth' must be (H, W) or (H, W, 1) with (H, W) = {expected} "
                         f"(sensor.height, sensor.width), got shape {np.shape(value)}")
    return depth.astype(np.float32, copy=False)[..., None]


def _checked_odometry(value, config: Config) -> np.ndarray:
    odometry = _numbers(value, "odometry").astype(float).reshape(-1)
    if odometry.shape != (3,):
        raise ValueError(f"observation 'odometry' must be three numbers (dx, dy, dyaw), got shape "
                         f"{np.shape(value)}")
    if not np.isfinite(odometry).all():
        raise ValueError(f"observation 'odometry' must be finite, got {odometry.tolist()}")
    reach = ODOMETRY_STEPS * config.robot.forward_step
    dx, dy, dyaw = odometry
    if max(abs(dx), abs(dy)) > reach or abs(dyaw) > np.pi:
        raise ValueError(f"observation 'odometry' ({dx:.4g} m, {dy:.4g} m, {dyaw:.4g} rad) is not one "
                         f"action's motion (|dx|, |dy| <= {reach:g} m, |dyaw| <= pi)")
    return odometry


def _checked_pointgoal(value) -> np.ndarray:
    goal = _numbers(value, "pointgoal").astype(float)
    if goal.ndim != 1 or goal.size not in (2, 3):
        raise ValueError(f"observation 'pointgoal' must be the goal (x, y) in the start frame (two or three "
                         f"numbers), got shape {goal.shape}")
    if not np.isfinite(goal).all():
        raise ValueError(f"observation 'pointgoal' must be finite, got {goal.tolist()}")
    return goal
