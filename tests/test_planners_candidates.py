"""planners.candidates, .registry and .traits: diverse, valid, reproducible candidate paths."""

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
from ompl import base as ob

from planners import registry, traits
from planners.candidates import (
    exploration_branches,
    pairwise_hausdorff,
    path_diversity,
    paths_to_goal,
    ring_goal_branches,
)
from planners.objectives import CostMapObjective, information_objective, risk_length_objective
from planners.paths import path_cells, path_length
from planners.space import GridPlanningSpace

RES = 0.05
N = 200  # 10 m x 10 m
DOOR = (6.0, 7.0)  # the door's y-range in the wall at x = 4.9 .. 5.1 m


def _wall_with_door() -> np.ndarray:
    p = np.full((N, N), 0.05)
    p[:, 98:102] = 0.95
    p[int(DOOR[0] / RES) : int(DOOR[1] / RES), 98:102] = 0.05
    return p


@pytest.fixture(scope="module")
def door_space() -> GridPlanningSpace:
    return GridPlanningSpace(_wall_with_door(), (0.0, 0.0), RES, 0.18)


@pytest.fixture(scope="module")
def room_space() -> GridPlanningSpace:
    rng = np.random.default_rng(2)
    p = np.full((N, N), 0.05)
    for r, c in rng.integers(10, 190, size=(12, 2)):
        p[r : r + 8, c : c + 8] = 0.9
    p[95:105, 95:105] = 0.05  # keep the agent's spot clear
    return GridPlanningSpace(p, (0.0, 0.0), RES, 0.18)


def _assert_valid_path(space, path):
    assert space.is_valid(path).all()
    cells = path_cells(path, space.origin_xy, space.resolution, space.shape)
    assert space.free_mask[cells[:, 0], cells[:, 1]].all(), "every cell the path touches must be free"


# ---------------------------------------------------------------------------------- goal paths
def test_paths_go_through_the_door_and_stay_free(door_space):
    cands = paths_to_goal(door_space, (2.0, 2.0), (8.0, 2.0), k=10, seed=0)
    assert len(cands) == 10 and all(c.exact for c in cands)
    for c in cands:
        _assert_valid_path(door_space, c.path)
        assert np.linalg.norm(c.path[-1] - [8.0, 2.0]) <= 0.1 + 1e-9
        assert c.length == pytest.approx(path_length(c.path))
        dense = np.vstack([np.linspace(a, b, 50) for a, b in zip(c.path[:-1], c.path[1:], strict=True)])
        in_wall = (dense[:, 0] > 4.9) & (dense[:, 0] < 5.1)
        assert in_wall.any() and (dense[in_wall, 1] > DOOR[0]).all() and (dense[in_wall, 1] < DOOR[1]).all()


def test_ten_candidates_are_diverse(room_space):
    cands = paths_to_goal(room_space, (1.0, 1.0), (9.0, 9.0), k=10, seed=3)
    assert len(cands) == 10
    d = pairwise_hausdorff([c.path for c in cands])
    assert path_diversity(cands) > 0.5  # metres, mean pairwise Hausdorff
    distinct = sum(1 for i in range(10) if all(d[i, j] > 0.1 for j in range(i)))
    assert distinct >= 8


def test_same_seed_same_paths(room_space):
    a = paths_to_goal(room_space, (1.0, 1.0), (9.0, 9.0), k=5, seed=11)
    b = paths_to_goal(room_space, (1.0, 1.0), (9.0, 9.0), k=5, seed=11)
    c = paths_to_goal(room_space, (1.0, 1.0), (9.0, 9.0), k=5, seed=12)
    assert all(np.array_equal(x.path, y.path) for x, y in zip(a, b, strict=True))
    # Another seed may find a different number of paths: compare the common prefix.
    assert not all(np.array_equal(x.path, y.path) for x, y in zip(a, c, strict=False))


def test_start_near_an_obstacle_is_snapped(door_space):
    start = (4.75, 3.0)  # 0.15 m from the wall face: inside the 0.18 m inflation
    assert not door_space.is_valid(start)
    cands = paths_to_goal(door_space, start, (8.0, 2.0), k=2, seed=0)
    assert len(cands) == 2
    first = cands[0].path[0]
    assert door_space.is_valid(first) and first[0] < 4.9
    assert np.hypot(*(first - start)) <= 0.18 + 2 * RES


