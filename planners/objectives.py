"""OMPL optimisation objectives that integrate a numpy cost map along motions.

They subclass ``ob.OptimizationObjective`` directly: in OMPL 2.0.1 a Python subclass of
``StateCostIntegralObjective`` is never dispatched from C++ (it silently becomes path length).
Set an objective on the ProblemDefinition *before* ``planner.setup()``. Never give one to
PRM / PRMstar (they deadlock on Python callbacks); see ``traits.objective_support``.
"""

from __future__ import annotations

import math

import numpy as np
from ompl import base as ob

# Segments with at most this many samples are integrated in pure Python (no numpy call overhead).
_PYTHON_LOOP_SAMPLES = 96


def _as_cost_map(values: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f"{name} must be a non-empty 2-D (H, W) array, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    if (a < 0).any():
        raise ValueError(f"{name} must be >= 0 everywhere (min {a.min():.3g}): planners add costs")
    return a


class CostMapObjective(ob.OptimizationObjective):
    """Cost of a motion = integral of a per-cell cost along it (cost x metres).

    The integral is the midpoint rule with one sample per cell length, so a segment of length L
    through cells of cost c costs c * L. Points off the grid use the nearest edge cell.
    """

    def __init__(self, si: ob.SpaceInformation, cost_array: np.ndarray, origin_xy, resolution: float) -> None:
        super().__init__(si)
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0 m, got {resolution}")
        self.cost = _as_cost_map(cost_array, "cost_array")
        self._rows = self.cost.tolist()  # nested lists: the cheapest per-sample lookup from Python
        self._x0, self._y0 = float(origin_xy[0]), float(origin_xy[1])
        self._res = float(resolution)
        self._h, self._w = self.cost.shape

    def _to_cells(self, x: float, y: float) -> tuple[float, float]:
        """Continuous (u, v) cell coordinates, clamped inside the grid."""
        u = min(max((x - self._x0) / self._res, 0.0), self._w - 1e-9)
        v = min(max((y - self._y0) / self._res, 0.0), self._h - 1e-9)
        return u, v

    def cell_cost(self, x: float, y: float) -> float:
        u, v = self._to_cells(x, y)
        return self._rows[int(v)][int(u)]

    def segment_cost(self, x1: float, y1: float, x2: float, y2: float) -> float:
        length = math.hypot(x2 - x1, y2 - y1)
        if length == 0.0:
            return 0.0
        u1, v1 = self._to_cells(x1, y1)
        u2, v2 = self._to_cells(x2, y2)
        n = max(1, math.ceil(length / self._res))
        du, dv = (u2 - u1) / n, (v2 - v1) / n
        u, v = u1 + 0.5 * du, v1 + 0.5 * dv  # sample mid-points: convex combinations stay on the grid
        if n <= _PYTHON_LOOP_SAMPLES:
            rows = self._rows
            total = 0.0
            for i in range(n):
                total += rows[int(v + i * dv)][int(u + i * du)]
            return total / n * length
        i = np.arange(n)
        return float(self.cost[(v + i * dv).astype(np.int64), (u + i * du).astype(np.int64)].mean()) * length

    def stateCost(self, s) -> ob.Cost:
        return ob.Cost(self.cell_cost(s[0], s[1]))

    def motionCost(self, s1, s2) -> ob.Cost:
        return ob.Cost(self.segment_cost(s1[0], s1[1], s2[0], s2[1]))


def weighted_sum(si: ob.SpaceInformation, terms) -> ob.MultiOptimizationObjective:
    """MultiOptimizationObjective of (objective, weight) pairs: sum_i w_i * cost_i."""
    total = ob.MultiOptimizationObjective(si)
    for objective, weight in terms:
        if not weight >= 0:
            raise ValueError(f"objective weights must be >= 0, got {weight}")
        if weight > 0:
            total.addObjective(objective, float(weight))
    if total.getObjectiveCount() == 0:
        raise ValueError("at least one objective weight must be > 0")
    return total


def risk_length_objective(
    si: ob.SpaceInformation,
    p_occupied: np.ndarray,
    origin_xy,
    resolution: float,
    w_risk: float = 1.0,
    w_length: float = 1.0,
) -> ob.MultiOptimizationObjective:
    """w_length * path length + w_risk * integral of P(occupied) along the path."""
    p = _as_cost_map(p_occupied, "p_occupied")
    if p.max() > 1.0:
        raise ValueError(f"p_occupied must be a probability in [0, 1] (max {p.max():.3g})")
    return weighted_sum(
        si,
        [
            (ob.PathLengthOptimizationObjective(si), w_length),
            (CostMapObjective(si, p, origin_xy, resolution), w_risk),
        ],
    )


def information_cost(variance: np.ndarray, scale: float | None = None) -> np.ndarray:
    """Per-cell cost 1 - variance / scale, clipped to [0, 1]: cheap where the ensemble disagrees.

    `scale` defaults to the map's maximum variance (all ones when the map has no variance).
    """
    v = _as_cost_map(variance, "variance")
    scale = float(v.max()) if scale is None else float(scale)
    if scale <= 0:
        return np.ones_like(v)
    return 1.0 - np.clip(v / scale, 0.0, 1.0)


def information_objective(
    si: ob.SpaceInformation,
    variance: np.ndarray,
    origin_xy,
    resolution: float,
    w_info: float = 1.0,
    w_length: float = 0.1,
    scale: float | None = None,
) -> ob.MultiOptimizationObjective:
    """w_info * integral of information_cost(variance) + w_length * path length.

    The small length term keeps paths from wandering inside regions that cost nothing.
    """
    cost = information_cost(variance, scale)
    return weighted_sum(
        si,
        [
            (CostMapObjective(si, cost, origin_xy, resolution), w_info),
            (ob.PathLengthOptimizationObjective(si), w_length),
        ],
    )
