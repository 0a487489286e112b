"""Furniture for procedural rooms: a catalogue, placement clear of doors, and a connectivity check.

Pieces are added one by one (none in corridors); a piece in the obstacle band is kept only if the
navigable space stays one component that reaches every room, so no room is ever walled off.
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import OCCUPIED
from upen_pipeline.sim.geodesic import ROBOT_RADIUS, navigable_components, navigable_mask
from upen_pipeline.sim.lattice import Rect, box_metres, rect_metres, uniform_ticks
from upen_pipeline.sim.rooms import Room
from upen_pipeline.sim.walls import Door

# name: (probability, length range m, depth range m, height range m, placement)
FURNITURE = {
    "rug": (0.10, (1.2, 2.6), (0.8, 1.8), (0.01, 0.03), "free"),
    "mat": (0.05, (0.5, 1.0), (0.4, 0.7), (0.015, 0.03), "free"),
    "platform": (0.05, (0.6, 1.4), (0.5, 1.0), (0.08, 0.15), "free"),
    "table": (0.22, (0.8, 1.8), (0.6, 1.0), (0.70, 0.78), "free"),
    "bed": (0.12, (1.9, 2.1), (0.9, 1.6), (0.40, 0.60), "head-on-wall"),
    "sofa": (0.12, (1.5, 2.2), (0.8, 1.0), (0.40, 0.60), "wall"),
    "shelf": (0.20, (0.6, 2.0), (0.30, 0.45), (1.60, 2.20), "wall"),
    "cabinet": (0.14, (0.5, 1.2), (0.4, 0.6), (0.75, 1.20), "wall"),
}
LOW = {"rug", "mat", "platform"}  # below the obstacle band: never blocks the robot
_DOOR_KEEPOUT = (6, 20)  # ticks beside / in front of a door kept free of furniture
_TABLE_TOP = 0.04  # m
_TABLE_LEG = 1  # ticks (5 cm square legs)
_PLACEMENT_TRIES = 12


def piece_boxes(name: str, foot: Rect, height: float) -> list[tuple[str, list[float]]]:
    """(kind, box in metres) for one piece; a table is four legs under an overhanging top."""
    x0, y0, x1, y1 = rect_metres(foot)
    if name in LOW:
        return [("low", [x0, y0, 0.0, x1, y1, height])]
    if name != "table":
        return [(name, [x0, y0, 0.0, x1, y1, height])]
    inset, leg = 1, _TABLE_LEG
    boxes = []
    for cx in (foot.x0 + inset, foot.x1 - inset - leg):
        for cy in (foot.y0 + inset, foot.y1 - inset - leg):
            leg_box = box_metres(Rect(cx, cy, cx + leg, cy + leg), 0.0, height - _TABLE_TOP)
            boxes.append(("table-leg", leg_box))
    boxes.append(("table-top", [x0, y0, height - _TABLE_TOP, x1, y1, height]))
    return boxes


def _free_footprint(rng: np.random.Generator, name: str, interior: Rect, length: int, depth: int):
    """Anywhere in the room, either way round (two ticks off the walls unless low)."""
    if rng.random() < 0.5:
        length, depth = depth, length
    margin = 2 if name not in LOW else 0
    x_hi, y_hi = interior.x1 - margin - length, interior.y1 - margin - depth
    x_lo, y_lo = interior.x0 + margin, interior.y0 + margin
    if x_hi < x_lo or y_hi < y_lo:
        return None
    x, y = int(rng.integers(x_lo, x_hi + 1)), int(rng.integers(y_lo, y_hi + 1))
    return Rect(x, y, x + length, y + depth)


def _wall_footprint(rng: np.random.Generator, interior: Rect, along: int, across: int) -> Rect | None:
    """Against one of the four walls, `along` ticks along it and `across` ticks into the room."""
    side = int(rng.integers(4))  # 0 left, 1 right, 2 bottom, 3 top
    if side < 2:
        if along > interior.h or across > interior.w // 2:
            return None
        y = int(rng.integers(interior.y0, interior.y1 - along + 1))
        x = interior.x0 if side == 0 else interior.x1 - across
        return Rect(x, y, x + across, y + along)
    if along > interior.w or across > interior.h // 2:
        return None
    x = int(rng.integers(interior.x0, interior.x1 - along + 1))
    y = interior.y0 if side == 2 else interior.y1 - across
    return Rect(x, y, x + along, y + across)


def propose_footprint(rng: np.random.Generator, name: str, interior: Rect) -> Rect | None:
    """A random footprint for `name` in the room `interior`, or None when it cannot fit."""
    _, length_m, depth_m, _, placement = FURNITURE[name]
    length, depth = uniform_ticks(rng, *length_m), uniform_ticks(rng, *depth_m)
    if placement == "free":
        return _free_footprint(rng, name, interior, length, depth)
    # "wall" puts the long side on the wall, "head-on-wall" the short side (a bed's head).
    along, across = (length, depth) if placement == "wall" else (depth, length)
    return _wall_footprint(rng, interior, along, across)


def door_keepouts(doors: list[Door]) -> list[Rect]:
    """The floor beside and in front of each door, on both sides of its wall."""
    beside, front = _DOOR_KEEPOUT
    out = []
    for d in doors:
        if d.axis == "x":
            out.append(Rect(d.coord - front, d.lo - beside, d.coord + front, d.hi + beside))
        else:
            out.append(Rect(d.lo - beside, d.coord - front, d.hi + beside, d.coord + front))
    return out


class NavigableTracker:
    """The navigable grid of the layout, updated as furniture goes in, to reject disconnecting pieces.

    `gt` is updated in place with every accepted footprint; `need` is `clearance_cells` of the grid.
    """

    def __init__(self, spec: GridSpec, gt: np.ndarray, room_boxes: list[list[float]], need: float):
        self.spec, self.gt, self.need = spec, gt, need
        self.xs, self.ys = spec.cell_centers()
        self.room_cells = [self._slices(b) for b in room_boxes]
        self.navigable = navigable_mask(gt, spec.resolution, ROBOT_RADIUS)

    def _slices(self, box: list[float]) -> tuple[slice, slice]:
        r0, r1, c0, c1 = self.cells_of(box)
        return slice(r0, r1), slice(c0, c1)

    def connected(self, navigable: np.ndarray) -> bool:
        """One navigable component, and it reaches into every room."""
        _, n = navigable_components(navigable)
        return n == 1 and all(navigable[rows, cols].any() for rows, cols in self.room_cells)

    def cells_of(self, box: list[float]) -> tuple[int, int, int, int]:
        """Cell ranges whose centres lie in the box footprint (as `rasterize_boxes` does)."""
        c0, c1 = np.searchsorted(self.xs, box[0]), np.searchsorted(self.xs, box[3])
        r0, r1 = np.searchsorted(self.ys, box[1]), np.searchsorted(self.ys, box[4])
        return int(r0), int(r1), int(c0), int(c1)

    def _block(self, navigable: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> None:
        """Clear the navigable cells within `need` cells of the block [r0, r1) x [c0, c1)."""
        k = int(np.ceil(self.need))
        h, w = self.spec.shape
        wr0, wr1, wc0, wc1 = max(r0 - k, 0), min(r1 + k, h), max(c0 - k, 0), min(c1 + k, w)
        rr = np.arange(wr0, wr1)[:, None]
        cc = np.arange(wc0, wc1)[None, :]
        dr = np.maximum(np.maximum(r0 - rr, rr - (r1 - 1)), 0)
        dc = np.maximum(np.maximum(c0 - cc, cc - (c1 - 1)), 0)
        navigable[wr0:wr1, wc0:wc1] &= np.hypot(dr, dc) >= self.need

    def try_add(self, footprints: list[list[float]]) -> bool:
        """Block the footprints (and their clearance ring); keep them only if the space stays connected."""
        candidate = self.navigable.copy()
        cells = [self.cells_of(b) for b in footprints]
        for r0, r1, c0, c1 in cells:
            if r1 > r0 and c1 > c0:
                self._block(candidate, r0, r1, c0, c1)
        if not self.connected(candidate):
            return False
        self.navigable = candidate
        for r0, r1, c0, c1 in cells:
            self.gt[r0:r1, c0:c1] = OCCUPIED
        return True


def _place(rng: np.random.Generator, name: str, interior: Rect, placed: list[Rect], keepouts: list[Rect]):
    """A footprint clear of the placed pieces (and, unless low, of the doors), or None after the tries."""
    low = name in LOW
    for _ in range(_PLACEMENT_TRIES):
        foot = propose_footprint(rng, name, interior)
        if foot is None or not foot.inside(interior):
            continue
        if any(foot.overlaps(p, gap=0 if low else 2) for p in placed):
            continue
        if not low and any(foot.overlaps(k) for k in keepouts):
            continue
        return foot
    return None


def furnish(
    rng: np.random.Generator,
    cfg: SceneConfig,
    rooms: list[Room],
    interiors: list[Rect],
    doors: list[Door],
    tracker: NavigableTracker,
) -> tuple[list[dict], int]:
    """Pieces per room (none in corridors): sampled, placed clear of other pieces and of doors, and
    kept only if the navigable space stays connected. Returns the pieces and how many were dropped."""
    names = list(FURNITURE)
    probs = np.array([FURNITURE[n][0] for n in names])
    probs /= probs.sum()
    keepouts = door_keepouts(doors)
    placed: list[Rect] = []
    pieces: list[dict] = []
    dropped = 0
    lo, hi = cfg.furniture_per_room
    for room_index, (room, interior) in enumerate(zip(rooms, interiors, strict=True)):
        if room.kind == "corridor":
            continue
        for _ in range(int(rng.integers(lo, hi + 1))):
            name = str(rng.choice(names, p=probs))
            foot = _place(rng, name, interior, placed, keepouts)
            if foot is None:
                continue
            height = float(rng.uniform(*FURNITURE[name][3]))
            boxes = piece_boxes(name, foot, height)
            # Only pieces in the obstacle band change the navigable space.
            if name not in LOW and not tracker.try_add([b for _, b in boxes]):
                dropped += 1
                continue
            placed.append(foot)
            pieces.append({"name": name, "room": room_index, "height": height, "boxes": boxes})
    return pieces, dropped
