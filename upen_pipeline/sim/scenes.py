"""Procedural indoor scenes, seeded: a footprint, rooms from guillotine splits, doors, furniture.

    scene = load_scene("test:17")            # test split, index 17 = rng seed 20017
    names = resolve_scenes("test", count=20)  # ["test:0", ..., "test:19"]

A building is a rectangle, an L or a T (a union of axis-aligned blocks). Each block is split
recursively into rooms; larger buildings get a corridor strip. Walls stand on every room boundary
and doors are cut along a random spanning tree of the room adjacency graph (corridor edges
preferred) plus a few extra doors for loops. Furniture is added piece by piece and a piece is dropped
if it would split the navigable space. Layout coordinates are integer multiples of `TICK` (5 cm), so
box faces fall on cell edges of a 5 cm ground-truth grid and door widths are exact there.
"""

from __future__ import annotations

import glob
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.sim.floorplans import load_floorplan
from upen_pipeline.sim.scene import FREE, OCCUPIED, UNKNOWN, Scene, rasterize_boxes

SPLITS: dict[str, tuple[int, int]] = {"train": (0, 10000), "val": (10000, 1000), "test": (20000, 1000)}
TICK = 0.05  # layout lattice (m)
ROBOT_RADIUS = 0.18  # the navigable-space check erodes free space by this radius
FLOORPLAN_SUFFIXES = (".yaml", ".yml", ".json")

_SLAB = 0.1  # floor / ceiling slab thickness (m)
_DOOR_MARGIN = 5  # ticks between a door and the end of the shared wall (clear of the crossing walls)
_DOOR_KEEPOUT = (6, 20)  # ticks beside / in front of a door kept free of furniture
_MAX_ATTEMPTS = 40
_FOUR = ndimage.generate_binary_structure(2, 1)


# ----------------------------------------------------------------------------------------------
# Names, splits, loading
# ----------------------------------------------------------------------------------------------
def _unknown_scene(name: str) -> ValueError:
    return ValueError(
        f"unknown scene '{name}': expected split:index with split one of {sorted(SPLITS)}, "
        f"or a floor-plan file ({', '.join(FLOORPLAN_SUFFIXES)})"
    )


def parse_scene_name(name: str) -> tuple[str, int]:
    """'test:17' -> ('test', 17); bad split or index -> ValueError naming the input."""
    split, sep, index_text = name.partition(":")
    if not sep or split not in SPLITS:
        raise _unknown_scene(name)
    try:
        index = int(index_text)
    except ValueError:
        raise ValueError(f"scene '{name}': index '{index_text}' is not an integer") from None
    size = SPLITS[split][1]
    if not 0 <= index < size:
        raise ValueError(f"scene '{name}': index {index} out of range for split '{split}' (0..{size - 1})")
    return split, index


def scene_seed(name: str) -> int:
    split, index = parse_scene_name(name)
    return SPLITS[split][0] + index


def _looks_like_path(text: str) -> bool:
    return Path(text).suffix.lower() in FLOORPLAN_SUFFIXES or "/" in text or Path(text).exists()


def load_scene(name_or_path: str, config: SceneConfig | None = None) -> Scene:
    """A procedural scene by name ('test:3') or an imported floor plan by path (.yaml ROS map, .json HouseExpo)."""
    config = config or SceneConfig()
    text = str(name_or_path)
    if ":" in text and text.split(":", 1)[0] in SPLITS:
        return generate_scene(scene_seed(text), config, name=text)
    if _looks_like_path(text):
        return load_floorplan(text, config)
    raise _unknown_scene(text)


