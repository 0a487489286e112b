"""planners.space.GridPlanningSpace: inflation, validity, snapping, OMPL set-up, errors."""

import numpy as np
import pytest
from scipy import ndimage

from planners.paths import path_cells
from planners.space import GridPlanningSpace

RES = 0.05
RADIUS = 0.18  # 3.6 cells


def _corridor(width_cells: int, size: int = 60) -> np.ndarray:
    """Two walls along x leaving a corridor `width_cells` wide in y, centred at row 30."""
    p = np.full((size, size), 0.9)
    lo = 30 - width_cells // 2
    p[lo : lo + width_cells, :] = 0.05
    return p


def _corridor_points(width_cells: int) -> np.ndarray:
    lo = (30 - width_cells // 2) * RES
    xs = np.linspace(0.5, 2.5, 41)
    ys = np.linspace(lo, lo + width_cells * RES, 4 * width_cells + 1)
    return np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)


@pytest.mark.parametrize("width_cells", [1, 2, 5, 7])
def test_corridor_narrower_than_robot_is_invalid(width_cells):
    assert width_cells * RES < 2 * RADIUS
    space = GridPlanningSpace(_corridor(width_cells), (0.0, 0.0), RES, RADIUS)
    assert not space.is_valid(_corridor_points(width_cells)).any()
    if width_cells == 1:
        assert not space.free_mask[30].any()


def test_corridor_wide_enough_is_valid():
    space = GridPlanningSpace(_corridor(8), (0.0, 0.0), RES, RADIUS)  # 0.40 m >= 0.36 m
    assert space.is_valid(_corridor_points(8)).any()
    assert space.is_valid((1.5, 1.5))  # on the corridor's centre line (y = 30 cells)


def test_inflation_is_a_disk_of_robot_radius():
    p = np.zeros((41, 41))
    p[20, 20] = 1.0
    space = GridPlanningSpace(p, (0.0, 0.0), RES, RADIUS)
    rr, cc = np.mgrid[0:41, 0:41]
    blocked = np.hypot(rr - 20, cc - 20) < RADIUS / RES
    np.testing.assert_array_equal(space.free_mask, ~blocked)
    no_radius = GridPlanningSpace(p, (0.0, 0.0), RES, 0.0)
    np.testing.assert_array_equal(no_radius.free_mask, p < 0.5)


@pytest.mark.parametrize("radius", [0.02, 0.05, 0.1, 0.18, 0.37])
def test_inflation_matches_a_disk_dilation_on_a_cluttered_map(radius):
    rng = np.random.default_rng(5)
    p = (rng.random((53, 71)) < 0.03).astype(float)
    rho = radius / RES
    n = int(np.ceil(rho))
    dy, dx = np.mgrid[-n : n + 1, -n : n + 1]
    disk = dx**2 + dy**2 < rho**2 - 1e-9
    disk[n, n] = True
    expected = ~ndimage.binary_dilation(p >= 0.5, structure=disk)
    np.testing.assert_array_equal(GridPlanningSpace(p, (0.0, 0.0), RES, radius).free_mask, expected)


def test_validity_checker_returns_python_bool_and_agrees_with_is_valid():
    space = GridPlanningSpace(_corridor(12), (-1.0, 2.0), RES, RADIUS)
    for xy in [(0.0, 3.5), (0.0, 2.2), (0.4, 3.45)]:
        s = space.state(*xy)
        verdict = space.validity_checker(s)
        assert type(verdict) is bool
        assert verdict == space.is_valid(xy) == space.si.isValid(s)
    assert space.is_valid((0.0, 3.5)) and not space.is_valid((0.0, 2.2))


def test_bounds_never_index_past_the_grid():
    space = GridPlanningSpace(np.zeros((30, 40)), (1.0, -2.0), RES, 0.1)
    bounds = space.space.getBounds()
    x_hi, y_hi = bounds.high[0], bounds.high[1]
    assert int((x_hi - 1.0) / RES) == 39 and int((y_hi + 2.0) / RES) == 29
    for xy in [(x_hi, y_hi), (1.0, -2.0), (x_hi, -2.0)]:
        assert space.validity_checker(space.state(*xy)) is False  # outer half-cell ring: no IndexError


