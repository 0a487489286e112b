"""Metrics (docs/architecture.md, "Metrics") on hand-made grids and trajectories with known answers."""

import math

import numpy as np
import pytest

from upen_pipeline.eval.metrics import (
    ate,
    coverage,
    coverage_percent,
    heading_error_deg,
    map_accuracy,
    map_iou,
    path_length,
    soft_spl,
    spl,
    success,
)
from upen_pipeline.geometry import GridSpec
from upen_pipeline.mapping.grid import resample_to

# GT: 0 void, 1 occupied, 2 free.     Prediction: 0 = not classified.
GT = np.array([[1, 1, 2, 2], [1, 2, 2, 2], [0, 2, 2, 1]])
PRED = np.array([[1, 2, 2, 0], [1, 2, 0, 2], [1, 2, 2, 0]])


def test_coverage_area_and_percent():
    observed = np.zeros((10, 10), dtype=bool)
    observed[:4, :5] = True  # 20 cells
    assert coverage(observed, 0.0025) == pytest.approx(0.05)
    reference = np.zeros((10, 10), dtype=bool)
    reference[:, :8] = True  # 80 cells
    assert coverage_percent(observed, reference) == pytest.approx(25.0)
    assert coverage_percent(np.ones((10, 10), bool), reference) == 100.0  # clipped
    # Different grids: areas, not counts, are compared.
    assert (
        coverage_percent(observed, reference[:5], observed_cell_area=0.01, reference_cell_area=0.04) == 12.5
    )
    with pytest.raises(ValueError, match="empty"):
        coverage_percent(observed, np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="cell_area"):
        coverage(observed, 0.0)


def test_map_accuracy_counts_classified_correct_cells_only():
    # Correct classified cells: (0,0) 1, (0,2) 2, (1,0) 1, (1,1) 2, (1,3) 2, (2,1) 2, (2,2) 2 -> 7.
    # (0,1) wrong, (2,0) occupied on void: wrong; unknown predictions never count.
    assert map_accuracy(PRED, GT, 0.0025) == pytest.approx(7 * 0.0025)
    assert map_accuracy(np.zeros_like(GT), np.zeros_like(GT), 1.0) == 0.0  # void == unknown is not credit
    with pytest.raises(ValueError, match="same shape"):
        map_accuracy(PRED, GT[:2], 1.0)
    with pytest.raises(ValueError, match="integer labels"):
        map_accuracy(PRED.astype(float), GT, 1.0)


def test_map_iou_known_values_and_absent_classes():
    iou = map_iou(PRED, GT)
    # occupied: pred {(0,0),(1,0),(2,0)}, gt {(0,0),(0,1),(1,0),(2,3)}: inter 2, union 5.
    # free: pred {(0,1),(0,2),(1,1),(1,3),(2,1),(2,2)},
    #       gt {(0,2),(0,3),(1,1..3),(2,1),(2,2)}: inter 5, union 8.
    assert iou.occupied == pytest.approx(2 / 5)
    assert iou.free == pytest.approx(5 / 8)
    assert iou.mean == pytest.approx((2 / 5 + 5 / 8) / 2)
    # Restricted to a region (e.g. the explored cells).
    region = PRED != 0
    r = map_iou(PRED, GT, region)
    assert r.occupied == pytest.approx(2 / 4) and r.free == pytest.approx(5 / 6)
    # No occupied anywhere: occupied IoU is undefined (NaN, not 0) and the mean ignores it.
    only_free = np.full((2, 2), 2)
    r = map_iou(only_free, only_free)
    assert math.isnan(r.occupied) and r.free == 1.0 and r.mean == 1.0
    assert all(math.isnan(v) for v in map_iou(np.zeros((2, 2), int), np.zeros((2, 2), int)))
    # Present in GT but never predicted: a real 0.
    assert map_iou(np.full((2, 2), 2), np.array([[1, 2], [2, 2]])).occupied == 0.0


def test_resample_to_other_grid_nearest():
    pred_spec = GridSpec((0.0, 0.0), 0.1, (4, 6))
    pred = np.arange(24).reshape(4, 6)
    # Same cells, GT grid shifted by one column and half the size.
    gt_spec = GridSpec((0.1, 0.0), 0.1, (2, 6))
    out = resample_to(pred, pred_spec, gt_spec)
    assert np.array_equal(out[:, :5], pred[:2, 1:]) and np.all(out[:, 5] == 0)  # beyond the map: unknown
    # Finer GT grid: each pred cell covers 2x2 GT cells.
    fine = resample_to(pred, pred_spec, GridSpec((0.0, 0.0), 0.05, (8, 12)))
    assert np.array_equal(fine, np.kron(pred, np.ones((2, 2), int)))
    # Prediction map frame rotated +90 deg about the GT origin: GT point (x, y) is pred point (y, -x).
    rotated = resample_to(
        pred, pred_spec, GridSpec((-0.4, 0.0), 0.1, (6, 4)), pred_frame_pose=(0, 0, np.pi / 2)
    )
    assert rotated[0, 3] == pred[0, 0]  # GT cell centre (-0.05, 0.05) -> pred (0.05, 0.05)
    assert rotated[5, 3] == pred[0, 5]  # GT (-0.05, 0.55) -> pred (0.55, 0.05)
    assert rotated[0, 0] == pred[3, 0]  # GT (-0.35, 0.05) -> pred (0.05, 0.35)
    with pytest.raises(ValueError, match="pred_spec"):
        resample_to(pred, gt_spec, gt_spec)


def test_success_spl_soft_spl():
    assert success(True, 0.15) == 1.0
    assert success(True, 0.2) == 1.0
    assert success(True, 0.21) == 0.0
    assert success(False, 0.0) == 0.0  # a timeout next to the goal is not a success
    assert spl(1.0, 5.0, 8.0) == pytest.approx(5 / 8)
    assert spl(1.0, 5.0, 4.0) == 1.0  # shorter than "shortest" (discretisation): capped
    assert spl(0.0, 5.0, 5.0) == 0.0
    assert soft_spl(1.0, 4.0, 8.0) == pytest.approx(0.75 * 0.5)
    assert soft_spl(6.0, 4.0, 2.0) == 0.0  # ended farther than it started
    assert soft_spl(0.0, 4.0, 4.0) == 1.0
    with pytest.raises(ValueError, match="shortest_path_length"):
        spl(1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="distance_to_goal"):
        success(True, float("nan"))


def test_path_length_ate_heading():
    assert path_length([[0, 0], [3, 4], [3, 5]]) == pytest.approx(6.0)
    assert path_length([[1, 1, 0]]) == 0.0
    true = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], dtype=float)
    est = true + np.array([[0, 0, 0], [0, 1, 0], [0, -1, 0], [1, 1, 0.1]])
    assert ate(est, true) == pytest.approx(np.sqrt((0 + 1 + 1 + 2) / 4))
    assert ate(true, true) == 0.0
    assert heading_error_deg(np.radians(179.0), np.radians(-179.0)) == pytest.approx(2.0)
    assert heading_error_deg(0.0, np.pi) == pytest.approx(180.0)
    assert np.allclose(heading_error_deg(np.radians([10.0, -10.0]), 0.0), [10.0, 10.0])
    with pytest.raises(ValueError, match="estimated and true"):
        ate(est[:3], true)
