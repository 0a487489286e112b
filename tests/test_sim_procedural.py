"""The procedural generator: pinned output, the layout pieces on hand-built cases, 20 test scenes."""

import hashlib

import numpy as np
import pytest
from scipy import ndimage

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.catalog import load_scene, resolve_scenes
from upen_pipeline.sim.furniture import NavigableTracker
from upen_pipeline.sim.geodesic import clearance_cells, navigable_mask
from upen_pipeline.sim.lattice import Rect, metres, tick_range, ticks, uniform_ticks
from upen_pipeline.sim.procedural import generate_scene
from upen_pipeline.sim.rooms import Room, footprint, split_rooms
from upen_pipeline.sim.walls import DOOR_MARGIN, Door, adjacencies, choose_doors, interior, wall_rects

CLASSIC = SceneConfig(style="classic")

RES = 0.05
RADIUS = 0.18
N_SCENES = 20

# sha256 of (boxes float64 bytes, GT at 5 cm, ",".join(kinds)), captured from the generator before it
# was split into modules: a change here means every scene of every split changed.
PINNED = {
    "test:0": (
        "30ef4f5d5e54eb1b340755b9386e510f39495a055ae5a6cda220211df3f6e389",
        "ad92cfb0aafd1785b45d33191840265389fb2a90d54310fe7c68dceab16f5bd8",
        "bd80262f09f0254f7c6ad37dd1a6e7a846b7f73df60cb0449134c162fc926ef3",
    ),
    "test:26": (
        "14bcd5a0fc265619b1e43edcd3dc4e5a605d4ce2f7efd7c4fe2aa89fc1d24a29",
        "b60707d07630b9075d4b6e6474bc96977dddb5162ea6abc3f07d7f32e2deb3ea",
        "62698bb57129b3a669a97bde31566b434b6b6df2d4bc2240ea056a24cd68ea10",
    ),
}


@pytest.fixture(scope="module")
def test_scenes():  # this file tests the classic style (the realistic one: test_realistic_scenes.py)
    scenes = [load_scene(name, CLASSIC) for name in resolve_scenes("test", N_SCENES)]
    return [(s, *s.ground_truth(s.grid_spec(RES))) for s in scenes]


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@pytest.mark.parametrize("name", sorted(PINNED))
def test_generator_output_is_pinned(name):
    scene = load_scene(name, CLASSIC)
    gt, _ = scene.ground_truth(scene.grid_spec(RES))
    assert scene.boxes.dtype == np.float64 and gt.dtype == np.uint8
    got = (_sha(scene.boxes.tobytes()), _sha(gt.tobytes()), _sha(",".join(scene.kinds).encode()))
    assert got == PINNED[name]


# ----- lattice, rooms, walls on hand-built cases --------------------------------------------------
def test_lattice_conversions_are_exact_on_ticks():
    assert ticks(1.2) == 24 and metres(408) == 20.4 and metres(-3) == -0.15
    assert tick_range(0.8, 1.0) == (16, 20) and tick_range(0.81, 0.84) == (17, 17)
    rng = np.random.default_rng(0)
    assert {uniform_ticks(rng, 0.10, 0.20) for _ in range(200)} == set(range(2, 5))
    a, b = Rect(0, 0, 10, 4), Rect(10, 0, 12, 4)
    assert a.area == 40 and not a.overlaps(b) and a.overlaps(b, gap=1)
    assert Rect(1, 1, 3, 3).inside(a) and not b.inside(a)


def test_footprint_blocks_share_edges_and_rooms_tile_each_block():
    rng = np.random.default_rng(3)
    for _ in range(30):
        shape, blocks = footprint(rng, 120.0, 50)
        assert shape in ("rect", "L", "T") and len(blocks) == (1 if shape == "rect" else 2)
        assert all(min(b.w, b.h) >= 50 for b in blocks)
        if len(blocks) == 2:
            a, b = blocks
            assert not a.overlaps(b) and a.overlaps(b, gap=1)  # disjoint but touching
        for block in blocks:
            rooms: list[Room] = []
            split_rooms(rng, block, 240 * 20, 50, rooms)
            assert sum(r.rect.area for r in rooms) == block.area
            assert all(r.rect.inside(block) for r in rooms)
            assert not any(r.rect.overlaps(s.rect) for i, r in enumerate(rooms) for s in rooms[i + 1 :])


