"""What a policy returns when it plans: the short-term goal and the candidates it weighed."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Plan:
    stg: np.ndarray  # short-term goal (x, y) in the agent's map frame
    path: np.ndarray  # (N, 2) chosen path from the agent towards the stg
    candidates: list[np.ndarray] = field(default_factory=list)
    scores: list[float] = field(default_factory=list)
    reason: str = ""
    # What the policy does with a goal that can no longer help (reached yet still uninformative, or
    # unreachable), e.g. a frontier blacklisted; None: the goal is simply replanned.
    give_up: Callable[[], None] | None = field(default=None, repr=False, compare=False)
    source: object = field(default=None, repr=False, compare=False)  # the policy that made it
    # The inflation radius (m) the plan was made with, which the controller must drive it with; None:
    # the usual one (`traversable.clearance_radius`).
    margin_m: float | None = None
