"""Evaluation metrics as docs/architecture.md ("Metrics") defines them (deliberately not the authors' code).

Class labels: 0 unknown, 1 occupied, 2 free. Map metrics compare label grids of the same GridSpec;
use `upen_pipeline.mapping.grid.resample_to` first when the agent's map and the ground-truth grid differ
in frame or cells.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from upen_pipeline.geometry import wrap_angle
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN

STALL_GROWTH_M2 = 0.5  # coverage growth below this over a run of steps: the run is a stall
# The project's criterion of a stall that matters: this many steps while this much floor in reach is left.
STALL_STEPS, STALL_LEFT_M2 = 300, 10.0


def _labels(array, name: str) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim != 2:
        raise ValueError(f"{name} must be a 2-D label grid (H, W), got shape {array.shape}")
    if not (np.issubdtype(array.dtype, np.integer) or array.dtype == bool):
        raise ValueError(f"{name} must hold integer labels 0/1/2, got dtype {array.dtype}")
    return array


def _same_shape(a: np.ndarray, b: np.ndarray, names: str) -> None:
    if a.shape != b.shape:
        raise ValueError(f"{names} must have the same shape, got {a.shape} and {b.shape} (use resample_to)")


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def _non_negative(value: float, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value}")
    return value


# --- maps -----------------------------------------------------------------------------------------


def coverage(observed_mask, cell_area: float) -> float:
    """Area (m^2) of the cells observed by ground-projected depth."""
    return float(np.count_nonzero(observed_mask)) * _positive(cell_area, "cell_area")


def coverage_percent(
    observed_mask, gt_reference_mask, observed_cell_area: float = 1.0, reference_cell_area: float = 1.0
) -> float:
    """Observed area / reference (navigable-and-visible) area x 100, clipped to 100.

    The two masks may live on different grids; give their cell areas when these differ.
    """
    reference = coverage(gt_reference_mask, reference_cell_area)
    if reference == 0:
        raise ValueError("gt_reference_mask is empty: coverage percent needs a non-empty reference area")
    return min(100.0, 100.0 * coverage(observed_mask, observed_cell_area) / reference)


def map_accuracy(pred_classes, gt_classes, cell_area: float) -> float:
    """Area (m^2) of cells the map has classified (label != unknown) whose label equals the GT."""
    pred, gt = _labels(pred_classes, "pred_classes"), _labels(gt_classes, "gt_classes")
    _same_shape(pred, gt, "pred_classes and gt_classes")
    correct = (pred != UNKNOWN) & (pred == gt)
    return float(np.count_nonzero(correct)) * _positive(cell_area, "cell_area")


class MapIoU(NamedTuple):
    """Intersection over union as fractions in [0, 1] (x100 for %); NaN where a class is absent."""

    occupied: float
    free: float
    mean: float


def map_iou(pred_classes, gt_classes, region=None) -> MapIoU:
    """Occupied and free IoU and their mean, over all cells (or over the boolean `region`).

    Unknown cells of the prediction count as misses of the GT class there. A class absent from both
    maps has an undefined IoU (NaN, not 0); the mean averages the defined ones (NaN if none).
    """
    pred, gt = _labels(pred_classes, "pred_classes"), _labels(gt_classes, "gt_classes")
    _same_shape(pred, gt, "pred_classes and gt_classes")
    if region is not None:
        region = np.asarray(region, dtype=bool)
        _same_shape(pred, region, "pred_classes and region")
        pred, gt = pred[region], gt[region]
    ious = []
    for label in (OCCUPIED, FREE):
        p, g = pred == label, gt == label
        union = np.count_nonzero(p | g)
        ious.append(np.count_nonzero(p & g) / union if union else float("nan"))
    defined = [v for v in ious if not np.isnan(v)]
    return MapIoU(ious[0], ious[1], float(np.mean(defined)) if defined else float("nan"))


# --- navigation -----------------------------------------------------------------------------------


def success(called_stop: bool, distance_to_goal: float, radius: float = 0.2) -> float:
    """1.0 when the agent issued STOP within `radius` (geodesic metres) of the goal, else 0.0."""
    distance = _non_negative(distance_to_goal, "distance_to_goal")
    return 1.0 if bool(called_stop) and distance <= _positive(radius, "radius") else 0.0


def spl(success_value: float, shortest_path_length: float, path_length: float) -> float:
    """Success weighted by path length: S * l / max(l, p)."""
    shortest = _positive(shortest_path_length, "shortest_path_length")
    travelled = _non_negative(path_length, "path_length")
    return float(success_value) * shortest / max(shortest, travelled)


def soft_spl(distance_to_goal: float, shortest_path_length: float, path_length: float) -> float:
    """Habitat's SoftSPL: max(0, 1 - d_T / d_0) * d_0 / max(d_0, p) (no STOP needed)."""
    d0 = _positive(shortest_path_length, "shortest_path_length")
    d_final = _non_negative(distance_to_goal, "distance_to_goal")
    travelled = _non_negative(path_length, "path_length")
    return max(0.0, 1.0 - d_final / d0) * d0 / max(d0, travelled)


def path_length(positions) -> float:
    """Sum of the Euclidean step lengths along (N, 2 or 3) positions (the travelled p of SPL)."""
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[0] == 0:
        raise ValueError(f"positions must be (N, D) with N >= 1, got shape {p.shape}")
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


# --- localisation ---------------------------------------------------------------------------------


def _trajectories(estimated, true) -> tuple[np.ndarray, np.ndarray]:
    est, ref = np.asarray(estimated, dtype=float), np.asarray(true, dtype=float)
    if est.ndim != 2 or est.shape[1] < 2 or est.shape != ref.shape or est.shape[0] == 0:
        raise ValueError(
            f"estimated and true must both be (N, 3) poses with N >= 1, got {est.shape} and {ref.shape}"
        )
    return est, ref


def ate(estimated, true) -> float:
    """RMS translation error (m) between estimated and true (N, 3) poses in the same frame (no alignment)."""
    est, ref = _trajectories(estimated, true)
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - ref[:, :2]) ** 2, axis=1))))


def heading_error_deg(estimated_yaw, true_yaw):
    """|wrap(estimated - true)| in degrees (scalar or array); e.g. the final heading error."""
    error = np.degrees(
        np.abs(wrap_angle(np.asarray(estimated_yaw, dtype=float) - np.asarray(true_yaw, dtype=float)))
    )
    return float(error) if np.ndim(error) == 0 else error
