"""planners.paths: exact supercover rasterisation, path cells, length, resampling."""

import numpy as np
import pytest

from planners.paths import (
    path_cells,
    path_length,
    point_at_distance,
    resample,
    segment_cell_lengths,
    supercover_cells,
)


def _cells(a, b):
    return [tuple(c) for c in supercover_cells(a, b).tolist()]


def _touches(a, b, row, col) -> bool:
    """Brute force: does segment a-b meet the closed square [col, col+1] x [row, row+1]?"""
    t0, t1 = 0.0, 1.0
    d = (b[0] - a[0], b[1] - a[1])
    for axis, lo in ((0, col), (1, row)):
        for p, q in ((-d[axis], a[axis] - lo), (d[axis], lo + 1 - a[axis])):
            if p == 0:
                if q < 0:
                    return False
            elif p < 0:
                t0 = max(t0, q / p)
            else:
                t1 = min(t1, q / p)
    return t0 <= t1


def test_horizontal_segment_covers_one_row():
    assert _cells((0.5, 2.5), (4.5, 2.5)) == [(2, 0), (2, 1), (2, 2), (2, 3), (2, 4)]
    assert _cells((4.5, 2.5), (0.5, 2.5)) == [(2, 4), (2, 3), (2, 2), (2, 1), (2, 0)]


def test_vertical_segment_covers_one_column_in_order():
    assert _cells((1.5, 0.2), (1.5, 3.7)) == [(0, 1), (1, 1), (2, 1), (3, 1)]
    assert _cells((1.5, 3.7), (1.5, 0.2)) == [(3, 1), (2, 1), (1, 1), (0, 1)]


def test_diagonal_through_corners_adds_both_neighbours():
    # 45 degrees through the corners (1, 1) and (2, 2): each crossing touches both side cells.
    expected = [(0, 0), (1, 0), (0, 1), (1, 1), (2, 1), (1, 2), (2, 2)]
    assert _cells((0.5, 0.5), (2.5, 2.5)) == expected
    assert _cells((2.5, 2.5), (0.5, 0.5)) == expected[::-1]
    anti = _cells((0.5, 2.5), (2.5, 0.5))
    assert anti[0] == (2, 0) and anti[-1] == (0, 2)
    assert set(anti) == {(2, 0), (1, 0), (2, 1), (1, 1), (0, 1), (1, 2), (0, 2)}


def test_shallow_slope_hand_computed():
    # y = 0.3 + (x - 0.2) * 1.1 / 2.9 crosses y = 1 at x = 2.045: cells (0,0) (0,1) (0,2) (1,2) (1,3)
    assert _cells((0.2, 0.3), (3.1, 1.4)) == [(0, 0), (0, 1), (0, 2), (1, 2), (1, 3)]


def test_point_segment_touches_its_cell():
    assert _cells((2.3, 4.6), (2.3, 4.6)) == [(4, 2)]


def _brute_force(a, b) -> set:
    r_lo, r_hi = int(np.floor(min(a[1], b[1]))) - 1, int(np.floor(max(a[1], b[1]))) + 1
    c_lo, c_hi = int(np.floor(min(a[0], b[0]))) - 1, int(np.floor(max(a[0], b[0]))) + 1
    return {(r, c) for r in range(r_lo, r_hi + 1) for c in range(c_lo, c_hi + 1) if _touches(a, b, r, c)}


def test_random_segments_match_brute_force_and_dense_sampling():
    rng = np.random.default_rng(7)
    for _ in range(150):
        a, b = rng.uniform(-2.0, 7.0, size=2), rng.uniform(-2.0, 7.0, size=2)
        got = supercover_cells(a, b)
        got_set = {tuple(c) for c in got.tolist()}
        assert len(got_set) == len(got), "cells must be unique"
        assert got_set == _brute_force(a, b)
        t = np.linspace(0.0, 1.0, 5001)
        dense = np.floor(a + t[:, None] * (b - a)).astype(int)
        assert {(int(y), int(x)) for x, y in dense} <= got_set


def test_grid_aligned_segments_match_brute_force():
    # End points on cell corners / edges: corner crossings and segments lying on grid lines
    # cover every cell they touch (closed cells), deterministically.
    rng = np.random.default_rng(11)
    for _ in range(150):
        a, b = rng.integers(-4, 12, size=2) / 2.0, rng.integers(-4, 12, size=2) / 2.0
        got = supercover_cells(a, b)
        assert {tuple(c) for c in got.tolist()} == _brute_force(a, b)
        np.testing.assert_array_equal(got, supercover_cells(a, b))
    assert _cells((0.5, 2.0), (2.5, 2.0)) == [(1, 0), (2, 0), (1, 1), (2, 1), (1, 2), (2, 2)]


