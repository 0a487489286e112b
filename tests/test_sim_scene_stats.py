"""Real-floor statistics on hand-built grids with known answers."""

import numpy as np
import pytest
from scipy import ndimage

from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.scene_stats import (
    REAL_FLOORS,
    clutter_mask,
    format_comparison,
    manhattan_share,
    scene_statistics,
    summarize,
)

RES = 0.05


def walled_room(inner_cells: int, wall: int = 2, margin: int = 5) -> np.ndarray:
    """A square room: `inner_cells` free cells a side inside `wall`-thick walls, unknown around it."""
    side = inner_cells + 2 * wall
    gt = np.full((side + 2 * margin,) * 2, UNKNOWN, dtype=np.uint8)
    gt[margin:margin + side, margin:margin + side] = OCCUPIED
    gt[margin + wall:margin + wall + inner_cells, margin + wall:margin + wall + inner_cells] = FREE
    return gt


def test_footprint_free_area_and_no_clutter_in_an_empty_room():
    gt = walled_room(100)  # 5 m x 5 m inside 10 cm walls
    s = scene_statistics(gt, RES)
    assert s["free_area_m2"] == pytest.approx(25.0)
    assert s["footprint_m2"] == pytest.approx(5.2 ** 2)
    assert s["clutter_share"] == 0.0 and s["clutter_blobs_per_100m2"] == 0.0


def test_free_standing_blocks_are_clutter_and_wall_attached_ones_are_not():
    gt = walled_room(100)
    gt[40:60, 40:60] = OCCUPIED  # 1 m x 1 m in the middle of the room
    gt[70:80, 80:90] = OCCUPIED  # a second, smaller blob
    gt[7:20, 30:40] = OCCUPIED  # against the wall: part of the outline's blob
    mask, blobs = clutter_mask(gt)
    assert blobs == 2
    assert mask.sum() == 400 + 100
    s = scene_statistics(gt, RES)
    assert s["clutter_share"] == pytest.approx(500 * RES**2 / 5.2**2)
    assert s["clutter_blobs_per_100m2"] == pytest.approx(100 * 2 / s["free_area_m2"])


def test_clearance_of_a_corridor():
    gt = np.full((30, 400), OCCUPIED, dtype=np.uint8)
    gt[5:25, :] = FREE  # 1 m wide, open at both ends of the grid (beyond the grid nothing is free)
    s = scene_statistics(gt, RES)
    # Across the corridor the 20 cells lie 1, 2, ..., 10, 10, ..., 1 cells from the walls.
    assert s["clearance_median_m"] == pytest.approx(0.05 * 5.5, abs=0.03)
    assert s["clearance_p90_m"] <= 0.5 + 1e-9
    assert s["share_clearance_below_0_3"] == pytest.approx(0.5, abs=0.02)  # 1..5 cells from a wall
    assert s["share_navigable"] == pytest.approx(0.7, abs=0.02)  # 4..10 cells (>= 0.18 m): 14 of 20


def test_manhattan_share_axis_aligned_rotated_and_round():
    room = walled_room(160, wall=4)
    assert manhattan_share(room) > 0.9
    # The same room turned by 30 degrees keeps one dominant pair of axes.
    turned = ndimage.rotate(room, 30, order=0, reshape=True, cval=UNKNOWN)
    assert manhattan_share(turned) > 0.8
    # A disk has every orientation: about 20 of 90 degrees lie within 10 degrees of any axis.
    yy, xx = np.mgrid[-100:101, -100:101]
    disk = np.where(np.hypot(yy, xx) < 80, OCCUPIED, FREE).astype(np.uint8)
    assert 0.15 < manhattan_share(disk) < 0.35


def test_summary_and_table():
    rows = [scene_statistics(walled_room(n), RES) for n in (60, 80, 100)]
    summary = summarize(rows)
    assert summary["free_area_m2"][1] == pytest.approx(16.0)
    text = format_comparison(summary, 3)
    assert "Manhattan share of wall edges" in text and f"of {len(REAL_FLOORS)} medians" in text


def test_a_grid_without_free_cells_is_refused():
    with pytest.raises(ValueError, match="free cells"):
        scene_statistics(np.zeros((10, 10), dtype=np.uint8), RES)
