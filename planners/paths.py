"""Geometry of polyline paths on a grid: exact cell rasterisation, length, resampling.

Cell units: a point (u, v) = ((x - x0) / res, (y - y0) / res); cell (r, c) is the square
[c, c+1] x [r, r+1]. Rasterisation uses *closed* cells: a segment covers every cell it touches,
including cells it only grazes at a corner or along an edge (the conservative choice for
collision and risk look-ups; exact corner crossings always add both neighbouring cells).
"""

from __future__ import annotations

import numpy as np


def _as_path(path_xy: np.ndarray, name: str = "path_xy") -> np.ndarray:
    path = np.asarray(path_xy, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) == 0:
        raise ValueError(f"{name} must be a non-empty (N, 2) array of (x, y), got shape {path.shape}")
    if not np.isfinite(path).all():
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return path


def _ranges(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Owner index and offset 0..count-1 of every element of concatenated ranges of `counts`."""
    owner = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    return owner, np.arange(counts.sum()) - first[owner]


def _supercover_many(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-cell supercover of S segments a[i] -> b[i] (cell units).

    Returns (cells (M, 2) [row, col], segment index (M,)), cells of each segment ordered from a to b.
    Works column strip by column strip: the part of the segment inside strip [c, c+1] spans a
    y-interval, and every row whose [r, r+1] meets that interval is covered.
    """
    flip = a[:, 0] > b[:, 0]  # walk every segment left to right, reverse the flipped ones at the end
    p = np.where(flip[:, None], b, a)
    q = np.where(flip[:, None], a, b)
    dx, dy = q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]
    slope = np.divide(dy, dx, out=np.zeros_like(dx), where=dx > 0)

    c_lo = np.ceil(p[:, 0]).astype(np.int64) - 1  # closed strips touching [p.x, q.x]
    c_hi = np.floor(q[:, 0]).astype(np.int64)
    strip_seg, k = _ranges(c_hi - c_lo + 1)
    col = c_lo[strip_seg] + k
    x_in = np.maximum(col, p[strip_seg, 0])
    x_out = np.minimum(col + 1, q[strip_seg, 0])
    y_in = p[strip_seg, 1] + (x_in - p[strip_seg, 0]) * slope[strip_seg]
    y_out = p[strip_seg, 1] + (x_out - p[strip_seg, 0]) * slope[strip_seg]
    vertical = dx[strip_seg] == 0  # the whole y-range lies in one (or two) strips
    y_in = np.where(vertical, p[strip_seg, 1], y_in)
    y_out = np.where(vertical, q[strip_seg, 1], y_out)
    seg_ylo = np.minimum(p[:, 1], q[:, 1])[strip_seg]
    seg_yhi = np.maximum(p[:, 1], q[:, 1])[strip_seg]
    y_lo = np.clip(np.minimum(y_in, y_out), seg_ylo, seg_yhi)  # no float overshoot past the ends
    y_hi = np.clip(np.maximum(y_in, y_out), seg_ylo, seg_yhi)
    r_lo = np.ceil(y_lo).astype(np.int64) - 1
    r_hi = np.floor(y_hi).astype(np.int64)

    cell_strip, j = _ranges(r_hi - r_lo + 1)
    going_up = dy[strip_seg[cell_strip]] >= 0
    row = np.where(going_up, r_lo[cell_strip] + j, r_hi[cell_strip] - j)
    cells = np.stack([row, col[cell_strip]], axis=1)
    seg = strip_seg[cell_strip]

    if flip.any():  # reverse the cell order inside every flipped segment
        counts = np.bincount(seg, minlength=len(a))
        first = np.cumsum(counts) - counts
        local = np.arange(len(seg)) - first[seg]
        order = np.where(flip[seg], first[seg] + counts[seg] - 1 - local, np.arange(len(seg)))
        cells = cells[np.argsort(order, kind="stable")]
    return cells, seg


def supercover_cells(a_uv, b_uv) -> np.ndarray:
    """Every cell the segment a -> b touches, ordered from a to b.

    Parameters
    ----------
    a_uv, b_uv : (2,) points (u, v) in cell units (u along columns / x, v along rows / y).

    Returns
    -------
    (M, 2) int64 array of (row, col).
    """
    a = np.asarray(a_uv, dtype=np.float64).reshape(1, 2)
    b = np.asarray(b_uv, dtype=np.float64).reshape(1, 2)
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("supercover_cells: segment end points must be finite")
    return _supercover_many(a, b)[0]


