"""planners.objectives: cost-map integrals, risk and information objectives steer RRTstar."""

import numpy as np
import pytest
from ompl import base as ob

from planners.candidates import paths_to_goal
from planners.objectives import (
    CostMapObjective,
    information_cost,
    information_objective,
    risk_length_objective,
)
from planners.paths import path_cells
from planners.space import GridPlanningSpace

RES = 0.05
N = 200  # 10 m x 10 m
YY, XX = (np.mgrid[0:N, 0:N] + 0.5) * RES
# r-disc RRT* calls a Python objective ~50x less often than the default k-nearest variant
RRTSTAR = {"planner": "RRTstar", "range_m": 1.0, "planner_settings": {"KNearest": False}, "time_limit": 20.0}


def _along(values, path):
    cells = path_cells(path, (0.0, 0.0), RES, values.shape)
    return values[cells[:, 0], cells[:, 1]]


def test_motion_cost_is_cost_times_length():
    space = GridPlanningSpace(np.zeros((N, N)), (0.0, 0.0), RES, 0.1)
    cost = np.full((N, N), 2.0)
    cost[:, 100:] = 4.0  # x >= 5 m costs 4
    obj = CostMapObjective(space.si, cost, (0.0, 0.0), RES)
    a, b = space.state(1.0, 1.0), space.state(4.0, 5.0)
    assert obj.motionCost(a, b).value() == pytest.approx(2.0 * 5.0)
    assert obj.stateCost(space.state(6.0, 1.0)).value() == 4.0
    # 3 m at cost 2 then 3 m at cost 4, long enough for the numpy branch (> 96 samples)
    assert obj.motionCost(space.state(2.0, 3.0), space.state(8.0, 3.0)).value() == pytest.approx(
        18.0, rel=1e-3
    )
    short = obj.motionCost(space.state(4.9, 3.0), space.state(5.1, 3.0)).value()
    assert short == pytest.approx(0.1 * 2.0 + 0.1 * 4.0, rel=1e-6)
    # the C++ side dispatches to the Python override (StateCostIntegralObjective would not)
    path = ob.MultiOptimizationObjective(space.si)
    path.addObjective(obj, 1.0)
    assert path.motionCost(a, b).value() == pytest.approx(10.0)


def test_cost_maps_are_validated():
    space = GridPlanningSpace(np.zeros((10, 10)), (0.0, 0.0), RES, 0.1)
    with pytest.raises(ValueError, match=">= 0"):
        CostMapObjective(space.si, -np.ones((10, 10)), (0.0, 0.0), RES)
    with pytest.raises(ValueError, match="NaN"):
        CostMapObjective(space.si, np.full((10, 10), np.nan), (0.0, 0.0), RES)
    with pytest.raises(ValueError, match="probability"):
        risk_length_objective(space.si, np.full((10, 10), 2.0), (0.0, 0.0), RES)
    with pytest.raises(ValueError, match="weight"):
        risk_length_objective(space.si, np.zeros((10, 10)), (0.0, 0.0), RES, w_risk=0.0, w_length=0.0)


def test_information_cost_is_cheap_where_variance_is_high():
    var = np.array([[0.0, 0.05], [0.1, 0.2]])
    np.testing.assert_allclose(information_cost(var), [[1.0, 0.75], [0.5, 0.0]])
    np.testing.assert_allclose(information_cost(var, scale=0.1), [[1.0, 0.5], [0.0, 0.0]])
    np.testing.assert_array_equal(information_cost(np.zeros((2, 2))), np.ones((2, 2)))


def _across(space, objective_factory=None):
    """One seeded RRT* solve from the west to the east side of the 10 m map, with the given objective."""
    return paths_to_goal(space, (1.0, 5.0), (9.0, 5.0), k=1, seed=0, max_iterations=1000, **RRTSTAR,
                         objective_factory=objective_factory)


def test_risk_objective_routes_around_a_risky_blob():
    # P(occupied) peaks at 0.45 on the straight line: passable, but risky.
    risk = 0.45 * np.exp(-((XX - 5.0) ** 2 + (YY - 5.0) ** 2) / (2 * 1.0**2))
    space = GridPlanningSpace(risk, (0.0, 0.0), RES, 0.1)
    plain = _across(space)
    aware = _across(space, lambda si: risk_length_objective(si, risk, (0.0, 0.0), RES, w_risk=20.0))
    assert plain and aware and aware[0].exact
    plain_risk, aware_risk = _along(risk, plain[0].path).max(), _along(risk, aware[0].path).max()
    assert plain_risk > 0.3
    assert aware_risk < 0.3 * plain_risk
    assert aware[0].length > plain[0].length  # the detour is longer


def test_information_objective_prefers_the_uncertain_region():
    variance = np.where(YY > 6.5, 1.0, 0.0)  # a band of high ensemble variance north of the line
    space = GridPlanningSpace(np.zeros((N, N)), (0.0, 0.0), RES, 0.1)
    plain = _across(space)
    curious = _across(space, lambda si: information_objective(si, variance, (0.0, 0.0), RES))
    assert _along(variance, plain[0].path).mean() < 0.1
    assert _along(variance, curious[0].path).mean() > 0.5
