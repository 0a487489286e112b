"""OMPL geometric planners by name, and what each can safely do from Python (OMPL 2.0.1).

Verified behaviour this module encodes:
* PRM / PRMstar run a second thread that calls back into Python; with a Python objective or a
  Python termination condition they hang forever. They only get C++ (timed) terminations and no
  Python objective.
* RRT, RRTConnect, the KPIECE family ignore optimisation objectives; AORRTC is unreliable with
  Python objectives ("Invalid goal" / zero-length paths). They plan without the objective.
"""

from __future__ import annotations

import warnings

from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

ou.setLogLevel(ou.LOG_NONE)  # OMPL defaults to LOG_DEBUG; planning must be silent

PLANNERS: dict[str, type] = {
    name: cls
    for name, cls in sorted(vars(og).items())
    if isinstance(cls, type) and issubclass(cls, ob.Planner)
}

# Planners that minimise the objective set on the problem definition.
_OPTIMISING = frozenset({"RRTstar", "InformedRRTstar", "SORRTstar", "BITstar", "FMT", "BFMT"})
# Planners that call Python back from a worker thread and deadlock on the GIL.
_PYTHON_CALLBACKS_DEADLOCK = frozenset({"PRM", "PRMstar"})
_UNRELIABLE_WITH_PYTHON_OBJECTIVE = frozenset({"AORRTC"})

_warned_objective: set[str] = set()


def _require_known(name: str) -> type:
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; valid names: {', '.join(sorted(PLANNERS))}")
    return PLANNERS[name]


def objective_support(name: str) -> bool:
    """Whether planner `name` can use (and honours) a Python optimisation objective."""
    _require_known(name)
    return name in _OPTIMISING


def objective_limitation(name: str) -> str | None:
    """Why planner `name` is run without a Python objective (None when it can use one)."""
    _require_known(name)
    if name in _PYTHON_CALLBACKS_DEADLOCK:
        return "deadlocks with Python objectives in OMPL 2.0.1"
    if name in _UNRELIABLE_WITH_PYTHON_OBJECTIVE:
        return "is unreliable with Python objectives in OMPL 2.0.1"
    if name not in _OPTIMISING:
        return "does not optimise an objective"
    return None


def use_objective(name: str) -> bool:
    """objective_support(name), warning once per planner name when the objective is dropped."""
    reason = objective_limitation(name)
    if reason is None:
        return True
    if name not in _warned_objective:
        _warned_objective.add(name)
        warnings.warn(
            f"planner {name} {reason}: planning without the objective", RuntimeWarning, stacklevel=3
        )
    return False


def python_objective_settings(name: str) -> dict:
    """Planner settings that keep a Python objective affordable: RRT*-family planners rewire within a
    radius instead of their k nearest neighbours (measured ~50x fewer Python cost calls, same paths)."""
    return {"KNearest": False} if hasattr(_require_known(name), "setKNearest") else {}


def python_callbacks_safe(name: str) -> bool:
    """Whether planner `name` may get Python termination conditions (False: PRM family)."""
    _require_known(name)
    return name not in _PYTHON_CALLBACKS_DEADLOCK


def termination_condition(
    name: str, max_iterations: int | None, time_limit: float
) -> ob.PlannerTerminationCondition:
    """Stop after `max_iterations` planner iterations or `time_limit` seconds, whichever is first.

    The iteration count is what makes runs reproducible; the time cap guarantees return. For the
    PRM family only the time cap applies (a Python counter would deadlock), so they are not
    reproducible.
    """
    if not time_limit > 0:
        raise ValueError(f"time_limit must be > 0 s, got {time_limit}")
    timed = ob.timedPlannerTerminationCondition(float(time_limit))
    if max_iterations is None or not python_callbacks_safe(name):
        return timed
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    count = [0]

    def iterations_done() -> bool:  # OMPL evaluates the condition once per iteration
        count[0] += 1
        return count[0] > max_iterations

    return ob.plannerOrTerminationCondition(ob.PlannerTerminationCondition(iterations_done), timed)


def make_planner(
    name: str,
    si: ob.SpaceInformation,
    range_m: float | None = None,
    goal_bias: float | None = None,
    **settings,
) -> ob.Planner:
    """A new planner `name` on `si`; range / goal bias are set when the planner has them.

    Extra keyword settings call the planner's own setters, e.g. ``KNearest=False`` calls
    ``setKNearest(False)`` (an unknown setting is a ValueError listing the planner's setters).
    """
    planner = _require_known(name)(si)
    if range_m is not None and hasattr(planner, "setRange"):
        if not range_m > 0:
            raise ValueError(f"range_m must be > 0 m, got {range_m}")
        planner.setRange(float(range_m))
    if goal_bias is not None and hasattr(planner, "setGoalBias"):
        if not 0.0 <= goal_bias <= 1.0:
            raise ValueError(f"goal_bias must be in [0, 1], got {goal_bias}")
        planner.setGoalBias(float(goal_bias))
    for key, value in settings.items():
        setter = getattr(planner, f"set{key}", None)
        if setter is None:
            known = sorted(a[3:] for a in dir(planner) if a.startswith("set") and len(a) > 3)
            raise ValueError(f"planner {name} has no setting {key!r}; settings: {', '.join(known)}")
        setter(value)
    return planner


def seed_ompl(seed: int) -> None:
    """Seed OMPL's global RNG (affects planners created afterwards).

    OMPL ignores seed 0, so `seed` s is passed as s + 1.
    """
    if not 0 <= int(seed) < 2**32 - 1:
        raise ValueError(f"seed must be an integer in [0, 2**32 - 1), got {seed}")
    ou.RNG.setSeed(int(seed) + 1)
