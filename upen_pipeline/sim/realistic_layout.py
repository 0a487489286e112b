"""The bare building of a realistic scene, as rasters: footprint, outer walls, rooms, partitions, doors.

The footprint is one to three rectangles (rect / L / T / U), some corners cut at an angle and sometimes a
wing slanted off the main block; it is partitioned recursively by split lines that are mostly
axis-aligned, sometimes slanted, and some of which get no wall (open plan) or only a stub. Every full
partition wall gets a door in each of its pieces, placed away from wall junctions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.sim import shapes

_SHAPES = ("rect", "L", "T", "U")
_SHAPE_P = (0.35, 0.30, 0.20, 0.15)
_FOOTPRINT_SIGMA = 0.55  # log-normal spread of the footprint area
_MARGIN = 1.0  # m of grid around the footprint
_ROOM_MEDIAN_M2, _ROOM_SIGMA = 11.0, 0.6  # target room size of the recursive partition
_MIN_ROOM_M2, _MIN_ROOM_WIDTH = 2.2, 1.2  # smallest room (a closet) and its narrowest inscribed width
_WALL_KINDS, _WALL_KIND_P = ("wall", "stub", "open"), (0.74, 0.14, 0.12)
_DOOR_END_GAP = 0.15  # m of wall kept between a door and the end of its wall piece
_DOOR_CLEAR = 0.45  # m on both sides of a door that must be clear of other walls


@dataclass
class Partition:
    """One split line: a wall band of `thickness` through `point` with unit `normal`."""

    point: np.ndarray
    normal: np.ndarray
    thickness: float
    band: np.ndarray
    kind: str


@dataclass
class Layout:
    """A building without furniture; masks are (H, W) over `spec`."""

    spec: GridSpec
    shape: str
    footprint: np.ndarray
    walls: np.ndarray
    rooms: list[np.ndarray]
    doors: list[dict]
    axes: list[float]  # directions (rad, mod pi/2) the walls run along
    partitions: list[Partition] = field(default_factory=list)


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def _wings(rng: np.random.Generator, shape: str, w: float, h: float, area: float, axes: list[float]):
    """Wings on the top side of the w x h main block; sometimes slanted (a parallelogram)."""
    count = 2 if shape == "U" else 1
    width = w * (rng.uniform(0.25, 0.35) if count == 2 else rng.uniform(0.3, 0.5))
    depth = max(2.5, area / count / width)
    lefts = {"L": [rng.choice([0.0, w - width])], "T": [(w - width) / 2], "U": [0.0, w - width]}[shape]
    slant = float(rng.choice([-1, 1]) * rng.uniform(np.radians(20), np.radians(45)))
    slanted = rng.random() < 0.45
    if slanted:
        axes.append(slant % (np.pi / 2))
    out = []
    for left in lefts:
        step = np.array([np.sin(slant), np.cos(slant)]) if slanted else np.array([0.0, 1.0])
        base = np.array([[left, h - 0.5], [left + width, h - 0.5]])
        top = base[::-1] + (depth + 0.5) * step
        out.append(np.vstack([base, top]))
    return out


def _corner_cuts(rng: np.random.Generator, w: float, h: float, axes: list[float]) -> list[np.ndarray]:
    """Triangles cutting bottom corners of the main block at an angle (chamfers)."""
    cuts = []
    for cx, sx in ((0.0, 1.0), (w, -1.0)):
        if rng.random() > 0.4:
            continue
        a, b = rng.uniform(1.2, max(1.3, min(4.0, w / 3))), rng.uniform(1.2, max(1.3, min(4.0, h / 3)))
        p1, p2 = np.array([cx + sx * a, 0.0]), np.array([cx, b])
        cuts.append(np.array([p1 + 0.2 * (p1 - p2), p2 + 0.2 * (p2 - p1), [cx - sx, -1.0]]))
        axes.append(float(np.arctan2(b, sx * a)) % (np.pi / 2))
    return cuts


def footprint_polygons(rng: np.random.Generator, cfg: SceneConfig):
    """(shape, polygons whose union is the building, polygons cut from it, wall axes)."""
    lo, hi = cfg.footprint_m2
    area = float(np.clip(rng.lognormal(np.log(cfg.footprint_median_m2), _FOOTPRINT_SIGMA), lo, hi))
    shape = str(rng.choice(_SHAPES, p=_SHAPE_P))
    main = area * (1.0 if shape == "rect" else rng.uniform(0.6, 0.78))
    aspect = rng.uniform(1.0, 2.0)
    w = float(np.sqrt(main * aspect))
    h = main / w
    axes = [0.0]
    polys = [_rect(0.0, 0.0, w, h)]
    if shape != "rect":
        polys += _wings(rng, shape, w, h, area - main, axes)
    return shape, polys, _corner_cuts(rng, w, h, axes), axes


def _grid_around(polys: list[np.ndarray], resolution: float) -> GridSpec:
    """A grid on the `resolution` lattice covering the polygons with `_MARGIN` to spare."""
    pts = np.vstack(polys)
    lo = np.floor((pts.min(axis=0) - _MARGIN) / resolution).astype(int)
    hi = np.ceil((pts.max(axis=0) + _MARGIN) / resolution).astype(int)
    return GridSpec(tuple(lo * resolution), resolution, (int(hi[1] - lo[1]), int(hi[0] - lo[0])))


def _largest(mask: np.ndarray) -> np.ndarray:
    labels, n = ndimage.label(mask)
    if n <= 1:
        return mask
    return labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1


def _crop(mask: np.ndarray, pad: int = 0) -> tuple[slice, slice]:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (slice(max(rows[0] - pad, 0), min(rows[-1] + 1 + pad, h)),
            slice(max(cols[0] - pad, 0), min(cols[-1] + 1 + pad, w)))


def _line_coords(spec: GridSpec, window: tuple[slice, slice], point, normal) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance across the line (along `normal`) and position along it, for the cells of `window`."""
    xs, ys = spec.cell_centers()
    dx, dy = xs[None, window[1]] - point[0], ys[window[0], None] - point[1]
    return dx * normal[0] + dy * normal[1], -dx * normal[1] + dy * normal[0]