def test_two_rooms_get_one_door_and_six_walls():
    rooms = [Room(Rect(0, 0, 40, 40), "room"), Room(Rect(40, 0, 80, 40), "room")]
    edges = adjacencies(rooms, min_overlap=20 + 2 * DOOR_MARGIN)
    assert [(e.a, e.b, e.axis, e.coord, e.lo, e.hi) for e in edges] == [(0, 1, "x", 40, 0, 40)]
    doors = choose_doors(np.random.default_rng(0), rooms, edges, (16, 20))
    assert len(doors) == 1 and doors[0].rooms == (0, 1) and doors[0].axis == "x"
    assert 16 <= doors[0].hi - doors[0].lo <= 20
    assert DOOR_MARGIN <= doors[0].lo and doors[0].hi <= 40 - DOOR_MARGIN
    walls = wall_rects(rooms, [Door("x", 40, 10, 28, (0, 1))], thickness=4)
    # On each line the wall spans [c - 2, c + 2); the shared wall stops flush at the door's edges and
    # the other ends reach over the crossing walls.
    assert sorted(walls, key=lambda r: (r.x0, r.y0)) == [
        Rect(-2, -2, 2, 42),
        Rect(-2, -2, 82, 2),
        Rect(-2, 38, 82, 42),
        Rect(38, -2, 42, 10),
        Rect(38, 28, 42, 42),
        Rect(78, -2, 82, 42),
    ]
    assert interior(rooms[0].rect, 4) == Rect(2, 2, 38, 38)
    island = rooms + [Room(Rect(0, 90, 9, 99), "room")]  # touches neither room: no spanning tree
    assert choose_doors(np.random.default_rng(0), island, edges, (16, 20)) is None


# ----- 20 test scenes ---------------------------------------------------------------------------------
def test_rooms_free_area_walls_and_ceiling(test_scenes):
    cfg = CLASSIC
    for scene, gt, spec in test_scenes:
        assert scene.num_rooms >= 3
        assert scene.num_rooms == sum(r["kind"] == "room" for r in scene.metadata["rooms"])
        free_area = (gt == FREE).sum() * spec.cell_area
        assert cfg.free_area_m2[0] <= free_area <= cfg.free_area_m2[1]
        assert 2.5 <= scene.ceiling_height <= 3.0
        t = scene.metadata["wall_thickness"]
        assert 0.10 - 1e-9 <= t <= 0.20 + 1e-9
        walls = scene.boxes[np.array(scene.kinds) == "wall"]
        thin = np.minimum(walls[:, 3] - walls[:, 0], walls[:, 4] - walls[:, 1])
        np.testing.assert_allclose(thin, t, atol=1e-9)
        np.testing.assert_allclose(walls[:, [2, 5]], [[0.0, scene.ceiling_height]] * len(walls))
        floor = scene.boxes[np.array(scene.kinds) == "floor"]
        assert np.all(floor[:, 5] == 0.0)
        # Exterior walls all round: no free cell touches a cell off the building.
        outside = ndimage.binary_dilation(gt == UNKNOWN, structure=np.ones((3, 3)))
        assert not np.any(outside & (gt == FREE))


