"""Point-goal baseline: plan on the observed map only, unknown = free, no prediction; shortest path wins."""

from __future__ import annotations

import numpy as np

from planners import path_length, paths_to_goal, point_at_distance
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy
from upen_pipeline.policies.upen import UpenParams, grid_space, planning_pose


class DirectPolicy(Policy):
    name = "shortest on observed map"

    def __init__(self, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        self.params, self.robot_radius, self.occupied_threshold = params, robot_radius, occupied_threshold

    def plan(self, view, pose, goal, seed) -> Plan | None:
        p = self.params
        deadline = p.deadline()
        space = grid_space(view, view.observed_probabilities()[1], view.unobserved, self.robot_radius,
                           self.occupied_threshold)
        pose = planning_pose(space, pose)
        if pose is None:
            return None
        paths = paths_to_goal(space, pose[:2], goal, k=p.candidates, planner=p.planner, seed=seed,
                              max_iterations=p.max_iterations, time_limit=p.time_limit, range_m=p.range_m,
                              goal_bias=p.goal_bias, params=p.planner_params, deadline=deadline)
        paths = [c.path for c in paths]
        if not paths:
            return None
        lengths = [path_length(q) for q in paths]
        best = int(np.argmin(lengths))
        return Plan(stg=point_at_distance(paths[best], p.stg_distance), path=paths[best], candidates=paths,
                    scores=lengths, reason="shortest on observed map")
