"""Gymnasium conventions: registration on `import upen_pipeline`, env_checker without a warning,
finite bounds, the render modes, and habitat's GPS + compass driving the `gt` localization."""

import subprocess
import sys
import tomllib
import warnings
from importlib import import_module
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import upen_pipeline
from upen_pipeline.actions import Action
from upen_pipeline.agent import Agent
from upen_pipeline.config import Config, load_config
from upen_pipeline.geometry import between
from upen_pipeline.localization import GroundTruthPose
from upen_pipeline.sim.env import UpenEnv, odometry_bound
from upen_pipeline.sim.episodes import PointNavEpisode

SMALL = ["sensor.width=32", "sensor.height=32"]
IDS = {"explore": "UPEN/Explore-v0", "pointnav": "UPEN/PointNav-v0"}


def make(two_rooms, task, *extra, **kwargs):
    """A registered env on the two-rooms scene (too small for `pointnav-hard` episodes)."""
    episode_set = "eval.episode_set=" + ("explore" if task == "explore" else "pointnav")
    cfg = two_rooms.config(task, *SMALL, episode_set, *extra)
    return gym.make(IDS[task], config=cfg, scenes=two_rooms.scenes, **kwargs)


def test_import_registers_the_ids_without_loading_torch_or_open3d():
    code = ("import sys, gymnasium, upen_pipeline; "
            "print(sorted(i for i in gymnasium.registry if i.startswith('UPEN/'))); "
            "print([m for m in ('torch', 'open3d', 'upen_pipeline.sim.env') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.splitlines() == ["['UPEN/Explore-v0', 'UPEN/PointNav-v0']", "[]"]
    for env_id in IDS.values():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == Config().eval.steps == 500
        assert spec.entry_point == "upen_pipeline.sim.env:UpenEnv"


def test_the_plugin_entry_point_names_the_registration_function():
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    (value,) = pyproject["project"]["entry-points"]["gymnasium.envs"].values()
    module, name = value.split(":")
    register = getattr(import_module(module), name)
    assert register is upen_pipeline.register_envs
    register()  # a second registration changes nothing (and warns about nothing)
    assert gym.spec(IDS["explore"]).kwargs == {"task": "explore"}


@pytest.mark.parametrize("task", ["explore", "pointnav"])
def test_env_checker_passes_without_a_warning(two_rooms, task):
    env = make(two_rooms, task, "noise.actuation=true", "noise.odometry=true")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_time_limit_from_the_registration(two_rooms):
    env = make(two_rooms, "explore", max_episode_steps=3)
    env.reset(seed=0, options={"episode": two_rooms.explore_episode()})
    truncated = [env.step(Action.TURN_LEFT)[3] for _ in range(3)]
    assert truncated == [False, False, True]


def test_observation_bounds_are_finite_and_physical(two_rooms):
    cfg = two_rooms.config("pointnav", *SMALL, "noise.actuation=true", "noise.odometry=true")
    space = UpenEnv(cfg, "pointnav").observation_space
    for key, box in space.spaces.items():
        assert np.isfinite(box.low).all() and np.isfinite(box.high).all(), key
    assert space["depth"].high.max() == pytest.approx(cfg.sensor.max_depth)
    reach = cfg.mapping.global_shape[0] * cfg.mapping.resolution  # 320 cells of 5 cm
    assert space["pointgoal"].high.tolist() == space["gps"].high.tolist() == pytest.approx([reach, reach])
    assert space["compass"].high[0] == pytest.approx(np.pi)
    # One forward step is 0.25 m: the bound holds it and its noise, with margin, but not ten steps.
    noisy, clean = odometry_bound(cfg), odometry_bound(Config())
    assert 0.25 < clean[0] < noisy[0] < 2.5 and np.deg2rad(10) < clean[2] < noisy[2] < np.pi
    np.testing.assert_allclose(space["odometry"].high, noisy, rtol=1e-6)


def test_a_goal_beyond_the_agents_map_is_refused(two_rooms):
    cfg = two_rooms.config("pointnav", *SMALL, "mapping.global_shape=[128,128]", "mapping.crop_shape=[80,80]")
    env = UpenEnv(cfg, "pointnav", scenes=two_rooms.scenes)
    # Straight through the door, 7.4 m along x, more than the 128 x 5 cm = 6.4 m map.
    far = PointNavEpisode("far", "two-rooms", (0.3, 2.5, 0.0), (7.7, 2.5), 7.4, 7.4, 1.0, "easy")
    with pytest.raises(ValueError, match="episode far: the goal lies 7.4 m .* the agent's map side 6.4 m"):
        env.reset(seed=0, options={"episode": far})


def test_render_modes(two_rooms):
    assert UpenEnv.metadata["render_modes"] == ["rgb_array", "depth_array"]
    assert UpenEnv.metadata["render_fps"] > 0
    with pytest.raises(ValueError, match="unknown render_mode 'human'"):
        UpenEnv(Config(), render_mode="human")
    env = make(two_rooms, "pointnav", render_mode="depth_array")
    obs, _ = env.reset(seed=0)
    depth = env.render()
    assert depth.shape == (32, 32) and depth.dtype == np.float32
    np.testing.assert_array_equal(depth, obs["depth"][..., 0])

    env = make(two_rooms, "pointnav", render_mode="rgb_array")
    episode = two_rooms.pointnav_episode(env.unwrapped)  # (1.5, 2.5, 0) -> (6.5, 1.5)
    env.reset(seed=0, options={"episode": episode})
    for _ in range(4):
        env.step(Action.MOVE_FORWARD)
    image = env.render()
    truth = env.unwrapped.ground_truth()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    scale = image.shape[0] // truth.gt_map.shape[0]
    assert image.shape[:2] == (truth.gt_map.shape[0] * scale, truth.gt_map.shape[1] * scale) and scale >= 1

    def pixel(xy):  # +y up: row 0 is the top of the map
        r, c = (truth.spec.world_to_continuous(xy) * scale).astype(int)
        return tuple(image[image.shape[0] - 1 - r, c])

    assert pixel([2.5, 2.5]) == (214, 39, 40)  # the robot, 1 m ahead of its start
    assert pixel([1.75, 2.5]) == (31, 119, 180)  # its trajectory
    assert pixel([6.5, 1.5]) == (44, 160, 44)  # the goal
    assert pixel([4.0, 1.0]) == (48, 48, 48) and pixel([2.0, 1.0]) == (255, 255, 255)  # the partition; floor


def test_gps_and_compass_are_the_pose_in_the_start_frame(two_rooms):
    env = make(two_rooms, "explore", "noise.actuation=true", "noise.odometry=true")
    obs, _ = env.reset(seed=3, options={"episode": two_rooms.explore_episode()})
    np.testing.assert_array_equal(obs["gps"], [0.0, 0.0])
    np.testing.assert_array_equal(obs["compass"], [0.0])
    for a in (1, 2, 2, 1, 3, 1):
        obs, *_ = env.step(a)
    truth = env.unwrapped.ground_truth()
    rel = between(truth.start_pose, truth.pose)
    assert obs["gps"].dtype == obs["compass"].dtype == np.float32
    np.testing.assert_allclose(obs["gps"], rel[:2], atol=1e-6)
    np.testing.assert_allclose(obs["compass"], [rel[2]], atol=1e-6)
    off = make(two_rooms, "explore", "sensor.pose_observation=false")
    assert set(off.reset(seed=0)[0]) == {"depth", "odometry"} and "gps" not in off.observation_space.spaces


def test_agent_localizes_from_gps_and_compass_as_from_gt_pose(two_rooms):
    """The README loop (no gt_pose) and the evaluation loop (gt_pose) take the same actions."""
    cfg = two_rooms.config("explore", "policy.method=fbe")
    runs = []
    for pass_pose in (False, True):
        env = UpenEnv(cfg, "explore", scenes=two_rooms.scenes)
        agent = Agent(cfg, "explore")
        obs, _ = env.reset(seed=0, options={"episode": two_rooms.explore_episode()})
        start, actions, poses = env.ground_truth().start_pose, [], []
        for _ in range(25):
            gt = between(start, env.true_pose()) if pass_pose else None
            actions.append(agent.act(obs, gt_pose=gt))
            poses.append(agent.pose.copy())
            obs, *_ = env.step(actions[-1])
        runs.append((actions, np.array(poses)))
    (a0, p0), (a1, p1) = runs
    assert a0 == a1 and len(set(a0)) > 1
    np.testing.assert_allclose(p0, p1, atol=1e-5)  # float32 observations against float64 truth


def test_gt_localization_without_a_pose_says_what_is_missing():
    gt = GroundTruthPose()
    gt.reset()
    with pytest.raises(ValueError, match="^slam.mode 'gt' needs gt_pose or the 'gps' observation"):
        gt.update({"odometry": np.zeros(3)}, None, 1, None)
    with pytest.raises(ValueError, match="'compass' observation"):
        gt.update({"gps": np.zeros(2, np.float32)}, None, 1, None)
    with pytest.raises(ValueError, match="observation 'gps' must hold 2 number"):
        gt.update({"gps": np.zeros(3), "compass": np.zeros(1)}, None, 1, None)
    pose = gt.update({"gps": np.array([1.0, 2.0]), "compass": np.array([np.pi])}, None, 1, None)
    np.testing.assert_allclose(pose, [1.0, 2.0, np.pi])
    np.testing.assert_array_equal(gt.update({}, None, 1, [3.0, 4.0, 0.5]), [3.0, 4.0, 0.5])  # gt_pose wins


@pytest.mark.parametrize("config", ["defaults", "noisy"])
def test_env_checker_passes_on_the_shipped_settings(config):
    """The full-size sensor on a procedural scene, as `gymnasium.make` gives it (and the noisy setting)."""
    env = gym.make(IDS["pointnav"], **({} if config == "defaults" else {"config": load_config(config)}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    assert env.unwrapped.observation_space["depth"].shape == (256, 256, 1)
    env.close()
