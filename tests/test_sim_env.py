import gymnasium as gym
import numpy as np
import pytest

from upen_pipeline import register_envs
from upen_pipeline.actions import Action
from upen_pipeline.config import Config, MappingConfig
from upen_pipeline.geometry import between
from upen_pipeline.sim.env import UpenEnv
from upen_pipeline.sim.episodes import ExploreEpisode, PointNavEpisode
from upen_pipeline.sim.scene import Scene

SMALL = {"width": 32, "height": 32}


def room_scene(w=6.0, d=4.0, t=0.1, h=2.5):
    floor = [0.0, 0.0, -0.05, w, d, 0.0]
    rects = [(-t, -t, w + t, 0), (-t, d, w + t, d + t), (-t, 0, 0, d), (w, 0, w + t, d)]
    walls = [[x0, y0, 0.0, x1, y1, h] for x0, y0, x1, y1 in rects]
    boxes = [floor] + walls + [[-t, -t, h, w + t, d + t, h + 0.1]]
    return Scene("room", np.array(boxes), ["floor"] + ["wall"] * 4 + ["ceiling"], np.array([floor]), h)


SCENES = {"room": room_scene()}
NAV = PointNavEpisode("0", "room", (1.0, 1.0, np.pi / 2), (1.0, 3.0), 2.0, 2.0, 1.0, "easy")
EXPLORE = ExploreEpisode("1", "room", (3.0, 2.0, 0.0))


def make(task="pointnav", max_steps=None, **noise):
    cfg = Config(sensor=SMALL, noise=noise)
    return UpenEnv(cfg, task=task, max_steps=max_steps, scenes=SCENES)


