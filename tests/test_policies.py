"""UPEN objectives, the frontier baseline and the controller on hand-made maps with known answers."""

import numpy as np
import pytest

from planners import GridPlanningSpace, path_length
from upen_pipeline.actions import Action
from upen_pipeline.config import load_config
from upen_pipeline.geometry import GridSpec, compose
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.frontier import FrontierPolicy, frontier_clusters
from upen_pipeline.policies.path_view import PathView
from upen_pipeline.policies.registry import get_method
from upen_pipeline.policies.traversable import free_space
from upen_pipeline.policies.upen import UpenExplore, UpenParams, UpenPointNav, mean_along, ucb_scores

RES = 0.05
SPEC = GridSpec((0.0, 0.0), RES, (120, 120))  # 6 m x 6 m


def two_corridors():
    """Walls everywhere except two corridors from the left to the right half: y in [1, 2] and [4, 5] m."""
    occ = np.full(SPEC.shape, 0.05, np.float32)
    occ[:, 50:70] = 0.95  # a 1 m thick wall at x in [2.5, 3.5]
    occ[20:40, 50:70] = 0.05  # lower corridor
    occ[80:100, 50:70] = 0.05  # upper corridor
    return occ


def space(occ):
    return GridPlanningSpace(occ, SPEC.origin_xy, RES, 0.18, unknown=None, unknown_is_free=True)


def corridor_path(y):
    return np.array([[1.0, 3.0], [2.0, y], [4.0, y], [5.0, 3.0]])


def member_maps(risky_rows, members=4):
    """Members agree the lower corridor is free; they disagree (0.05 vs 0.9) about the upper one."""
    maps = np.full((members, *SPEC.shape), 0.05, np.float32)
    maps[:, :, 50:70] = 0.95
    maps[:, 20:40, 50:70] = 0.1
    for i in range(members):
        maps[i, risky_rows, 50:70] = 0.9 if i % 2 else 0.05
    return maps


def test_ucb_picks_the_safe_corridor_at_a1_zero_and_the_uncertain_one_when_a1_is_large():
    maps = member_maps(slice(80, 100))
    paths = [corridor_path(1.5), corridor_path(4.5)]  # safe, uncertain (same length)
    safe, _ = ucb_scores(maps, paths, SPEC, UpenParams(a1=0.0, a2=0.5))
    assert int(np.argmin(safe)) == 0
    bold, parts = ucb_scores(maps, paths, SPEC, UpenParams(a1=2.0, a2=0.5))
    assert int(np.argmin(bold)) == 1
    mu, sigma, d = parts[1]
    assert mu == pytest.approx(0.475, abs=1e-6) and sigma > 0.4
    assert d == pytest.approx(path_length(paths[1]) / UpenParams().length_norm)  # 5.6 m of the 25 m norm


def test_point_goal_policy_plans_through_the_safe_corridor():
    occ = two_corridors()
    maps = member_maps(slice(80, 100))
    params = get_method("upen-occ").upen_params(load_config(None, ["planner.max_iterations=3000"]))
    policy = UpenPointNav(params, 0.18)
    plan = policy.choose(space(occ), maps, np.array([1.0, 3.0, 0.0]), np.array([5.0, 3.0]), 1, SPEC)
    assert plan is not None and len(plan.candidates) >= 5
    through_wall = plan.path[(plan.path[:, 0] > 2.6) & (plan.path[:, 0] < 3.4)]
    # upen-occ (a1 = a2 = 0) must cross in the lower, agreed-free corridor.
    assert np.all(through_wall[:, 1] < 2.0)
    assert np.linalg.norm(plan.stg - plan.path[0]) <= 2.5 + 1e-6


def test_variants_are_configuration_only():
    cfg = load_config(None, ["policy.a1=0.1", "policy.a2=0.5"])
    weights = {m: (get_method(m).upen_params(cfg).a1, get_method(m).upen_params(cfg).a2)
               for m in ("upen", "upen-occ", "upen-greedy")}
    assert weights == {"upen": (0.1, 0.5), "upen-occ": (0.0, 0.0), "upen-greedy": (0.0, 0.5)}


