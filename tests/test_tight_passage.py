"""A doorway a few centimetres wider than the robot, mapped with walls a cell thicker than they are:
the usual margin closes it; the chains plan and drive through it with the least margin."""

import numpy as np
import pytest

from planners import paths_to_goal
from planners.space import GridPlanningSpace
from upen_pipeline.actions import Action
from upen_pipeline.agent import StepTimer
from upen_pipeline.config import RobotConfig, load_config
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.mapping.view import MapView
from upen_pipeline.policies.direct import DirectPolicy
from upen_pipeline.policies.frontier import FrontierPolicy
from upen_pipeline.policies.navigator import Navigator
from upen_pipeline.policies.policy import Chain
from upen_pipeline.policies.registry import make_policy
from upen_pipeline.policies.rescue import CoverageRescue, RescueConfig
from upen_pipeline.policies.straight import StraightToGoal
from upen_pipeline.policies.tight_passage import TIGHT_AFTER
from upen_pipeline.policies.traversable import clearance_radius, tight_radius
from upen_pipeline.policies.upen import UpenParams
from upen_pipeline.sim.geodesic import ClearanceField
from upen_pipeline.sim.robot import Robot

RADIUS, RES = 0.18, 0.05
GOAL = np.array([2.0, 0.0])


def config():
    return load_config("pointnav", ["mapping.global_shape=[200,200]", "policy.method=direct"])


def walls(spec, half_rows_below: int, half_rows_above: int) -> np.ndarray:
    """Classes of a free room crossed by a 0.3 m wall at x = 0.5..0.8 m, with a doorway of the free rows
    from `half_rows_below` below the origin's row to `half_rows_above` above it."""
    classes = np.full(spec.shape, FREE, np.uint8)
    classes[[0, -1], :] = classes[:, [0, -1]] = OCCUPIED
    r0, c0 = spec.world_to_cell([0.5, 0.0])
    _, c1 = spec.world_to_cell([0.8, 0.0])
    classes[:, c0:c1] = OCCUPIED
    classes[r0 - half_rows_below:r0 + half_rows_above + 1, c0:c1] = FREE
    return classes


def write(mapper: Mapper, classes: np.ndarray) -> None:
    """The hand-built classes as confident observations everywhere."""
    probs = np.full((3, *classes.shape), 0.01, np.float32)
    for k in (OCCUPIED, FREE):
        probs[k][classes == k] = 0.98
    mapper.observed.fuse_window(slice(0, classes.shape[0]), slice(0, classes.shape[1]), probs, classes > 0)
    mapper.occupied[:] = mapper.observed.classes() == OCCUPIED


@pytest.fixture()
def doorway():
    """The mapper whose map shows the doorway 8 cells (0.40 m) wide, and the true world, where it is
    10 cells (0.50 m): each wall's face mapped one cell thicker."""
    cfg = config()
    mapper = Mapper(cfg)
    write(mapper, walls(mapper.spec, 4, 3))
    return cfg, mapper, walls(mapper.spec, 5, 4)


def test_the_usual_margin_closes_the_doorway_and_the_tight_one_opens_it(doorway):
    _, mapper, _ = doorway
    occupancy = mapper.occupied.astype(np.float32)
    spec = mapper.spec
    for margin, found in ((clearance_radius(RADIUS, RES), False), (tight_radius(RADIUS, RES), True)):
        space = GridPlanningSpace(occupancy, spec.origin_xy, RES, margin)
        paths = paths_to_goal(space, (-1.0, 0.0), GOAL, k=1, seed=0, max_iterations=20000)
        assert bool(paths) == found


