import json
import tracemalloc

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from upen_pipeline.config import SceneConfig, SensorConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.catalog import load_scene, scene_source
from upen_pipeline.sim.floorplans import load_floorplan, mask_to_rects, read_houseexpo, read_ros_map
from upen_pipeline.sim.renderer import DepthRenderer

# A 6 x 8 map, image row 0 = top. 0 black = occupied, 254 white = free, 205 grey = unknown.
B, W, G = 0, 254, 205
IMAGE = np.array(
    [
        [B, B, B, B, B, B, B, B],
        [B, B, W, W, W, W, W, B],  # a pillar at the top-left inside corner
        [B, W, W, W, W, W, W, B],
        [B, W, W, W, W, W, G, B],  # one unknown pixel
        [B, W, W, W, W, W, W, B],
        [B, B, B, B, B, B, B, B],
    ],
    dtype=np.uint8,
)
CLASSES_TOP_DOWN = np.where(IMAGE == B, OCCUPIED, np.where(IMAGE == W, FREE, UNKNOWN)).astype(np.uint8)
ROS_YAML = (
    "image: {image}\nresolution: 0.1\norigin: [{x}, {y}, {yaw}]\nnegate: {negate}\n"
    "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
)


def write_map(tmp_path, image=IMAGE, name="map.pgm", x=-1.0, y=2.0, yaw=0.0, negate=0, text=None):
    Image.fromarray(image).save(tmp_path / name)
    path = tmp_path / "map.yaml"
    path.write_text(
        text if text is not None else ROS_YAML.format(image=name, x=x, y=y, yaw=yaw, negate=negate)
    )
    return path


def test_ros_map_grid_follows_map_server_semantics(tmp_path):
    grid, spec = read_ros_map(write_map(tmp_path))
    assert spec == GridSpec((-1.0, 2.0), 0.1, (6, 8))
    # Image row 0 is the top of the map: grid row 0 (smallest y) is the image's last row.
    np.testing.assert_array_equal(grid, np.flipud(CLASSES_TOP_DOWN))
    # The pillar pixel (image row 1, col 1) sits at the top-left: x in [-0.9, -0.8), y in [2.4, 2.5).
    r, c = spec.world_to_cell([-0.85, 2.45])
    assert grid[r, c] == OCCUPIED and grid[r, c + 1] == FREE


def test_ros_map_scene_gt_and_free_area(tmp_path):
    scene = load_floorplan(write_map(tmp_path), SceneConfig(floorplan_wall_height=2.4))
    n_free = int((CLASSES_TOP_DOWN == FREE).sum())  # 22 pixels of 0.1 m
    assert n_free == 22
    assert scene.metadata["free_area_m2"] == pytest.approx(n_free * 0.01)
    # At the map's own cells the GT reproduces the map; at 5 cm every pixel becomes 2 x 2 cells.
    gt, _ = scene.ground_truth(GridSpec((-1.0, 2.0), 0.1, (6, 8)))
    np.testing.assert_array_equal(gt, np.flipud(CLASSES_TOP_DOWN))
    fine, fine_spec = scene.ground_truth(scene.grid_spec(0.05))
    assert (fine == FREE).sum() * fine_spec.cell_area == pytest.approx(n_free * 0.01)
    assert (fine == OCCUPIED).sum() * fine_spec.cell_area == pytest.approx(
        (CLASSES_TOP_DOWN == OCCUPIED).sum() * 0.01
    )
    walls = scene.boxes[np.array(scene.kinds) == "wall"]
    np.testing.assert_allclose(walls[:, [2, 5]], [[0.0, 2.4]] * len(walls))
    # Runs merged: top row, bottom row, left column (rows 1-4 share col 0; row 1 also col 1), right column.
    assert len(walls) == 5
    assert scene.ceiling_height == 2.4


def test_ros_map_negate_thresholds_and_png(tmp_path):
    grid_neg, _ = read_ros_map(write_map(tmp_path, image=255 - IMAGE, negate=1))
    np.testing.assert_array_equal(grid_neg, np.flipud(CLASSES_TOP_DOWN))
    # p = (255 - 128) / 255 = 0.498: unknown between the thresholds; free once free_thresh is above it.
    grey = np.full((2, 2), 128, dtype=np.uint8)
    grid, _ = read_ros_map(write_map(tmp_path, image=grey))
    assert (grid == UNKNOWN).all()
    text = ROS_YAML.format(image="map.pgm", x=0, y=0, yaw=0, negate=0).replace(
        "free_thresh: 0.196", "free_thresh: 0.6"
    )
    grid, _ = read_ros_map(write_map(tmp_path, image=grey, text=text))
    assert (grid == FREE).all()
    rgb = np.repeat(IMAGE[:, :, None], 3, axis=2)
    grid_png, _ = read_ros_map(write_map(tmp_path, image=rgb, name="map.png"))
    np.testing.assert_array_equal(grid_png, np.flipud(CLASSES_TOP_DOWN))


