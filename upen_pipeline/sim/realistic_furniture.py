"""Dense, small, rotated and round furniture for realistic scenes, drawn as rasters.

Pieces stand against walls (turned to the local wall direction) or free in the room (tables with chairs
around them, armchairs, plants, bins, irregular piles, pillars), free ones leaving passages of
0.45-0.9 m. A blocking piece (or a table with its chairs) is kept only if the navigable space stays one
component reaching every room (`NavigableSpace`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from upen_pipeline.geometry import GridSpec
from upen_pipeline.sim import shapes
from upen_pipeline.sim.geodesic import ROBOT_RADIUS, clearance_cells, navigable_components
from upen_pipeline.sim.realistic_layout import Layout

# name: (weight, placement, length m, depth m, height m); "disk" pieces use length as the diameter.
PIECES = {
    "shelf": (0.13, "wall", (0.6, 2.0), (0.30, 0.45), (1.6, 2.2)),
    "cabinet": (0.14, "wall", (0.4, 1.2), (0.40, 0.60), (0.75, 1.2)),
    "bed": (0.04, "head", (1.9, 2.1), (0.9, 1.6), (0.45, 0.6)),
    "sofa": (0.05, "wall", (1.5, 2.2), (0.80, 0.95), (0.4, 0.8)),
    "desk": (0.09, "wall", (1.0, 1.6), (0.60, 0.80), (0.72, 0.76)),
    "table": (0.14, "free", (0.8, 1.8), (0.60, 1.00), (0.72, 0.76)),
    "island": (0.12, "free", (1.2, 2.4), (0.60, 1.20), (0.85, 0.95)),
    "round-table": (0.07, "disk", (0.7, 1.2), (0.0, 0.0), (0.72, 0.76)),
    "armchair": (0.04, "free", (0.65, 0.9), (0.65, 0.90), (0.7, 0.9)),
    "plant": (0.02, "disk", (0.25, 0.40), (0.0, 0.0), (0.5, 1.5)),
    "bin": (0.02, "disk", (0.25, 0.40), (0.0, 0.0), (0.3, 0.7)),
    "pile": (0.07, "pile", (0.6, 1.4), (0.40, 1.00), (0.3, 1.2)),
    "pillar": (0.01, "free", (0.3, 0.5), (0.30, 0.50), (2.4, 2.4)),
    "rug": (0.06, "low", (1.2, 2.6), (0.8, 1.8), (0.01, 0.03)),
}
_CHAIR = (0.40, 0.50)  # m square
_CHAIR_HEIGHT = (0.45, 0.9)
_CHAIR_GAP = (-0.1, 0.1)  # m between a chair and its table: most are pushed in (one blob in a scan)
_PASSAGE = (0.45, 0.9)  # m kept between a free piece and the walls / other pieces
_SMALL_GAP = (0.0, 0.3)  # plants and bins stand close to walls and other pieces
_TRIES_PER_PIECE = 6


class NavigableSpace:
    """Cells with the robot's clearance, updated as pieces go in; a piece that splits it is refused."""

    def __init__(self, free: np.ndarray, rooms: list[np.ndarray], resolution: float):
        self.need = clearance_cells(resolution, ROBOT_RADIUS)
        edt = ndimage.distance_transform_edt(np.pad(free, 1))[1:-1, 1:-1]
        self.navigable = edt >= self.need
        self.rooms = rooms

    def connected(self, navigable: np.ndarray) -> bool:
        """One component, reaching into every room."""
        _, n = navigable_components(navigable)
        return n == 1 and all((navigable & room).any() for room in self.rooms)

    def try_block(self, mask: np.ndarray) -> bool:
        """Block `mask` (and the ring within the clearance around it) if the space stays connected."""
        window = _window(mask, int(np.ceil(self.need)) + 1)
        candidate = self.navigable.copy()
        distance = ndimage.distance_transform_edt(~mask[window])
        candidate[window] &= distance >= self.need
        if not self.connected(candidate):
            return False
        self.navigable = candidate
        return True


