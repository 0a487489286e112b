"""Ways through passages the usual margin closes: when a search has found no way under the usual
inflation several times in a row, the same search with the least inflation under which the robot may
still fit (point goal: the observed map's shortest way to the goal; exploration: the nearest frontier).

Obstacles are inflated by the robot radius plus half a cell (`traversable.clearance_radius`) because a
face may lie half a cell nearer than the centre of the cell that maps it. A doorway or a gap between
furniture only a few centimetres wider than the robot then closes on the agent's map, when the walls
on either side come out a cell thicker than they are (a wall's face maps every cell it touches). With
no way left, the agent used to head straight for the goal, into the wall between: on a floor cut from
a scan the robot spent 380 of its 500 steps in the corridor below such a passage. The tight search
inflates by the robot radius less half a cell (`traversable.tight_radius`), and its plan tells the
controller to drive it with that margin; where the passage is not there after all, the bumps close it
and the chain's next policy takes over. It waits for TIGHT_AFTER misses in a row: a miss is often
a wall seen once, which the next views correct, and with actuation noise a passage with 2-5 cm to
spare costs bumps (tried at the first miss, UPEN bumped 13.0 times per noisy `pointnav-hard` episode
instead of 9.0, for no success more).
"""

from __future__ import annotations

from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy

TIGHT_AFTER = 3  # searches in a row that found no way under the usual margin before a tight one


class TightPassage(Policy):
    """`usual` as it is; after TIGHT_AFTER calls in a row in which it found nothing, `tight` (the same
    search made with `margin_m`, the least inflation), whose plans carry that margin."""

    def __init__(self, usual: Policy, tight: Policy, margin_m: float, after: int = TIGHT_AFTER):
        self.usual, self.tight, self.margin_m, self.after = usual, tight, margin_m, after
        self.name = f"{usual.name} > {usual.name} (tight passage)"
        self.misses = 0

    def reset(self) -> None:
        self.misses = 0
        self.usual.reset()
        self.tight.reset()

    def mark_unreachable(self, xy) -> None:
        self.usual.mark_unreachable(xy)
        self.tight.mark_unreachable(xy)

    def stats(self) -> dict:
        return self.usual.stats()

    def plan(self, view, pose, goal, seed) -> Plan | None:
        plan = self.usual.plan(view, pose, goal, seed)
        if plan is not None:
            self.misses = 0
            return plan
        self.misses += 1
        if self.misses < self.after:
            return None
        plan = self.tight.plan(view, pose, goal, seed)
        if plan is not None:
            plan.reason, plan.margin_m = f"{plan.reason} (tight passage)", self.margin_m
        return plan
