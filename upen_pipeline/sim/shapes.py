"""Raster primitives on a `GridSpec`: which cells have their centre inside a shape.

    wall = thick_segment(spec, (0.0, 0.0), (4.0, 2.0), 0.12)    # an angled wall, a 5 cm staircase
    table = disk(spec, (2.0, 1.5), 0.45)                       # a round table
    bed = rotated_rect(spec, (3.0, 1.0), (2.0, 1.4), np.pi / 6)

Every function returns a boolean (H, W) mask of the whole grid but only evaluates the cells of the
shape's bounding box, so many small shapes on a large grid stay cheap. Angled and round geometry of
the realistic scenes is drawn with these and then covered with boxes, so the GT and the rendered
mesh agree cell for cell.
"""

from __future__ import annotations

import numpy as np
from matplotlib.path import Path

from upen_pipeline.geometry import GridSpec


def _window(spec: GridSpec, lo, hi) -> tuple[slice, slice, np.ndarray, np.ndarray] | None:
    """Row / column slices of the cells whose centres may lie in the box [lo, hi] (metres), with the
    centres' x (1, w) and y (h, 1); None when the box misses the grid."""
    xs, ys = spec.cell_centers()
    c0, c1 = np.searchsorted(xs, lo[0], side="left"), np.searchsorted(xs, hi[0], side="right")
    r0, r1 = np.searchsorted(ys, lo[1], side="left"), np.searchsorted(ys, hi[1], side="right")
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1), xs[None, c0:c1], ys[r0:r1, None]


def _fill(spec: GridSpec, lo, hi, inside) -> np.ndarray:
    """Full-grid mask set where `inside(x, y)` holds, evaluated on the window of [lo, hi] only."""
    mask = np.zeros(spec.shape, dtype=bool)
    window = _window(spec, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    if window is not None:
        rows, cols, x, y = window
        mask[rows, cols] = inside(x, y)
    return mask


def polygon(spec: GridSpec, vertices) -> np.ndarray:
    """Cells whose centre is inside the polygon `vertices` (N, 2) [x, y] (even-odd rule)."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
        raise ValueError(f"polygon needs at least 3 [x, y] vertices, got shape {v.shape}")
    path = Path(v)

    def inside(x, y):
        gx, gy = np.broadcast_arrays(x, y)
        return path.contains_points(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)

    return _fill(spec, v.min(axis=0), v.max(axis=0), inside)


def rotated_rect(spec: GridSpec, centre, size, angle: float) -> np.ndarray:
    """Cells inside a rectangle of `size` (length along `angle`, width across) about `centre`."""
    cx, cy = (float(v) for v in centre)
    half_l, half_w = float(size[0]) / 2, float(size[1]) / 2
    if half_l <= 0 or half_w <= 0:
        raise ValueError(f"rectangle size must be positive, got {tuple(size)}")
    c, s = np.cos(angle), np.sin(angle)
    reach = np.array([abs(c) * half_l + abs(s) * half_w, abs(s) * half_l + abs(c) * half_w])

    def inside(x, y):
        dx, dy = x - cx, y - cy
        return (np.abs(dx * c + dy * s) < half_l) & (np.abs(-dx * s + dy * c) < half_w)

    return _fill(spec, (cx, cy) - reach, (cx, cy) + reach, inside)


def thick_segment(spec: GridSpec, a, b, thickness: float) -> np.ndarray:
    """A wall of `thickness` along the segment a -> b, with square ends at a and b."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    length = float(np.hypot(*(b - a)))
    if length <= 0:
        raise ValueError(f"segment from {a.tolist()} to {b.tolist()} has zero length")
    angle = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
    return rotated_rect(spec, (a + b) / 2, (length, thickness), angle)


def ellipse(spec: GridSpec, centre, radii, angle: float = 0.0) -> np.ndarray:
    """Cells inside an ellipse with semi-axes `radii` (along `angle`, across) about `centre`."""
    cx, cy = (float(v) for v in centre)
    ra, rb = (float(r) for r in radii)
    if ra <= 0 or rb <= 0:
        raise ValueError(f"ellipse radii must be positive, got {tuple(radii)}")
    c, s = np.cos(angle), np.sin(angle)
    reach = max(ra, rb)

    def inside(x, y):
        dx, dy = x - cx, y - cy
        return ((dx * c + dy * s) / ra) ** 2 + ((-dx * s + dy * c) / rb) ** 2 < 1.0

    return _fill(spec, (cx - reach, cy - reach), (cx + reach, cy + reach), inside)


def disk(spec: GridSpec, centre, radius: float) -> np.ndarray:
    """Cells inside a circle of `radius` about `centre`."""
    return ellipse(spec, centre, (radius, radius))


def half_plane(spec: GridSpec, point, normal) -> np.ndarray:
    """Cells on the side of the line through `point` that `normal` points to (signed distance > 0)."""
    xs, ys = spec.cell_centers()
    n = np.asarray(normal, dtype=float)
    return (xs[None, :] - point[0]) * n[0] + (ys[:, None] - point[1]) * n[1] > 0