def resolve_scenes(spec: str, count: int | None = None) -> list[str]:
    """Expand 'test' (first `count` scenes), 'test:3', a floor-plan path, or a glob of floor-plan files."""
    if count is not None and count < 1:
        raise ValueError(f"scene count must be >= 1, got {count}")
    text = str(spec).strip()
    if text in SPLITS:
        size = SPLITS[text][1]
        n = size if count is None else count
        if n > size:
            raise ValueError(f"scene spec '{text}': count {n} exceeds the split size {size}")
        return [f"{text}:{i}" for i in range(n)]
    if ":" in text and text.split(":", 1)[0] in SPLITS:
        parse_scene_name(text)
        return [text]
    if any(ch in text for ch in "*?["):
        matches = sorted(p for p in glob.glob(text) if Path(p).suffix.lower() in FLOORPLAN_SUFFIXES)
        if not matches:
            raise ValueError(
                f"scene glob '{text}' matches no floor-plan file ({', '.join(FLOORPLAN_SUFFIXES)})"
            )
        return matches[:count] if count is not None else matches
    if _looks_like_path(text):
        if not Path(text).is_file():
            raise FileNotFoundError(f"floor-plan file '{text}' does not exist")
        return [text]
    raise _unknown_scene(text)


# ----------------------------------------------------------------------------------------------
# Navigable space (the same rule as sim/geodesic.py: clearance = EDT - one cell >= robot radius)
# ----------------------------------------------------------------------------------------------
def clearance_cells(resolution: float, radius: float = ROBOT_RADIUS) -> float:
    """EDT value (cells, centre to nearest non-free centre) a cell needs to be navigable."""
    return (radius + resolution) / resolution


def navigable_mask(gt: np.ndarray, resolution: float, radius: float = ROBOT_RADIUS) -> np.ndarray:
    """Free cells with at least `radius` of clearance (one cell subtracted: a face may lie a cell beyond)."""
    free = np.pad(gt == FREE, 1, constant_values=False)
    edt = ndimage.distance_transform_edt(free)[1:-1, 1:-1]
    return edt >= clearance_cells(resolution, radius)


def navigable_components(navigable: np.ndarray) -> tuple[np.ndarray, int]:
    """4-connected components (the stricter connectivity, as the geodesic grid uses)."""
    return ndimage.label(navigable, structure=_FOUR)


# ----------------------------------------------------------------------------------------------
# Layout pieces (integer ticks)
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rect:
    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def w(self) -> int:
        return self.x1 - self.x0

    @property
    def h(self) -> int:
        return self.y1 - self.y0

    @property
    def area(self) -> int:
        return self.w * self.h

    def overlaps(self, other: Rect, gap: int = 0) -> bool:
        return (
            self.x0 < other.x1 + gap
            and other.x0 < self.x1 + gap
            and self.y0 < other.y1 + gap
            and other.y0 < self.y1 + gap
        )

    def inside(self, other: Rect) -> bool:
        return self.x0 >= other.x0 and self.y0 >= other.y0 and self.x1 <= other.x1 and self.y1 <= other.y1


@dataclass(frozen=True)
class Room:
    rect: Rect
    kind: str  # "room" or "corridor"


@dataclass(frozen=True)
class Door:
    """An opening in the wall on line `axis` = `coord` ('x': the wall runs along y), spanning [lo, hi)."""

    axis: str
    coord: int
    lo: int
    hi: int
    rooms: tuple[int, int]


@dataclass(frozen=True)
class _Adjacency:
    a: int
    b: int
    axis: str
    coord: int
    lo: int
    hi: int


def _ticks(metres: float) -> int:
    return round(metres / TICK)


def _tick_range(lo_m: float, hi_m: float) -> tuple[int, int]:
    """Integer ticks inside [lo_m, hi_m] (inclusive)."""
    lo, hi = int(np.ceil(lo_m / TICK - 1e-9)), int(np.floor(hi_m / TICK + 1e-9))
    return lo, max(lo, hi)


def _uniform_ticks(rng: np.random.Generator, lo_m: float, hi_m: float) -> int:
    lo, hi = _tick_range(lo_m, hi_m)
    return int(rng.integers(lo, hi + 1))


def _main_and_arm(rng: np.random.Generator, area: float, arm_share, aspect, arm_width):
    """(w, h, arm_w, arm_h): a main block of aspect w / h and an arm `arm_width` x w wide that together
    cover `area`, the arm taking `arm_share` of it (each drawn uniformly from its range, in this order)."""
    share = rng.uniform(*arm_share)
    ratio = rng.uniform(*aspect)
    w = np.sqrt(area * (1 - share) * ratio)
    h = area * (1 - share) / w
    arm_w = rng.uniform(*arm_width) * w
    return w, h, arm_w, area * share / arm_w


