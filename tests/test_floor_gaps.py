"""Rays below the horizon that return nothing mark where the floor is missing (the outside seen
through a gap in a wall): those cells block like obstacles and are no frontier."""

import numpy as np

from upen_pipeline.camera import intrinsics
from upen_pipeline.config import load_config
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import OCCUPIED
from upen_pipeline.mapping.floor_gaps import FloorGaps
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.policies.frontier import frontier_clusters

CONFIG = load_config("explore", ["mapping.global_shape=[200,200]"])


def floor_depth(sensor) -> np.ndarray:
    """z-depth of a flat, endless floor (0 at and above the horizon: no return)."""
    K = intrinsics(sensor.width, sensor.height, sensor.hfov_deg)
    v = (np.arange(sensor.height) + 0.5 - K[1, 2]) / K[1, 1]
    with np.errstate(divide="ignore"):
        rows = np.where(v > 0, sensor.camera_height / v, 0.0)
    return np.repeat(rows[:, None], sensor.width, axis=1).astype(np.float32)


def cell(spec: GridSpec, x: float, y: float):
    return tuple(spec.world_to_cell(np.array([x, y])))


def test_a_frame_without_returns_marks_the_floor_the_projection_would_have_mapped():
    spec = GridSpec.centered((200, 200), 0.05)
    gaps = FloorGaps(spec, CONFIG.sensor, CONFIG.mapping)
    window = gaps.add(np.zeros((CONFIG.sensor.height, CONFIG.sensor.width), np.float32), np.zeros(3))
    assert window is not None
    floorless = gaps.floorless((slice(0, 200), slice(0, 200)), np.zeros((200, 200), bool))
    assert floorless[cell(spec, 2.0, 0.0)] and floorless[cell(spec, 2.5, 0.0)]
    assert floorless[cell(spec, 2.0, 1.5)]  # 37 degrees off the axis: in the 90-degree view
    assert not floorless[cell(spec, 1.0, 0.0)]  # the camera sees the floor from 1.25 m on
    assert not floorless[cell(spec, 3.3, 0.0)]  # beyond the 3 m the projection maps
    assert not floorless[cell(spec, 2.0, 2.5)]  # outside the field of view
    assert not floorless[cell(spec, -2.0, 0.0)]  # behind the camera
    # Turned by 90 degrees, the same frame marks the floor to the left.
    gaps.add(np.zeros((CONFIG.sensor.height, CONFIG.sensor.width), np.float32), np.array([0, 0, np.pi / 2]))
    assert gaps.floorless((slice(0, 200), slice(0, 200)), np.zeros((200, 200), bool))[cell(spec, 0.0, 2.0)]


def test_a_floor_and_the_dropouts_of_noisy_depth_mark_nothing():
    mapper = Mapper(CONFIG)
    rng = np.random.default_rng(0)
    depth = floor_depth(CONFIG.sensor)
    for step in range(30):
        noisy = np.where(rng.random(depth.shape) < 0.01, np.float32(0.0), depth)  # 1 % dropout
        mapper.integrate(step, noisy, np.array([0.0, 0.0, step * np.deg2rad(10)]))
    full = (slice(0, 200), slice(0, 200))
    assert mapper.floor_gaps.misses.max() >= 1  # dropouts did miss ...
    assert not mapper.floorless(full).any()  # ... but floor points win wherever a ray found floor


def test_the_outside_seen_through_a_gap_blocks_and_is_no_frontier():
    """The floor ends 2 m ahead of the robot (a gap onto the outside): beyond it rays return nothing.
    Those cells block like obstacles, and the observed map's frontier there goes away."""
    mapper = Mapper(CONFIG)
    depth = floor_depth(CONFIG.sensor)
    depth[depth > 2.0] = 0.0  # no floor farther than 2 m ahead
    mapper.integrate(0, depth, np.zeros(3))
    full = (slice(0, 200), slice(0, 200))
    spec = mapper.spec
    floorless = mapper.floorless(full)
    assert floorless[cell(spec, 2.5, 0.0)] and not floorless[cell(spec, 1.75, 0.0)]
    assert mapper.floorless_m2 == floorless.sum() * spec.cell_area > 1.0
    assert mapper.occupied[cell(spec, 2.5, 0.0)] and not mapper.occupied[cell(spec, 1.75, 0.0)]
    view = mapper.view(full)
    assert view.floorless[cell(spec, 2.5, 0.0)] and view.occupied[cell(spec, 2.5, 0.0)]
    observed = view.observed_classes()

    def frontier_far_side(classes):
        return [c for cluster in frontier_clusters(classes, 12) for c in cluster
                if spec.cell_to_world(c)[0] > 1.9 and abs(spec.cell_to_world(c)[1]) < 1.5]

    assert frontier_far_side(observed)  # the map's edge 2 m ahead is a frontier of the observations ...
    judged = np.where(view.floorless, np.uint8(OCCUPIED), observed)
    assert not frontier_far_side(judged)  # ... which the missing floor closes


def test_a_sensor_that_drops_near_returns_judges_no_ray():
    config = load_config("explore", ["mapping.global_shape=[200,200]", "sensor.min_depth=0.3"])
    gaps = FloorGaps(GridSpec.centered((200, 200), 0.05), config.sensor, config.mapping)
    assert gaps.add(np.zeros((config.sensor.height, config.sensor.width), np.float32), np.zeros(3)) is None
