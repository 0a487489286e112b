"""Where the round robot fits and how far it is from there: the one inflation rule and the one
geodesic distance the agent side uses (controller and frontier exploration alike).

A path that is merely shortest runs along the inflation boundary, one discretisation error from the
obstacle: the controller therefore marches with a speed that drops near obstacles (`clearance_speed`),
so its paths keep away from them where there is room and still pass gaps the robot just fits.
"""

from __future__ import annotations

import numpy as np
import skfmm
from scipy import ndimage


def _disk(shape, center, radius: float) -> np.ndarray:
    rr, cc = np.ogrid[: shape[0], : shape[1]]
    return (rr - center[0]) ** 2 + (cc - center[1]) ** 2 <= radius**2


def clearance_radius(robot_radius: float, resolution: float) -> float:
    """The radius (m) the agent inflates obstacles by: the robot's plus half a cell, since an
    obstacle's face may lie half a cell nearer than the centre of the cell that maps it. Every planner
    and the controller use it, so no plan runs through a gap the controller will not drive."""
    return robot_radius + resolution / 2


def tight_radius(robot_radius: float, resolution: float) -> float:
    """The least inflation (m) under which the robot may still fit: an obstacle's face may also lie
    half a cell farther than the centre of the cell that maps it. Only a way the usual margin
    (`clearance_radius`) closes is planned and driven with it (`policies/tight_passage.py`)."""
    return robot_radius - resolution / 2


def obstacle_distance(occupied: np.ndarray) -> np.ndarray:
    """Distance (cells) from each cell to the nearest occupied one (inf everywhere without obstacles)."""
    if not occupied.any():
        return np.full(occupied.shape, np.inf)
    return ndimage.distance_transform_edt(~occupied)


def free_space(occupied: np.ndarray, radius_cells: float, release=(), distance: np.ndarray | None = None
               ) -> np.ndarray:
    """Traversable cells: farther than the robot radius from every obstacle.

    Near each cell in `release` (the agent, which the map may show inside an obstacle's margin, and
    targets such as frontiers, which lie on it) half the margin is enough, so the robot can leave a
    tight spot without being allowed to drive into what it knows is there. `distance`: the
    `obstacle_distance` of `occupied`, when the caller has it already.
    """
    if not occupied.any():
        return np.ones(occupied.shape, dtype=bool)
    distance = obstacle_distance(occupied) if distance is None else distance
    free = distance > radius_cells
    for rc in release:
        free[_disk(free.shape, rc, radius_cells + 1.0) & (distance > radius_cells / 2)] = True
        free[rc[0], rc[1]] = True
    return free


def clearance_speed(distance: np.ndarray, radius_cells: float, comfort_cells: float,
                    slowest: float = 0.2) -> np.ndarray:
    """Marching speed per cell: 1 at `comfort_cells` or more beyond the robot radius from the nearest
    obstacle, falling linearly to `slowest` at the radius (a cost map's inflation decay)."""
    if comfort_cells <= 0:
        return np.ones(distance.shape)
    return np.clip((distance - radius_cells) / comfort_cells, slowest, 1.0)


def geodesic_distance(traversable: np.ndarray, source_rc, resolution: float,
                      speed: np.ndarray | None = None) -> np.ndarray:
    """Fast-marching distance (m) from a cell over the traversable cells connected to it; inf elsewhere
    (everywhere when fewer than two cells are connected). With `speed` (0 < speed <= 1 per cell) it is
    the travel time, in metres at full speed."""
    r, c = source_rc
    labels, _ = ndimage.label(traversable)
    reachable = labels == labels[r, c]
    out = np.full(traversable.shape, np.inf)
    if reachable.sum() < 2:
        return out
    phi = np.ones(traversable.shape)
    phi[r, c] = -1.0
    phi = np.ma.MaskedArray(phi, ~reachable)
    if speed is None:
        field = skfmm.distance(phi, dx=resolution)
    else:
        field = skfmm.travel_time(phi, np.ma.MaskedArray(speed, ~reachable), dx=resolution)
    out[reachable] = np.ma.filled(field, np.inf)[reachable]
    return out
