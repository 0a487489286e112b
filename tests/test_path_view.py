"""The floor a path lets the camera see, and local branches scored by it (`policy.branch_score=view`)."""

import numpy as np
import pytest

from planners import GridPlanningSpace
from upen_pipeline.config import load_config
from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.path_view import PathView
from upen_pipeline.policies.upen import UpenExplore, UpenParams

SPEC = GridSpec((0.0, 0.0), 0.05, (200, 300))  # 10 x 15 m


def seen_xy(cells: np.ndarray) -> np.ndarray:
    rc = np.stack(np.unravel_index(cells, SPEC.shape), axis=1)
    return SPEC.cell_to_world(rc)


def test_a_straight_path_sees_the_floor_ahead_of_each_pose_and_nothing_past_a_wall():
    blocking = np.zeros(SPEC.shape, dtype=bool)
    blocking[:, 200] = True  # a wall across the grid at x = 10 m
    view = PathView(near_m=1.25, far_m=3.0, hfov_deg=90.0)
    xy = seen_xy(view.cells(np.array([[5.0, 5.0], [8.0, 5.0]]), blocking, SPEC))
    assert len(xy) > 0
    # Poses at x = 5 ... 7.5 face +x: each sees the floor 1.25-3 m ahead (z-depth) within 45 deg of its
    # heading, and nothing past the wall.
    assert xy[:, 0].min() == pytest.approx(5.0 + 1.25, abs=0.1)
    assert xy[:, 0].max() < 10.0
    poses_x = np.arange(5.0, 8.0, 0.5)
    ahead = xy[:, 0, None] - poses_x[None, :]
    in_view = (ahead >= 1.25 - 0.06) & (ahead <= 3.0 + 0.06) & (np.abs(xy[:, 1, None] - 5.0) <= ahead + 0.06)
    assert in_view.any(axis=1).all()
    assert np.abs(xy[:, 1] - 5.0).max() == pytest.approx(3.0, abs=0.1)  # the far corners of the view
    # Nothing the robot drives over near its start is seen (the camera's blind zone).
    assert not np.any((np.abs(xy[:, 0] - 5.2) < 0.15) & (np.abs(xy[:, 1] - 5.0) < 0.15))
    # Beside the last pose (x = 7.5), the floor 2 m ahead is seen, the floor 2 m behind the wall is not.
    assert np.any(np.hypot(xy[:, 0] - 9.5, xy[:, 1] - 5.0) < 0.1)
    assert not np.any(xy[:, 0] > 10.0)
    assert len(view.cells(np.array([[5.0, 5.0]]), blocking, SPEC)) == 0  # no motion, no heading


def test_view_scores_prefer_the_branch_that_looks_at_uncertain_floor_over_one_that_drives_through_it():
    occupancy = np.zeros(SPEC.shape, np.float32)
    occupancy[:, 250] = 1.0  # a wall at x = 12.5 m
    space = GridPlanningSpace(occupancy, SPEC.origin_xy, SPEC.resolution, 0.18)
    variance = np.zeros(SPEC.shape, np.float32)
    variance[60:140, 130:170] = 0.05  # x 6.5-8.5 m: uncertain floor 1.5-3.5 m east of the agent at x = 5
    variance[60:140, 252:300] = 0.05  # behind the wall: no view reaches it
    east = np.array([[5.0, 5.0], [6.0, 5.0]])  # looks at the uncertain floor ahead
    # Passes beside it, then faces the wall.
    through = np.array([[5.0, 3.0], [9.0, 3.0], [9.0, 5.0], [12.0, 5.0]])
    config = load_config("explore")
    assert config.policy.branch_score == "view"  # the default
    view_policy = UpenExplore(UpenParams.from_config(config), 0.18)
    paper = load_config("explore", ["policy.branch_score=path"])
    path_policy = UpenExplore(UpenParams.from_config(paper), 0.18)
    by_view = view_policy._scores(variance, [east, through], space, SPEC, seed=0)
    by_path = path_policy._scores(variance, [east, through], space, SPEC, seed=0)
    assert by_path[0] == 0.0 < by_path[1]  # Eq. 1 over the cells passed: only the second passes any
    assert by_view[0] > by_view[1] > 0.0
    assert view_policy.params.view_near_m == pytest.approx(1.25, abs=0.05)
    assert view_policy.params.view_far_m == config.mapping.proj_max_depth


def test_gain_scores_rank_by_all_the_variance_in_view_where_view_scores_rank_by_its_mean():
    """North of the agent a strip of very uncertain floor ends at a wall 2.5 m away; south lies a
    large area of less uncertain floor. The mean over the view prefers the strip, the variance the
    view takes in (`branch_score=gain`, in m^2) the large area."""
    occupancy = np.zeros(SPEC.shape, np.float32)
    occupancy[150, :] = 1.0  # a wall at y = 7.5 m
    space = GridPlanningSpace(occupancy, SPEC.origin_xy, SPEC.resolution, 0.18)
    variance = np.zeros(SPEC.shape, np.float32)
    variance[100:150, :] = 0.1  # y 5-7.5 m
    variance[:100, :] = 0.08  # y 0-5 m
    north, south = np.array([[5.0, 5.0], [5.0, 5.5]]), np.array([[5.0, 5.0], [5.0, 4.5]])

    def scores(kind):
        config = load_config("explore", [f"policy.branch_score={kind}"])
        policy = UpenExplore(UpenParams.from_config(config), 0.18)
        return policy._scores(variance, [north, south], space, SPEC, seed=0)

    by_mean, by_gain = scores("view"), scores("gain")
    assert by_mean[0] == pytest.approx(0.1) and by_mean[1] == pytest.approx(0.08)
    assert by_gain[1] > by_gain[0]
    # In m^2: the floor in view times its variance (the view from one pose 1.25-3 m deep, 90 deg wide:
    # about 7 m^2 of floor, less the cells its rays miss).
    assert 0.08 * 4.0 < by_gain[1] < 0.08 * 7.5