def _room_ok(mask: np.ndarray, resolution: float) -> bool:
    """Big enough, one piece, and wide enough somewhere (EDT on every second cell: cheap, close enough)."""
    if mask.sum() * resolution**2 < _MIN_ROOM_M2 or ndimage.label(mask)[1] != 1:
        return False
    return ndimage.distance_transform_edt(mask[::2, ::2]).max() * 2 * resolution >= _MIN_ROOM_WIDTH / 2


def _split_line(rng: np.random.Generator, spec: GridSpec, window, slanted_share: float):
    """A split point and normal across the region's window: mostly across its long side."""
    xs, ys = spec.cell_centers()
    x0, x1, y0, y1 = xs[window[1]][[0, -1]].tolist() + ys[window[0]][[0, -1]].tolist()
    across_x = ((x1 - x0) >= (y1 - y0)) == (rng.random() < 0.8)
    lo, hi = (x0, x1) if across_x else (y0, y1)
    if rng.random() < 0.3 and hi - lo > 3.0:  # a strip: corridor, bathroom or closet row
        width = rng.uniform(1.3, 2.6)
        offset = lo + width if rng.random() < 0.5 else hi - width
    else:
        offset = lo + rng.uniform(0.3, 0.7) * (hi - lo)
    angle = 0.0 if across_x else np.pi / 2
    if rng.random() < slanted_share:
        angle += float(rng.choice([-1, 1]) * rng.uniform(np.radians(10), np.radians(40)))
    point = np.array([offset, (y0 + y1) / 2]) if across_x else np.array([(x0 + x1) / 2, offset])
    return point, np.array([np.cos(angle), np.sin(angle)])


def _split(rng: np.random.Generator, region: np.ndarray, spec: GridSpec, cfg: SceneConfig):
    """(side a, side b, Partition) or None when the drawn line leaves a side too small or in pieces."""
    window = _crop(region)
    point, normal = _split_line(rng, spec, window, cfg.slanted_wall_share)
    thickness = float(rng.uniform(*cfg.inner_wall_thickness))
    d, _ = _line_coords(spec, window, point, normal)
    sub = region[window]
    sides = [sub & (d < -thickness / 2), sub & (d > thickness / 2)]
    if not all(_room_ok(s, spec.resolution) for s in sides):
        return None
    full = [np.zeros_like(region) for _ in range(3)]
    full[0][window], full[1][window] = sides
    full[2][window] = sub & ~sides[0] & ~sides[1]
    kind = str(rng.choice(_WALL_KINDS, p=_WALL_KIND_P))
    return full[0], full[1], Partition(point, normal, thickness, full[2], kind)


