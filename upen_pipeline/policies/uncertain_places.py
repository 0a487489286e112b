"""Where the uncertainty is: regions of high ensemble variance, their peaks and masses (UPEN
exploration's far mode reads these)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from planners import GridPlanningSpace
from upen_pipeline.geometry import GridSpec


def hot_threshold(variance: np.ndarray, floor: float) -> float:
    """The variance above which a cell belongs to an uncertain region: the median of the positive
    variances (what stands out of the map as it is now), never below `floor`."""
    positive = variance[variance > 0]
    return max(floor, float(np.quantile(positive, 0.5))) if positive.size else floor


def still_uncertain(variance: np.ndarray, spec: GridSpec, xy, radius_m: float, floor: float) -> bool:
    """Whether a cell within `radius_m` of `xy` still belongs to an uncertain region."""
    rc, r = spec.world_to_cell(np.asarray(xy, dtype=float)), int(np.ceil(radius_m / spec.resolution))
    lo, hi = np.maximum(rc - r, 0), np.minimum(rc + r + 1, variance.shape)
    patch = variance[lo[0]:hi[0], lo[1]:hi[1]]
    return bool(patch.size and patch.max() > hot_threshold(variance, floor))


def uncertainty_peaks(variance: np.ndarray, spec: GridSpec, k: int, floor: float,
                      space: GridPlanningSpace) -> list[tuple[np.ndarray, float]]:
    """Up to k (valid place, variance mass) of locally maximal uncertainty, one per uncertain region
    (largest region first); the mass is the region's summed variance."""
    hot = variance > hot_threshold(variance, floor)
    labels, n = ndimage.label(hot, structure=np.ones((3, 3)))
    if n == 0:
        return []
    index = np.arange(1, n + 1)
    sizes = ndimage.sum(hot, labels, index=index)
    masses = ndimage.sum(variance, labels, index=index)
    peaks = ndimage.maximum_position(variance, labels, index=index)
    goals = []
    for i in np.argsort(-sizes, kind="stable"):
        xy = spec.cell_to_world(np.array(peaks[i]))
        snapped = space.nearest_valid(xy, 0.5)
        if snapped is not None:
            goals.append((snapped, float(masses[i])))
        if len(goals) == k:
            break
    return goals
