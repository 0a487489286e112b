"""Point-goal baseline: plan on the observed map only, unknown = free, no prediction; shortest path wins."""

from __future__ import annotations

import numpy as np

from planners import GridPlanningSpace, path_length, paths_to_goal, point_at_distance
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy
from upen_pipeline.policies.upen import UpenParams, grid_space, planning_pose

LONGER_SEARCH = 8  # a search to the goal on the observed map that found nothing where the grid has a way:
# this many times the iterations, once. The sampler's budget misses long ways round through doorways: on
# `pointnav-hard` `test:1` 2500 RRT iterations found none of a 19 m way the grid had, 20000 found it in
# 0.1 s. Not for UPEN's own candidates on the belief: there a way its search misses is one the prediction
# makes doubtful, and the chain's next planner, on the observed map, is the one that got through (`test:9`:
# with the longer search on the belief, UPEN kept choosing predicted ways and timed out).


def goal_paths(space: GridPlanningSpace, start_xy, goal, p: UpenParams, seed: int,
               deadline: float | None = None) -> tuple[list[np.ndarray], bool]:
    """Up to `p.candidates` paths to `goal`, and whether the longer search was needed to find any (only
    when the candidates' search found none and the grid has a way; its one path is the candidate, in
    what is left of the time before `deadline`)."""
    common = dict(planner=p.planner, time_limit=p.time_limit, range_m=p.range_m, goal_bias=p.goal_bias,
                  params=p.planner_params)
    found = paths_to_goal(space, start_xy, goal, k=p.candidates, seed=seed, max_iterations=p.max_iterations,
                          deadline=deadline, **common)
    if found or not space.maybe_connected(start_xy, goal):
        return [c.path for c in found], False
    found = paths_to_goal(space, start_xy, goal, k=1, seed=seed + 1,
                          max_iterations=LONGER_SEARCH * p.max_iterations, deadline=deadline, **common)
    return [c.path for c in found], bool(found)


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