def test_states_map_to_free_cells_with_an_offset_origin():
    rng = np.random.default_rng(0)
    p = (rng.random((50, 70)) < 0.03).astype(float)
    origin = (-3.2, 4.1)
    space = GridPlanningSpace(p, origin, RES, 0.1)
    pts = rng.uniform([origin[0], origin[1]], [origin[0] + 70 * RES, origin[1] + 50 * RES], size=(2000, 2))
    ok = space.is_valid(pts)
    assert ok.any() and not ok.all()
    for xy in pts[ok]:
        cells = path_cells(xy[None], origin, RES, space.shape)  # every cell the point touches
        assert space.free_mask[cells[:, 0], cells[:, 1]].all()


def test_accepted_motions_touch_only_free_cells():
    """OMPL's sampled motion check implies the exact supercover check (the space's guarantee)."""
    rng = np.random.default_rng(4)
    p = np.zeros((80, 80))
    for r, c in rng.integers(5, 75, size=(25, 2)):
        p[r : r + rng.integers(1, 6), c : c + rng.integers(1, 6)] = 1.0
    space = GridPlanningSpace(p, (0.0, 0.0), RES, 0.1)
    accepted = 0
    for _ in range(3000):
        a, b = rng.uniform(0, 4.0, 2), rng.uniform(0, 4.0, 2)
        if not (space.is_valid(a) and space.is_valid(b)):
            continue
        if space.si.checkMotion(space.state(*a), space.state(*b)):
            accepted += 1
            assert space.segment_valid(a, b)
    assert accepted > 50


def test_nearest_valid_snaps_out_of_the_inflated_zone():
    p = np.zeros((60, 60))
    p[:, 30:32] = 1.0  # wall at x = 1.5 .. 1.6
    space = GridPlanningSpace(p, (0.0, 0.0), RES, RADIUS)
    inside_inflation = np.array([1.45, 1.0])
    assert not space.is_valid(inside_inflation)
    snapped = space.nearest_valid(inside_inflation, max_radius=0.4)
    assert snapped is not None and space.is_valid(snapped)
    assert snapped[0] < 1.5  # stays on its own side of the wall
    assert np.hypot(*(snapped - inside_inflation)) <= 0.4
    np.testing.assert_array_equal(space.nearest_valid((0.5, 1.0), 0.1), [0.5, 1.0])  # already valid
    assert space.nearest_valid((1.55, 1.0), max_radius=0.05) is None
    with pytest.raises(ValueError, match="outside the grid"):
        space.nearest_valid((5.0, 1.0), 0.3)


def test_unknown_cells_follow_unknown_is_free():
    p = np.full((60, 60), 0.5)  # P = 0.5 is 'occupied' at the default threshold ...
    unknown = np.zeros((60, 60), dtype=bool)
    unknown[:, :30] = True  # ... but the left half is unknown
    as_free = GridPlanningSpace(p, (0.0, 0.0), RES, 0.1, unknown=unknown, unknown_is_free=True)
    as_blocked = GridPlanningSpace(p * 0.0, (0.0, 0.0), RES, 0.1, unknown=unknown, unknown_is_free=False)
    assert as_free.is_valid((0.7, 1.5)) and not as_free.is_valid((2.2, 1.5))
    assert not as_blocked.is_valid((0.7, 1.5)) and as_blocked.is_valid((2.2, 1.5))
    assert not as_blocked.is_valid((1.55, 1.5))  # unknown space is inflated too


def test_maybe_connected_detects_separated_rooms():
    p = np.zeros((60, 60))
    p[:, 29:31] = 1.0
    closed = GridPlanningSpace(p, (0.0, 0.0), RES, 0.1)
    assert not closed.maybe_connected((0.5, 1.5), (2.5, 1.5))
    assert closed.maybe_connected((0.5, 1.5), (0.5, 0.5))
    p[20:40, 29:31] = 0.0
    assert GridPlanningSpace(p, (0.0, 0.0), RES, 0.1).maybe_connected((0.5, 1.5), (2.5, 1.5))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"p_occupied": np.zeros((3, 4, 5))}, "2-D"),
        ({"p_occupied": np.array([[0.1, np.nan]])}, "NaN"),
        ({"resolution": 0.0}, "resolution"),
        ({"robot_radius": -0.1}, "robot_radius"),
        ({"unknown": np.zeros((2, 2), dtype=bool)}, "unknown"),
        ({"origin_xy": (0.0, np.inf)}, "origin_xy"),
    ],
)
def test_bad_input_gets_a_clear_error(kwargs, message):
    args = {"p_occupied": np.zeros((10, 10)), "origin_xy": (0.0, 0.0), "resolution": RES, "robot_radius": 0.1}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        GridPlanningSpace(**args)