def test_reset_and_step_shapes():
    env = make()
    obs, info = env.reset(seed=0, options={"episode": NAV})
    assert set(obs) == {"depth", "odometry", "pointgoal", "gps", "compass"} and info == {"collided": False}
    assert obs["depth"].shape == (32, 32, 1) and obs["depth"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert not obs["odometry"].any()
    # facing +y from (1, 1): the goal (1, 3) is 2 m straight ahead in the start frame
    np.testing.assert_allclose(obs["pointgoal"], [2.0, 0.0], atol=1e-6)
    assert 0.0 < obs["depth"][16, 16, 0] <= 3.0 + 1e-3  # the far wall is 3 m ahead
    obs, reward, terminated, truncated, info = env.step(Action.MOVE_FORWARD)
    assert env.observation_space.contains(obs) and set(info) == {"collided"}
    np.testing.assert_allclose(obs["odometry"], [0.25, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(obs["pointgoal"], [2.0, 0.0], atol=1e-6)  # constant, given at reset
    assert reward == pytest.approx(0.25 - 0.01, abs=0.02) and not (terminated or truncated)


def test_true_pose_is_only_in_ground_truth():
    # The same room shifted by (10, 5) m: identical observations, different true poses.
    shifted = room_scene()
    shifted.boxes = shifted.boxes + [10.0, 5.0, 0.0, 10.0, 5.0, 0.0]
    shifted.floor_boxes = shifted.floor_boxes + [10.0, 5.0, 0.0, 10.0, 5.0, 0.0]
    shifted.name = "shifted"
    runs = []
    for scene, start in ((SCENES["room"], (3.0, 2.0, 0.0)), (shifted, (13.0, 7.0, 0.0))):
        config = Config(sensor=SMALL, noise={"odometry": True})
        env = UpenEnv(config, task="explore", scenes={scene.name: scene})
        obs, _ = env.reset(seed=0, options={"episode": ExploreEpisode("1", scene.name, start)})
        out = [obs] + [env.step(a)[0] for a in (1, 1, 2, 1)]
        runs.append((out, env.ground_truth()))
    (a, truth_a), (b, truth_b) = runs
    assert all(set(o) == {"depth", "odometry", "gps", "compass"} for o in a)
    for oa, ob in zip(a, b, strict=True):
        np.testing.assert_allclose(oa["depth"], ob["depth"], atol=1e-4)
        np.testing.assert_array_equal(oa["odometry"], ob["odometry"])
        np.testing.assert_allclose(oa["gps"], ob["gps"], atol=1e-5)  # the start frame, not the world
    np.testing.assert_allclose(truth_b.pose - truth_a.pose, [10.0, 5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(truth_a.pose[:2], [3.75, 2.0 + 0.0], atol=0.05)
    assert truth_a.trajectory.shape == (5, 3) and truth_a.path_length == pytest.approx(0.75)
    assert truth_a.gt_map.shape == truth_a.spec.shape and np.isnan(truth_a.geodesic_to_goal)


def test_noisy_odometry_reports_true_motion_plus_error():
    env = make("explore", odometry=True, actuation=True)
    env.reset(seed=4, options={"episode": EXPLORE})
    prev = env.ground_truth().pose
    obs, *_ = env.step(Action.MOVE_FORWARD)
    true = between(prev, env.ground_truth().pose)
    assert not np.allclose(obs["odometry"], true, atol=1e-6)
    np.testing.assert_allclose(obs["odometry"], true, atol=0.02)  # ANS errors are millimetres
    assert not np.allclose(true, [0.25, 0.0, 0.0], atol=1e-3)  # actuation noise moved it off the command


def test_same_seed_same_observations():
    actions = [1, 1, 2, 1, 3, 1, 1, 2, 2, 1]

    def rollout(seed):
        cfg = Config(sensor={**SMALL, "depth_noise": True}, noise={"odometry": True, "actuation": True})
        env = UpenEnv(cfg, task="pointnav", scenes=SCENES)
        obs, _ = env.reset(seed=seed, options={"episode": NAV})
        out = [obs]
        out += [env.step(a)[0] for a in actions]
        return out, env.ground_truth().pose

    (a, pa), (b, pb), (c, pc) = rollout(3), rollout(3), rollout(4)
    for oa, ob in zip(a, b, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    np.testing.assert_array_equal(pa, pb)
    assert not np.array_equal(pa, pc)
    assert not np.array_equal(a[0]["depth"], c[0]["depth"])  # depth noise follows the seed too
    env = UpenEnv(Config(sensor={**SMALL, "depth_noise": True}), task="pointnav", scenes=SCENES)
    first = env.reset(seed=5, options={"episode": NAV})[0]["depth"]
    env.step(Action.MOVE_FORWARD)
    again = env.reset(seed=5, options={"episode": NAV})[0]["depth"]
    np.testing.assert_array_equal(again, first)  # cached renderer


def test_episode_end_stop_budget_and_collisions():
    env = make(max_steps=5)
    env.reset(seed=0, options={"episode": NAV})
    _, _, terminated, truncated, _ = env.step(Action.STOP)
    assert terminated and not truncated
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(Action.MOVE_FORWARD)
    env.reset(seed=0, options={"episode": NAV})
    results = [env.step(Action.MOVE_FORWARD) for _ in range(5)]
    assert [r[3] for r in results] == [False] * 4 + [True]
    env = make(max_steps=20)
    env.reset(seed=0, options={"episode": NAV})
    collided = [env.step(Action.MOVE_FORWARD)[4]["collided"] for _ in range(13)]
    assert collided[-1] and not collided[0]  # 3 m to the wall face at y = 4, less the radius
    assert env.ground_truth().collisions >= 1


def test_stop_at_the_goal_is_rewarded():
    env = make()
    env.reset(seed=0, options={"episode": NAV})
    for _ in range(8):
        env.step(Action.MOVE_FORWARD)
    assert env.ground_truth().geodesic_to_goal <= 0.2
    _, reward, terminated, _, _ = env.step(Action.STOP)
    assert terminated and reward > 2.0


def test_bad_inputs():
    with pytest.raises(ValueError, match="unknown task"):
        UpenEnv(Config(), task="fly")
    env = make()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(1)
    wall_goal = PointNavEpisode("9", "room", (1.0, 1.0, 0.0), (6.05, 1.0), 5.0, 5.0, 1.0, "easy")
    with pytest.raises(ValueError, match="episode 9 .*off the floor|episode 9 .*inside a wall"):
        env.reset(seed=0, options={"episode": wall_goal})
    env.reset(seed=0, options={"episode": NAV})
    with pytest.raises(ValueError, match="action must be one of"):
        env.step(9)


def test_registered_ids_and_scene_cache():
    register_envs()  # a second registration is a no-op
    assert "UPEN/Explore-v0" in gym.registry and "UPEN/PointNav-v0" in gym.registry
    env = gym.make("UPEN/Explore-v0", config=Config(sensor=SMALL), scenes=SCENES)
    obs, _ = env.reset(seed=1, options={"episode": EXPLORE})
    assert set(obs) == {"depth", "odometry", "gps", "compass"}
    inner = env.unwrapped
    renderer = inner._renderer
    env.reset(seed=2, options={"episode": EXPLORE})
    assert inner._renderer is renderer  # same scene: cached
    env.close()


def test_auto_map_side_is_twice_the_building_diagonal_plus_the_crop_in_blocks_of_32():
    auto = MappingConfig()
    assert auto.global_shape == "auto"
    assert auto.shape_for(10.0) == (576, 576)  # 400 + 160 = 560 cells -> 576
    assert auto.shape_for(0.0) == (160, 160)  # never below the crop
    assert auto.shape_for(None) == (768, 768)  # no building known: the paper's map
    assert MappingConfig(crop_shape=(200, 100)).shape_for(0.0) == (224, 224)
    assert MappingConfig(global_shape=(320, 256)).shape_for(100.0) == (320, 256)
    with pytest.raises(ValueError, match="must be 'auto' or \\[H, W\\] cells"):
        MappingConfig(global_shape="big")


def test_the_agents_map_follows_the_building_and_bounds_the_positions():
    env = make()
    assert env.map_shape is None
    obs, _ = env.reset(seed=0, options={"episode": NAV})
    # 6.2 x 4.2 m of boxes: diagonal 7.49 m -> 2 * 7.49 / 0.05 + 160 = 459.6 -> 480 cells of 5 cm.
    assert env.map_shape == (480, 480)
    assert env.observation_space["gps"].high.tolist() == pytest.approx([24.0, 24.0])
    assert env.observation_space["pointgoal"].high.tolist() == pytest.approx([24.0, 24.0])
    assert env.observation_space.contains(obs)
    fixed = UpenEnv(Config(sensor=SMALL, mapping={"global_shape": [320, 320]}), "pointnav", scenes=SCENES)
    fixed.reset(seed=0, options={"episode": NAV})
    assert fixed.map_shape == (320, 320)


def test_an_explicit_map_too_small_for_the_building_is_one_error_naming_the_setting():
    cfg = Config(sensor=SMALL, mapping={"global_shape": [100, 100], "crop_shape": [80, 80]})
    env = UpenEnv(cfg, "pointnav", scenes=SCENES)
    # From (1, 1) the farthest corner of the boxes, (6.1, 4.1), lies 5.97 m away: beyond the 5 m map.
    with pytest.raises(ValueError, match=r"^mapping.global_shape \[100, 100\] \(5.0 m\) cannot hold scene "
                                         r"'room': its farthest corner lies 6.0 m from the start"):
        env.reset(seed=0, options={"episode": NAV})


def test_a_map_too_large_for_memory_is_refused_before_it_is_allocated():
    cfg = Config(sensor=SMALL, mapping={"global_shape": [40000, 40000]})
    env = UpenEnv(cfg, "explore", scenes=SCENES)
    with pytest.raises(ValueError, match=r"scene 'room': GT grids for 6 x 4 m and a 40000 x 40000 "
                                         r"agent's map \(mapping.global_shape\) would need an estimated "
                                         r"143\.1 GiB, more than scene.max_memory_gb = 8"):
        env.reset(seed=0, options={"episode": EXPLORE})