def test_cells_are_ordered_along_the_segment():
    rng = np.random.default_rng(3)
    for _ in range(100):
        a, b = rng.uniform(0, 20, 2), rng.uniform(0, 20, 2)
        cells, lengths = segment_cell_lengths(a, b)
        centre_t = []
        d = b - a
        for (r, c), length in zip(cells, lengths, strict=True):
            if length > 1e-9:  # where the segment enters the cell (parameter t)
                lo = max(
                    min((c - a[0]) / d[0], (c + 1 - a[0]) / d[0]),
                    min((r - a[1]) / d[1], (r + 1 - a[1]) / d[1]),
                )
                centre_t.append(lo)
        assert np.all(np.diff(centre_t) >= -1e-12)


def test_cell_lengths_are_exact_and_sum_to_the_segment_length():
    _, lengths = segment_cell_lengths((0.5, 2.5), (4.5, 2.5))
    np.testing.assert_allclose(lengths, [0.5, 1, 1, 1, 0.5])
    rng = np.random.default_rng(1)
    for _ in range(50):
        a, b = rng.uniform(0, 30, 2), rng.uniform(0, 30, 2)
        _, lengths = segment_cell_lengths(a, b)
        assert lengths.min() >= 0
        assert lengths.sum() == pytest.approx(np.hypot(*(b - a)), rel=1e-9)


def test_path_cells_are_unique_ordered_and_clipped():
    # Cell units u = (x + 1) / 0.5, v = (y - 2) / 0.5: the triangle (0.5, 0.5) -> (4.5, 0.5) ->
    # (4.5, 4.5) -> back. Column 4 lies off the 4 x 4 grid, so the second leg vanishes and the
    # diagonal leg enters the grid at the corner (4, 4), touching (3, 3) first.
    path = np.array([[-0.75, 2.25], [1.25, 2.25], [1.25, 4.25], [-0.75, 2.25]])
    cells = path_cells(path, (-1.0, 2.0), 0.5, (4, 4))
    expected = [
        (0, 0),
        (0, 1),
        (0, 2),
        (0, 3),
        (3, 3),
        (2, 3),
        (3, 2),
        (2, 2),
        (1, 2),
        (2, 1),
        (1, 1),
        (1, 0),
    ]
    assert [tuple(c) for c in cells.tolist()] == expected


def test_path_cells_outside_grid_is_empty_and_nan_is_rejected():
    assert path_cells(np.array([[50.0, 50.0], [60.0, 55.0]]), (0, 0), 0.05, (10, 10)).shape == (0, 2)
    with pytest.raises(ValueError, match="NaN"):
        path_cells(np.array([[0.0, 0.0], [np.nan, 1.0]]), (0, 0), 0.05, (10, 10))


def test_path_length_and_resample_round_trip():
    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    assert path_length(path) == pytest.approx(7.0)
    dense = resample(path, 0.5)  # 0.5 divides both legs: the corner is a sample
    assert path_length(dense) == pytest.approx(7.0)
    np.testing.assert_allclose(dense[0], path[0])
    np.testing.assert_allclose(dense[-1], path[-1])
    assert len(dense) == 15
    gaps = np.hypot(*np.diff(dense, axis=0).T)
    np.testing.assert_allclose(gaps, 0.5)


def test_resample_keeps_end_and_never_exceeds_spacing():
    path = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.5, -1.0]])  # includes a repeated point
    dense = resample(path, 0.3)
    np.testing.assert_allclose(dense[-1], [2.5, -1.0])
    along = np.hypot(*np.diff(dense, axis=0).T)
    assert along.max() <= 0.3 + 1e-12
    assert path_length(dense) <= path_length(path) + 1e-9
    straight = resample(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.3)
    np.testing.assert_allclose(straight[:, 0], [0.0, 0.3, 0.6, 0.9, 1.0])
    with pytest.raises(ValueError, match="spacing"):
        resample(path, 0.0)


def test_point_at_distance_interpolates_and_clamps():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    np.testing.assert_allclose(point_at_distance(path, 1.0), [1.0, 0.0])
    np.testing.assert_allclose(point_at_distance(path, 3.0), [2.0, 1.0])
    np.testing.assert_allclose(point_at_distance(path, -5.0), [0.0, 0.0])
    np.testing.assert_allclose(point_at_distance(path, 99.0), [2.0, 2.0])
