"""Solves that time, not the iteration bound, ended are counted, per process and per episode, and the
run's summary says so: those results depend on the machine's speed and load."""

import time

import numpy as np

from planners import GridPlanningSpace, exploration_branches, paths_to_goal, time_cuts
from upen_pipeline.agent import Agent
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.eval.summary import decisions, format_summary, summarize

RES = 0.05


def open_room() -> GridPlanningSpace:
    occupancy = np.zeros((100, 100), np.float32)
    occupancy[:, 48:52] = 1.0
    occupancy[45:55, 48:52] = 0.0  # a doorway in a wall across the room
    return GridPlanningSpace(occupancy, (0.0, 0.0), RES, 0.18)


def test_iteration_bounded_solves_are_not_time_cuts():
    space, before = open_room(), time_cuts()
    found = paths_to_goal(space, (1.0, 1.0), (4.0, 4.0), k=3, max_iterations=2000, time_limit=30.0)
    branches = exploration_branches(space, (1.0, 1.0), iterations=200, time_limit=30.0)
    assert found and branches
    assert time_cuts() == before


def test_a_solve_that_runs_out_of_time_and_solves_skipped_by_a_spent_budget_are_counted():
    space, before = open_room(), time_cuts()
    # Millions of iterations cannot finish in 20 ms: the tree grows until its time limit.
    exploration_branches(space, (1.0, 1.0), iterations=10_000_000, time_limit=0.02)
    assert time_cuts() == before + 1
    spent = time.perf_counter() - 1.0  # the planning call's budget ran out a second ago
    assert paths_to_goal(space, (1.0, 1.0), (4.0, 4.0), k=4, deadline=spent) == []
    assert time_cuts() == before + 1 + 4  # none of its four solves started
    assert exploration_branches(space, (1.0, 1.0), deadline=spent) == []
    assert time_cuts() == before + 6


def test_an_episode_records_its_time_cuts_and_the_summary_says_so(two_rooms):
    cfg = two_rooms.config("explore", "policy.method=upen", "eval.steps=30", "planner.replan_budget=1e-6")
    env = two_rooms.env(cfg)
    result = run_episode(cfg, "explore", two_rooms.explore_episode(), env=env,
                         agent=Agent(cfg, "explore", ensemble=two_rooms.ensemble(cfg)))
    assert result["time_cut_solves"] > 0  # no budget: no replan could start all its solves
    result = {**result, "status": "ok"}  # as the runner records a finished episode
    summary = summarize([result, {**result, "time_cut_solves": 0}], cfg)
    assert summary["time_cut_solves"] == result["time_cut_solves"] and summary["episodes_with_time_cuts"] == 1
    assert "may not reproduce exactly" in format_summary(summary).splitlines()[-1]
    clean = summarize([{**result, "time_cut_solves": 0}], cfg)
    assert clean["time_cut_solves"] == 0 and "reproduce" not in format_summary(clean)
    assert "time_cut_solves" not in decisions([{"plan_modes": {}}])  # results without the count: silent


def test_a_planner_that_stops_on_time_alone_is_named_under_the_table(two_rooms):
    cfg = two_rooms.config("explore", "policy.method=upen", "planner.name=PRM")
    result = {"status": "ok", "planner_deterministic": False, "time_cut_solves": 0, "plan_modes": {}}
    summary = summarize([result], cfg)
    last = format_summary(summary).splitlines()[-1]
    assert last == "note: PRM stops on time alone: its paths vary from run to run"
