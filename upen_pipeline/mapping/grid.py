"""The map-frame code: egocentric grids, rotated crops out of a global map and pastes back into it.

An egocentric grid is `GridSpec.centered(shape, res)` in the agent frame: the agent sits at the
centre of cell (H//2, W//2), +col is forward (agent x), +row is the agent's left (agent y). Global
grids are plain `GridSpec`s in the map frame; a pose (x, y, yaw) places the agent in that frame.

Both directions resample by looking up, for every target cell centre, the source value at that
point: nearest (order=0, the source cell containing the point) or bilinear between source cell
centres (order=1). Rows and columns are float indices where cell (r, c) spans [r, r+1) x [c, c+1).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import UNKNOWN

__all__ = ["GridSpec", "crop", "ego_spec", "footprint_window", "paste_window", "resample_to", "sample",
           "window_spec"]


@lru_cache(maxsize=16)
def ego_spec(shape: tuple[int, int], resolution: float) -> GridSpec:
    """The egocentric grid layout: agent at the centre of cell (H//2, W//2), facing +col."""
    return GridSpec.centered((int(shape[0]), int(shape[1])), float(resolution))


@lru_cache(maxsize=16)
def _ego_cell_centres(shape: tuple[int, int], resolution: float) -> np.ndarray:
    """Agent-frame (h, w, 2) [x, y] of the egocentric cell centres (cached: the crop hot path)."""
    xs, ys = ego_spec(shape, resolution).cell_centers()
    centres = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None]), axis=-1)
    centres.setflags(write=False)
    return centres


def window_spec(spec: GridSpec, rows: slice, cols: slice) -> GridSpec:
    """The GridSpec of the sub-grid spec[rows, cols] (slices with explicit start and stop)."""
    res = spec.resolution
    origin = (spec.origin_xy[0] + cols.start * res, spec.origin_xy[1] + rows.start * res)
    return GridSpec(origin, res, (rows.stop - rows.start, cols.stop - cols.start))


def _as_pose(pose) -> tuple[float, float, float]:
    p = np.asarray(pose, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"pose must be three finite numbers (x, y, yaw), got {pose!r}")
    return float(p[0]), float(p[1]), float(p[2])


def footprint_window(pose, ego_shape: tuple[int, int], global_spec: GridSpec, pad: int = 0):
    """(row_slice, col_slice) of the global cells that an egocentric grid at `pose` can touch.

    The bounding box of the rotated ego grid's four corners, grown by `pad` cells, clipped to the
    global grid (slices may be empty when the ego grid lies entirely outside).
    """
    x, y, yaw = _as_pose(pose)
    spec = ego_spec(tuple(ego_shape), global_spec.resolution)
    (x0, y0), (ex, ey) = spec.origin_xy, spec.extent_xy
    corners = np.array([[x0, y0], [x0 + ex, y0], [x0, y0 + ey], [x0 + ex, y0 + ey]])
    c, s = np.cos(yaw), np.sin(yaw)
    world = np.stack(
        [x + c * corners[:, 0] - s * corners[:, 1], y + s * corners[:, 0] + c * corners[:, 1]], -1
    )
    rc = global_spec.world_to_continuous(world)
    H, W = global_spec.shape
    r0 = int(np.clip(np.floor(rc[:, 0].min()) - pad, 0, H))
    r1 = int(np.clip(np.ceil(rc[:, 0].max()) + pad, 0, H))
    c0 = int(np.clip(np.floor(rc[:, 1].min()) - pad, 0, W))
    c1 = int(np.clip(np.ceil(rc[:, 1].max()) + pad, 0, W))
    return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))