def _window(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (slice(max(rows[0] - pad, 0), min(rows[-1] + 1 + pad, h)),
            slice(max(cols[0] - pad, 0), min(cols[-1] + 1 + pad, w)))


class Furnisher:
    """Places pieces into the rooms of a `Layout`; `parts` collects (name, mask, height, record)."""

    def __init__(self, rng: np.random.Generator, layout: Layout, keepout: np.ndarray):
        self.rng, self.layout, self.spec = rng, layout, layout.spec
        self.occupied = layout.walls.copy()
        self.keepout = keepout
        self.space = NavigableSpace(layout.footprint & ~layout.walls, layout.rooms, self.spec.resolution)
        wall_distance = ndimage.distance_transform_edt(~layout.walls)
        self.near_wall = wall_distance <= 1.5
        smooth = ndimage.gaussian_filter(wall_distance, 2.0)
        self.grad_y, self.grad_x = np.gradient(smooth)
        self.parts: list[tuple[str, np.ndarray, float, dict]] = []
        self.dropped = 0

    def furnish(self, density: float) -> None:
        names = list(PIECES)
        weights = np.array([PIECES[n][0] for n in names])
        for index, room in enumerate(self.layout.rooms):
            for _ in range(int(self.rng.poisson(room.sum() * self.spec.cell_area * density))):
                name = str(self.rng.choice(names, p=weights / weights.sum()))
                self._place(name, index, room)

    def _place(self, name: str, room_index: int, room: np.ndarray) -> None:
        allowed = room & ~self.occupied & ~self.keepout
        if not allowed.any():
            return
        window = _window(room, int(np.ceil(_PASSAGE[1] / self.spec.resolution)))
        clear = np.zeros(self.spec.shape)
        clear[window] = ndimage.distance_transform_edt(~self.occupied[window]) * self.spec.resolution
        for _ in range(_TRIES_PER_PIECE):
            group = self._propose(name, allowed, clear)
            if group is None:
                continue
            union = np.logical_or.reduce([m for _, m, _, _ in group]) & ~self.layout.walls
            if not union.any() or (union & ~allowed).any() or not self._gap_ok(name, union):
                continue
            if PIECES[name][1] != "low" and not self.space.try_block(union):
                self.dropped += 1
                return
            for part_name, mask, height, record in group:
                mask &= ~self.layout.walls
                if PIECES[name][1] != "low":
                    self.occupied |= mask
                self.parts.append((part_name, mask, height, dict(record, room=room_index)))
            return

    def _gap_ok(self, name: str, union: np.ndarray) -> bool:
        """Free pieces keep a passage from everything already standing; wall pieces may touch."""
        placement = PIECES[name][1]
        if placement in ("wall", "head", "low"):
            return True
        gap = self.rng.uniform(*(_SMALL_GAP if name in ("plant", "bin") else _PASSAGE))
        pad = int(np.ceil(gap / self.spec.resolution)) + 1
        window = _window(union, pad)
        near = self.occupied[window]
        if not near.any():
            return True
        distance = ndimage.distance_transform_edt(~near) * self.spec.resolution
        return bool(distance[union[window]].min() >= gap)

    def _axis_angle(self) -> float:
        """A wall direction of the building (or, sometimes, any direction)."""
        if self.rng.random() < 0.5:
            return float(self.rng.uniform(0, np.pi))
        return float(self.rng.choice(self.layout.axes) + self.rng.integers(4) * np.pi / 2)

    def _snap(self, angle: float) -> float:
        """The nearest wall direction of the building when within 8 degrees, else `angle` itself."""
        for axis in self.layout.axes:
            turn = (angle - axis) / (np.pi / 2)
            if abs(turn - round(turn)) * 90 < 8:
                return float(axis + round(turn) * np.pi / 2)
        return angle

    def _propose(self, name: str, allowed: np.ndarray, clear: np.ndarray):
        """A group of (name, mask, height, record) for one piece (a table: with its chairs), or None."""
        placement = PIECES[name][1]
        if placement in ("wall", "head"):
            cells = np.argwhere(allowed & self.near_wall)
            return self._against_wall(name, cells) if len(cells) else None
        # Free pieces start where a passage and half a small piece fit (plants and bins anywhere).
        room_for = 0.0 if name in ("plant", "bin") or placement == "low" else _PASSAGE[0] + 0.3
        cells = np.argwhere(allowed & (clear >= room_for))
        if len(cells) == 0:
            return None
        r, c = cells[self.rng.integers(len(cells))]
        centre = self.spec.cell_to_world(np.array([r, c]))
        return self._free_piece(name, centre)

    def _sizes(self, name: str) -> tuple[float, float, float]:
        _, _, length, depth, height = PIECES[name]
        return (float(self.rng.uniform(*length)), float(self.rng.uniform(*depth)),
                float(self.rng.uniform(*height)))

    def _against_wall(self, name: str, cells: np.ndarray):
        """A rectangle with its back on the wall at a random wall-side cell, turned to the wall."""
        r, c = cells[self.rng.integers(len(cells))]
        normal_angle = self._snap(float(np.arctan2(self.grad_y[r, c], self.grad_x[r, c])))
        normal = np.array([np.cos(normal_angle), np.sin(normal_angle)])
        length, depth, height = self._sizes(name)
        if PIECES[name][1] == "head":  # a bed: the short side on the wall
            length, depth = depth, length
        back = self.spec.cell_to_world(np.array([r, c])) - normal * self.spec.resolution
        centre = back + normal * depth / 2
        mask = shapes.rotated_rect(self.spec, centre, (length, depth), normal_angle + np.pi / 2)
        group = [(name, mask, height, _record(name, centre, (length, depth), normal_angle + np.pi / 2))]
        if name == "desk":
            pushed_in = self.rng.uniform(-0.15, 0.0)  # a desk chair stands at (or under) its desk
            seat = centre + normal * (depth / 2 + _CHAIR[1] / 2 + pushed_in)
            group += self._chairs_at([seat], [normal_angle])
        return group

    def _free_piece(self, name: str, centre: np.ndarray):
        length, depth, height = self._sizes(name)
        angle = self._axis_angle()
        placement = PIECES[name][1]
        if placement == "disk":
            mask, size = shapes.disk(self.spec, centre, length / 2), (length, length)
        elif placement == "pile":
            mask, size = self._pile(centre, length, depth), (length, depth)
        else:
            mask, size = shapes.rotated_rect(self.spec, centre, (length, depth), angle), (length, depth)
        if name == "pillar" and self.rng.random() < 0.5:
            mask = shapes.disk(self.spec, centre, length / 2)
        group = [(name, mask, height, _record(name, centre, size, angle))]
        if name == "table":
            group += self._table_chairs(centre, length, depth, angle)
        elif name == "round-table":
            group += self._round_chairs(centre, length / 2)
        return group

    def _pile(self, centre: np.ndarray, length: float, depth: float) -> np.ndarray:
        """Irregular clutter: two or three overlapping ellipses and boxes at random turns."""
        mask = np.zeros(self.spec.shape, dtype=bool)
        for _ in range(int(self.rng.integers(2, 4))):
            offset = self.rng.uniform(-0.25, 0.25, size=2) * [length, depth]
            size = self.rng.uniform(0.4, 0.8, size=2) * [length, depth]
            turn = float(self.rng.uniform(0, np.pi))
            draw = shapes.ellipse if self.rng.random() < 0.5 else _rect_from_radii
            mask |= draw(self.spec, centre + offset, size / 2 + 0.05, turn)
        return mask

    def _chairs_at(self, centres, facing_angles) -> list:
        out = []
        for centre, angle in zip(centres, facing_angles, strict=True):
            side = float(self.rng.uniform(*_CHAIR))
            height = float(self.rng.uniform(*_CHAIR_HEIGHT))
            mask = shapes.rotated_rect(self.spec, centre, (side, side), angle)
            out.append(("chair", mask, height, _record("chair", centre, (side, side), angle)))
        return out

    def _table_chairs(self, centre: np.ndarray, length: float, depth: float, angle: float) -> list:
        """One or two chairs on each long side, pushed in or just off the table."""
        along, across = np.array([np.cos(angle), np.sin(angle)]), np.array([-np.sin(angle), np.cos(angle)])
        per_side = 2 if length > 1.3 else 1
        centres, facing = [], []
        for sign in (-1, 1):
            if self.rng.random() < 0.2:
                continue
            for k in range(per_side):
                shift = (k - (per_side - 1) / 2) * length / per_side
                gap = depth / 2 + self.rng.uniform(*_CHAIR_GAP) + _CHAIR[1] / 2
                centres.append(centre + shift * along + sign * gap * across)
                facing.append(angle)
        return self._chairs_at(centres, facing)

    def _round_chairs(self, centre: np.ndarray, radius: float) -> list:
        count = int(self.rng.integers(2, 5))
        start = float(self.rng.uniform(0, 2 * np.pi))
        angles = start + 2 * np.pi * np.arange(count) / count
        gap = radius + self.rng.uniform(*_CHAIR_GAP) + _CHAIR[1] / 2
        centres = [centre + gap * np.array([np.cos(a), np.sin(a)]) for a in angles]
        return self._chairs_at(centres, list(angles))


def _rect_from_radii(spec: GridSpec, centre, radii, angle: float) -> np.ndarray:
    return shapes.rotated_rect(spec, centre, 2 * np.asarray(radii), angle)


def _record(name: str, centre, size, angle: float) -> dict:
    return {"name": name, "centre": np.round(centre, 3).tolist(), "size": np.round(size, 3).tolist(),
            "angle": round(float(angle), 4)}
