"""How much a floor looks like a real building: aggregate statistics of a ground-truth grid.

    stats = scene_statistics(gt, resolution=0.05)   # one floor
    table = summarize([stats, ...])                  # p25 / median / p75 per statistic

The definitions are those the real-floor reference (`REAL_FLOORS`, 130 scanned floors of 40-400 m^2 on
5 cm grids) was measured with:

- footprint: the area inside the building's outline (the known cells with their holes filled);
- clutter: occupied blobs (8-connected) that do not touch the outline, i.e. free-standing furniture and
  stubs rather than the walls, which all join the outer wall;
- clearance: the distance from a free cell to the nearest cell that is not free;
- Manhattan share: of the wall-edge length, weighted by edge strength (the gradient magnitude of the
  smoothed occupancy), the part whose orientation lies within 10 degrees of the floor's dominant axes.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN

# p25 / median / p75 on the real floors.
REAL_FLOORS: dict[str, tuple[float, float, float]] = {
    "free_area_m2": (66.0, 98.0, 164.0),
    "footprint_m2": (111.0, 158.0, 247.0),
    "clutter_share": (0.025, 0.070, 0.113),
    "clutter_blobs_per_100m2": (5.6, 9.2, 12.4),
    "clearance_median_m": (0.30, 0.32, 0.38),
    "clearance_p90_m": (0.67, 0.76, 0.95),
    "share_clearance_below_0_3": (0.39, 0.44, 0.49),
    "share_navigable": (0.70, 0.73, 0.77),
    "manhattan_share": (0.57, 0.65, 0.71),
}
LABELS = {
    "free_area_m2": "free area m^2",
    "footprint_m2": "building footprint m^2",
    "clutter_share": "clutter share of footprint",
    "clutter_blobs_per_100m2": "clutter blobs per 100 m^2 free",
    "clearance_median_m": "median clearance m",
    "clearance_p90_m": "90th-percentile clearance m",
    "share_clearance_below_0_3": "share of free cells with clearance < 0.3 m",
    "share_navigable": "share of free cells navigable (clearance >= 0.18 m)",
    "manhattan_share": "Manhattan share of wall edges",
}
NAVIGABLE_CLEARANCE_M = 0.18  # the robot's radius
NARROW_CLEARANCE_M = 0.3
MANHATTAN_TOLERANCE_DEG = 10.0
_EIGHT = np.ones((3, 3), dtype=bool)


def footprint_mask(gt: np.ndarray) -> np.ndarray:
    """Cells inside the building's outline: the known cells with every enclosed hole filled."""
    return ndimage.binary_fill_holes(gt != UNKNOWN)


