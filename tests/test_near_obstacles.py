"""Obstacles nearer than `mapping.proj_min_depth` enter the map; near floor points still carve nothing.

A robot starts 0.3 m from a wall (its body 0.12 m from it): the depth camera sees the wall only at
depths 0.3-0.35 m, all below the 0.5 m projection minimum.
"""

import numpy as np
import pytest

from upen_pipeline.config import Config
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.sim.renderer import DepthRenderer
from upen_pipeline.sim.scene import Scene

WALL_X = 0.3  # the wall's face, 0.3 m ahead of a robot at the origin facing +x


def wall_scene(h=2.6):
    floor = [-3.0, -3.0, -0.05, 3.0, 3.0, 0.0]
    boxes = [floor, [WALL_X, -3.0, 0.0, WALL_X + 0.1, 3.0, h]]
    return Scene("wall", np.array(boxes), ["floor", "wall"], np.array([floor]), h)


def first_step_map(*overrides: tuple[str, object]) -> Mapper:
    """The observed map after the first frame of a robot at the origin facing the wall."""
    settings = {"sensor": {"width": 64, "height": 64}, "mapping": {"global_shape": [160, 160]}}
    for section_key, value in overrides:
        section, key = section_key.split(".")
        settings.setdefault(section, {})[key] = value
    config = Config.model_validate(settings)
    depth = DepthRenderer(wall_scene(), config.sensor).render((0.0, 0.0, 0.0))
    assert 0 < depth[depth > 0].max() < config.mapping.proj_min_depth  # everything seen is nearer than 0.5 m
    mapper = Mapper(config)
    mapper.integrate(0, depth, np.zeros(3))
    return mapper


def wall_cells(mapper: Mapper) -> tuple[np.ndarray, np.ndarray]:
    """The map cells of the wall's face straight ahead (y within +-0.2 m)."""
    spec = mapper.spec
    r0, c = spec.world_to_cell([WALL_X + 0.01, -0.2])
    r1, _ = spec.world_to_cell([WALL_X + 0.01, 0.2])
    return slice(r0, r1 + 1), slice(c, c + 1)


def test_a_wall_0_3_m_ahead_is_in_the_observed_map_after_the_first_step():
    mapper = first_step_map()
    window = wall_cells(mapper)
    assert (mapper.observed.classes(window) == OCCUPIED).all()
    assert mapper.occupied[window].all()  # the mask the controller and planners block on
    # Nothing beyond the wall and nothing between the robot and it is called occupied.
    occupied_x = mapper.spec.cell_to_world(np.argwhere(mapper.occupied))[:, 0]
    assert occupied_x.min() >= WALL_X - 0.05 and occupied_x.max() <= WALL_X + 0.1


def test_without_near_obstacles_the_wall_is_missed_as_before():
    mapper = first_step_map(("mapping.proj_near_obstacles", False))
    assert not mapper.observed.observed.any()


@pytest.mark.parametrize("near_obstacles", [True, False])
def test_near_floor_points_make_no_free_cells(near_obstacles):
    # A camera 0.3 m above the floor sees floor from 0.3 m on, in front of the wall moved to 2 m.
    settings = {"sensor": {"width": 64, "height": 64, "camera_height": 0.3},
                "mapping": {"global_shape": [160, 160], "proj_near_obstacles": near_obstacles}}
    config = Config.model_validate(settings)
    floor = [-3.0, -3.0, -0.05, 3.0, 3.0, 0.0]
    scene = Scene("far-wall", np.array([floor, [2.0, -3.0, 0.0, 2.1, 3.0, 2.6]]), ["floor", "wall"],
                  np.array([floor]), 2.6)
    mapper = Mapper(config)
    mapper.integrate(0, DepthRenderer(scene, config.sensor).render((0.0, 0.0, 0.0)), np.zeros(3))
    classes = mapper.observed.classes()
    xy = mapper.spec.cell_to_world(np.argwhere(classes == FREE))
    assert len(xy) and xy[:, 0].min() >= config.mapping.proj_min_depth - 0.05  # no free cell nearer
    r, c = mapper.spec.world_to_cell([1.0, 0.0])
    assert classes[r, c] == FREE  # the floor farther than the minimum is free as always