@pytest.mark.parametrize("branch_score", ["path", "view"])
def test_exploration_prefers_the_branch_into_high_variance(branch_score):
    occ = np.full(SPEC.shape, 0.05, np.float32)
    variance = np.zeros(SPEC.shape, np.float32)
    variance[:, 80:] = 0.2  # uncertain region east of x = 4 m
    policy = UpenExplore(UpenParams(candidates=10, branch_length=2.5, branch_score=branch_score), 0.18)
    grid = space(occ)
    plan = policy.explore(grid, variance, np.array([3.0, 3.0, 0.0]), 3, SPEC)
    assert plan is not None and len(plan.candidates) >= 8
    assert plan.stg[0] > 3.5  # heads east
    best = max(plan.scores)
    if branch_score == "path":  # the paper's Eq. 1: the cells the branch passes
        assert best == pytest.approx(mean_along(variance, plan.path, SPEC))
    else:  # the floor the camera sees while driving it
        assert best == pytest.approx(PathView().means(variance, [plan.path], grid.blocked, SPEC)[0])
    assert all(np.linalg.norm(np.diff(c, axis=0), axis=1).sum() <= 2.5 + 0.05 for c in plan.candidates)


def test_exploration_scores_the_mean_not_the_sum():
    variance = np.zeros(SPEC.shape, np.float32)
    variance[60:62, 60:90] = 1.0
    short = np.array([[3.0, 3.05], [3.5, 3.05]])
    long = np.array([[3.0, 3.05], [4.5, 3.05], [4.5, 5.0]])
    assert mean_along(variance, short, SPEC) > mean_along(variance, long, SPEC)


def test_exploration_without_uncertainty_returns_none():
    occ = np.full(SPEC.shape, 0.05, np.float32)
    policy = UpenExplore(UpenParams(), 0.18)
    no_variance = np.zeros(SPEC.shape, np.float32)
    assert policy.explore(space(occ), no_variance, np.array([3.0, 3.0, 0.0]), 0, SPEC) is None


def test_point_goal_bad_inputs():
    occ = two_corridors()
    maps = member_maps(slice(80, 100))
    policy = UpenPointNav(UpenParams(), 0.18)
    with pytest.raises(ValueError, match="goal"):
        policy.choose(space(occ), maps, np.array([1.0, 3.0, 0.0]), np.array([9.0, 3.0]), 0, SPEC)
    # A goal buried deep in a wall cannot be reached: no plan, not a crash.
    assert policy.choose(space(occ), maps, np.array([1.0, 3.0, 0.0]), np.array([3.0, 3.0]), 0, SPEC) is None


def test_frontier_clusters_and_nearest_reachable_frontier():
    classes = np.zeros(SPEC.shape, np.uint8)
    classes[20:100, 20:100] = 2  # a known free square; everything around is unknown
    classes[20:100, 60] = 1  # a wall splits it...
    classes[55:65, 60] = 2  # ...with a door
    clusters = frontier_clusters(classes, min_cells=8)
    assert len(clusters) >= 1 and all(len(c) >= 8 for c in clusters)
    occupied = classes == 1
    policy = FrontierPolicy()
    plan = policy.nearest(classes, occupied, np.array([1.5, 3.0, 0.0]), SPEC)
    assert plan is not None
    assert plan.stg[0] < 3.0  # the nearest frontier is on the agent's side of the wall
    policy.mark_unreachable(plan.stg)
    again = policy.nearest(classes, occupied, np.array([1.5, 3.0, 0.0]), SPEC)
    assert again is not None and np.linalg.norm(again.stg - plan.stg) >= 0.5


def drive(controller, occupied, pose, goal, steps=200):
    for _ in range(steps):
        controller.notice_motion(pose)
        out = controller.act(occupied, pose, goal)
        if out.action == Action.STOP:
            return pose, out
        delta = {Action.MOVE_FORWARD: (0.25, 0, 0), Action.TURN_LEFT: (0, 0, np.deg2rad(10)),
                 Action.TURN_RIGHT: (0, 0, -np.deg2rad(10))}[out.action]
        pose = compose(pose, delta)
    return pose, out


