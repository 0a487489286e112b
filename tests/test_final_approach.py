"""The final approach: with an estimated pose the agent first drives to within 0.05 m of the goal (by
the estimate), since the estimate's error adds to where it stops; with exact poses nothing changes."""

import numpy as np
import pytest

from upen_pipeline.actions import Action
from upen_pipeline.agent import Agent
from upen_pipeline.config import load_config
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.navigator import stop_within

SPEC = GridSpec((0.0, 0.0), 0.05, (60, 60))  # 3 x 3 m


def drive(controller, occupied, pose, goal, within):
    """Exact moves of the approach from `pose`: the final pose and the forward moves' sweeps."""
    pose, sweeps = np.array(pose, dtype=float), []
    while (action := controller.approach(occupied, pose, goal, within)) is not None:
        if action == Action.MOVE_FORWARD:
            start = pose[:2].copy()
            pose[:2] += 0.25 * np.array([np.cos(pose[2]), np.sin(pose[2])])
            sweeps.append(start + np.linspace(0, 1, 26)[:, None] * (pose[:2] - start))
        else:
            pose[2] += np.deg2rad(10.0) * (1 if action == Action.TURN_LEFT else -1)
        if not controller.approaching:
            break
    return pose, sweeps


@pytest.mark.parametrize("bearing", [0.0, 1.0, 2.5, -2.0])
def test_the_approach_ends_within_reach_of_the_goal_and_clear_of_the_wall(bearing):
    occupied = np.zeros(SPEC.shape, bool)
    occupied[:, 40:] = True  # a wall 0.5 m east of the goal
    goal = np.array([1.5, 1.5])
    start = goal + 0.14 * np.array([np.cos(bearing), np.sin(bearing)])
    controller = Controller(SPEC, ControllerConfig())
    end, sweeps = drive(controller, occupied, (*start, 0.3), goal, 0.05)
    assert np.hypot(*(end[:2] - goal)) <= 0.05 and controller.approaches == 1
    assert len(sweeps) <= 2 and all(s[:, 0].max() <= 2.0 - 0.18 + 1e-9 for s in sweeps)


def test_stop_distance_follows_the_localisation():
    assert stop_within(load_config(overrides=["slam.mode=gt"])) == pytest.approx(0.15)
    assert stop_within(load_config(overrides=["slam.mode=slam"])) == pytest.approx(0.05)
    assert stop_within(load_config(overrides=["slam.mode=slam", "policy.stop_within=0.1"])) == 0.1
    with pytest.raises(ValueError, match="policy.stop_within"):
        load_config(overrides=["policy.stop_within=-1"])


def test_with_an_estimated_pose_the_agent_stops_nearer_the_goal(two_rooms):
    def run(mode):
        cfg = two_rooms.config("pointnav", "policy.method=direct", "eval.steps=200", f"slam.mode={mode}")
        env = two_rooms.env(cfg, "pointnav")
        episode = two_rooms.pointnav_episode(env)
        return run_episode(cfg, "pointnav", episode, env=env, agent=Agent(cfg, "pointnav"))

    exact, estimated = run("gt"), run("odometry")  # noise-free odometry: the estimate is the truth
    assert exact["success"] == estimated["success"] == 1.0
    assert exact["final_approaches"] == 0 and estimated["final_approaches"] >= 1
    assert estimated["distance_to_goal"] <= 0.05 + 0.01 < exact["distance_to_goal"]