def _footprint(rng: np.random.Generator, area_m2: float, min_side: int) -> tuple[str, list[Rect]]:
    """Blocks (disjoint rectangles, sharing edges) whose union is the building interior."""
    shape = str(rng.choice(["rect", "L", "T"], p=[0.4, 0.35, 0.25]))
    area = area_m2 / TICK**2
    if shape == "rect":
        aspect = rng.uniform(1.0, 2.0)
        w = np.sqrt(area * aspect)
        blocks = [(0.0, 0.0, w, area / w)]
    elif shape == "L":
        w, h, arm_w, arm_h = _main_and_arm(rng, area, (0.2, 0.45), (1.0, 1.8), (0.4, 0.7))
        blocks = [(0.0, 0.0, w, h), (0.0, h, arm_w, h + arm_h)]
    else:  # T: a bar on top of a centred stem
        w, h, stem_w, stem_h = _main_and_arm(rng, area, (0.2, 0.4), (1.6, 2.6), (0.3, 0.5))
        x0 = (w - stem_w) / 2
        blocks = [(0.0, stem_h, w, stem_h + h), (x0, 0.0, x0 + stem_w, stem_h)]
    # Snap to 10 cm, keep every block splittable into rooms of at least `min_side`.
    rects = []
    for x0, y0, x1, y1 in blocks:
        a, b = 2 * int(np.round(x0 / 2)), 2 * int(np.round(y0 / 2))
        c, d = 2 * int(np.round(x1 / 2)), 2 * int(np.round(y1 / 2))
        rects.append([a, b, max(c, a + min_side), max(d, b + min_side)])
    if shape == "L":  # the arm sits on the main block's top edge
        rects[1][1] = rects[0][3]
        rects[1][3] = max(rects[1][3], rects[1][1] + min_side)
        rects[1][2] = min(rects[1][2], rects[0][2])
    if shape == "T":  # the bar sits on the stem
        rects[0][1] = rects[1][3]
        rects[0][3] = max(rects[0][3], rects[0][1] + min_side)
    # Random mirror / transpose for variety.
    if rng.random() < 0.5:
        rects = [[r[1], r[0], r[3], r[2]] for r in rects]
    xmax, ymax = max(r[2] for r in rects), max(r[3] for r in rects)
    if rng.random() < 0.5:
        rects = [[xmax - r[2], r[1], xmax - r[0], r[3]] for r in rects]
    if rng.random() < 0.5:
        rects = [[r[0], ymax - r[3], r[2], ymax - r[1]] for r in rects]
    return shape, [Rect(*map(int, r)) for r in rects]


def _split(rng: np.random.Generator, rect: Rect, room_area: float, min_side: int, out: list[Room]) -> None:
    """Guillotine split perpendicular to the longer side until rooms are about `room_area` ticks^2."""
    long_side = max(rect.w, rect.h)
    if long_side < 2 * min_side or rect.area <= room_area * rng.uniform(1.1, 1.7):
        out.append(Room(rect, "room"))
        return
    lo, hi = min_side, long_side - min_side
    cut = int(np.clip(2 * round(rng.uniform(0.35, 0.65) * long_side / 2), lo, hi))
    if rect.w >= rect.h:
        parts = Rect(rect.x0, rect.y0, rect.x0 + cut, rect.y1), Rect(rect.x0 + cut, rect.y0, rect.x1, rect.y1)
    else:
        parts = Rect(rect.x0, rect.y0, rect.x1, rect.y0 + cut), Rect(rect.x0, rect.y0 + cut, rect.x1, rect.y1)
    for part in parts:
        _split(rng, part, room_area, min_side, out)