def test_controller_reaches_a_goal_in_an_empty_room_and_stops_within_0_2_m():
    occupied = np.zeros(SPEC.shape, bool)
    occupied[[0, -1], :] = occupied[:, [0, -1]] = True
    controller = Controller(SPEC, ControllerConfig())
    pose, out = drive(controller, occupied, np.array([1.0, 1.0, 0.0]), np.array([4.6, 4.1]))
    assert out.reached and out.action == Action.STOP
    assert np.linalg.norm(pose[:2] - [4.6, 4.1]) <= 0.2


def test_controller_goes_around_a_wall():
    occupied = np.zeros(SPEC.shape, bool)
    occupied[0:90, 58:62] = True  # wall from the bottom, open at the top
    start, goal = np.array([1.0, 1.0, 0.0]), np.array([5.0, 1.0])
    pose, out = drive(Controller(SPEC, ControllerConfig()), occupied, start, goal, steps=400)
    assert out.reached and np.linalg.norm(pose[:2] - goal) <= 0.2


def test_controller_reports_an_unreachable_target():
    occupied = np.zeros(SPEC.shape, bool)
    occupied[:, 58:62] = True  # a full wall
    out = Controller(SPEC).act(occupied, np.array([1.0, 1.0, 0.0]), np.array([5.0, 1.0]))
    assert out.action == Action.STOP and not out.reachable and not out.reached


def test_controller_searches_no_farther_than_its_bounds():
    occupied = np.zeros(SPEC.shape, bool)
    occupied[0:90, 58:62] = True  # open at the top, rows 90-119
    agent, goal = np.array([1.0, 1.0, 0.0]), np.array([5.0, 1.0])
    assert Controller(SPEC).act(occupied, agent, goal, bounds=(slice(0, 120), slice(0, 120))).reachable
    # The way round lies outside the bounds: reported unreachable, without searching the whole map.
    out = Controller(SPEC).act(occupied, agent, goal, bounds=(slice(0, 80), slice(0, 120)))
    assert out.action == Action.STOP and not out.reachable


def test_blocked_forward_moves_mark_a_bump_and_free_space_keeps_obstacles():
    c = Controller(SPEC)
    pose = np.array([3.0, 3.0, 0.0])
    c.last_action, c.last_pose = Action.MOVE_FORWARD, pose.copy()
    assert c.notice_motion(pose)  # did not move: blocked
    ahead = SPEC.world_to_cell([3.26, 3.0])
    assert c.bumps[ahead[0], ahead[1]] and not c.bumps[tuple(SPEC.world_to_cell(pose[:2]))]
    occupied = np.zeros((20, 20), bool)
    occupied[10, :] = True
    free = free_space(occupied, 3.6, [np.array([8, 5])])
    assert free[8, 5] and not free[10, 5]  # the agent may leave its margin, never cross the wall


def test_rrtstar_with_the_risk_objective_avoids_a_band_the_length_objective_crosses():
    from planners import path_cells, risk_length_objective

    occ = np.full(SPEC.shape, 0.02, np.float32)
    band = np.zeros(SPEC.shape, bool)
    band[50:70, 50:70] = True  # 1 m x 1 m of P(occupied) 0.45: valid, but risky, across the straight line
    occ[band] = 0.45
    members = np.repeat(occ[None], 4, axis=0)
    start, goal = np.array([1.0, 3.0, 0.0]), np.array([5.0, 3.0])

    def in_band(objective):
        params = UpenParams(
            candidates=1, planner="RRTstar", max_iterations=3000, time_limit=2.0, objective=objective
        )
        policy = UpenPointNav(params, 0.18)
        factory = policy._objective(risk_length_objective, occ, SPEC)
        plan = policy.choose(space(occ), members, start, goal, 7, SPEC, objective_factory=factory)
        cells = path_cells(plan.path, SPEC.origin_xy, RES, SPEC.shape)
        return band[cells[:, 0], cells[:, 1]].mean(), plan

    crossing, _ = in_band("length")
    avoiding, plan = in_band("ensemble")
    assert crossing > 0.15 and avoiding < 0.02  # the length objective goes straight through it
    assert plan.reason == "ucb"
