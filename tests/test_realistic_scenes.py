"""The realistic scene style: raster shapes, exact GT of rastered pieces, angled walls, determinism,
style dispatch, connectivity of the navigable space and footprint limits."""

import numpy as np
import pytest
from scipy import ndimage

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.sim import shapes
from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.geodesic import navigable_components, navigable_mask
from upen_pipeline.sim.procedural import generate_scene
from upen_pipeline.sim.realistic import generate_realistic_scene, mask_boxes
from upen_pipeline.sim.scene import Scene

RES = 0.05
SPEC = GridSpec((-2.0, -2.0), RES, (80, 100))  # x in [-2, 3), y in [-2, 2)


def _edge_angles(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge orientation (deg, mod 90) and strength of a mask's outline, smoothed by one cell."""
    image = mask.astype(float)
    gy = ndimage.gaussian_filter(image, 1.0, order=(1, 0))
    gx = ndimage.gaussian_filter(image, 1.0, order=(0, 1))
    strength = np.hypot(gx, gy)
    edges = strength > 0.05 * strength.max()
    return np.degrees(np.arctan2(gy[edges], gx[edges])) % 90.0, strength[edges]


# ----- shapes on hand-built cases ------------------------------------------------------------------
def test_shapes_cover_their_area_and_turn_exactly():
    assert shapes.disk(SPEC, (0.0, 0.0), 0.5).sum() * RES**2 == pytest.approx(np.pi * 0.25, rel=0.02)
    assert shapes.polygon(SPEC, [[0, 0], [2, 0], [0, 1]]).sum() * RES**2 == pytest.approx(1.0, rel=0.03)
    # A 1 x 0.5 m rectangle on the cell lattice: exactly 20 x 10 cells; turned by 90 deg: 10 x 20.
    flat = shapes.rotated_rect(SPEC, (0.5, 0.25), (1.0, 0.5), 0.0)
    turned = shapes.rotated_rect(SPEC, (0.5, 0.25), (1.0, 0.5), np.pi / 2)
    rows, cols = np.nonzero(flat)
    assert flat.sum() == 200 and np.ptp(rows) + 1 == 10 and np.ptp(cols) + 1 == 20
    rows, cols = np.nonzero(turned)
    assert turned.sum() == 200 and np.ptp(rows) + 1 == 20 and np.ptp(cols) + 1 == 10
    assert shapes.ellipse(SPEC, (0.0, 0.0), (1.0, 0.5)).sum() * RES**2 == pytest.approx(np.pi * 0.5, rel=0.02)
    with pytest.raises(ValueError, match="zero length"):
        shapes.thick_segment(SPEC, (1.0, 1.0), (1.0, 1.0), 0.1)
    with pytest.raises(ValueError, match="at least 3"):
        shapes.polygon(SPEC, [[0, 0], [1, 1]])


def test_an_angled_wall_reads_at_its_angle_not_on_the_axes():
    wall = shapes.thick_segment(SPEC, (-1.5, -1.5), (2.5, 0.8), 0.15)
    angle_deg = np.degrees(np.arctan2(0.8 + 1.5, 4.0))  # about 29.9 deg
    angles, strength = _edge_angles(wall)
    off_axis = np.minimum(angles, 90.0 - angles) > 10.0
    assert strength[off_axis].sum() / strength.sum() > 0.9
    near_own_angle = np.abs((angles - angle_deg + 45.0) % 90.0 - 45.0) < 10.0
    assert strength[near_own_angle].sum() / strength.sum() > 0.7  # the staircase reads as the wall's angle


def test_ground_truth_of_a_rastered_round_table_is_its_mask():
    table = shapes.disk(SPEC, (0.52, -0.31), 0.45)
    floor = mask_boxes(np.ones(SPEC.shape, dtype=bool), SPEC, -0.1, 0.0)
    boxes = np.concatenate([floor, mask_boxes(table, SPEC, 0.0, 0.74)])
    scene = Scene("round-table", boxes, ["floor"] * len(floor) + ["round-table"] * (len(boxes) - len(floor)),
                  floor, 2.5)
    gt, _ = scene.ground_truth(SPEC)
    np.testing.assert_array_equal(gt == OCCUPIED, table)
    assert (gt[~table] == FREE).all()
    assert len(boxes) - len(floor) < table.sum()  # runs merged, not one box per cell


# ----- generated scenes ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scenes():
    return [generate_realistic_scene(20000 + i, name=f"test:{i}") for i in range(4)]


def test_same_seed_same_boxes_other_seed_other_scene(scenes):
    again = generate_realistic_scene(20000, name="test:0")
    np.testing.assert_array_equal(again.boxes, scenes[0].boxes)
    assert again.kinds == scenes[0].kinds and again.metadata == scenes[0].metadata
    assert not np.array_equal(scenes[1].boxes, scenes[0].boxes)


def test_style_dispatch_in_load_scene(scenes):
    realistic = load_scene("test:0")
    assert realistic.metadata["style"] == "realistic" and realistic.source == "test:0"
    np.testing.assert_array_equal(realistic.boxes, scenes[0].boxes)
    classic = load_scene("test:0", SceneConfig(style="classic"))
    np.testing.assert_array_equal(classic.boxes, generate_scene(20000, SceneConfig()).boxes)
    assert classic.metadata["style"] == "classic"
    with pytest.raises(ValueError, match="style"):
        SceneConfig(style="baroque")


def test_navigable_space_is_one_component_reaching_every_room(scenes):
    for scene in scenes:
        gt, spec = scene.ground_truth(scene.grid_spec(RES))
        navigable = navigable_mask(gt, RES)
        _, n = navigable_components(navigable)
        assert n == 1, scene.name
        assert len(scene.metadata["rooms"]) == scene.num_rooms >= 2
        for room in scene.metadata["rooms"]:
            x0, y0, x1, y1 = room["interior"]
            r0, c0 = spec.world_to_cell([x0 + RES / 2, y0 + RES / 2])
            r1, c1 = spec.world_to_cell([x1 - RES / 2, y1 - RES / 2])
            assert navigable[r0 : r1 + 1, c0 : c1 + 1].any(), (scene.name, room)


def test_scenes_have_furniture_and_a_slanted_wall_somewhere(scenes):
    more = scenes + [generate_realistic_scene(20000 + i) for i in range(4, 8)]
    slanted = [s for s in more if any(0.1 < a < np.pi / 2 - 0.1 for a in s.metadata["wall_axes"])]
    assert slanted  # a slanted wing, corner cut or partition in 8 scenes
    for scene in slanted[:2]:
        gt, _ = scene.ground_truth(scene.grid_spec(RES))
        walls = np.isin(np.arange(len(scene.boxes)), np.flatnonzero(np.array(scene.kinds) == "wall"))
        wall_gt, _ = Scene("walls", scene.boxes[walls], ["wall"] * int(walls.sum()), scene.floor_boxes,
                           scene.ceiling_height).ground_truth(scene.grid_spec(RES))
        angles, strength = _edge_angles(wall_gt == OCCUPIED)
        off_axis = np.minimum(angles, 90.0 - angles) > 10.0
        assert strength[off_axis].sum() / strength.sum() > 0.02, scene.name
    names = {f["name"] for s in scenes for f in s.metadata["furniture"]}
    assert len(names) >= 5 and sum(len(s.metadata["furniture"]) for s in scenes) >= 40


def test_footprint_stays_inside_the_configured_limits():
    config = SceneConfig(footprint_m2=(60.0, 90.0))
    for seed in range(3):
        scene = generate_realistic_scene(seed, config)
        gt, _ = scene.ground_truth()
        area = ndimage.binary_fill_holes(gt > 0).sum() * RES**2
        assert 60.0 <= scene.metadata["footprint_m2"] <= 90.0
        assert area == pytest.approx(scene.metadata["footprint_m2"], abs=1e-6)


def test_impossible_config_raises_one_clear_line():
    with pytest.raises(ValueError, match=r"scene 'tiny'.*footprint_m2=\(0.5, 1.0\)"):
        generate_realistic_scene(0, SceneConfig(footprint_m2=(0.5, 1.0)), name="tiny")