def test_ros_map_origin_yaw_quarter_turn(tmp_path):
    grid, spec = read_ros_map(write_map(tmp_path, x=1.0, y=2.0, yaw=float(np.pi / 2)))
    # Rotating by +90 deg about the origin: map (x_l, y_l) -> world (1 - y_l, 2 + x_l).
    assert spec.shape == (8, 6)
    assert spec.origin_xy == pytest.approx((1.0 - 0.6, 2.0))
    # The pillar's centre in map coordinates: x_l = 0.15, y_l = 0.45.
    r, c = spec.world_to_cell([1.0 - 0.45, 2.0 + 0.15])
    assert grid[r, c] == OCCUPIED
    r, c = spec.world_to_cell([1.0 - 0.45, 2.0 + 0.25])  # its free neighbour in +x_l
    assert grid[r, c] == FREE
    assert (grid == FREE).sum() == 22


def test_ros_scene_renders_its_walls(tmp_path):
    scene = load_scene(str(write_map(tmp_path)))
    sensor = SensorConfig(width=32, height=32)
    # Standing in the free cell x = -0.55 (col 4), y = 2.25 (row 2), facing +x: the wall at x = -0.3.
    depth = DepthRenderer(scene, sensor).render([-0.55, 2.25, 0.0])
    assert depth[16, 16] == pytest.approx(0.25, abs=1e-5)


def test_mask_to_rects_covers_the_mask_exactly():
    rng = np.random.default_rng(0)
    mask = rng.random((30, 40)) < 0.3
    mask[5:15, 10:20] = True
    rects = mask_to_rects(mask)
    cover = np.zeros(mask.shape, dtype=int)
    for r0, r1, c0, c1 in rects:
        cover[r0:r1, c0:c1] += 1
    np.testing.assert_array_equal(cover, mask.astype(int))  # exact, no overlaps
    block = np.zeros((10, 10), dtype=bool)
    block[2:6, 3:8] = True
    assert mask_to_rects(block) == [(2, 6, 3, 8)]


@pytest.mark.parametrize(
    "text, error, pattern",
    [
        (None, FileNotFoundError, "does not exist"),
        ("image: [unclosed\n", ValueError, "not valid YAML"),
        ("- a\n- b\n", ValueError, "mapping"),
        (
            "image: map.pgm\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
            ValueError,
            "missing key 'resolution'",
        ),
        (
            ROS_YAML.format(image="map.pgm", x=0, y=0, yaw=0, negate=0).replace(
                "resolution: 0.1", "resolution: -1"
            ),
            ValueError,
            "resolution",
        ),
        (ROS_YAML.format(image="map.pgm", x=0, y=0, yaw=0.3, negate=0), ValueError, "multiple of 90"),
        (ROS_YAML.format(image="map.pgm", x=0, y=0, yaw=0, negate=2), ValueError, "negate"),
        (ROS_YAML.format(image="map.pgm", x="a", y=0, yaw=0, negate=0), ValueError, "origin"),
        (
            ROS_YAML.format(image="map.pgm", x=0, y=0, yaw=0, negate=0).replace("0.196", "0.9"),
            ValueError,
            "free_thresh",
        ),
        (ROS_YAML.format(image="gone.pgm", x=0, y=0, yaw=0, negate=0), FileNotFoundError, "gone.pgm"),
    ],
)
def test_bad_ros_maps_raise_clear_errors(tmp_path, text, error, pattern):
    if text is None:
        path = tmp_path / "nothing.yaml"
    else:
        path = write_map(tmp_path, text=text)
    with pytest.raises(error, match=pattern) as info:
        load_floorplan(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_unreadable_image_is_a_value_error(tmp_path):
    path = write_map(tmp_path)
    (tmp_path / "map.pgm").write_bytes(b"not an image")
    with pytest.raises(ValueError, match="cannot read image"):
        load_floorplan(path)


# ----- HouseExpo ----------------------------------------------------------------------------------
HOUSE = {
    "id": "house_a",
    "room_num": 2,
    "bbox": {"min": [0.0, 0.0], "max": [5.0, 4.0]},
    # A 5 m x 4 m square with a 1 m x 2 m notch cut from the top-right corner: 18 m^2.
    "verts": [[0.0, 0.0], [5.0, 0.0], [5.0, 2.0], [4.0, 2.0], [4.0, 4.0], [0.0, 4.0]],
}


def test_houseexpo_polygon_becomes_floor_inside_walls(tmp_path):
    path = tmp_path / "house_a.json"
    path.write_text(json.dumps(HOUSE))
    grid, spec, rooms, name = read_houseexpo(path, 0.05, 0.15)
    assert rooms == 2 and name == "house_a"
    assert (grid == FREE).sum() * spec.cell_area == pytest.approx(18.0)
    xs, ys = spec.cell_centers()
    # Inside the notch is not floor; the wall along y = 0 is 3 cells (0.15 m) thick, just outside.
    r, c = spec.world_to_cell([4.5, 3.0])
    assert grid[r, c] != FREE
    col = np.argmin(np.abs(xs - 2.525))
    below = grid[ys < 0.0, col]
    assert list(below[::-1][:4]) == [OCCUPIED, OCCUPIED, OCCUPIED, UNKNOWN]
    # Closed: no free cell touches the unknown outside.
    assert not np.any(ndimage.binary_dilation(grid == UNKNOWN, np.ones((3, 3))) & (grid == FREE))

    scene = load_floorplan(path, SceneConfig(wall_thickness=(0.1, 0.2)))
    assert scene.num_rooms == 2 and scene.name == "house_a"
    gt, gspec = scene.ground_truth(scene.grid_spec(0.05))
    assert (gt == FREE).sum() * gspec.cell_area == pytest.approx(18.0)
    depth = DepthRenderer(scene, SensorConfig(width=32, height=32)).render([1.0, 1.0, 0.0])
    assert depth[16, 16] == pytest.approx(4.0, abs=1e-5)  # the wall face at x = 5


@pytest.mark.parametrize(
    "content, pattern",
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"room_num": 1}), "missing key 'verts'"),
        (json.dumps({"verts": [[0, 0], [1, 0]]}), "at least 3"),
        (json.dumps({"verts": "abc"}), "verts"),
        (json.dumps({"verts": HOUSE["verts"], "room_num": 0}), "room_num"),
    ],
)
def test_bad_houseexpo_files_raise_clear_errors(tmp_path, content, pattern):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=pattern) as info:
        load_floorplan(path)
    assert str(path) in str(info.value)


