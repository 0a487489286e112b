"""The whole pipeline on small hand-made scenes: env -> agent -> metrics, every method."""

import numpy as np
import pytest

from upen_pipeline.agent import Agent
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.eval.summary import format_summary, summarize


def explore(two_rooms, method, steps=60, extra=()):
    cfg = two_rooms.config("explore", f"policy.method={method}", f"eval.steps={steps}", *extra)
    ensemble = two_rooms.ensemble(cfg) if method.startswith("upen") else None
    return run_episode(cfg, "explore", two_rooms.explore_episode(), env=two_rooms.env(cfg),
                       agent=Agent(cfg, "explore", ensemble=ensemble))


@pytest.mark.parametrize("method", ["fbe", "random", "upen"])
def test_exploration_runs_end_to_end_and_observes_the_room(two_rooms, method):
    r = explore(two_rooms, method)
    assert r["steps"] == 60
    snap = r["snapshots"]["40"]
    assert snap["coverage_m2"] > 2.0 and 0 < snap["coverage_percent"] <= 100
    assert r["final_coverage_m2"] >= snap["coverage_m2"]  # coverage never shrinks
    assert r["final_map_accuracy_m2"] > 0.5 * r["final_coverage_m2"] * 0.5
    assert r["ate"] == 0.0  # noise-free, gt localization
    assert r["curve"]["step"] == [20, 40, 60]


def test_fbe_leaves_the_first_room(two_rooms):
    r = explore(two_rooms, "fbe", steps=200)
    assert r["final_coverage_percent"] > 60


def test_replans_count_as_made_with_floor_left_only_while_10_m2_in_reach_are_unobserved(
        two_rooms, small_room):
    r = explore(two_rooms, "fbe", steps=200)  # 40 m^2 of floor: the first replans have most of it left
    left, made = sum(r["plan_modes_floor_left"].values()), sum(r["plan_modes"].values())
    assert 0 < left < made  # the last ones come with under 10 m^2 left
    assert set(r["plan_modes_floor_left"]) <= set(r["plan_modes"])
    summary = summarize([{**r, "status": "ok"}], two_rooms.config("explore", "policy.method=fbe"))
    assert summary["plan_modes_floor_left"] == r["plan_modes_floor_left"]
    assert format_summary(summary).splitlines()[-1].startswith("replans while floor was left (>= 10 m^2")
    small = explore(small_room, "fbe", steps=100)  # one room of 9 m^2: never 10 m^2 left
    assert sum(small["plan_modes"].values()) > 0 and small["plan_modes_floor_left"] == {}


def test_direct_point_goal_reaches_the_other_room_and_stops(two_rooms):
    cfg = two_rooms.config("pointnav", "policy.method=direct", "eval.steps=200")
    env = two_rooms.env(cfg, "pointnav")
    episode = two_rooms.pointnav_episode(env)
    r = run_episode(cfg, "pointnav", episode, env=env, agent=Agent(cfg, "pointnav"))
    assert r["called_stop"] and r["success"] == 1.0
    assert r["distance_to_goal"] <= 0.2
    assert 0.5 < r["spl"] <= 1.0


def test_noisy_odometry_with_dead_reckoning_drifts_but_runs(two_rooms):
    noisy = ["noise.actuation=true", "noise.odometry=true", "noise.noise_level=5", "slam.mode=odometry"]
    r = explore(two_rooms, "fbe", steps=60, extra=noisy)
    assert r["ate"] > 0.0


def test_methods_must_fit_the_task(two_rooms):
    with pytest.raises(ValueError, match="point-goal method"):
        Agent(two_rooms.config("explore", "policy.method=direct"), "explore")
    with pytest.raises(ValueError, match="exploration method"):
        Agent(two_rooms.config("pointnav", "policy.method=fbe"), "pointnav")


@pytest.mark.parametrize("planner", ["RRT", "RRTstar", "InformedRRTstar", "BITstar", "FMT"])
def test_any_planner_runs_exploration_and_point_goal_end_to_end(two_rooms, planner):
    extra = [f"planner.name={planner}", "eval.steps=25", "policy.replan_every_explore=10",
             "policy.replan_every_pointnav=10", "planner.time_limit=0.2"]
    cfg = two_rooms.config("explore", "policy.method=upen", *extra)
    env = two_rooms.env(cfg)
    ensemble = two_rooms.ensemble(cfg)
    r = run_episode(cfg, "explore", two_rooms.explore_episode(), env=env,
                    agent=Agent(cfg, "explore", ensemble=ensemble))
    assert r["steps"] == 25 and r["plans"] >= 2 and r["final_coverage_m2"] > 2.0
    cfg = two_rooms.config("pointnav", "policy.method=upen", *extra)
    env = two_rooms.env(cfg, "pointnav")
    r = run_episode(cfg, "pointnav", two_rooms.pointnav_episode(env), env=env,
                    agent=Agent(cfg, "pointnav", ensemble=ensemble))
    assert r["plans"] >= 2 and r["soft_spl"] > 0.0  # it made progress towards the goal


@pytest.mark.parametrize("bad", [0.0, np.nan, np.inf])
def test_an_empty_or_invalid_depth_frame_leaves_the_maps_unchanged(two_rooms, bad):
    cfg = two_rooms.config("explore", "policy.method=upen", "eval.steps=5")
    env = two_rooms.env(cfg)
    agent = Agent(cfg, "explore", ensemble=two_rooms.ensemble(cfg))
    obs, _ = env.reset(options={"episode": two_rooms.explore_episode()})
    agent.reset()
    agent.act(obs, gt_pose=np.zeros(3))
    observed, logodds = agent.mapper.observed.observed.copy(), agent.mapper.observed.logodds.copy()
    obs, *_ = env.step(2)
    obs["depth"] = np.full_like(obs["depth"], bad)
    agent.act(obs, gt_pose=np.array([0.0, 0.0, np.deg2rad(10)]))
    np.testing.assert_array_equal(agent.mapper.observed.observed, observed)
    np.testing.assert_array_equal(agent.mapper.observed.logodds, logodds)
    assert np.isfinite(agent.mapper.maps.mean_and_variance()[1]).all()


def test_planning_window_holds_everything_known_the_agent_and_the_goal(two_rooms):
    cfg = two_rooms.config("pointnav", "policy.method=upen", "eval.steps=30")
    env = two_rooms.env(cfg, "pointnav")
    agent = Agent(cfg, "pointnav", ensemble=two_rooms.ensemble(cfg))
    run_episode(cfg, "pointnav", two_rooms.pointnav_episode(env), env=env, agent=agent)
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
    assert (r >= rows.start).all() and (r < rows.stop).all()
    assert (c >= cols.start).all() and (c < cols.stop).all()
    # Cells the observations call occupied are occupied for the planner too, whatever the prediction.
    window = (rows, cols)
    # So are cells the prediction calls outside the building (void).
    view = agent.mapper.view(window)
    blocked = view.blocked(np.zeros(view.occupied.shape, np.float32))
    assert view.occupied.any() and (blocked == (view.occupied | view.void)).all()
    assert not (view.void & ~agent.mapper.maps.predicted[window]).any()
