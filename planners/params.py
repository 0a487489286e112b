"""A planner's OMPL parameters (its ParamSet) by their declared names: range, goal_bias, rewire_factor, ...

OMPL declares every tunable setting of a planner once, under a snake_case name bound to a setter and
a getter, and sets it from a string (``planner.params().setParam("range", "0.4")``). The OMPL 2.0.1
Python bindings cannot return that ParamSet (``planner.params()`` raises TypeError), so this module
reads the declared names and current values where OMPL prints them (``printSettings()``) and sets a
parameter through the setter OMPL declared it with, converting the string the way ParamSet does.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

from ompl import base as ob

# Declared names whose setter is not the CamelCase of the name (from OMPL 2.0.1's declareParam calls);
# the first setter a planner has is the one. Every other name maps to set<CamelCase>.
_SETTER_ALIASES: dict[str, tuple[str, ...]] = {
    "delay_collision_checking": ("setDelayCC",),
    "use_k_nearest": ("setKNearest", "setNearestK", "setUseKNearest"),
    "number_sampling_attempts": ("setNumSamplingAttempts",),
    "ordering_batch_size": ("setBatchSize",),
    "use_admissible_heuristic": ("setAdmissibleCostToCome",),
    "failed_expansion_score_factor": ("setFailedExpansionCellScoreFactor",),
    "delay_rewiring_to_first_solution": ("setDelayRewiringUntilInitialSolution",),
    "drop_unconnected_samples_on_prune": ("setDropSamplesOnPrune",),
    "find_approximate_solutions": ("setConsiderApproximateSolutions",),
    "prune_threshold_as_fractional_cost_change": ("setPruneThresholdFraction",),
    "stop_on_each_solution_improvement": ("setStopOnSolnImprovement",),
    "use_graph_pruning": ("setPruning",),
    "use_just_in_time_sampling": ("setJustInTimeSampling",),
    "use_strict_queue_ordering": ("setStrictQueueOrdering",),
}
# Values OMPL accepts that make no sense to the pipeline's planners: (low, high, closed at low).
_LIMITS = {"range": (0.0, math.inf, False), "goal_bias": (0.0, 1.0, True)}
_SIGNATURE = re.compile(r"\(self, \w+: (float|int|bool)\)")


def param_values(planner: ob.Planner) -> dict[str, str]:
    """The planner's declared parameters and their current values, as OMPL prints them."""
    lines = planner.printSettings().splitlines()[1:]  # the first line names the planner
    return dict(line.split(" = ", 1) for line in lines if " = " in line)


def param_names(planner: ob.Planner) -> list[str]:
    """The names `planner.params` may set on this planner, sorted."""
    return sorted(param_values(planner))


def _setter(planner: ob.Planner, name: str) -> tuple[str, str] | None:
    """(setter attribute, its argument type) of parameter `name`, or None when Python cannot set it."""
    attrs = [a for a in _SETTER_ALIASES.get(name, ()) if hasattr(planner, a)]
    wanted = "set" + name.replace("_", "").lower()
    attrs += [a for a in dir(planner) if a.lower() == wanted]
    if not attrs:
        return None
    for cls in type(planner).__mro__:  # the OMPL class's binding documents the argument type
        doc = getattr(cls.__dict__.get(attrs[0]), "__doc__", None) or ""
        match = _SIGNATURE.search(doc.split("\n", 1)[0])
        if match:
            return attrs[0], match.group(1)
    return None


def _convert(text: str, kind: str, label: str):
    """`text` as OMPL's ParamSet reads it for a setter of type `kind` (float, int or bool)."""
    try:
        if kind == "bool":
            flags = {"1": True, "true": True, "0": False, "false": False}
            return flags[text.strip().lower()]
        value = int(text) if kind == "int" else float(text)
    except (KeyError, ValueError):
        raise ValueError(f"{label}: {text!r} is not a valid {kind}") from None
    if not math.isfinite(value):
        raise ValueError(f"{label}: {text!r} is not a finite {kind}")
    return value


def _check_limits(name: str, value, label: str) -> None:
    if name not in _LIMITS:
        return
    low, high, closed = _LIMITS[name]
    if not ((value >= low if closed else value > low) and value <= high):
        bound = f"in [{low:g}, {high:g}]" if math.isfinite(high) else f"> {low:g}"
        raise ValueError(f"{label} must be {bound}, got {value}")


def apply_params(planner: ob.Planner, params: Mapping[str, object], planner_name: str | None = None,
                 label: str = "planner.params") -> None:
    """Set each OMPL parameter `name: value` on `planner`, as ``params().setParam(name, str(value))`` does.

    An unknown name is a one-line ValueError listing the planner's parameters; `planner_name` (default
    OMPL's name of it) and `label` (the setting, ``planner.params``) name them in errors.
    """
    if not params:
        return
    known = param_names(planner)
    who = planner_name or planner.getName()
    for name, value in params.items():
        if name not in known:
            raise ValueError(f"{label}: planner {who} has no parameter {name!r}; "
                             f"its parameters: {', '.join(known) or 'none'}")
        setter = _setter(planner, name)
        if setter is None:
            raise ValueError(f"{label}.{name}: OMPL's Python bindings have no setter for it on "
                             f"planner {who}")
        attr, kind = setter
        converted = _convert(str(value), kind, f"{label}.{name}")
        _check_limits(name, converted, f"{label}.{name}")
        getattr(planner, attr)(converted)
