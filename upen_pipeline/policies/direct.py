"""Point-goal baseline: plan on the observed map only, unknown = free, no prediction; shortest path wins."""

from __future__ import annotations

import numpy as np

from planners import GridPlanningSpace, path_length, paths_to_goal, point_at_distance
from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.upen import UpenParams


class DirectPolicy:
    def __init__(self, spec: GridSpec, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        self.spec, self.params = spec, params
        self.robot_radius, self.occupied_threshold = robot_radius, occupied_threshold

    def pointnav(self, observed_occupancy, unknown, pose, goal_xy, seed: int,
                 spec: GridSpec | None = None) -> Plan | None:
        """`spec`: the grid the arrays cover (default the policy's; the agent passes a window of it)."""
        p, spec = self.params, spec or self.spec
        space = GridPlanningSpace(
            observed_occupancy, spec.origin_xy, spec.resolution, self.robot_radius,
            occupied_threshold=self.occupied_threshold, unknown=unknown, unknown_is_free=True,
        )
        paths = paths_to_goal(space, pose[:2], goal_xy, k=p.candidates, planner=p.planner, seed=seed,
                              max_iterations=p.max_iterations, time_limit=p.time_limit, range_m=p.range_m,
                              goal_bias=p.goal_bias)
        paths = [c.path for c in paths]
        if not paths:
            return None
        lengths = [path_length(q) for q in paths]
        best = int(np.argmin(lengths))
        return Plan(stg=point_at_distance(paths[best], p.stg_distance), path=paths[best], candidates=paths,
                    scores=lengths, reason="shortest on observed map")
