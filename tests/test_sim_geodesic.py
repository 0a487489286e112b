import numpy as np
import pytest

from upen_pipeline.sim.geodesic import (
    ClearanceField,
    NavigableGrid,
    clearance_cells,
    navigable_components,
    navigable_mask,
)
from upen_pipeline.sim.scene import Scene

R = 0.18


def room_scene(width=12.0, depth=10.0, inner=(), t=0.1, h=2.5):
    """A floor [0, width] x [0, depth] with outer walls (faces on the floor's edges) and extra wall boxes."""
    floor = [0.0, 0.0, -0.05, width, depth, 0.0]
    rects = [(-t, -t, width + t, 0), (-t, depth, width + t, depth + t)]
    rects += [(-t, 0, 0, depth), (width, 0, width + t, depth)]
    rects += list(inner)
    boxes = [floor] + [[x0, y0, 0.0, x1, y1, h] for x0, y0, x1, y1 in rects]
    return Scene("room", np.array(boxes), ["floor"] + ["wall"] * len(rects), np.array([floor]), h)


def grid(scene, method="fmm", res=0.05):
    gt, spec = scene.ground_truth(scene.grid_spec(res))
    return NavigableGrid(gt, spec, R, method=method)


@pytest.fixture(scope="module")
def open_room():
    return grid(room_scene())


WALL = (5.9, 0.0, 6.1, 7.0)  # from the bottom wall up to y = 7: paths from left to right go over its top


@pytest.fixture(scope="module")
def walled_room():
    return grid(room_scene(inner=[WALL]))


def around_corner(a, b, r=R):
    """Analytic shortest path from a (left of WALL) to b (right of it) for a disc of radius r."""
    c1, c2 = np.array([WALL[0], WALL[3]]), np.array([WALL[2], WALL[3]])
    da, db = np.linalg.norm(a - c1), np.linalg.norm(b - c2)
    ang_a = np.arctan2(a[1] - c1[1], a[0] - c1[0]) % (2 * np.pi)
    ang_b = np.arctan2(b[1] - c2[1], b[0] - c2[0])
    arc_a = (ang_a - np.arccos(r / da)) - np.pi / 2
    arc_b = np.pi / 2 - (ang_b + np.arccos(r / db))
    return np.sqrt(da**2 - r**2) + r * arc_a + (c2[0] - c1[0]) + r * arc_b + np.sqrt(db**2 - r**2)


def test_open_room_geodesic_equals_euclidean(open_room):
    rng = np.random.default_rng(0)
    goal = np.array([1.013, 1.021])
    for _ in range(100):
        p = rng.uniform([0.4, 0.4], [11.6, 9.6])
        d = np.linalg.norm(p - goal)
        if d > 1.0:
            assert open_room.geodesic_distance(p, goal) == pytest.approx(d, rel=0.02)


def test_geodesic_goes_around_a_wall(walled_room):
    goal = np.array([3.0, 2.0])
    for p in [(9.0, 2.0), (8.0, 1.0), (10.0, 5.0), (7.0, 0.5)]:
        p = np.array(p)
        g = walled_room.geodesic_distance(p, goal)
        assert g > 1.4 * np.linalg.norm(p - goal)
        # conservative erosion (<= one cell) makes it slightly longer than the analytic path, never shorter
        assert around_corner(goal, p) * 0.995 <= g <= around_corner(goal, p) * 1.03


def test_dijkstra_is_octile_in_the_open(open_room):
    dij = grid(room_scene(), method="dijkstra")
    goal = np.array([1.025, 1.025])
    for p in [(9.025, 1.025), (9.025, 9.025), (9.025, 4.025)]:
        d = np.linalg.norm(np.array(p) - goal)
        g = dij.geodesic_distance(p, goal)
        assert d - 1e-9 <= g <= 1.0824 * d + 1e-9  # octile metric: exact on axes and diagonals, +8.2 % worst
    assert dij.geodesic_distance((9.025, 1.025), goal) == pytest.approx(8.0)
    assert dij.geodesic_distance((9.025, 4.025), goal) > 1.05 * np.hypot(8, 3)  # FMM is within 1 % here
    assert open_room.geodesic_distance((9.025, 4.025), goal) == pytest.approx(np.hypot(8, 3), rel=0.01)