def sample(
    flat: np.ndarray,
    shape: tuple[int, int],
    rows: np.ndarray,
    cols: np.ndarray,
    order: int,
    fill: np.ndarray | None,
) -> np.ndarray:
    """Look up `flat` (C, h*w), a (C, h, w) grid, at float cell coordinates `rows`, `cols` (K,).

    Returns (C, K). Coordinates follow the cell-span convention (centre of cell r at r + 0.5).
    Outside the grid: `fill` (C,) per channel, or, when `fill` is None, the nearest edge value.
    """
    h, w = shape

    def lookup(r: np.ndarray, c: np.ndarray) -> np.ndarray:
        values = np.take(flat, np.clip(r, 0, h - 1) * w + np.clip(c, 0, w - 1), axis=1)
        if fill is not None:
            outside = (r < 0) | (r >= h) | (c < 0) | (c >= w)
            if outside.any():
                values[:, outside] = fill[:, None]
        return values

    if order == 0:
        return lookup(np.floor(rows).astype(np.intp), np.floor(cols).astype(np.intp))
    if order != 1:
        raise ValueError(f"order must be 0 (nearest) or 1 (bilinear), got {order}")
    # Bilinear between cell centres (centre-indexed coordinates) as three lerps; float32 is ample.
    # Alternatives measured (K = 25.6k lookups): one scipy.sparse (K, h*w) product is slower for 3
    # channels and only ~30 % faster for 12; torch grid_sample is ~3x faster for 12 channels but
    # would tie the map-frame code to torch. Plain numpy it is.
    ftype = np.float64 if flat.dtype == np.float64 else np.float32
    qr, qc = (rows - 0.5).astype(ftype), (cols - 0.5).astype(ftype)
    r0, c0 = np.floor(qr), np.floor(qc)
    fr, fc = qr - r0, qc - c0
    r0, c0 = r0.astype(np.intp), c0.astype(np.intp)
    top = lookup(r0, c0).astype(ftype, copy=False)
    top += (lookup(r0, c0 + 1) - top) * fc
    bottom = lookup(r0 + 1, c0).astype(ftype, copy=False)
    bottom += (lookup(r0 + 1, c0 + 1) - bottom) * fc
    top += (bottom - top) * fr
    return top


