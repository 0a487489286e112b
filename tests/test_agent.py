"""The whole pipeline on small hand-made scenes: env -> agent -> metrics, every method."""

import numpy as np
import pytest

from upen_pipeline.agent import Agent
from upen_pipeline.config import load_config
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.mapping.predictor import Architecture, Ensemble, init_model, pack_members
from upen_pipeline.sim.env import UpenEnv
from upen_pipeline.sim.episodes import ExploreEpisode, PointNavEpisode
from upen_pipeline.sim.scene import Scene


def two_rooms(w=8.0, d=5.0, t=0.1, h=2.6):
    """Two rooms side by side joined by a 0.9 m door, with a table in the right room."""
    floor = [0.0, 0.0, -0.05, w, d, 0.0]
    rects = [(-t, -t, w + t, 0), (-t, d, w + t, d + t), (-t, 0, 0, d), (w, 0, w + t, d),
             (3.95, 0, 4.05, 2.05), (3.95, 2.95, 4.05, d)]
    boxes = [floor] + [[x0, y0, 0.0, x1, y1, h] for x0, y0, x1, y1 in rects]
    boxes += [[6.0, 3.5, 0.0, 6.8, 4.3, 0.75], [-t, -t, h, w + t, d + t, h + 0.1]]
    kinds = ["floor"] + ["wall"] * 6 + ["furniture", "ceiling"]
    return Scene("two-rooms", np.array(boxes), kinds, np.array([floor]), h, num_rooms=2)


SCENES = {"two-rooms": two_rooms()}
SMALL = ["sensor.width=64", "sensor.height=64", "mapping.global_shape=[320,320]", "eval.snapshots=[40]",
         "eval.curve_every=20"]


def config(*extra):
    return load_config("explore", SMALL + list(extra))


def untrained_ensemble(cfg, members=4):
    """A real ensemble with random weights: exercises the plumbing without the shipped file."""
    arch = Architecture(base_channels=8, downsample=2, crop_shape=tuple(cfg.mapping.crop_shape))
    return Ensemble(pack_members([init_model(arch, seed=s) for s in range(members)]), threads=1)


def explore(method, steps=60, **kwargs):
    cfg = config(f"policy.method={method}", f"eval.steps={steps}", *kwargs.get("extra", ()))
    env = UpenEnv(cfg, "explore", scenes=SCENES)
    ensemble = untrained_ensemble(cfg) if method.startswith("upen") else None
    agent = Agent(cfg, "explore", ensemble=ensemble)
    return run_episode(cfg, "explore", ExploreEpisode("0", "two-rooms", (1.5, 2.5, 0.0)), env=env, agent=agent)


@pytest.mark.parametrize("method", ["fbe", "random", "upen"])
def test_exploration_runs_end_to_end_and_observes_the_room(method):
    r = explore(method)
    assert r["steps"] == 60
    snap = r["snapshots"]["40"]
    assert snap["coverage_m2"] > 2.0 and 0 < snap["coverage_percent"] <= 100
    assert r["final_coverage_m2"] >= snap["coverage_m2"]  # coverage never shrinks
    assert r["final_map_accuracy_m2"] > 0.5 * r["final_coverage_m2"] * 0.5
    assert r["ate"] == 0.0  # noise-free, gt localization
    assert r["curve"]["step"] == [20, 40, 60]


def test_fbe_leaves_the_first_room():
    r = explore("fbe", steps=200)
    assert r["final_coverage_percent"] > 60


def test_direct_point_goal_reaches_the_other_room_and_stops():
    cfg = load_config("pointnav", SMALL + ["policy.method=direct", "eval.steps=200"])
    env = UpenEnv(cfg, "pointnav", scenes=SCENES)
    episode = pointnav_episode(env)
    r = run_episode(cfg, "pointnav", episode, env=env, agent=Agent(cfg, "pointnav"))
    assert r["called_stop"] and r["success"] == 1.0
    assert r["distance_to_goal"] <= 0.2
    assert 0.5 < r["spl"] <= 1.0


def test_noisy_odometry_with_dead_reckoning_drifts_but_runs():
    r = explore("fbe", steps=60, extra=["noise.actuation=true", "noise.odometry=true", "noise.noise_level=5",
                                         "slam.mode=odometry"])
    assert r["ate"] > 0.0


def test_methods_must_fit_the_task():
    with pytest.raises(ValueError, match="point-goal method"):
        Agent(config("policy.method=direct"), "explore")
    with pytest.raises(ValueError, match="exploration method"):
        Agent(load_config("pointnav", SMALL + ["policy.method=fbe"]), "pointnav")