def _partition(rng: np.random.Generator, interior: np.ndarray, spec: GridSpec, cfg: SceneConfig):
    """Leaf regions (rooms) and the partitions between them, by recursive splits."""
    stack, rooms, partitions = [interior], [], []
    while stack:
        region = stack.pop()
        area = region.sum() * spec.cell_area
        target = float(np.clip(rng.lognormal(np.log(_ROOM_MEDIAN_M2), _ROOM_SIGMA), 4.0, 45.0))
        if area <= target or (area < 60.0 and rng.random() < 0.1):  # the latter: an open-plan hall
            rooms.append(region)
            continue
        split = next((s for s in (_split(rng, region, spec, cfg) for _ in range(6)) if s is not None), None)
        if split is None:
            rooms.append(region)
            continue
        stack += [split[0], split[1]]
        partitions.append(split[2])
    return rooms, partitions


def _trim_stub(rng: np.random.Generator, part: Partition, spec: GridSpec) -> None:
    """Keep 30-60 % of the wall from one end: an open-plan divider."""
    window = _crop(part.band)
    _, s = _line_coords(spec, window, part.point, part.normal)
    on = part.band[window]
    lo, hi = s[on].min(), s[on].max()
    cut = rng.uniform(0.3, 0.6) * (hi - lo)
    keep = (s <= lo + cut) if rng.random() < 0.5 else (s >= hi - cut)
    part.band[window] = on & keep


def _cut_door(rng: np.random.Generator, part: Partition, piece: np.ndarray, others: np.ndarray,
              spec: GridSpec, width_range) -> dict | None:
    """Remove a door's cells from one wall piece, clear of other walls on both sides; None if none fits."""
    window = _crop(piece, pad=int(np.ceil((_DOOR_CLEAR + part.thickness) / spec.resolution)) + 1)
    d, s = _line_coords(spec, window, part.point, part.normal)
    on = piece[window]
    lo, hi = s[on].min() + _DOOR_END_GAP, s[on].max() - _DOOR_END_GAP
    for _ in range(10):
        width = rng.uniform(*width_range)
        if hi - lo < width:
            return None
        s0 = rng.uniform(lo, hi - width)
        zone = (np.abs(d) <= part.thickness / 2 + _DOOR_CLEAR) & (s >= s0 - 0.1) & (s <= s0 + width + 0.1)
        if (others[window] & zone).any():
            continue
        door = on & (s >= s0) & (s <= s0 + width)
        part.band[window] &= ~door
        centre = part.point + (s0 + width / 2) * np.array([-part.normal[1], part.normal[0]])
        return {"centre": centre.round(3).tolist(), "width": round(float(width), 3),
                "angle": round(float(np.arctan2(part.normal[1], part.normal[0]) + np.pi / 2), 4),
                "cells": (window, door)}
    return None


def _place_doors(rng: np.random.Generator, parts: list[Partition], outer: np.ndarray, spec: GridSpec,
                 cfg: SceneConfig) -> list[dict]:
    """A door in every piece of every full wall; a piece with no room for one is left open."""
    doors = []
    solid = outer | np.logical_or.reduce([p.band for p in parts if p.kind != "open"] + [outer])
    for part in (p for p in parts if p.kind == "wall"):
        labels, n = ndimage.label(part.band, structure=np.ones((3, 3)))
        for i in range(1, n + 1):
            piece = labels == i
            door = _cut_door(rng, part, piece, solid & ~part.band, spec, cfg.door_width)
            if door is None:
                part.band &= ~piece
            else:
                doors.append(door)
    return doors


def draw_layout(rng: np.random.Generator, cfg: SceneConfig) -> Layout:
    """Footprint, outer wall, rooms, partition walls and doors, drawn at `cfg.gt_resolution`."""
    shape, polys, cuts, axes = footprint_polygons(rng, cfg)
    spec = _grid_around(polys, cfg.gt_resolution)
    footprint = np.logical_or.reduce([shapes.polygon(spec, p) for p in polys])
    for cut in cuts:
        footprint &= ~shapes.polygon(spec, cut)
    footprint = _largest(footprint)
    depth_in = ndimage.distance_transform_edt(np.pad(footprint, 1))[1:-1, 1:-1]
    outer = footprint & (depth_in <= rng.uniform(*cfg.outer_wall_thickness) / spec.resolution)
    rooms, parts = _partition(rng, footprint & ~outer, spec, cfg)
    for part in (p for p in parts if p.kind == "stub"):
        _trim_stub(rng, part, spec)
    doors = _place_doors(rng, parts, outer, spec, cfg)
    walls = np.logical_or.reduce([outer] + [p.band for p in parts if p.kind != "open"])
    axes += [float(np.arctan2(p.normal[1], p.normal[0])) % (np.pi / 2) for p in parts if p.kind != "open"]
    rooms = [r & ~walls for r in rooms]
    return Layout(spec, shape, footprint, walls, rooms, doors, sorted(set(np.round(axes, 4))), parts)