# ----- where a plan comes from, and what it would cost -----------------------------------------------
def test_a_plan_is_named_by_its_stem_and_loads_again_from_its_source(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_map(tmp_path)
    scene = load_scene("map.yaml")  # relative to the working directory
    assert scene.name == "map" and scene.source == str(tmp_path / "map.yaml")
    assert scene_source(scene) == scene.source and scene_source(load_scene("test:2")) == "test:2"
    monkeypatch.chdir(tmp_path.parent)
    again = load_scene(scene_source(scene))
    np.testing.assert_array_equal(again.boxes, scene.boxes)


def test_a_plan_too_large_for_memory_is_refused_before_any_grid_is_made(tmp_path):
    # The tiny 6 x 8 image at 100 m per pixel spans 800 x 600 m: its 5 cm GT grids would need ~60 GiB.
    text = ROS_YAML.format(image="map.pgm", x=0, y=0, yaw=0, negate=0).replace("resolution: 0.1",
                                                                               "resolution: 100")
    path = write_map(tmp_path, text=text)
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"GT grids of its 800 x 600 m plan would need an estimated "
                                             r"\d+\.\d GiB, more than scene.max_memory_gb = 8") as info:
            load_floorplan(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    assert peak < 2**20  # refused from the sizes alone
    assert load_floorplan(path, SceneConfig(max_memory_gb=1e3)).metadata["map_resolution"] == 100


def test_a_map_image_too_large_for_memory_is_refused_before_it_is_read(tmp_path):
    path = write_map(tmp_path, image=np.full((200, 200), W, np.uint8))  # 200 x 200 px x 48 B = 1.8 MiB
    with pytest.raises(ValueError, match=r"reading its 200 x 200 image 'map.pgm' would need an estimated "
                                         r"1\.8 MiB, more than scene.max_memory_gb = 0.001") as info:
        load_floorplan(path, SceneConfig(max_memory_gb=0.001))
    assert str(path) in str(info.value)
    with pytest.raises(ValueError, match="max_memory_gb"):
        SceneConfig(max_memory_gb=0)


def test_a_houseexpo_plan_in_kilometres_is_refused_before_its_grid_is_made(tmp_path):
    path = tmp_path / "campus.json"
    path.write_text(json.dumps({"verts": [[0, 0], [2000, 0], [2000, 1500], [0, 1500]]}))
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"GT grids of its 2000 x 1500 m plan would need an estimated"):
            load_floorplan(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2**20