def segment_cell_lengths(a_uv, b_uv) -> tuple[np.ndarray, np.ndarray]:
    """Cells of supercover_cells(a, b) and the length (cell units) of the segment inside each.

    Lengths sum to |b - a|; grazed cells get 0. Multiply by a cell value to get an exact line
    integral of a piecewise-constant map.
    """
    cells = supercover_cells(a_uv, b_uv)
    a = np.asarray(a_uv, dtype=np.float64)
    d = np.asarray(b_uv, dtype=np.float64) - a
    length = float(np.hypot(d[0], d[1]))
    if length == 0.0:
        return cells, np.zeros(len(cells))
    t_lo, t_hi = np.zeros(len(cells)), np.ones(len(cells))
    for axis, index in ((0, cells[:, 1]), (1, cells[:, 0])):  # u uses the column, v the row
        if d[axis] == 0.0:
            continue
        t1 = (index - a[axis]) / d[axis]
        t2 = (index + 1 - a[axis]) / d[axis]
        t_lo = np.maximum(t_lo, np.minimum(t1, t2))
        t_hi = np.minimum(t_hi, np.maximum(t1, t2))
    return cells, np.clip(t_hi - t_lo, 0.0, None) * length


def _clip_segments(a: np.ndarray, b: np.ndarray, width: int, height: int):
    """Liang-Barsky clip of segments to the box [0, width] x [0, height]; returns kept a, b."""
    d = b - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    keep = np.ones(len(a), dtype=bool)
    for axis, hi in ((0, width), (1, height)):
        for pk, qk in ((-d[:, axis], a[:, axis]), (d[:, axis], hi - a[:, axis])):
            parallel = pk == 0
            keep &= ~(parallel & (qk < 0))
            with np.errstate(divide="ignore", invalid="ignore"):
                r = qk / pk
            t0 = np.where(~parallel & (pk < 0), np.maximum(t0, r), t0)
            t1 = np.where(~parallel & (pk > 0), np.minimum(t1, r), t1)
    keep &= t0 <= t1
    return (a + t0[:, None] * d)[keep], (a + t1[:, None] * d)[keep]


def path_cells(path_xy, origin_xy, resolution: float, shape) -> np.ndarray:
    """Ordered unique (row, col) cells a polyline touches, clipped to a grid of `shape` (H, W).

    Parameters
    ----------
    path_xy : (N, 2) world points (x, y) in metres; a single point gives the cells it touches.
    origin_xy : (x0, y0) of the grid's lower-left corner.
    resolution : cell size in metres.
    shape : (H, W) of the grid.
    """
    path = _as_path(path_xy)
    if resolution <= 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    height, width = int(shape[0]), int(shape[1])
    uv = (path - np.asarray(origin_xy, dtype=np.float64)) / resolution
    a, b = (uv[:-1], uv[1:]) if len(uv) > 1 else (uv, uv)
    a, b = _clip_segments(a, b, width, height)
    if len(a) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    cells, _ = _supercover_many(a, b)
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < height) & (cells[:, 1] >= 0) & (cells[:, 1] < width)
    cells = cells[inside]
    _, first = np.unique(cells[:, 0] * width + cells[:, 1], return_index=True)
    return cells[np.sort(first)]


def path_length(path_xy) -> float:
    """Length of the polyline in metres (0 for a single point)."""
    path = _as_path(path_xy)
    return float(np.hypot(*np.diff(path, axis=0).T).sum()) if len(path) > 1 else 0.0


def _arc_lengths(path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Path without zero-length steps, and the cumulative distance at each of its points."""
    step = np.hypot(*np.diff(path, axis=0).T)
    keep = np.concatenate([[True], step > 0])
    return path[keep], np.concatenate([[0.0], np.cumsum(step[step > 0])])


def point_at_distance(path_xy, distance: float) -> np.ndarray:
    """Point `distance` metres along the path (clamped to its ends)."""
    path, s = _arc_lengths(_as_path(path_xy))
    d = float(np.clip(distance, 0.0, s[-1]))
    return np.array([np.interp(d, s, path[:, 0]), np.interp(d, s, path[:, 1])])


def resample(path_xy, spacing: float) -> np.ndarray:
    """Points every `spacing` metres along the path; both end points are kept.

    The last gap is shorter than `spacing` (never a near-duplicate of the end point).
    """
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0, got {spacing}")
    path, s = _arc_lengths(_as_path(path_xy))
    if len(path) == 1:
        return path.copy()
    d = np.arange(0.0, s[-1], spacing)
    if s[-1] - d[-1] < 1e-9 * max(1.0, s[-1]):
        d = d[:-1]
    d = np.append(d, s[-1])
    return np.stack([np.interp(d, s, path[:, 0]), np.interp(d, s, path[:, 1])], axis=1)
