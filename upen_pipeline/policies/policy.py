"""The policy interface, and the explicit fallback chain a method is configured with.

A policy plans on a `MapView` of the agent's maps: `plan(view, pose, goal, seed) -> Plan | None`
(None: nothing worth going to, let the next policy of the chain try). `seed` makes every OMPL solve
reproducible; `goal` is the point goal in the map frame (None when exploring). `mark_unreachable(xy)`
tells a policy that the agent got stuck going to `xy` (the navigator's progress monitor).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from upen_pipeline.mapping.view import MapView
from upen_pipeline.policies.plan import Plan


class Policy:
    """Base of every policy: stateless unless it overrides `reset`."""

    name = "policy"
    escape: Policy | None = None  # where to go when the controller cannot reach this policy's goal
    last_resort = False  # a goal chosen without planning (e.g. straight at the goal): a plan failure

    def plan(self, view: MapView, pose: np.ndarray, goal: np.ndarray | None, seed: int) -> Plan | None:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget what the last episode taught (blacklists, counters)."""

    def mark_unreachable(self, xy: np.ndarray) -> None:
        """The agent could not get to `xy` (map frame): a policy that chooses goals should not choose
        one near it again (this episode). Policies without a memory of goals ignore it."""

    def stats(self) -> dict:
        """Counters worth reporting per episode (e.g. how often a term of the objective decided)."""
        return {}


class Chain(Policy):
    """Policies tried in order: the first plan wins. `escape` (optional) is tried when the controller
    cannot reach a plan that some other policy made."""

    def __init__(self, policies: Sequence[Policy], escape: Policy | None = None):
        if not policies:
            raise ValueError("a policy chain needs at least one policy")
        self.policies, self.escape = list(policies), escape
        self.name = " > ".join(p.name for p in self.policies)

    def plan(self, view, pose, goal, seed) -> Plan | None:
        for policy in self.policies:
            plan = policy.plan(view, pose, goal, seed)
            if plan is not None:
                plan.source = plan.source or policy
                return plan
        return None

    def _members(self) -> list[Policy]:
        return list({id(p): p for p in [*self.policies, self.escape] if p is not None}.values())

    def reset(self) -> None:
        for policy in self._members():
            policy.reset()

    def mark_unreachable(self, xy) -> None:
        for policy in self._members():  # whichever member plans next must avoid it too
            policy.mark_unreachable(xy)

    def stats(self) -> dict:
        out: dict = {}
        for policy in self._members():
            out.update(policy.stats())
        return out
