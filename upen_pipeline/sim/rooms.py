"""The floor plan of a procedural building: footprint blocks, a corridor, rooms from guillotine splits.

A building is a rectangle, an L or a T (a union of axis-aligned blocks sharing edges). Larger
buildings get a corridor strip along the biggest block; every block is then split recursively,
perpendicular to its longer side, into rooms of about the drawn room area. All sizes are in ticks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from upen_pipeline.sim.lattice import TICK, Rect, uniform_ticks


@dataclass(frozen=True)
class Room:
    rect: Rect  # between wall centre lines
    kind: str  # "room" or "corridor"


def _main_and_arm(rng: np.random.Generator, area: float, arm_share, aspect, arm_width):
    """(w, h, arm_w, arm_h): a main block of aspect w / h and an arm `arm_width` x w wide that together
    cover `area`, the arm taking `arm_share` of it (each drawn uniformly from its range, in this order)."""
    share = rng.uniform(*arm_share)
    ratio = rng.uniform(*aspect)
    w = np.sqrt(area * (1 - share) * ratio)
    h = area * (1 - share) / w
    arm_w = rng.uniform(*arm_width) * w
    return w, h, arm_w, area * share / arm_w


def _shape_blocks(rng: np.random.Generator, shape: str, area: float) -> list[tuple[float, ...]]:
    """Unsnapped blocks (x0, y0, x1, y1) in ticks for a 'rect', 'L' or 'T' building of `area` ticks^2."""
    if shape == "rect":
        aspect = rng.uniform(1.0, 2.0)
        w = np.sqrt(area * aspect)
        return [(0.0, 0.0, w, area / w)]
    if shape == "L":
        w, h, arm_w, arm_h = _main_and_arm(rng, area, (0.2, 0.45), (1.0, 1.8), (0.4, 0.7))
        return [(0.0, 0.0, w, h), (0.0, h, arm_w, h + arm_h)]
    # T: a bar on top of a centred stem
    w, h, stem_w, stem_h = _main_and_arm(rng, area, (0.2, 0.4), (1.6, 2.6), (0.3, 0.5))
    x0 = (w - stem_w) / 2
    return [(0.0, stem_h, w, stem_h + h), (x0, 0.0, x0 + stem_w, stem_h)]


def _snap(blocks: list[tuple[float, ...]], shape: str, min_side: int) -> list[list[int]]:
    """Snap to 10 cm and keep every block splittable into rooms of at least `min_side`, blocks touching."""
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
    return rects


def _mirror(rng: np.random.Generator, rects: list[list[int]]) -> list[list[int]]:
    """Random transpose, then random flips in x and in y, for variety."""
    if rng.random() < 0.5:
        rects = [[r[1], r[0], r[3], r[2]] for r in rects]
    xmax, ymax = max(r[2] for r in rects), max(r[3] for r in rects)
    if rng.random() < 0.5:
        rects = [[xmax - r[2], r[1], xmax - r[0], r[3]] for r in rects]
    if rng.random() < 0.5:
        rects = [[r[0], ymax - r[3], r[2], ymax - r[1]] for r in rects]
    return rects


def footprint(rng: np.random.Generator, area_m2: float, min_side: int) -> tuple[str, list[Rect]]:
    """The shape and its blocks (disjoint rectangles, sharing edges) whose union is the building interior."""
    shape = str(rng.choice(["rect", "L", "T"], p=[0.4, 0.35, 0.25]))
    blocks = _shape_blocks(rng, shape, area_m2 / TICK**2)
    rects = _mirror(rng, _snap(blocks, shape, min_side))
    return shape, [Rect(*map(int, r)) for r in rects]


def split_rooms(
    rng: np.random.Generator, rect: Rect, room_area: float, min_side: int, out: list[Room]
) -> None:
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
        split_rooms(rng, part, room_area, min_side, out)


def carve_corridor(rng: np.random.Generator, block: Rect, min_side: int) -> tuple[Rect, list[Rect]] | None:
    """A corridor strip along the block's long axis; returns (corridor, the blocks beside it)."""
    width = uniform_ticks(rng, 1.2, 1.6)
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


def plan_rooms(rng: np.random.Generator, area: float, min_side: int) -> tuple[str, list[Rect], list[Room]]:
    """Footprint blocks, a corridor in larger buildings, and rooms from guillotine splits."""
    shape, blocks = footprint(rng, area, min_side)
    rooms: list[Room] = []
    room_area = rng.uniform(12.0, max(13.0, min(30.0, area / 3.2))) / TICK**2
    to_split = list(blocks)
    if area > 100.0 and rng.random() < 0.85:
        biggest = max(range(len(to_split)), key=lambda i: to_split[i].area)
        carved = carve_corridor(rng, to_split[biggest], min_side)
        if carved is not None:
            corridor, sides = carved
            rooms.append(Room(corridor, "corridor"))
            to_split = to_split[:biggest] + sides + to_split[biggest + 1 :]
    for block in to_split:
        split_rooms(rng, block, room_area, min_side, rooms)
    return shape, blocks, rooms