def clutter_mask(gt: np.ndarray, footprint: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Occupied cells of the blobs that do not touch the outline, and how many blobs there are."""
    footprint = footprint_mask(gt) if footprint is None else footprint
    labels, count = ndimage.label(gt == OCCUPIED, structure=_EIGHT)
    # A blob touches the outline when it is next to the outside (or to the grid's border).
    outside = np.pad(~footprint, 1, constant_values=True)
    touching = ndimage.binary_dilation(outside, structure=_EIGHT)[1:-1, 1:-1]
    wall_ids = np.unique(labels[touching & (labels > 0)])
    is_clutter = np.ones(count + 1, dtype=bool)
    is_clutter[0] = False
    is_clutter[wall_ids] = False
    return is_clutter[labels], int(is_clutter.sum())


def clearance(gt: np.ndarray, resolution: float) -> np.ndarray:
    """Distance (m) from each free cell to the nearest cell that is not free; 0 elsewhere."""
    free = np.pad(gt == FREE, 1, constant_values=False)  # beyond the grid nothing is free
    return ndimage.distance_transform_edt(free)[1:-1, 1:-1] * resolution


def manhattan_share(gt: np.ndarray, tolerance_deg: float = MANHATTAN_TOLERANCE_DEG) -> float:
    """Share of the edge strength of the occupancy's outlines within `tolerance_deg` of the dominant axes.

    The occupancy is smoothed by one cell first, so a 5 cm staircase reads as the wall's true angle.
    Orientations are taken modulo 90 degrees; the dominant axis is the peak of their strength-weighted
    histogram (1 degree bins, smoothed circularly by 2 degrees)."""
    occupied = (gt == OCCUPIED).astype(np.float32)
    gy = ndimage.gaussian_filter(occupied, 1.0, order=(1, 0))
    gx = ndimage.gaussian_filter(occupied, 1.0, order=(0, 1))
    strength = np.hypot(gx, gy)
    edges = strength > 0.05 * strength.max() if strength.max() > 0 else np.zeros_like(strength, bool)
    if not edges.any():
        return float("nan")
    weight = strength[edges]
    angle = np.degrees(np.arctan2(gy[edges], gx[edges])) % 90.0
    hist = np.bincount(np.minimum(angle.astype(int), 89), weights=weight, minlength=90)
    smooth = ndimage.gaussian_filter1d(hist, 2.0, mode="wrap")
    dominant = (np.argmax(smooth) + 0.5) % 90.0
    off = np.abs((angle - dominant + 45.0) % 90.0 - 45.0)
    return float(weight[off <= tolerance_deg].sum() / weight.sum())


def scene_statistics(gt: np.ndarray, resolution: float) -> dict[str, float]:
    """The `REAL_FLOORS` statistics of one GT grid (classes 0 unknown, 1 occupied, 2 free)."""
    gt = np.asarray(gt)
    if gt.ndim != 2 or not (gt == FREE).any():
        raise ValueError(f"scene statistics need a 2-D GT grid with free cells, got shape {gt.shape}")
    cell = resolution * resolution
    footprint = footprint_mask(gt)
    clutter, blobs = clutter_mask(gt, footprint)
    free = gt == FREE
    free_area = float(free.sum() * cell)
    distance = clearance(gt, resolution)[free]
    return {
        "free_area_m2": free_area,
        "footprint_m2": float(footprint.sum() * cell),
        "clutter_share": float(clutter.sum() / footprint.sum()),
        "clutter_blobs_per_100m2": 100.0 * blobs / free_area,
        "clearance_median_m": float(np.median(distance)),
        "clearance_p90_m": float(np.percentile(distance, 90)),
        "share_clearance_below_0_3": float(np.mean(distance < NARROW_CLEARANCE_M)),
        "share_navigable": float(np.mean(distance >= NAVIGABLE_CLEARANCE_M)),
        "manhattan_share": manhattan_share(gt),
    }


def summarize(rows: list[dict[str, float]]) -> dict[str, tuple[float, float, float]]:
    """p25 / median / p75 of each statistic over floors (NaN entries left out)."""
    out = {}
    for key in REAL_FLOORS:
        values = np.array([r[key] for r in rows], dtype=float)
        values = values[np.isfinite(values)]
        quartiles = np.percentile(values, [25, 50, 75]) if len(values) else np.full(3, np.nan)
        out[key] = tuple(float(v) for v in quartiles)
    return out


def format_comparison(summary: dict[str, tuple[float, float, float]], count: int) -> str:
    """The statistics table beside the real floors', with whether each median lies in their p25..p75."""
    lines = [f"{'statistic (p25 / median / p75)':<52} {'these ' + str(count) + ' floors':>24} "
             f"{'real floors':>24}  median in real p25..p75"]
    inside = 0
    for key, (lo, mid, hi) in REAL_FLOORS.items():
        p25, med, p75 = summary[key]
        ok = lo <= med <= hi
        inside += ok
        lines.append(f"{LABELS[key]:<52} {_triple(p25, med, p75):>24} {_triple(lo, mid, hi):>24}  "
                     f"{'yes' if ok else 'NO'}")
    lines.append(f"{inside} of {len(REAL_FLOORS)} medians inside the real floors' interquartile range")
    return "\n".join(lines)


def _triple(a: float, b: float, c: float) -> str:
    digits = 1 if max(abs(a), abs(b), abs(c)) >= 10 else 3
    return f"{a:.{digits}f} / {b:.{digits}f} / {c:.{digits}f}"