def drive(cfg, mapper, truth, policy, steps: int = 200):
    """The navigator on the fixed map, the robot in the true world; the final pose and the modes."""
    navigator = Navigator(cfg, "pointnav", policy, mapper.spec)
    navigator.reset(GOAL)
    robot = Robot(ClearanceField(truth, mapper.spec), RobotConfig(), pose=(-1.0, 0.0, 0.0))
    timer = StepTimer()
    for _ in range(steps):
        navigator.controller.notice_motion(robot.pose, mapper.occupied)
        action = navigator.act(mapper, robot.pose, timer)
        if action == Action.STOP:
            break
        robot.step(action)
    return robot.pose, navigator.plan_modes


def test_the_point_goal_chain_drives_through_a_doorway_the_usual_margin_closes(doorway):
    cfg, mapper, truth = doorway
    pose, modes = drive(cfg, mapper, truth, make_policy(cfg, "pointnav"))
    assert np.hypot(*(pose[:2] - GOAL)) <= cfg.policy.success_radius
    # It waited for three searches in a row without a way (the last resort drove meanwhile).
    assert modes["shortest on observed map (tight passage)"] >= 1
    assert modes["straight to goal"] == TIGHT_AFTER - 1
    # Without it the chain's last resort heads straight for the goal, into the wall beside the doorway.
    params = UpenParams.from_config(cfg)
    usual = Chain([DirectPolicy(params, clearance_radius(RADIUS, RES)), StraightToGoal()])
    stuck, modes = drive(cfg, mapper, truth, usual)
    assert stuck[0] < 0.5 and modes["straight to goal"] >= 1


def test_a_doorway_narrower_than_the_robot_stays_closed_also_to_the_tight_margin():
    cfg = config()
    mapper = Mapper(cfg)
    write(mapper, walls(mapper.spec, 3, 2))  # 6 cells: 0.30 m for a 0.36 m robot
    space = GridPlanningSpace(mapper.occupied.astype(np.float32), mapper.spec.origin_xy, RES,
                              tight_radius(RADIUS, RES))
    assert paths_to_goal(space, (-1.0, 0.0), GOAL, k=1, seed=0, max_iterations=20000) == []


def shut_out(cfg):
    """A map whose every frontier lies behind the 0.40 m doorway: the view of it and the robot's pose."""
    mapper = Mapper(cfg)
    classes = walls(mapper.spec, 4, 3)  # the 0.40 m doorway on the map
    _, beyond = mapper.spec.world_to_cell([1.2, 0.0])
    classes[1:-1, beyond:-1] = 0  # past the doorway's far side, the rest of the building is unseen
    write(mapper, classes)
    return MapView(mapper, (slice(0, 200), slice(0, 200))), np.array([-1.0, 0.0, 0.0])


def test_an_explorer_whose_frontiers_all_lie_behind_a_tight_doorway_is_sent_through_it():
    cfg = load_config("explore", ["mapping.global_shape=[200,200]", "policy.method=fbe-observed"])
    view, pose = shut_out(cfg)
    assert FrontierPolicy(clearance_radius(RADIUS, RES)).plan(view, pose, None, 0) is None
    chain = make_policy(cfg, "explore")
    assert [chain.plan(view, pose, None, 0) for _ in range(TIGHT_AFTER - 1)] == [None] * (TIGHT_AFTER - 1)
    plan = chain.plan(view, pose, None, 0)  # the third search in a row that found no way
    assert plan.reason == "frontier (tight passage)" and plan.margin_m == tight_radius(RADIUS, RES)
    assert plan.stg[0] > 0.8  # beyond the doorway


def test_the_coverage_rescue_goes_through_a_tight_doorway_at_its_first_search():
    """The rescue is the last resort already: it does not wait for misses in a row."""
    view, pose = shut_out(load_config("explore", ["mapping.global_shape=[200,200]"]))
    rescue = CoverageRescue(RescueConfig(10, 0.5, 2.0), clearance_radius(RADIUS, RES),
                            tight_radius(RADIUS, RES))
    plan = rescue.policy.plan(view, pose, None, 0)
    assert plan.reason == "frontier (tight passage)" and plan.margin_m == tight_radius(RADIUS, RES)
    assert plan.stg[0] > 0.8