def pointnav_episode(env, start=(1.5, 2.5, 0.0), goal=(6.5, 1.5)):
    env.reset(options={"scene": "two-rooms"})
    d0 = env.ground_truth().navigable.geodesic_distance(start[:2], goal)
    euclid = float(np.hypot(goal[0] - start[0], goal[1] - start[1]))
    return PointNavEpisode("0", "two-rooms", start, goal, d0, euclid, d0 / euclid, "easy")


@pytest.mark.parametrize("planner", ["RRT", "RRTstar", "InformedRRTstar", "BITstar", "FMT"])
def test_any_planner_runs_exploration_and_point_goal_end_to_end(planner):
    extra = [f"planner.name={planner}", "eval.steps=25", "policy.replan_every_explore=10",
             "policy.replan_every_pointnav=10", "planner.time_limit=0.2"]
    cfg = config("policy.method=upen", *extra)
    env = UpenEnv(cfg, "explore", scenes=SCENES)
    ensemble = untrained_ensemble(cfg)
    r = run_episode(cfg, "explore", ExploreEpisode("0", "two-rooms", (1.5, 2.5, 0.0)), env=env,
                    agent=Agent(cfg, "explore", ensemble=ensemble))
    assert r["steps"] == 25 and r["plans"] >= 2 and r["final_coverage_m2"] > 2.0
    cfg = load_config("pointnav", SMALL + ["policy.method=upen", *extra])
    env = UpenEnv(cfg, "pointnav", scenes=SCENES)
    r = run_episode(cfg, "pointnav", pointnav_episode(env), env=env, agent=Agent(cfg, "pointnav", ensemble=ensemble))
    assert r["plans"] >= 2 and r["soft_spl"] > 0.0  # it made progress towards the goal


@pytest.mark.parametrize("bad", [0.0, np.nan, np.inf])
def test_an_empty_or_invalid_depth_frame_leaves_the_maps_unchanged(bad):
    cfg = config("policy.method=upen", "eval.steps=5")
    env = UpenEnv(cfg, "explore", scenes=SCENES)
    agent = Agent(cfg, "explore", ensemble=untrained_ensemble(cfg))
    obs, _ = env.reset(options={"episode": ExploreEpisode("0", "two-rooms", (1.5, 2.5, 0.0))})
    agent.reset()
    agent.act(obs, gt_pose=np.zeros(3))
    observed, logodds = agent.mapper.observed.observed.copy(), agent.mapper.observed.logodds.copy()
    obs, *_ = env.step(2)
    obs["depth"] = np.full_like(obs["depth"], bad)
    agent.act(obs, gt_pose=np.array([0.0, 0.0, np.deg2rad(10)]))
    np.testing.assert_array_equal(agent.mapper.observed.observed, observed)
    np.testing.assert_array_equal(agent.mapper.observed.logodds, logodds)
    assert np.isfinite(agent.mapper.maps.mean_and_variance()[1]).all()


def test_planning_window_holds_everything_known_the_agent_and_the_goal():
    cfg = load_config("pointnav", SMALL + ["policy.method=upen", "eval.steps=30"])
    env = UpenEnv(cfg, "pointnav", scenes=SCENES)
    agent = Agent(cfg, "pointnav", ensemble=untrained_ensemble(cfg))
    run_episode(cfg, "pointnav", pointnav_episode(env), env=env, agent=agent)
    rows, cols = agent.mapper.planning_window(agent.pose, agent.goal)
    known = agent.mapper.observed.observed | agent.mapper.maps.predicted
    assert known.sum() > 0 and known[rows, cols].sum() == known.sum()
    margin = round(cfg.planner.window_margin / cfg.mapping.resolution)
    for xy in (agent.pose[:2], agent.goal):
        r, c = agent.spec.world_to_cell(xy)
        assert rows.start + margin <= r < rows.stop - margin and cols.start + margin <= c < cols.stop - margin
    assert (rows.stop - rows.start) * (cols.stop - cols.start) < known.size  # smaller than the map
    # The plan made in the window lies in it.
    plan = agent.navigator.plan_with(agent.navigator.policy, agent.mapper, agent.pose)
    r, c = agent.spec.world_to_cell(plan.path).T
    assert (r >= rows.start).all() and (r < rows.stop).all() and (c >= cols.start).all() and (c < cols.stop).all()
    # Cells the observations call occupied are occupied for the planner too, whatever the prediction.
    window = (rows, cols)
    blocked = agent.mapper.view(window).blocked(np.zeros(agent.mapper.occupied[window].shape, np.float32))
    assert agent.mapper.occupied[window].any() and (blocked == agent.mapper.occupied[window]).all()
