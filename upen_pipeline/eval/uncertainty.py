"""How good the uncertainty is on the maps the planner reads (evaluation only: reads the GT).

Over the cells inside the building (GT free or occupied) that the ensemble has predicted and the agent
has not observed:
- `uncertain_fraction_unobserved`: the share whose member variance of P(occupied) exceeds 0.01;
- `variance_error_spearman`: Spearman correlation of that variance with the absolute error of the
  mean belief |P(occupied) - [GT occupied]| (does the ensemble know where it is wrong?);
and over the whole map:
- `predicted_free_outside_m2`: area the belief labels free where the GT is outside the building;
- `free_predicted_outside_m2`: the mirror, GT-free floor the belief puts outside the building
  (predicted void, unobserved). Void carries no exploration value and blocks planning, so this is
  floor the agent is kept from: members that agree on it hide it from the uncertainty too.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from upen_pipeline.geometry import between
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.mapping.grid import resample_to

UNCERTAIN_VARIANCE = 0.01


def uncertainty_quality(mapper, truth, belief_classes: np.ndarray | None = None) -> dict:
    """The four figures above for an agent's `mapper` against the episode's ground truth `truth`;
    `belief_classes`: the mapper's belief labels when the caller already has them."""
    spec = mapper.spec
    gt = resample_to(truth.gt_map, truth.spec, spec, between(truth.start_pose, np.zeros(3)))
    window = mapper.planning_window(np.zeros(3))  # every known cell (and the start)
    mean, variance = mapper.maps.mean_and_variance(window)
    gt_w = gt[window]
    inside = (gt_w == FREE) | (gt_w == OCCUPIED)
    cells = inside & mapper.maps.predicted[window] & ~mapper.observed.observed[window]
    out = {"uncertain_fraction_unobserved": float("nan"), "variance_error_spearman": float("nan")}
    if cells.any():
        v = variance[cells]
        error = np.abs(mean[1][cells] - (gt_w[cells] == OCCUPIED))
        out["uncertain_fraction_unobserved"] = float((v > UNCERTAIN_VARIANCE).mean())
        if np.ptp(v) > 0 and np.ptp(error) > 0:
            out["variance_error_spearman"] = float(stats.spearmanr(v, error).statistic)
    belief = mapper.belief_classes() if belief_classes is None else belief_classes
    outside_free = (belief == FREE) & (gt == UNKNOWN)
    out["predicted_free_outside_m2"] = float(outside_free.sum() * spec.cell_area)
    floor_void = mapper.view(window).void & (gt_w == FREE)
    out["free_predicted_outside_m2"] = float(floor_void.sum() * spec.cell_area)
    return out