def _carve_corridor(rng: np.random.Generator, block: Rect, min_side: int) -> tuple[Rect, list[Rect]] | None:
    """A corridor strip along the block's long axis; returns (corridor, the blocks beside it)."""
    width = _uniform_ticks(rng, 1.2, 1.6)
    along_x = block.w >= block.h
    short = block.h if along_x else block.w
    if max(block.w, block.h) < 3 * min_side or short < min_side + width:
        return None
    if short >= 2 * min_side + width:
        offset = int(rng.integers(min_side, short - min_side - width + 1))
    else:
        offset = 0 if rng.random() < 0.5 else short - width
    if along_x:
        y0, y1 = block.y0 + offset, block.y0 + offset + width
        corridor = Rect(block.x0, y0, block.x1, y1)
        sides = [Rect(block.x0, block.y0, block.x1, y0), Rect(block.x0, y1, block.x1, block.y1)]
    else:
        x0, x1 = block.x0 + offset, block.x0 + offset + width
        corridor = Rect(x0, block.y0, x1, block.y1)
        sides = [Rect(block.x0, block.y0, x0, block.y1), Rect(x1, block.y0, block.x1, block.y1)]
    return corridor, [s for s in sides if s.area > 0]


def _adjacencies(rooms: list[Room], min_overlap: int) -> list[_Adjacency]:
    out = []
    for i, a in enumerate(rooms):
        for j in range(i + 1, len(rooms)):
            b = rooms[j]
            ra, rb = a.rect, b.rect
            for coord in {ra.x0, ra.x1} & {rb.x0, rb.x1}:
                if (coord == ra.x1 and coord == rb.x0) or (coord == ra.x0 and coord == rb.x1):
                    lo, hi = max(ra.y0, rb.y0), min(ra.y1, rb.y1)
                    if hi - lo >= min_overlap:
                        out.append(_Adjacency(i, j, "x", coord, lo, hi))
            for coord in {ra.y0, ra.y1} & {rb.y0, rb.y1}:
                if (coord == ra.y1 and coord == rb.y0) or (coord == ra.y0 and coord == rb.y1):
                    lo, hi = max(ra.x0, rb.x0), min(ra.x1, rb.x1)
                    if hi - lo >= min_overlap:
                        out.append(_Adjacency(i, j, "y", coord, lo, hi))
    return out


