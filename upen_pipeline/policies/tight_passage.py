"""Ways through passages the usual margin closes: planned and driven with the least inflation under
which the robot may still fit, when no way is left under the usual one (point goal: the observed
map's shortest way to the goal; exploration: the nearest frontier).

Obstacles are inflated by the robot radius plus half a cell (`traversable.clearance_radius`) because a
face may lie half a cell nearer than the centre of the cell that maps it. A doorway or a gap between
furniture only a few centimetres wider than the robot then closes on the agent's map, when the walls
on either side come out a cell thicker than they are (a wall's face maps every cell it touches). With
no way left, the agent used to head straight for the goal, into the wall between: on a floor cut from
a scan the robot spent 380 of its 500 steps in the corridor below such a passage. Here the same search
runs with the obstacles inflated by the robot radius less half a cell (`traversable.tight_radius`), and
the plan tells the controller to drive it with that margin; where the passage is not there after all,
the bumps close it and the chain's last resort takes over. An explorer whose frontiers all lie behind
such passages would otherwise stop exploring with rooms unseen.
"""

from __future__ import annotations

from upen_pipeline.policies.direct import DirectPolicy
from upen_pipeline.policies.frontier import FrontierPolicy
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy
from upen_pipeline.policies.traversable import tight_radius
from upen_pipeline.policies.upen import UpenParams


class TightPassage(Policy):
    name = "tight passage"

    def __init__(self, params: UpenParams, robot_radius: float, resolution: float,
                 occupied_threshold: float = 0.5):
        self.margin_m = tight_radius(robot_radius, resolution)
        self.search = DirectPolicy(params, self.margin_m, occupied_threshold)

    def plan(self, view, pose, goal, seed) -> Plan | None:
        plan = self.search.plan(view, pose, goal, seed)
        if plan is not None:
            plan.reason, plan.margin_m = self.name, self.margin_m
        return plan


class TightFrontier(FrontierPolicy):
    """The nearest frontier reachable only with the least margin (frontiers of the fused map when
    `on_belief`, as the chain's usual frontier search)."""

    name = "frontier (tight passage)"

    def __init__(self, robot_radius: float, resolution: float, on_belief: bool = False):
        self.margin_m = tight_radius(robot_radius, resolution)
        super().__init__(self.margin_m, on_belief=on_belief)

    def stats(self) -> dict:
        return {}  # its blacklist resets are the usual search's business

    def plan(self, view, pose, goal, seed) -> Plan | None:
        plan = super().plan(view, pose, goal, seed)
        if plan is not None:
            plan.reason, plan.margin_m = self.name, self.margin_m
        return plan
