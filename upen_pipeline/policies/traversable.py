"""Where the round robot fits and how far it is from there: the one inflation rule and the one
geodesic distance the agent side uses (controller and frontier exploration alike)."""

from __future__ import annotations

import numpy as np
import skfmm
from scipy import ndimage


def _disk(shape, center, radius: float) -> np.ndarray:
    rr, cc = np.ogrid[: shape[0], : shape[1]]
    return (rr - center[0]) ** 2 + (cc - center[1]) ** 2 <= radius**2


def free_space(occupied: np.ndarray, radius_cells: float, release=()) -> np.ndarray:
    """Traversable cells: farther than the robot radius from every obstacle.

    Near each cell in `release` (the agent, which the map may show inside an obstacle's margin, and
    targets such as frontiers, which lie on it) half the margin is enough, so the robot can leave a
    tight spot without being allowed to drive into what it knows is there.
    """
    if not occupied.any():
        return np.ones(occupied.shape, dtype=bool)
    distance = ndimage.distance_transform_edt(~occupied)
    free = distance > radius_cells
    for rc in release:
        free[_disk(free.shape, rc, radius_cells + 1.0) & (distance > radius_cells / 2)] = True
        free[rc[0], rc[1]] = True
    return free


def geodesic_distance(traversable: np.ndarray, source_rc, resolution: float) -> np.ndarray:
    """Fast-marching distance (m) from a cell over the traversable cells connected to it; inf elsewhere
    (everywhere when fewer than two cells are connected)."""
    r, c = source_rc
    labels, _ = ndimage.label(traversable)
    reachable = labels == labels[r, c]
    out = np.full(traversable.shape, np.inf)
    if reachable.sum() < 2:
        return out
    phi = np.ones(traversable.shape)
    phi[r, c] = -1.0
    field = skfmm.distance(np.ma.MaskedArray(phi, ~reachable), dx=resolution)
    out[reachable] = np.ma.filled(field, np.inf)[reachable]
    return out