def test_unreachable_is_inf_and_bad_goals_raise():
    split = grid(room_scene(6.0, 4.0, inner=[(2.9, 0.0, 3.1, 4.0)]))
    assert split.geodesic_distance((1.0, 2.0), (5.0, 2.0)) == np.inf
    assert split.geodesic_distance((1.0, 2.0), (2.0, 2.0)) == pytest.approx(1.0, rel=0.02)
    with pytest.raises(ValueError, match="not on a navigable cell"):
        split.distance_field((3.0, 2.0))  # inside the wall
    with pytest.raises(ValueError, match="not on a navigable cell"):
        split.distance_field((40.0, 2.0))  # off the map


def test_navigable_is_free_space_eroded_by_the_radius(open_room):
    assert not open_room.is_navigable((0.10, 5.0))
    assert not open_room.is_navigable((0.15, 5.0))
    assert open_room.is_navigable((0.25, 5.0))
    assert not open_room.is_navigable((-0.5, 5.0))
    rng = np.random.default_rng(1)
    for _ in range(20):
        assert open_room.is_navigable(open_room.sample_navigable(rng))


def test_clearance_is_a_tight_lower_bound():
    scene = room_scene(6.0, 4.0)
    for res in (0.05, 0.025):
        field = ClearanceField.from_scene(scene, res, 0.25, 2.25)
        pts = np.random.default_rng(0).uniform([0.05, 0.05], [5.95, 3.95], size=(500, 2))
        # distance to the faces
        true = np.min([pts[:, 0], 6.0 - pts[:, 0], pts[:, 1], 4.0 - pts[:, 1]], axis=0)
        c = field(pts)
        assert np.all(c <= true + 1e-9) and np.all(c >= true - res - 1e-9)
    assert field(np.array([100.0, 0.0])) < 0


def test_components_and_island_radius():
    # rooms 2.9, 1.4, 1.4 wide
    scene = room_scene(6.0, 4.0, inner=[(2.9, 0.0, 3.1, 4.0), (4.5, 0.0, 4.6, 4.0)])
    nav = grid(scene)
    big = nav.largest_component()
    assert big[nav.cell_of((1.0, 2.0))] and not big[nav.cell_of((5.3, 2.0))]
    assert nav.component_mask((5.3, 2.0)).sum() < big.sum()
    # left room: navigable x in ~[0.2, 2.7], y in ~[0.2, 3.8] -> half-diagonal ~2.2 m
    assert nav.island_radius((1.0, 2.0)) == pytest.approx(np.hypot(2.5, 3.6) / 2, abs=0.1)
    assert nav.island_radius((3.0, 2.0)) == 0.0


def test_shortest_path_descends_to_the_goal(walled_room):
    a, b = np.array([9.0, 2.0]), np.array([3.0, 2.0])
    path = walled_room.shortest_path(a, b)
    np.testing.assert_allclose(path[-1], b)
    assert all(walled_room.is_navigable(p) for p in path[:-1])
    field = walled_room.distance_field(b)
    values = [field[walled_room.cell_of(p)] for p in path[:-1]]
    assert np.all(np.diff(values) < 0)
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    geo = walled_room.geodesic_distance(a, b)
    assert geo * 0.99 <= length <= geo * 1.09  # a staircase of cell centres
    assert path[:, 1].max() > WALL[3]  # it goes over the top of the wall


def test_shortest_path_edge_cases(walled_room):
    b = np.array([3.0, 2.0])
    start_cell = walled_room.cell_of((9.0, 2.0))
    assert len(walled_room.shortest_path((9.0, 2.0), b, max_cells=5)) == 5  # stopped early, goal not added
    off_grid = walled_room.spec.cell_to_world(np.array([-1, start_cell[1]]))  # a cell below the grid
    assert len(walled_room.shortest_path(off_grid, b)) == 0
    inside = walled_room.shortest_path((9.0, 2.0), b)
    np.testing.assert_allclose(inside[0], walled_room.spec.cell_to_world(np.array(start_cell)))


def test_grid_only_navigability_is_the_navigable_grid_rule():
    assert clearance_cells(0.05) == pytest.approx((0.18 + 0.05) / 0.05)
    for inner in ([], [(2.9, 0.0, 3.1, 4.0), (4.5, 0.0, 4.6, 4.0)]):
        scene = room_scene(6.0, 4.0, inner=inner)
        gt, spec = scene.ground_truth(scene.grid_spec(0.05))
        mask = navigable_mask(gt, 0.05, R)
        assert np.array_equal(mask, NavigableGrid(gt, spec, R).navigable)
        _, n = navigable_components(mask)
        assert n == 1 + len(inner)  # the inner walls cut the room into 1 + len(inner) parts
    diagonal = np.eye(3, dtype=bool)  # touching corners only: three components under 4-connectivity
    assert navigable_components(diagonal)[1] == 3
