"""Point-goal searches on a hand-built serpentine: the candidates' sampler budget misses a long way round
that the grid has; one longer search finds it, and none is tried where the grid has no way."""

import numpy as np

from planners import GridPlanningSpace
from upen_pipeline.policies.direct import goal_paths
from upen_pipeline.policies.upen import UpenParams

RES, SIZE_M = 0.05, 12.0
START, GOAL = (0.5, 6.0), (11.5, 6.0)
# Iterations decide, not time: on a loaded machine the 0.5 s limit cut the longer search.
PARAMS = UpenParams(time_limit=60.0)


def serpentine(walls: int, gap_m: float = 0.8) -> np.ndarray:
    """A 12 m square room split by `walls` walls, each open at alternate ends: a 60 m way round."""
    n = int(SIZE_M / RES)
    occupancy = np.zeros((n, n), np.float32)
    occupancy[[0, -1], :] = occupancy[:, [0, -1]] = 1.0
    gap, every = int(gap_m / RES), n // (walls + 1)
    for i in range(1, walls + 1):
        col = i * every
        occupancy[:, col:col + 2] = 1.0
        rows = slice(n - 1 - gap, n - 1) if i % 2 else slice(1, gap + 1)
        occupancy[rows, col:col + 2] = 0.0
    return occupancy


def test_a_long_way_round_the_candidates_miss_is_found_by_the_longer_search():
    space = GridPlanningSpace(serpentine(4), (0.0, 0.0), RES, 0.18)
    paths, longer = goal_paths(space, START, GOAL, PARAMS, seed=0)
    assert longer and len(paths) == 1  # the 10 candidate solves of 2500 iterations found none
    path = paths[0]
    assert np.hypot(*(path[-1] - GOAL)) <= 0.1 + 1e-9 and space.is_valid(path).all()
    assert np.sum(np.hypot(*np.diff(path, axis=0).T)) > 4 * 5.0  # it winds through every gap


def test_no_longer_search_where_the_grid_has_no_way():
    closed = serpentine(4)
    closed[:, 48:50] = 1.0  # the first wall's gap shut
    space = GridPlanningSpace(closed, (0.0, 0.0), RES, 0.18)
    assert goal_paths(space, START, GOAL, PARAMS, seed=0) == ([], False)
