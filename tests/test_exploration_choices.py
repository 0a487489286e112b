"""UPEN exploration's choices on hand-built maps: the uncertainty it maximises, far places, a wedged start."""

import numpy as np
import pytest

from planners import GridPlanningSpace
from upen_pipeline.config import load_config
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.policies.upen import START_SNAP_M, UpenExplore, UpenParams, planning_pose

RES = 0.05


def test_a_wedged_robot_plans_from_the_nearest_valid_place():
    occupancy = np.zeros((100, 100), np.float32)
    occupancy[45:55, 53:57] = 1.0  # an obstacle 0.15 m in front of the robot at (2.5, 2.5)
    space = GridPlanningSpace(occupancy, (0.0, 0.0), RES, 0.2)
    pose = np.array([2.5, 2.5, 0.3])
    assert not space.is_valid(pose[:2])
    start = planning_pose(space, pose)
    assert start is not None and space.is_valid(start[:2]) and start[2] == 0.3
    assert 0 < np.hypot(*(start[:2] - pose[:2])) <= START_SNAP_M
    free_pose = np.array([1.0, 1.0, 0.0])
    assert np.array_equal(planning_pose(space, free_pose), free_pose)  # a valid pose stays where it is
    walled = np.ones((100, 100), np.float32)
    assert planning_pose(GridPlanningSpace(walled, (0.0, 0.0), RES, 0.2), pose) is None


def test_far_places_are_scored_by_their_uncertainty_per_metre():
    policy = UpenExplore(UpenParams(), 0.18)
    near, far = np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 0.0], [10.0, 0.0]])
    # A small pocket 1 m away against a large region 10 m away: 1 / 2 < 40 / 11.
    scores = policy._far_scores([1.0, 40.0], [near, far], seed=0)
    assert scores == pytest.approx([0.5, 40.0 / 11.0]) and int(np.argmax(scores)) == 1
    assert int(np.argmax(policy._far_scores([1.0, 4.0], [near, far], seed=0))) == 0  # 0.5 > 4 / 11


def test_exploration_variance_of_free_ignores_wall_or_outside_disagreement(two_rooms):
    config = load_config("explore", ["mapping.global_shape=[200,200]"])
    mapper = Mapper(config, two_rooms.ensemble(config))
    members = np.zeros((4, 3, *config.mapping.crop_shape), np.float32)
    # Left half of the crop: members unsure between wall and outside (never free), wall likelier.
    members[:, OCCUPIED, :, :80] = np.array([0.5, 0.6, 0.7, 0.8])[:, None, None]
    members[:, UNKNOWN, :, :80] = 1.0 - members[:, OCCUPIED, :, :80]
    # Right half: unsure between free and wall, as at an unseen doorway.
    members[:, OCCUPIED, :, 80:] = np.array([0.2, 0.4, 0.6, 0.8])[:, None, None]
    members[:, FREE, :, 80:] = 1.0 - members[:, OCCUPIED, :, 80:]
    mapper.maps.update(members, np.zeros(3))
    view = mapper.view((slice(0, 200), slice(0, 200)))
    occupied, free = view.informative_variance("occupied"), view.informative_variance("free")
    uncertain = occupied > 0.01
    assert uncertain.sum() > 2 * 70 * 70  # both halves of the crop
    # Half of the uncertain cells (wall or outside) carry no uncertainty about being free, half do.
    assert np.mean(free[uncertain] == 0.0) == pytest.approx(0.5, abs=0.05)
    assert not view.void.any()
    assert np.allclose(free[uncertain & (free > 0)], occupied[uncertain & (free > 0)])


def test_a_far_place_is_kept_until_it_is_seen_or_reached():
    """Two uncertain regions beyond branch reach; the agent keeps going to the one it chose although
    the other grows, and chooses anew once nothing near the first is uncertain."""
    spec_shape = (100, 300)  # 5 x 15 m, the agent at (7.5, 2.5)
    space = GridPlanningSpace(np.zeros(spec_shape, np.float32), (0.0, 0.0), RES, 0.18)
    from upen_pipeline.geometry import GridSpec

    spec = GridSpec((0.0, 0.0), RES, spec_shape)
    variance = np.full(spec_shape, 0.001, np.float32)  # a little everywhere: the regions stand out
    variance[40:60, 10:30] = 0.05  # west, 6 m away: the larger mass
    variance[45:55, 270:280] = 0.05  # east, 6 m away
    policy = UpenExplore(UpenParams(branch_length=1.0, min_uncertainty=0.5, planner="RRTConnect"), 0.18)
    pose = np.array([7.5, 2.5, 0.0])
    first = policy.explore(space, variance, pose, seed=0, spec=spec)
    assert first.reason == "max mean uncertainty (far)" and first.path[-1][0] < 7.5  # west
    variance[30:70, 250:290] = 0.05  # the east region grows past the west one's mass
    kept = policy.explore(space, variance, pose, seed=1, spec=spec)
    assert kept.reason == "max mean uncertainty (far, kept)" and kept.path[-1][0] < 7.5
    variance[40:60, 10:30] = 0.001  # the west region has been seen
    anew = policy.explore(space, variance, pose, seed=2, spec=spec)
    assert anew.reason == "max mean uncertainty (far)" and anew.path[-1][0] > 7.5
    policy.mark_unreachable(anew.stg)  # stuck on the way east: the place is given up too
    assert policy.far_goal is None