def test_navigable_space_is_one_component_reaching_every_room(test_scenes):
    for scene, gt, spec in test_scenes:
        # Independent of the generator's incremental check: EDT from scratch (clearance = EDT - 1 cell).
        edt = ndimage.distance_transform_edt(np.pad(gt == FREE, 1))[1:-1, 1:-1] * RES - RES
        nav = edt >= RADIUS
        assert np.array_equal(nav, navigable_mask(gt, RES, RADIUS))
        _, n = ndimage.label(nav)  # 4-connected
        assert n == 1, scene.name
        xs, ys = spec.cell_centers()
        for room in scene.metadata["rooms"]:
            x0, y0, x1, y1 = room["interior"]
            cols = (xs > x0) & (xs < x1)
            rows = (ys > y0) & (ys < y1)
            assert nav[np.ix_(rows, cols)].any(), (scene.name, room)


def test_doors_are_openings_of_the_sampled_width(test_scenes):
    for scene, gt, spec in test_scenes:
        doors = scene.metadata["doors"]
        assert len(doors) >= scene.num_rooms - 1  # a spanning tree at least
        xs, ys = spec.cell_centers()
        for door in doors:
            assert 0.8 - 1e-9 <= door["width"] <= 1.0 + 1e-9
            lo, hi = door["span"]
            # The cell line just above the wall line lies inside the wall (any thickness 0.10-0.20).
            across = door["coord"] + RES / 2
            if door["axis"] == "x":
                line, along = gt[:, np.argmin(np.abs(xs - across))], ys
            else:
                line, along = gt[np.argmin(np.abs(ys - across)), :], xs
            mid = np.searchsorted(along, (lo + hi) / 2)
            assert line[mid] == FREE
            run = ndimage.label(line == FREE)[0]
            opening = np.flatnonzero(run == run[mid])
            assert len(opening) * RES == pytest.approx(door["width"], abs=1e-6)
            assert line[opening[0] - 1] == OCCUPIED and line[opening[-1] + 1] == OCCUPIED


def test_shapes_and_corridors_vary(test_scenes):
    shapes = {s.metadata["shape"] for s, _, _ in test_scenes}
    assert shapes == {"rect", "L", "T"}
    kinds = [r["kind"] for s, _, _ in test_scenes for r in s.metadata["rooms"]]
    assert "corridor" in kinds


# ----- furniture ----------------------------------------------------------------------------------
def _boxes_of(scene, kind):
    return scene.boxes[np.array(scene.kinds) == kind]


def test_furniture_kinds_heights_and_low_objects_are_free(test_scenes):
    seen = set()
    for scene, gt, spec in test_scenes:
        seen |= set(scene.kinds)
        for box in _boxes_of(scene, "low"):
            assert 0.0 < box[5] <= 0.15
            r, c = spec.world_to_cell([(box[0] + box[3]) / 2, (box[1] + box[4]) / 2])
            assert gt[r, c] == FREE  # below the 0.25 m obstacle threshold
        for box in _boxes_of(scene, "shelf"):
            assert 1.6 <= box[5] <= 2.2
        for kind in ("bed", "sofa"):
            for box in _boxes_of(scene, kind):
                assert 0.4 <= box[5] <= 0.6
    assert {"low", "table-top", "table-leg", "shelf", "bed", "sofa"} <= seen


def test_tables_are_four_legs_under_an_overhanging_top(test_scenes):
    n_tables = 0
    for scene, _, _ in test_scenes:
        kinds = np.array(scene.kinds)
        for piece in scene.metadata["furniture"]:
            if piece["name"] != "table":
                continue
            n_tables += 1
            parts = scene.boxes[piece["box_indices"]]
            assert sorted(kinds[piece["box_indices"]]) == ["table-leg"] * 4 + ["table-top"]
            top = parts[kinds[piece["box_indices"]] == "table-top"][0]
            legs = parts[kinds[piece["box_indices"]] == "table-leg"]
            assert 0.70 <= top[5] <= 0.78
            np.testing.assert_allclose(legs[:, 5], top[2])  # legs end under the slab
            assert np.all(legs[:, :2] >= top[:2]) and np.all(legs[:, 3:5] <= top[3:5])
            leg_area = np.prod(legs[:, 3:5] - legs[:, :2], axis=1).sum()
            assert leg_area < 0.1 * np.prod(top[3:5] - top[:2])  # the top mostly overhangs open floor
            # Nothing else stands under the top.
            others = np.delete(np.arange(len(scene.boxes)), piece["box_indices"])
            b = scene.boxes[others]
            b = b[(kinds[others] != "floor") & (kinds[others] != "ceiling")]
            overlap = (b[:, 0] < top[3]) & (b[:, 3] > top[0]) & (b[:, 1] < top[4]) & (b[:, 4] > top[1])
            assert not overlap.any()
    assert n_tables > 0


