"""What each planner can safely do from Python (OMPL 2.0.1), by the OMPL planner it is or derives from.

Verified behaviour this module encodes:
* PRM / PRMstar run a second thread that calls back into Python; with a Python objective or a
  Python termination condition they hang forever. They only get C++ (timed) terminations and no
  Python objective, so their results are not reproducible, and they always spend their whole time
  limit; a planning call's `deadline` (candidates.py) splits its time among their solves. Any
  planner OMPL specifies as multithreaded is treated the same way.
* RRT, RRTConnect, the KPIECE family ignore optimisation objectives; AORRTC is unreliable with
  Python objectives ("Invalid goal" / zero-length paths). They plan without the objective.
* Only RRT, RRTstar, InformedRRTstar, SORRTstar and KPIECE1 grow one tree from the start under a
  goal that is never reached (measured): they alone can give goal-free exploration branches.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

from ompl import base as ob

from .registry import PLANNERS, planner_info, probe_planner

# Planners that minimise the objective set on the problem definition.
_OPTIMISING = frozenset({"RRTstar", "InformedRRTstar", "SORRTstar", "BITstar", "FMT", "BFMT"})
# Planners that call Python back from a worker thread and deadlock on the GIL.
_PYTHON_CALLBACKS_DEADLOCK = frozenset({"PRM", "PRMstar"})
_UNRELIABLE_WITH_PYTHON_OBJECTIVE = frozenset({"AORRTC"})
_GROWS_ONE_TREE = frozenset({"RRT", "RRTstar", "InformedRRTstar", "SORRTstar", "KPIECE1"})
CANDIDATE_SOURCES = ("auto", "tree", "goals")

_warned_objective: set[str] = set()


def _base(name: str) -> str | None:
    return planner_info(name).ompl_planner


def python_callbacks_safe(name: str) -> bool:
    """Whether planner `name` may get Python termination conditions (False: PRM family, threads)."""
    info = planner_info(name)
    return not (info.multithreaded or info.ompl_planner in _PYTHON_CALLBACKS_DEADLOCK)


def deterministic(name: str) -> bool:
    """Whether planner `name` gives the same paths for the same seed: its solves stop after a number
    of iterations. False where only a time limit can stop them (PRM, PRMstar: their roadmap thread)."""
    return python_callbacks_safe(name)


def objective_support(name: str) -> bool:
    """Whether planner `name` can use (and honours) a Python optimisation objective."""
    return objective_limitation(name) is None


def objective_limitation(name: str) -> str | None:
    """Why planner `name` is run without a Python objective (None when it can use one)."""
    base = _base(name)
    if not python_callbacks_safe(name):
        return "deadlocks with Python objectives in OMPL 2.0.1"
    if base in _UNRELIABLE_WITH_PYTHON_OBJECTIVE:
        return "is unreliable with Python objectives in OMPL 2.0.1"
    if base not in _OPTIMISING:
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
    base = _base(name)
    return {"KNearest": False} if base is not None and hasattr(PLANNERS[base], "setKNearest") else {}


def grows_tree(name: str) -> bool:
    """Whether planner `name` grows one tree from the start (goal-free exploration branches)."""
    return _base(name) in _GROWS_ONE_TREE


def candidate_source(name: str, setting: str = "auto") -> str:
    """Where exploration candidates of planner `name` come from: "tree" (branches of one tree from the
    start) or "goals" (paths to spread-out goals); "auto" is tree for the planners that grow one."""
    if setting not in CANDIDATE_SOURCES:
        raise ValueError(f"planner.candidates_from must be one of {', '.join(CANDIDATE_SOURCES)}, "
                         f"got {setting!r}")
    if setting == "auto":
        return "tree" if grows_tree(name) else "goals"
    if setting == "tree" and not grows_tree(name):
        raise ValueError(f"planner.candidates_from=tree: planner {name} does not grow one tree from the "
                         f"start (those that do: {', '.join(sorted(_GROWS_ONE_TREE))} and their "
                         "subclasses); use goals or auto")
    return setting


def check_planner(name: str, params: Mapping[str, object] | None = None,
                  candidates_from: str = "auto") -> None:
    """Every error planner `name` with OMPL `params` and `candidates_from` would meet in a run, raised
    now (one line each): an unknown name or path, a bad parameter, a tree asked of a planner without one."""
    probe_planner(name, params)
    candidate_source(name, candidates_from)


def termination_condition(
    name: str, max_iterations: int | None, time_limit: float
) -> ob.PlannerTerminationCondition:
    """Stop after `max_iterations` planner iterations or `time_limit` seconds, whichever is first.

    The iteration count is what makes runs reproducible; the time cap guarantees return. For the
    PRM family only the time cap applies (a Python counter would deadlock), so they are not
    reproducible (`deterministic`).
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