def test_a_far_place_is_looked_at_from_where_the_camera_sees_its_floor():
    from upen_pipeline.geometry import GridSpec

    shape = (100, 300)
    space = GridPlanningSpace(np.zeros(shape, np.float32), (0.0, 0.0), RES, 0.18)
    spec = GridSpec((0.0, 0.0), RES, shape)
    variance = np.full(shape, 0.001, np.float32)
    variance[45:55, 155:165] = 0.05  # a pocket 0.5 m from the agent: in the blind zone
    variance[45:55, 205:215] = 0.02  # a smaller mass 3 m away
    params = UpenParams(branch_length=1.0, min_uncertainty=0.5, planner="RRTConnect", view_near_m=1.25)
    plan = UpenExplore(params, 0.18).explore(space, variance, np.array([7.5, 2.5, 0.0]), seed=0, spec=spec)
    assert plan.reason == "max mean uncertainty (far)"
    place = plan.path[-1]
    assert place[0] > 9.5  # the pocket beside the agent is not chosen
    assert np.hypot(*(plan.stg - place)) >= 1.25 - 1e-6  # the short-term goal stops short of the place


def test_a_far_place_once_in_view_is_not_chosen_again_while_it_stays_uncertain():
    from upen_pipeline.geometry import GridSpec

    shape = (100, 300)
    space = GridPlanningSpace(np.zeros(shape, np.float32), (0.0, 0.0), RES, 0.18)
    spec = GridSpec((0.0, 0.0), RES, shape)
    variance = np.full(shape, 0.001, np.float32)
    variance[40:60, 10:30] = 0.05  # west (the larger mass): floor behind furniture, say
    variance[45:55, 270:280] = 0.05  # east
    policy = UpenExplore(UpenParams(branch_length=1.0, min_uncertainty=0.5, planner="RRTConnect"), 0.18)
    first = policy.explore(space, variance, np.array([7.5, 2.5, 0.0]), seed=0, spec=spec)
    assert first.path[-1][0] < 7.5
    near_west = np.array([2.0, 2.5, np.pi])  # the agent has come within view of the west place
    after = policy.explore(space, variance, near_west, seed=1, spec=spec)
    assert after.reason == "max mean uncertainty (far)" and after.path[-1][0] > 7.5  # east, though west
    assert not policy.looked_at.allows(first.path[-1])  # is as uncertain as before


def test_a_far_place_on_the_way_to_where_the_agent_got_stuck_is_not_chosen_again():
    from upen_pipeline.geometry import GridSpec

    shape = (100, 300)
    space = GridPlanningSpace(np.zeros(shape, np.float32), (0.0, 0.0), RES, 0.18)
    spec = GridSpec((0.0, 0.0), RES, shape)
    variance = np.full(shape, 0.001, np.float32)
    variance[40:60, 10:30] = 0.05  # west (the larger mass)
    variance[45:55, 270:280] = 0.05  # east
    policy = UpenExplore(UpenParams(branch_length=1.0, min_uncertainty=0.5, planner="RRTConnect"), 0.18)
    pose = np.array([7.5, 2.5, 0.0])
    first = policy.explore(space, variance, pose, seed=0, spec=spec)
    assert first.path[-1][0] < 7.5
    policy.mark_unreachable(first.stg)  # stuck on the way west
    again = policy.explore(space, variance, pose, seed=1, spec=spec)
    assert again.reason == "max mean uncertainty (far)" and again.path[-1][0] > 7.5


def test_unknown_regions_tell_a_pocket_from_the_unseen_rest_of_a_building():
    from upen_pipeline.geometry import GridSpec
    from upen_pipeline.policies.unknown_regions import unknown_regions

    spec = GridSpec((0.0, 0.0), RES, (100, 100))
    classes = np.full((100, 100), FREE, np.uint8)
    classes[10:20, 10:20] = UNKNOWN  # a pocket behind furniture: 0.25 m^2
    classes[20:30, 20:30] = UNKNOWN  # another, touching the first at a corner only
    classes[50:100, 40:100] = UNKNOWN  # the unseen rest of the building: 7.5 m^2
    labels, area = unknown_regions(classes, spec)
    assert labels[15, 15] != labels[25, 25]  # 4-connected: no leak through a corner
    assert area[labels[15, 15]] == pytest.approx(0.25) and area[labels[70, 70]] == pytest.approx(7.5)
    assert area[0] == 0.0
    seam = np.zeros(classes.shape, dtype=bool)
    seam[30:50, 25] = seam[49, 25:41] = True  # a one-cell seam from the second pocket into the rest
    classes[seam] = UNKNOWN
    labels, area = unknown_regions(classes, spec)
    assert labels[25, 25] == labels[70, 70]  # joined through the seam
    labels, area = unknown_regions(classes, spec, where=~seam)  # where a robot fits: not in the seam
    assert labels[25, 25] != labels[70, 70] and labels[seam].max() == 0
    assert area[labels[70, 70]] == pytest.approx(7.5)