def _check_map(array, name: str, ndim: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim not in ndim:
        raise ValueError(
            f"{name} must have {' or '.join(map(str, ndim))} dims (.., H, W), got shape {array.shape}"
        )
    return array


def _fill_vector(fill, channels: int, dtype) -> np.ndarray:
    if np.size(fill) not in (1, channels):
        raise ValueError(f"fill must be a scalar or one value per channel ({channels}), got {fill!r}")
    return np.ascontiguousarray(np.broadcast_to(np.asarray(fill, dtype=dtype).reshape(-1), (channels,)))


def crop(
    global_map, global_spec: GridSpec, pose, crop_shape: tuple[int, int], order: int = 1, fill=0.0
) -> np.ndarray:
    """Rotated egocentric crop of `global_map` (C, H, W) or (N, C, H, W) for an agent at `pose`.

    Returns (C, h, w) or (N, C, h, w) in the egocentric layout (`ego_spec(crop_shape, res)`).
    Cells that fall outside the global map take `fill`: a scalar or one value per channel C
    (e.g. (1, 0, 0) for "unknown" in a class-probability map).
    """
    global_map = _check_map(global_map, "global_map", (3, 4))
    if tuple(global_map.shape[-2:]) != global_spec.shape:
        raise ValueError(
            f"global_map spatial shape {global_map.shape[-2:]} does not match global_spec {global_spec.shape}"
        )
    lead = global_map.shape[:-2]
    channels = global_map.shape[-3]
    x, y, yaw = _as_pose(pose)
    h, w = int(crop_shape[0]), int(crop_shape[1])
    ego = _ego_cell_centres((h, w), global_spec.resolution)
    c, s = np.cos(yaw), np.sin(yaw)
    wx = x + c * ego[..., 0] - s * ego[..., 1]
    wy = y + s * ego[..., 0] + c * ego[..., 1]
    rows = ((wy - global_spec.origin_xy[1]) / global_spec.resolution).reshape(-1)
    cols = ((wx - global_spec.origin_xy[0]) / global_spec.resolution).reshape(-1)
    dtype = global_map.dtype if np.issubdtype(global_map.dtype, np.floating) or order == 0 else np.float32
    flat = global_map.reshape(-1, global_spec.shape[0] * global_spec.shape[1]).astype(dtype, copy=False)
    fill_all = np.tile(_fill_vector(fill, channels, dtype), flat.shape[0] // channels)
    out = sample(flat, global_spec.shape, rows, cols, order, fill_all)
    return out.reshape(*lead, h, w)


def paste_window(patch, pose, global_spec: GridSpec, order: int = 1):
    """Resample an egocentric `patch` (C, h, w) placed at `pose` onto the global cells it touches.

    Returns (row_slice, col_slice, resampled (C, wh, ww), valid (wh, ww)): the global window, the
    patch looked up at each window cell's centre, and which window cells have their centre inside
    the patch footprint (only those carry patch values; the others are 0). Bilinear lookups within
    half a cell of the patch border use the border values.
    """
    patch = _check_map(patch, "patch", (3,))
    channels, h, w = patch.shape
    rows_sl, cols_sl = footprint_window(pose, (h, w), global_spec)
    wh, ww = rows_sl.stop - rows_sl.start, cols_sl.stop - cols_sl.start
    dtype = patch.dtype if np.issubdtype(patch.dtype, np.floating) else np.float32
    resampled = np.zeros((channels, wh, ww), dtype=dtype)
    valid = np.zeros((wh, ww), dtype=bool)
    if wh == 0 or ww == 0:
        return rows_sl, cols_sl, resampled, valid
    x, y, yaw = _as_pose(pose)
    res = global_spec.resolution
    gx = global_spec.origin_xy[0] + (np.arange(cols_sl.start, cols_sl.stop) + 0.5) * res - x
    gy = global_spec.origin_xy[1] + (np.arange(rows_sl.start, rows_sl.stop) + 0.5) * res - y
    c, s = np.cos(yaw), np.sin(yaw)
    spec = ego_spec((h, w), res)
    # World offset -> agent frame (inverse rotation), then ego float cell coordinates.
    ego_cols = (c * gx[None, :] + s * gy[:, None] - spec.origin_xy[0]) / res
    ego_rows = (-s * gx[None, :] + c * gy[:, None] - spec.origin_xy[1]) / res
    valid = (ego_rows >= 0) & (ego_rows < h) & (ego_cols >= 0) & (ego_cols < w)
    if valid.any():
        flat = patch.reshape(channels, h * w).astype(dtype, copy=False)
        resampled[:, valid] = sample(flat, (h, w), ego_rows[valid], ego_cols[valid], order, None)
    return rows_sl, cols_sl, resampled, valid


def resample_to(
    pred_classes, pred_spec: GridSpec, gt_spec: GridSpec, pred_frame_pose=(0.0, 0.0, 0.0), fill: int = UNKNOWN
) -> np.ndarray:
    """Labels of `pred_classes` (on `pred_spec`) looked up at every `gt_spec` cell centre (nearest).

    `pred_frame_pose` is the pose of the prediction map's frame in the GT frame (identity when both
    grids share the world frame). GT cells outside the prediction grid get `fill`.
    """
    pred = np.asarray(pred_classes)
    if pred.ndim != 2 or not (np.issubdtype(pred.dtype, np.integer) or pred.dtype == bool):
        raise ValueError(f"pred_classes must be a 2-D integer label grid (H, W), got shape {pred.shape}, "
                         f"dtype {pred.dtype}")
    if pred.shape != pred_spec.shape:
        raise ValueError(f"pred_classes shape {pred.shape} does not match pred_spec {pred_spec.shape}")
    x, y, yaw = _as_pose(pred_frame_pose)
    xs, ys = gt_spec.cell_centers()
    dx, dy = xs[None, :] - x, ys[:, None] - y
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack(np.broadcast_arrays(c * dx + s * dy, -s * dx + c * dy), axis=-1)
    rc = pred_spec.world_to_cell(local)
    inside = pred_spec.contains(rc)
    out = np.full(gt_spec.shape, fill, dtype=pred.dtype)
    out[inside] = pred[rc[inside, 0], rc[inside, 1]]
    return out
