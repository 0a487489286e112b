"""How often time, not the iteration bound, ended planning in this process.

Solves stop after `max_iterations`, so a seed gives the same paths on any machine, unless a solve
reaches its time limit first (its share of a replan's budget, on a slow or loaded machine) or a
planning call's budget is spent before a solve starts. Either way the paths depend on the machine's
speed and load, and one changed choice changes the rest of an episode: read `time_cuts()` before and
after a run to know whether it is exactly reproducible.
"""

from __future__ import annotations

import time

from ompl import base as ob

from .traits import termination_condition

_cuts = 0


def time_cuts() -> int:
    """Solves ended by time or skipped for want of time, in this process so far."""
    return _cuts


def count_time_cuts(n: int = 1) -> None:
    """Record `n` solves that time decided (e.g. skipped because the planning call's budget was spent)."""
    global _cuts
    _cuts += n


def solve_bounded(solver: ob.Planner, name: str, max_iterations: int | None, time_limit: float) -> None:
    """`solver.solve` under `termination_condition` (iterations or `time_limit` s, whichever is first),
    counted as a time cut when it ran for its whole time limit."""
    start = time.perf_counter()
    solver.solve(termination_condition(name, max_iterations, time_limit))
    if time.perf_counter() - start >= time_limit:
        count_time_cuts()