def _choose_doors(
    rng: np.random.Generator, rooms: list[Room], edges: list[_Adjacency], width_range: tuple[int, int]
) -> list[Door] | None:
    """Doors on a random spanning tree (Kruskal; corridor edges first) plus a few loop doors."""
    weights = [
        rng.random() - (2.0 if "corridor" in (rooms[e.a].kind, rooms[e.b].kind) else 0.0) for e in edges
    ]
    parent = list(range(len(rooms)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    tree, rest = [], []
    for k in np.argsort(weights, kind="stable"):
        e = edges[k]
        ra, rb = find(e.a), find(e.b)
        if ra != rb:
            parent[ra] = rb
            tree.append(e)
        else:
            rest.append(e)
    if len(tree) != len(rooms) - 1:
        return None  # the adjacency graph is not connected
    n_extra = min(len(rest), int(rng.integers(0, 1 + max(1, len(rooms) // 3))))
    chosen = tree + [rest[k] for k in rng.choice(len(rest), size=n_extra, replace=False)] if rest else tree
    doors = []
    for e in chosen:
        width = int(rng.integers(width_range[0], width_range[1] + 1))
        lo = int(rng.integers(e.lo + _DOOR_MARGIN, e.hi - _DOOR_MARGIN - width + 1))
        doors.append(Door(e.axis, e.coord, lo, lo + width, (e.a, e.b)))
    return doors


def _merge_intervals(intervals: list[tuple[int, int]]) -> list[list[int]]:
    merged: list[list[int]] = []
    for lo, hi in sorted(intervals):
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return merged


def _wall_rects(rooms: list[Room], doors: list[Door], thickness: int) -> list[Rect]:
    """Wall footprints on every room edge, doors cut out; the wall on line c spans [c - t//2, c - t//2 + t)."""
    below = thickness // 2
    lines: dict[tuple[str, int], list[tuple[int, int]]] = {}
    for room in rooms:
        r = room.rect
        lines.setdefault(("x", r.x0), []).append((r.y0, r.y1))
        lines.setdefault(("x", r.x1), []).append((r.y0, r.y1))
        lines.setdefault(("y", r.y0), []).append((r.x0, r.x1))
        lines.setdefault(("y", r.y1), []).append((r.x0, r.x1))
    openings: dict[tuple[str, int], list[Door]] = {}
    for door in doors:
        openings.setdefault((door.axis, door.coord), []).append(door)
    rects = []
    for (axis, coord), intervals in lines.items():
        for lo, hi in _merge_intervals(intervals):
            # Split the run at the doors; ends at a door stay flush, other ends reach over the crossing wall.
            pieces, start, start_is_door = [], lo, False
            for door in sorted(openings.get((axis, coord), []), key=lambda d: d.lo):
                if lo <= door.lo and door.hi <= hi:
                    pieces.append((start, door.lo, start_is_door, True))
                    start, start_is_door = door.hi, True
            pieces.append((start, hi, start_is_door, False))
            for a, b, a_door, b_door in pieces:
                a_ext = a if a_door else a - below
                b_ext = b if b_door else b - below + thickness
                if b_ext <= a_ext:
                    continue
                across = coord - below, coord - below + thickness
                if axis == "x":
                    rects.append(Rect(across[0], a_ext, across[1], b_ext))
                else:
                    rects.append(Rect(a_ext, across[0], b_ext, across[1]))
    return rects


def _interior(rect: Rect, thickness: int) -> Rect:
    """The free part of a room: its rectangle minus the walls standing on its edges."""
    below = thickness // 2
    return Rect(rect.x0 - below + thickness, rect.y0 - below + thickness, rect.x1 - below, rect.y1 - below)


# ----------------------------------------------------------------------------------------------
# Furniture
# ----------------------------------------------------------------------------------------------
# name: (probability, length range m, depth range m, height range m, placement)
_FURNITURE = {
    "rug": (0.10, (1.2, 2.6), (0.8, 1.8), (0.01, 0.03), "free"),
    "mat": (0.05, (0.5, 1.0), (0.4, 0.7), (0.015, 0.03), "free"),
    "platform": (0.05, (0.6, 1.4), (0.5, 1.0), (0.08, 0.15), "free"),
    "table": (0.22, (0.8, 1.8), (0.6, 1.0), (0.70, 0.78), "free"),
    "bed": (0.12, (1.9, 2.1), (0.9, 1.6), (0.40, 0.60), "head-on-wall"),
    "sofa": (0.12, (1.5, 2.2), (0.8, 1.0), (0.40, 0.60), "wall"),
    "shelf": (0.20, (0.6, 2.0), (0.30, 0.45), (1.60, 2.20), "wall"),
    "cabinet": (0.14, (0.5, 1.2), (0.4, 0.6), (0.75, 1.20), "wall"),
}
_LOW = {"rug", "mat", "platform"}
_TABLE_TOP = 0.04  # m
_TABLE_LEG = 1  # ticks (5 cm square legs)


def _piece_boxes(name: str, foot: Rect, height: float) -> list[tuple[str, list[float]]]:
    """(kind, box in metres) for one piece; a table is four legs under an overhanging top."""
    x0, y0, x1, y1 = _rect_m(foot)
    if name in _LOW:
        return [("low", [x0, y0, 0.0, x1, y1, height])]
    if name != "table":
        return [(name, [x0, y0, 0.0, x1, y1, height])]
    inset, leg = 1, _TABLE_LEG
    boxes = []
    for cx in (foot.x0 + inset, foot.x1 - inset - leg):
        for cy in (foot.y0 + inset, foot.y1 - inset - leg):
            boxes.append(("table-leg", _box(Rect(cx, cy, cx + leg, cy + leg), 0.0, height - _TABLE_TOP)))
    boxes.append(("table-top", [x0, y0, height - _TABLE_TOP, x1, y1, height]))
    return boxes


def _propose_footprint(rng: np.random.Generator, name: str, interior: Rect) -> Rect | None:
    _, length_m, depth_m, _, placement = _FURNITURE[name]
    length, depth = _uniform_ticks(rng, *length_m), _uniform_ticks(rng, *depth_m)
    if placement == "free":
        if rng.random() < 0.5:
            length, depth = depth, length
        margin = 2 if name not in _LOW else 0
        x_hi, y_hi = interior.x1 - margin - length, interior.y1 - margin - depth
        x_lo, y_lo = interior.x0 + margin, interior.y0 + margin
        if x_hi < x_lo or y_hi < y_lo:
            return None
        x, y = int(rng.integers(x_lo, x_hi + 1)), int(rng.integers(y_lo, y_hi + 1))
        return Rect(x, y, x + length, y + depth)
    # Against a wall: "wall" puts the long side on it, "head-on-wall" the short side (a bed's head).
    along, across = (length, depth) if placement == "wall" else (depth, length)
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


def _door_keepouts(doors: list[Door]) -> list[Rect]:
    beside, front = _DOOR_KEEPOUT
    out = []
    for d in doors:
        if d.axis == "x":
            out.append(Rect(d.coord - front, d.lo - beside, d.coord + front, d.hi + beside))
        else:
            out.append(Rect(d.lo - beside, d.coord - front, d.hi + beside, d.coord + front))
    return out


def _m(ticks: int) -> float:
    """Ticks -> metres, rounded so that e.g. 408 ticks is 20.4 and not 20.400000000000002."""
    return round(ticks * TICK, 6)


def _rect_m(rect: Rect) -> list[float]:
    return [_m(rect.x0), _m(rect.y0), _m(rect.x1), _m(rect.y1)]


def _box(rect: Rect, z0: float, z1: float) -> list[float]:
    return [_m(rect.x0), _m(rect.y0), z0, _m(rect.x1), _m(rect.y1), z1]


class _NavigableTracker:
    """The navigable grid of the layout, updated as furniture goes in, to reject disconnecting pieces."""

    def __init__(self, spec: GridSpec, gt: np.ndarray, room_boxes: list[list[float]], need: float):
        self.spec, self.gt, self.need = spec, gt, need
        self.xs, self.ys = spec.cell_centers()
        self.room_cells = [self._slices(b) for b in room_boxes]
        self.navigable = navigable_mask(gt, spec.resolution, ROBOT_RADIUS)

    def _slices(self, box: list[float]) -> tuple[slice, slice]:
        r0, r1, c0, c1 = self.cells_of(box)
        return slice(r0, r1), slice(c0, c1)

    def connected(self, navigable: np.ndarray) -> bool:
        _, n = navigable_components(navigable)
        return n == 1 and all(navigable[rows, cols].any() for rows, cols in self.room_cells)

    def cells_of(self, box: list[float]) -> tuple[int, int, int, int]:
        """Cell ranges whose centres lie in the box footprint (as `rasterize_boxes` does)."""
        c0, c1 = np.searchsorted(self.xs, box[0]), np.searchsorted(self.xs, box[3])
        r0, r1 = np.searchsorted(self.ys, box[1]), np.searchsorted(self.ys, box[4])
        return int(r0), int(r1), int(c0), int(c1)

    def try_add(self, footprints: list[list[float]]) -> bool:
        """Block the footprints (and their clearance ring); keep them only if the space stays connected."""
        candidate = self.navigable.copy()
        k = int(np.ceil(self.need))
        h, w = self.spec.shape
        cells = [self.cells_of(b) for b in footprints]
        for r0, r1, c0, c1 in cells:
            if r1 <= r0 or c1 <= c0:
                continue
            wr0, wr1, wc0, wc1 = max(r0 - k, 0), min(r1 + k, h), max(c0 - k, 0), min(c1 + k, w)
            rr = np.arange(wr0, wr1)[:, None]
            cc = np.arange(wc0, wc1)[None, :]
            dr = np.maximum(np.maximum(r0 - rr, rr - (r1 - 1)), 0)
            dc = np.maximum(np.maximum(c0 - cc, cc - (c1 - 1)), 0)
            candidate[wr0:wr1, wc0:wc1] &= np.hypot(dr, dc) >= self.need
        if not self.connected(candidate):
            return False
        self.navigable = candidate
        for r0, r1, c0, c1 in cells:
            self.gt[r0:r1, c0:c1] = OCCUPIED
        return True


# ----------------------------------------------------------------------------------------------
# The generator
# ----------------------------------------------------------------------------------------------
def generate_scene(seed: int, config: SceneConfig | None = None, name: str | None = None) -> Scene:
    """One procedural scene; the same seed and config give identical boxes.

    `scene.metadata` holds (metres): shape ('rect' / 'L' / 'T'), footprint blocks [x0, y0, x1, y1],
    rooms (kind 'room' / 'corridor', rect between wall centre lines, interior = free part), doors
    (axis 'x' = a wall at constant x, coord of that line, span along it, width, the two room
    indices), wall_thickness, furniture (name, room, height, box_indices into scene.boxes),
    furniture_dropped (pieces rejected by the connectivity check), free_area_m2, seed, attempts.
    """
    config = config or SceneConfig()
    rng = np.random.default_rng(seed)
    for attempt in range(1, _MAX_ATTEMPTS + 1):
        scene = _try_generate(rng, config, name or f"seed:{seed}")
        if scene is not None:
            scene.metadata.update(seed=int(seed), attempts=attempt)
            return scene
    raise ValueError(
        f"scene '{name or seed}': no valid layout in {_MAX_ATTEMPTS} attempts; check the scene config "
        f"(free_area_m2={config.free_area_m2}, min_room_side={config.min_room_side})"
    )


def _plan_rooms(rng: np.random.Generator, area: float, min_side: int) -> tuple[str, list[Rect], list[Room]]:
    """Footprint blocks, a corridor in larger buildings, and rooms from guillotine splits."""
    shape, blocks = _footprint(rng, area, min_side)
    rooms: list[Room] = []
    room_area = rng.uniform(12.0, max(13.0, min(30.0, area / 3.2))) / TICK**2
    to_split = list(blocks)
    if area > 100.0 and rng.random() < 0.85:
        biggest = max(range(len(to_split)), key=lambda i: to_split[i].area)
        carved = _carve_corridor(rng, to_split[biggest], min_side)
        if carved is not None:
            corridor, sides = carved
            rooms.append(Room(corridor, "corridor"))
            to_split = to_split[:biggest] + sides + to_split[biggest + 1 :]
    for block in to_split:
        _split(rng, block, room_area, min_side, rooms)
    return shape, blocks, rooms


def _layout_grid(blocks: list[Rect], resolution: float) -> GridSpec:
    """The grid `Scene.grid_spec` gives for this footprint (slabs 0.5 m beyond it, 0.5 m margin)."""
    x0, y0 = _m(min(b.x0 for b in blocks)) - 1.0, _m(min(b.y0 for b in blocks)) - 1.0
    x1, y1 = _m(max(b.x1 for b in blocks)) + 1.0, _m(max(b.y1 for b in blocks)) + 1.0
    return GridSpec(
        (x0, y0), resolution, (int(np.ceil((y1 - y0) / resolution)), int(np.ceil((x1 - x0) / resolution)))
    )


def _try_generate(rng: np.random.Generator, cfg: SceneConfig, name: str) -> Scene | None:
    free_lo, free_hi = cfg.free_area_m2
    min_side = _ticks(cfg.min_room_side)
    thickness = _uniform_ticks(rng, *cfg.wall_thickness)
    ceiling = float(rng.uniform(*cfg.ceiling_height))
    door_range = _tick_range(*cfg.door_width)
    area = rng.uniform(1.3 * free_lo, free_hi)

    shape, blocks, rooms = _plan_rooms(rng, area, min_side)
    if sum(r.kind == "room" for r in rooms) < 3:
        return None
    doors = _choose_doors(rng, rooms, _adjacencies(rooms, door_range[1] + 2 * _DOOR_MARGIN), door_range)
    if doors is None:
        return None
    floor_boxes = np.array([_box(b, -_SLAB, 0.0) for b in blocks])
    wall_boxes = np.array([_box(w, 0.0, ceiling) for w in _wall_rects(rooms, doors, thickness)])

    # Ground truth of the bare layout; furniture is added to it piece by piece.
    spec = _layout_grid(blocks, cfg.gt_resolution)
    gt = np.full(spec.shape, UNKNOWN, dtype=np.uint8)
    gt[rasterize_boxes(spec, floor_boxes)] = FREE
    gt[rasterize_boxes(spec, wall_boxes)] = OCCUPIED
    interiors = [_interior(r.rect, thickness) for r in rooms]
    tracker = _NavigableTracker(
        spec, gt, [_box(i, 0.0, 0.0) for i in interiors], clearance_cells(spec.resolution)
    )
    if not tracker.connected(tracker.navigable):
        return None
    pieces, dropped = _furnish(rng, cfg, rooms, interiors, doors, tracker)
    free_area = float((tracker.gt == FREE).sum() * spec.cell_area)
    if not free_lo <= free_area <= free_hi:
        return None

    fx0, fy0, fx1, fy1 = (
        floor_boxes[:, 0].min(),
        floor_boxes[:, 1].min(),
        floor_boxes[:, 3].max(),
        floor_boxes[:, 4].max(),
    )
    slab = [fx0 - 0.5, fy0 - 0.5, fx1 + 0.5, fy1 + 0.5]
    boxes = [
        [slab[0], slab[1], -_SLAB, slab[2], slab[3], 0.0],
        [slab[0], slab[1], ceiling, slab[2], slab[3], ceiling + _SLAB],
    ]
    kinds = ["floor", "ceiling"] + ["wall"] * len(wall_boxes)
    boxes += wall_boxes.tolist()
    for piece in pieces:
        parts = piece.pop("boxes")
        piece["box_indices"] = list(range(len(boxes), len(boxes) + len(parts)))
        boxes += [b for _, b in parts]
        kinds += [k for k, _ in parts]
    metadata = {
        "shape": shape,
        "footprint": [_rect_m(b) for b in blocks],
        "rooms": [
            {"kind": r.kind, "rect": _rect_m(r.rect), "interior": _rect_m(i)}
            for r, i in zip(rooms, interiors)
        ],
        "doors": [
            {
                "axis": d.axis,
                "coord": _m(d.coord),
                "span": [_m(d.lo), _m(d.hi)],
                "width": _m(d.hi - d.lo),
                "rooms": list(d.rooms),
            }
            for d in doors
        ],
        "wall_thickness": _m(thickness),
        "furniture": pieces,
        "furniture_dropped": dropped,
        "free_area_m2": free_area,
    }
    return Scene(
        name=name,
        boxes=np.asarray(boxes, dtype=float),
        kinds=kinds,
        floor_boxes=floor_boxes,
        ceiling_height=ceiling,
        num_rooms=sum(r.kind == "room" for r in rooms),
        source="procedural",
        metadata=metadata,
    )


def _furnish(
    rng: np.random.Generator,
    cfg: SceneConfig,
    rooms: list[Room],
    interiors: list[Rect],
    doors: list[Door],
    tracker: _NavigableTracker,
) -> tuple[list[dict], int]:
    """Pieces per room (none in corridors): sampled, placed clear of other pieces and of doors, and
    kept only if the navigable space stays connected. Returns the pieces and how many were dropped."""
    names = list(_FURNITURE)
    probs = np.array([_FURNITURE[n][0] for n in names])
    probs /= probs.sum()
    keepouts = _door_keepouts(doors)
    placed: list[Rect] = []
    pieces: list[dict] = []
    dropped = 0
    lo, hi = cfg.furniture_per_room
    for room_index, (room, interior) in enumerate(zip(rooms, interiors)):
        if room.kind == "corridor":
            continue
        for _ in range(int(rng.integers(lo, hi + 1))):
            name = str(rng.choice(names, p=probs))
            low = name in _LOW
            for _try in range(12):
                foot = _propose_footprint(rng, name, interior)
                if foot is None or not foot.inside(interior):
                    continue
                if any(foot.overlaps(p, gap=0 if low else 2) for p in placed):
                    continue
                if not low and any(foot.overlaps(k) for k in keepouts):
                    continue
                break
            else:
                continue
            height = float(rng.uniform(*_FURNITURE[name][3]))
            boxes = _piece_boxes(name, foot, height)
            # Only pieces in the obstacle band change the navigable space.
            if not low and not tracker.try_add([b for _, b in boxes]):
                dropped += 1
                continue
            placed.append(foot)
            pieces.append({"name": name, "room": room_index, "height": height, "boxes": boxes})
    return pieces, dropped
