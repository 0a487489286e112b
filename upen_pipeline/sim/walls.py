"""Walls on every room boundary and the doors cut into them (all in ticks).

Doors are cut along a random spanning tree of the room adjacency graph (corridor edges preferred),
plus a few extra doors for loops, so every room is reachable. A wall on the line c is `thickness`
thick and spans [c - t//2, c - t//2 + t) across the line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from upen_pipeline.sim.lattice import Rect
from upen_pipeline.sim.rooms import Room

DOOR_MARGIN = 5  # ticks between a door and the end of the shared wall (clear of the crossing walls)


@dataclass(frozen=True)
class Door:
    """An opening in the wall on line `axis` = `coord` ('x': the wall runs along y), spanning [lo, hi)."""

    axis: str
    coord: int
    lo: int
    hi: int
    rooms: tuple[int, int]


@dataclass(frozen=True)
class Adjacency:
    """Rooms a and b share the wall segment [lo, hi) of the line `axis` = `coord`."""

    a: int
    b: int
    axis: str
    coord: int
    lo: int
    hi: int


def _shared_edges(i: int, j: int, ra: Rect, rb: Rect, min_overlap: int) -> list[Adjacency]:
    out = []
    for coord in {ra.x0, ra.x1} & {rb.x0, rb.x1}:
        if (coord == ra.x1 and coord == rb.x0) or (coord == ra.x0 and coord == rb.x1):
            lo, hi = max(ra.y0, rb.y0), min(ra.y1, rb.y1)
            if hi - lo >= min_overlap:
                out.append(Adjacency(i, j, "x", coord, lo, hi))
    for coord in {ra.y0, ra.y1} & {rb.y0, rb.y1}:
        if (coord == ra.y1 and coord == rb.y0) or (coord == ra.y0 and coord == rb.y1):
            lo, hi = max(ra.x0, rb.x0), min(ra.x1, rb.x1)
            if hi - lo >= min_overlap:
                out.append(Adjacency(i, j, "y", coord, lo, hi))
    return out


def adjacencies(rooms: list[Room], min_overlap: int) -> list[Adjacency]:
    """Every pair of rooms sharing at least `min_overlap` ticks of wall, in room order."""
    out = []
    for i, a in enumerate(rooms):
        for j in range(i + 1, len(rooms)):
            out += _shared_edges(i, j, a.rect, rooms[j].rect, min_overlap)
    return out


def _spanning_tree(
    n_rooms: int, edges: list[Adjacency], weights: list[float]
) -> tuple[list[Adjacency], list[Adjacency]]:
    """Kruskal on `weights` (stable order on ties): (tree edges, the other edges)."""
    parent = list(range(n_rooms))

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
    return tree, rest


def choose_doors(
    rng: np.random.Generator, rooms: list[Room], edges: list[Adjacency], width_range: tuple[int, int]
) -> list[Door] | None:
    """Doors on a random spanning tree (corridor edges first) plus a few loop doors; None if the
    adjacency graph is not connected."""
    weights = [
        rng.random() - (2.0 if "corridor" in (rooms[e.a].kind, rooms[e.b].kind) else 0.0) for e in edges
    ]
    tree, rest = _spanning_tree(len(rooms), edges, weights)
    if len(tree) != len(rooms) - 1:
        return None
    n_extra = min(len(rest), int(rng.integers(0, 1 + max(1, len(rooms) // 3))))
    chosen = tree + [rest[k] for k in rng.choice(len(rest), size=n_extra, replace=False)] if rest else tree
    doors = []
    for e in chosen:
        width = int(rng.integers(width_range[0], width_range[1] + 1))
        lo = int(rng.integers(e.lo + DOOR_MARGIN, e.hi - DOOR_MARGIN - width + 1))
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


def _wall_lines(rooms: list[Room]) -> dict[tuple[str, int], list[tuple[int, int]]]:
    """(axis, coord) of every wall line -> the room edges lying on it, in first-seen order."""
    lines: dict[tuple[str, int], list[tuple[int, int]]] = {}
    for room in rooms:
        r = room.rect
        lines.setdefault(("x", r.x0), []).append((r.y0, r.y1))
        lines.setdefault(("x", r.x1), []).append((r.y0, r.y1))
        lines.setdefault(("y", r.y0), []).append((r.x0, r.x1))
        lines.setdefault(("y", r.y1), []).append((r.x0, r.x1))
    return lines


def _run_pieces(lo: int, hi: int, doors: list[Door]) -> list[tuple[int, int, bool, bool]]:
    """The wall run [lo, hi) split at its doors: (start, end, start is a door, end is a door)."""
    pieces, start, start_is_door = [], lo, False
    for door in sorted(doors, key=lambda d: d.lo):
        if lo <= door.lo and door.hi <= hi:
            pieces.append((start, door.lo, start_is_door, True))
            start, start_is_door = door.hi, True
    pieces.append((start, hi, start_is_door, False))
    return pieces


def wall_rects(rooms: list[Room], doors: list[Door], thickness: int) -> list[Rect]:
    """Wall footprints on every room edge, doors cut out; ends at a door stay flush, other ends reach
    over the crossing wall."""
    below = thickness // 2
    openings: dict[tuple[str, int], list[Door]] = {}
    for door in doors:
        openings.setdefault((door.axis, door.coord), []).append(door)
    rects = []
    for (axis, coord), intervals in _wall_lines(rooms).items():
        across = coord - below, coord - below + thickness
        for lo, hi in _merge_intervals(intervals):
            for a, b, a_door, b_door in _run_pieces(lo, hi, openings.get((axis, coord), [])):
                a_ext = a if a_door else a - below
                b_ext = b if b_door else b - below + thickness
                if b_ext <= a_ext:
                    continue
                if axis == "x":
                    rects.append(Rect(across[0], a_ext, across[1], b_ext))
                else:
                    rects.append(Rect(a_ext, across[0], b_ext, across[1]))
    return rects


def interior(rect: Rect, thickness: int) -> Rect:
    """The free part of a room: its rectangle minus the walls standing on its edges."""
    below = thickness // 2
    return Rect(rect.x0 - below + thickness, rect.y0 - below + thickness, rect.x1 - below, rect.y1 - below)
