import numpy as np
import pytest
from scipy import ndimage

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.sim.scene import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.scenes import (
    _NavigableTracker,
    generate_scene,
    load_scene,
    navigable_mask,
    resolve_scenes,
    scene_seed,
)

RES = 0.05
RADIUS = 0.18
N_SCENES = 20


@pytest.fixture(scope="module")
def test_scenes():
    scenes = [load_scene(name) for name in resolve_scenes("test", N_SCENES)]
    return [(s, *s.ground_truth(s.grid_spec(RES))) for s in scenes]


# ----- names and splits -------------------------------------------------------------------------
def test_split_seeds_are_disjoint_ranges():
    assert scene_seed("train:0") == 0 and scene_seed("train:9999") == 9999
    assert scene_seed("val:0") == 10000 and scene_seed("val:999") == 10999
    assert scene_seed("test:17") == 20017


def test_resolve_scenes_expands_splits_indices_paths_and_globs(tmp_path):
    assert resolve_scenes("test", 3) == ["test:0", "test:1", "test:2"]
    assert len(resolve_scenes("val")) == 1000
    assert resolve_scenes("test:3") == ["test:3"]
    for name in ("b.yaml", "a.json", "c.txt"):
        (tmp_path / name).write_text("{}")
    assert resolve_scenes(str(tmp_path / "*")) == [str(tmp_path / "a.json"), str(tmp_path / "b.yaml")]
    assert resolve_scenes(str(tmp_path / "b.yaml")) == [str(tmp_path / "b.yaml")]


@pytest.mark.parametrize(
    "spec, pattern",
    [
        ("bogus:1", "unknown scene 'bogus:1'"),
        ("kitchen", "unknown scene 'kitchen'"),
        ("test:1000", "index 1000 out of range"),
        ("val:-1", "index -1 out of range"),
        ("test:x", "index 'x' is not an integer"),
    ],
)
def test_bad_names_raise_a_clear_error(spec, pattern):
    with pytest.raises(ValueError, match=pattern):
        load_scene(spec)
    with pytest.raises(ValueError, match=pattern):
        resolve_scenes(spec)


def test_glob_matching_nothing_and_missing_path(tmp_path):
    with pytest.raises(ValueError, match="matches no floor-plan file"):
        resolve_scenes(str(tmp_path / "*.yaml"))
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        load_scene(str(tmp_path / "missing.yaml"))
    with pytest.raises(ValueError, match="count"):
        resolve_scenes("test", 0)


def test_same_seed_gives_identical_boxes_and_splits_differ():
    a, b = load_scene("test:5"), load_scene("test:5")
    assert np.array_equal(a.boxes, b.boxes) and a.kinds == b.kinds
    assert a.name == "test:5" and a.metadata["seed"] == 20005
    for other in (load_scene("test:6"), load_scene("val:5")):
        assert other.boxes.shape != a.boxes.shape or not np.allclose(other.boxes, a.boxes)


# ----- the layout ---------------------------------------------------------------------------------
def test_rooms_free_area_walls_and_ceiling(test_scenes):
    cfg = SceneConfig()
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
    for scene, gt, spec in test_scenes:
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
    for scene, gt, spec in test_scenes:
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
    tracker = _NavigableTracker(spec, gt.copy(), rooms, (RADIUS + RES) / RES)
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


# ----- command line -------------------------------------------------------------------------------
def test_cli_show_and_stats(tmp_path, capsys):
    from upen_pipeline.scenes import main, start_pose

    out = tmp_path / "scene.png"
    assert main(["show", "test:3", "--out", str(out)]) == 0
    assert out.stat().st_size > 10000
    assert main(["stats", "test", "--count", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[2].startswith("test:0") and lines[3].startswith("test:1") and "median" in lines[-1]
    assert main(["show", "test:1000"]) == 2
    assert "index 1000 out of range" in capsys.readouterr().err

    scene = load_scene("test:3")
    x, y, yaw = start_pose(scene)
    gt, spec = scene.ground_truth(scene.grid_spec(RES))
    assert navigable_mask(gt, RES)[tuple(spec.world_to_cell([x, y]))]
    largest = max(
        (r for r in scene.metadata["rooms"] if r["kind"] == "room"),
        key=lambda r: (r["interior"][2] - r["interior"][0]) * (r["interior"][3] - r["interior"][1]),
    )
    x0, y0, x1, y1 = largest["interior"]
    assert x0 < x < x1 and y0 < y < y1
    to_centre = np.array([(x0 + x1) / 2 - x, (y0 + y1) / 2 - y])
    assert np.dot(to_centre, [np.cos(yaw), np.sin(yaw)]) > 0.9 * np.linalg.norm(
        to_centre
    )  # faces into the room
