"""Point-goal baseline: plan on the observed map only, unknown = free, no prediction; shortest path wins."""

from __future__ import annotations

import numpy as np

from planners import path_length, point_at_distance
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy
from upen_pipeline.policies.upen import UpenParams, goal_paths, grid_space, planning_pose


class DirectPolicy(Policy):
    name = "shortest on observed map"

    def __init__(self, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        self.params, self.robot_radius, self.occupied_threshold = params, robot_radius, occupied_threshold
        self.reset()

    def reset(self) -> None:
        self.longer_searches = 0

    def stats(self) -> dict:
        return {"longer_searches": self.longer_searches}

    def plan(self, view, pose, goal, seed) -> Plan | None:
        p = self.params
        deadline = p.deadline()
        space = grid_space(view, view.observed_probabilities()[1], view.unobserved, self.robot_radius,
                           self.occupied_threshold)
        pose = planning_pose(space, pose)
        if pose is None:
            return None
        paths, longer = goal_paths(space, pose[:2], goal, p, seed, deadline=deadline)
        self.longer_searches += int(longer)
        if not paths:
            return None
        lengths = [path_length(q) for q in paths]
        best = int(np.argmin(lengths))
        return Plan(stg=point_at_distance(paths[best], p.stg_distance), path=paths[best], candidates=paths,
                    scores=lengths, reason="shortest on observed map")
