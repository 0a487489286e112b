"""A planning call's budget: no solve starts after the deadline nor is allowed to run past it (PRM and
PRMstar, which only stop on time, included); a generous deadline changes no iteration-bounded result;
a replan whose planner finds nothing is a recorded plan failure."""

import time

import numpy as np
import pytest

from planners import candidates
from planners.candidates import (
    exploration_branches,
    paths_to_goal,
    ring_goal_branches,
    share_of_deadline,
    solve_time,
)
from planners.space import GridPlanningSpace
from upen_pipeline.agent import Agent
from upen_pipeline.camera import intrinsics
from upen_pipeline.config import Config, load_config
from upen_pipeline.policies.upen import UpenParams

RES = 0.05


@pytest.fixture(scope="module")
def open_space() -> GridPlanningSpace:
    p = np.full((120, 120), 0.05)  # 6 m x 6 m
    p[40:80, 58:62] = 0.95  # one wall to go around
    return GridPlanningSpace(p, (0.0, 0.0), RES, 0.18)


def test_solve_time_is_the_limit_cut_to_a_share_of_what_is_left():
    assert solve_time(2.0, None, 5) == 2.0
    assert solve_time(2.0, time.perf_counter() + 1000.0, 1) == 2.0
    share = solve_time(500.0, time.perf_counter() + 100.0, 4)
    assert 24.0 < share <= 25.0  # 100 s left among 4 solves
    assert solve_time(2.0, time.perf_counter() - 1.0) == 0.0
    assert share_of_deadline(None, 3) is None
    now = time.perf_counter()
    assert share_of_deadline(now + 100.0, 4) == pytest.approx(now + 25.0, abs=0.01)
    assert share_of_deadline(now - 5.0, 2) >= now  # a passed deadline stays passed, never earlier than now


@pytest.mark.parametrize("deadline", [float("nan"), float("inf"), "soon"])
def test_a_deadline_that_is_no_time_is_one_error_line(open_space, deadline):
    with pytest.raises(ValueError, match="deadline must be a finite time.perf_counter"):
        paths_to_goal(open_space, (1.0, 3.0), (5.0, 3.0), k=1, deadline=deadline)


def test_a_passed_deadline_starts_no_solve(open_space, monkeypatch):
    started = []
    real = candidates.solve_bounded
    monkeypatch.setattr(candidates, "solve_bounded", lambda *a: started.append(a) or real(*a))
    past = time.perf_counter() - 1.0
    assert paths_to_goal(open_space, (1.0, 3.0), (5.0, 3.0), k=3, deadline=past) == []
    assert exploration_branches(open_space, (1.0, 3.0), k=3, deadline=past) == []
    assert ring_goal_branches(open_space, (1.0, 3.0), k=3, deadline=past) == []
    assert started == []
    assert len(paths_to_goal(open_space, (1.0, 3.0), (5.0, 3.0), k=3)) == 3  # the same calls, unbounded
    assert len(started) == 3


def test_a_generous_deadline_changes_no_iteration_bounded_result(open_space):
    far = time.perf_counter() + 600.0
    a = paths_to_goal(open_space, (1.0, 3.0), (5.0, 3.0), k=3, seed=7)
    b = paths_to_goal(open_space, (1.0, 3.0), (5.0, 3.0), k=3, seed=7, deadline=far)
    assert [c.path.tolist() for c in a] == [c.path.tolist() for c in b]
    tree = exploration_branches(open_space, (1.0, 3.0), k=4, seed=7)
    bounded = exploration_branches(open_space, (1.0, 3.0), k=4, seed=7, deadline=far)
    assert [t.tolist() for t in tree] == [t.tolist() for t in bounded]


@pytest.mark.parametrize("planner, source", [("PRM", "goal"), ("PRMstar", "ring")])
def test_time_only_planners_get_solves_that_end_by_the_deadline(open_space, monkeypatch, planner, source):
    solves = []  # (a time before the solve's limit was chosen, the limit)
    real = candidates.solve_time

    def recorded(*args):
        before = time.perf_counter()
        limit = real(*args)
        solves.append((before, limit))
        return limit

    monkeypatch.setattr(candidates, "solve_time", recorded)
    deadline = time.perf_counter() + 0.4
    if source == "goal":
        found = paths_to_goal(open_space, (1.0, 3.0), (5.0, 3.0), k=4, planner=planner, time_limit=2.0,
                              deadline=deadline)
    else:
        found = ring_goal_branches(open_space, (3.0, 1.0), k=4, max_length=2.0, planner=planner,
                                   time_limit=2.0, deadline=deadline)
    assert found  # it planned, and no solve was allowed past the deadline
    assert all(limit < 2.0 and before + limit <= deadline for before, limit in solves)
    assert any(limit > 0.0 for _, limit in solves)


# -- the setting, and what the pipeline makes of it -----------------------------------------------
def test_replan_budget_is_a_finite_setting_the_policies_read():
    assert 0.0 < Config().planner.replan_budget <= 120.0
    for bad in (".inf", ".nan", "0", "121"):
        with pytest.raises(ValueError, match="bad value for 'planner.replan_budget'"):
            load_config("explore", [f"planner.replan_budget={bad}"])
    params = UpenParams.from_config(load_config("explore", ["planner.replan_budget=0.75"]))
    assert params.replan_budget == 0.75
    assert 0.7 < params.deadline() - time.perf_counter() <= 0.75


@pytest.mark.parametrize("budget, failures", [("1.5", False), ("1e-9", True)])
def test_a_replan_whose_planner_finds_nothing_is_a_plan_failure(budget, failures):
    # An open floor ahead: the direct planner's map is free; without time it finds nothing and the
    # chain falls back to heading straight at the goal, which the navigator counts as a failure.
    cfg = load_config("pointnav", ["policy.method=direct", "mapping.global_shape=[320,320]",
                                   f"planner.replan_budget={budget}"])
    agent = Agent(cfg, "pointnav")
    agent.reset()
    s = cfg.sensor
    down = (np.arange(s.height) + 0.5 - s.height / 2) / intrinsics(s.width, s.height, s.hfov_deg)[1, 1]
    with np.errstate(divide="ignore"):  # z-depth of a flat floor; no return at and above the horizon
        rows = np.where(down > 0, s.camera_height / down, 0.0)
    floor = np.repeat(rows[:, None, None], s.width, axis=1).astype(np.float32)
    agent.act({"depth": floor, "pointgoal": np.array([3.0, 1.0])}, gt_pose=np.zeros(3))
    assert agent.plans_made == 1
    assert agent.plan_failures == int(failures)
    assert (agent.plan.reason == "shortest on observed map") != failures
