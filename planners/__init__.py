"""OMPL planning on occupancy grids with numpy interfaces (never imports upen_pipeline)."""

from .candidates import (
    Candidate,
    exploration_branches,
    pairwise_hausdorff,
    path_diversity,
    paths_to_goal,
    ring_goal_branches,
    share_of_deadline,
    solve_time,
)
from .objectives import CostMapObjective, information_cost, information_objective, risk_length_objective
from .params import apply_params, param_names
from .paths import (
    path_cells,
    path_length,
    point_at_distance,
    resample,
    segment_cell_lengths,
    supercover_cells,
)
from .registry import PLANNERS, PlannerFactory, make_planner, planner_info, planner_names, register
from .space import GridPlanningSpace
from .time_cuts import time_cuts
from .traits import candidate_source, check_planner, deterministic, grows_tree, objective_support

__all__ = [
    "PLANNERS",
    "Candidate",
    "CostMapObjective",
    "GridPlanningSpace",
    "PlannerFactory",
    "apply_params",
    "candidate_source",
    "check_planner",
    "deterministic",
    "exploration_branches",
    "grows_tree",
    "information_cost",
    "information_objective",
    "make_planner",
    "objective_support",
    "pairwise_hausdorff",
    "param_names",
    "path_cells",
    "path_diversity",
    "path_length",
    "paths_to_goal",
    "planner_info",
    "planner_names",
    "point_at_distance",
    "register",
    "resample",
    "ring_goal_branches",
    "risk_length_objective",
    "segment_cell_lengths",
    "share_of_deadline",
    "solve_time",
    "supercover_cells",
    "time_cuts",
]
