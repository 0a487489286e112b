"""OMPL planning on occupancy grids with numpy interfaces (never imports upen_pipeline)."""

from .candidates import Candidate, exploration_branches, pairwise_hausdorff, path_diversity, paths_to_goal
from .objectives import CostMapObjective, information_cost, information_objective, risk_length_objective
from .paths import (
    path_cells,
    path_length,
    point_at_distance,
    resample,
    segment_cell_lengths,
    supercover_cells,
)
from .registry import PLANNERS, make_planner, objective_support
from .space import GridPlanningSpace

__all__ = [
    "PLANNERS",
    "Candidate",
    "CostMapObjective",
    "GridPlanningSpace",
    "exploration_branches",
    "information_cost",
    "information_objective",
    "make_planner",
    "objective_support",
    "pairwise_hausdorff",
    "path_cells",
    "path_diversity",
    "path_length",
    "paths_to_goal",
    "point_at_distance",
    "resample",
    "risk_length_objective",
    "segment_cell_lengths",
    "supercover_cells",
]
