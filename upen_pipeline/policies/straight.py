"""The last resort of point-goal navigation: head straight for the goal (the controller then finds
the way on the observed map)."""

from __future__ import annotations

import numpy as np

from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy


class StraightToGoal(Policy):
    name = "straight to goal"
    last_resort = True  # every planner failed: the navigator counts it as a plan failure

    def plan(self, view, pose, goal, seed) -> Plan:
        return Plan(stg=goal.copy(), path=np.array([pose[:2], goal]), reason="straight to goal")