def test_unreachable_goal_gives_no_paths():
    p = _wall_with_door()
    p[:, 98:102] = 0.95  # close the door
    space = GridPlanningSpace(p, (0.0, 0.0), RES, 0.18)
    assert paths_to_goal(space, (2.0, 2.0), (8.0, 2.0), k=3, seed=0) == []
    p2 = np.full((N, N), 0.05)
    p2[80:120, 80:120] = 0.95
    space2 = GridPlanningSpace(p2, (0.0, 0.0), RES, 0.18)
    assert paths_to_goal(space2, (1.0, 1.0), (5.0, 5.0), k=3, seed=0) == []  # goal deep inside a block
    approx = paths_to_goal(
        space, (2.0, 2.0), (8.0, 2.0), k=2, seed=0, max_iterations=300, allow_approximate=True
    )
    assert approx and not any(c.exact for c in approx)
    with pytest.raises(ValueError, match="goal_xy .* outside the grid"):
        paths_to_goal(space, (2.0, 2.0), (12.0, 2.0))


# ---------------------------------------------------------------------------------- branches
def test_exploration_branches_are_short_valid_and_distinct(room_space):
    branches = exploration_branches(room_space, (5.0, 5.0), k=10, max_length=2.5, seed=0)
    assert len(branches) == 10
    for b in branches:
        np.testing.assert_array_equal(b[0], [5.0, 5.0])
        assert path_length(b) <= 2.5 + 1e-9
        _assert_valid_path(room_space, b)
    ends = np.array([b[-1] for b in branches])
    gaps = np.hypot(*(ends[:, None] - ends[None]).transpose(2, 0, 1))
    distinct = sum(1 for i in range(10) if all(gaps[i, j] > 0.25 for j in range(i)))
    assert distinct >= 8
    assert np.median([path_length(b) for b in branches]) > 1.5  # they reach out, not stubs


def test_exploration_branches_respect_walls_and_seeds(door_space):
    a = exploration_branches(door_space, (4.5, 3.0), k=10, max_length=2.5, seed=5)
    b = exploration_branches(door_space, (4.5, 3.0), k=10, max_length=2.5, seed=5)
    assert len(a) == 10 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    for branch in a:
        _assert_valid_path(door_space, branch)
        assert (branch[:, 0] < 4.9).all()  # the door is 3 m away: nothing reaches the far side


def test_exploration_needs_a_tree_planner(room_space):
    with pytest.raises(ValueError, match="single tree"):
        exploration_branches(room_space, (5.0, 5.0), planner="RRTConnect", seed=0)


def test_ring_goal_branches_serve_planners_without_a_tree(door_space):
    # RRTConnect grows two trees: its goal-free candidates are paths to goals on a ring, cut at 2.5 m.
    a = ring_goal_branches(door_space, (4.5, 3.0), k=8, max_length=2.5, seed=5, planner="RRTConnect")
    b = ring_goal_branches(door_space, (4.5, 3.0), k=8, max_length=2.5, seed=5, planner="RRTConnect")
    c = ring_goal_branches(door_space, (4.5, 3.0), k=8, max_length=2.5, seed=6, planner="RRTConnect")
    assert 4 <= len(a) <= 8 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=False))
    for branch in a:
        np.testing.assert_array_equal(branch[0], [4.5, 3.0])
        assert path_length(branch) <= 2.5 + 1e-9
        _assert_valid_path(door_space, branch)
        assert (branch[:, 0] < 4.9).all()  # goals beyond the wall are 3 m round by the door: cut before it
    with pytest.raises(ValueError, match="inner must be in"):
        ring_goal_branches(door_space, (4.5, 3.0), inner=1.5)
    with pytest.raises(ValueError, match="start_xy"):
        ring_goal_branches(door_space, (14.5, 3.0))


def test_path_diversity_measures_separation():
    line = np.array([[0.0, 0.0], [4.0, 0.0]])
    assert path_diversity([line, line.copy()]) == 0.0
    assert path_diversity([line, line + [0.0, 1.0]]) == pytest.approx(1.0)
    assert path_diversity([line]) == 0.0


# ---------------------------------------------------------------------------------- registry
def test_registry_lists_planners_and_rejects_unknown_names():
    assert {"RRT", "RRTstar", "RRTConnect", "PRM", "BITstar", "FMT"} <= set(registry.PLANNERS)
    assert all(issubclass(c, ob.Planner) for c in registry.PLANNERS.values())
    with pytest.raises(ValueError) as err:
        registry.make_planner("RRTsharp", None)
    assert ", ".join(registry.planner_names()) in str(err.value) and "\n" not in str(err.value)


def test_make_planner_applies_settings_it_has(door_space):
    rrt = registry.make_planner("RRT", door_space.si, range_m=0.25, goal_bias=0.2)
    assert rrt.getRange() == 0.25 and rrt.getGoalBias() == pytest.approx(0.2)
    registry.make_planner("PRM", door_space.si, range_m=0.25, goal_bias=0.2)  # no such setters: ignored
    star = registry.make_planner("RRTstar", door_space.si, KNearest=False)
    assert star.getKNearest() is False
    with pytest.raises(ValueError, match="no setting 'Colour'"):
        registry.make_planner("RRT", door_space.si, Colour=1)