def test_shelves_stand_against_walls_away_from_doors(test_scenes):
    n_shelves = 0
    for scene, _, _ in test_scenes:
        walls = _boxes_of(scene, "wall")
        for shelf in _boxes_of(scene, "shelf"):
            n_shelves += 1
            touches = (
                (np.isclose(walls[:, 3], shelf[0]) | np.isclose(walls[:, 0], shelf[3]))
                & (walls[:, 1] < shelf[4])
                & (walls[:, 4] > shelf[1])
            )
            touches |= (
                (np.isclose(walls[:, 4], shelf[1]) | np.isclose(walls[:, 1], shelf[4]))
                & (walls[:, 0] < shelf[3])
                & (walls[:, 3] > shelf[0])
            )
            assert touches.any()
            for door in scene.metadata["doors"]:  # clear of 0.25 m beside and 0.9 m in front of a door
                lo, hi = door["span"]
                a, b = (1, 0) if door["axis"] == "x" else (0, 1)  # along-wall and across-wall axes
                beside = shelf[a] < hi + 0.25 and shelf[a + 3] > lo - 0.25
                in_front = shelf[b] < door["coord"] + 0.9 and shelf[b + 3] > door["coord"] - 0.9
                assert not (beside and in_front), (scene.name, shelf, door)
    assert n_shelves > 0


def test_connectivity_check_drops_a_piece_that_blocks_a_passage():
    # Two 2 m x 2 m rooms joined by a 1 m wide passage, on a 5 cm grid.
    spec = GridSpec((0.0, 0.0), RES, (60, 120))
    gt = np.full(spec.shape, OCCUPIED, dtype=np.uint8)
    gt[10:50, 10:50] = FREE  # room A: x 0.5-2.5, y 0.5-2.5
    gt[10:50, 70:110] = FREE  # room B: x 3.5-5.5
    gt[20:40, 50:70] = FREE  # passage: y 1.0-2.0
    rooms = [[0.5, 0.5, 0, 2.5, 2.5, 0], [3.5, 0.5, 0, 5.5, 2.5, 0]]
    tracker = NavigableTracker(spec, gt.copy(), rooms, clearance_cells(RES, RADIUS))
    assert tracker.connected(tracker.navigable)
    assert not tracker.try_add([[2.8, 1.2, 0.0, 3.2, 1.8, 0.8]])  # a table in the passage
    assert (tracker.gt == gt).all()  # rejected pieces leave no trace
    assert tracker.try_add([[0.5, 0.5, 0.0, 1.0, 1.5, 2.0]])  # a shelf in room A's corner
    assert (tracker.gt[10:30, 10:20] == OCCUPIED).all()
    assert not tracker.try_add([[3.5, 0.5, 0.0, 5.5, 2.5, 0.5]])  # a block filling room B


def test_scene_config_is_respected():
    cfg = SceneConfig(
        free_area_m2=(60.0, 80.0), wall_thickness=(0.2, 0.2), door_width=(0.9, 0.9), furniture_per_room=(0, 0)
    )
    for seed in range(3):
        scene = generate_scene(seed, cfg)
        gt, spec = scene.ground_truth(scene.grid_spec(RES))
        assert 60.0 <= (gt == FREE).sum() * spec.cell_area <= 80.0
        assert scene.metadata["wall_thickness"] == pytest.approx(0.2)
        assert all(d["width"] == pytest.approx(0.9) for d in scene.metadata["doors"])
        assert scene.metadata["furniture"] == []