def test_objective_support():
    assert traits.objective_support("RRTstar") and traits.objective_support("BITstar")
    assert not traits.objective_support("PRM") and not traits.objective_support("PRMstar")
    assert not traits.objective_support("RRT") and not traits.objective_support("RRTConnect")


def test_unusable_objective_is_dropped_with_one_warning(door_space):
    traits._warned_objective.discard("RRTConnect")

    def factory(si):
        return risk_length_objective(si, np.zeros((N, N)), (0.0, 0.0), RES)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(2):
            out = paths_to_goal(
                door_space, (2.0, 2.0), (8.0, 2.0), k=1, planner="RRTConnect", objective_factory=factory
            )
            assert len(out) == 1
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert messages == ["planner RRTConnect does not optimise an objective: planning without the objective"]


PRM_SCRIPT = """
import json, warnings, numpy as np
from planners.candidates import paths_to_goal
from planners.objectives import CostMapObjective, information_objective, risk_length_objective
from planners.space import GridPlanningSpace
p = np.full((100, 100), 0.05); p[:, 48:52] = 0.95; p[60:80, 48:52] = 0.05
space = GridPlanningSpace(p, (0.0, 0.0), 0.05, 0.1)
factory = lambda si: risk_length_objective(si, p, (0.0, 0.0), 0.05)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    out = paths_to_goal(space, (1.0, 1.0), (4.0, 1.0), k=2, planner="PRM", time_limit=0.3,
                        objective_factory=factory)
print(json.dumps({"n": len(out), "exact": all(c.exact for c in out),
                  "warnings": [str(w.message) for w in caught]}))
"""


def test_prm_with_an_objective_does_not_hang():
    # In a subprocess with a timeout: a regression would otherwise hang the whole test run.
    done = subprocess.run(
        [sys.executable, "-c", PRM_SCRIPT], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["n"] == 2 and result["exact"]
    assert result["warnings"] == [
        "planner PRM deadlocks with Python objectives in OMPL 2.0.1: planning without the objective"
    ]


def test_simplified_paths_stay_valid_and_get_shorter(door_space):
    raw = paths_to_goal(door_space, (2.0, 2.0), (8.0, 2.0), k=3, seed=4)
    smooth = paths_to_goal(door_space, (2.0, 2.0), (8.0, 2.0), k=3, seed=4, simplify=True)
    assert len(smooth) == 3
    for r, s in zip(raw, smooth, strict=True):
        _assert_valid_path(door_space, s.path)
        assert s.length <= r.length + 1e-9


def test_exploration_with_an_optimising_planner_and_objective(room_space):
    variance = np.zeros((N, N))
    variance[:, 100:] = 1.0  # east of the agent is uncertain

    def factory(si):
        return information_objective(si, variance, (0.0, 0.0), RES)

    branches = exploration_branches(
        room_space, (5.0, 5.0), k=10, seed=1, planner="RRTstar", iterations=600, objective_factory=factory
    )
    assert len(branches) == 10
    for b in branches:
        assert path_length(b) <= 2.5 + 1e-9
        _assert_valid_path(room_space, b)


def test_first_solution_stops_an_optimising_planner_at_its_first_path(door_space):
    calls = {"refined": 0, "first": 0}

    class Counting(CostMapObjective):
        def __init__(self, si, key):
            super().__init__(si, np.ones((N, N)), (0.0, 0.0), RES)
            self.key = key

        def motionCost(self, s1, s2):  # noqa: N802 (OMPL's name)
            calls[self.key] += 1
            return super().motionCost(s1, s2)

    def counting(key):
        return lambda si: Counting(si, key)

    kwargs = dict(k=1, planner="RRTstar", seed=3, max_iterations=3000, time_limit=20.0)
    refined = paths_to_goal(door_space, (2.0, 2.0), (8.0, 8.0), objective_factory=counting("refined"),
                            **kwargs)
    first = paths_to_goal(door_space, (2.0, 2.0), (8.0, 8.0), objective_factory=counting("first"),
                          first_solution=True, **kwargs)
    assert len(refined) == len(first) == 1
    _assert_valid_path(door_space, first[0].path)
    assert calls["first"] < calls["refined"] / 3  # stopped early instead of rewiring for 3000 iterations
    # Without an objective the planner gets a length objective that any path satisfies.
    assert paths_to_goal(door_space, (2.0, 2.0), (8.0, 8.0), first_solution=True, **kwargs)
