"""Procedural indoor scenes, seeded: a footprint, rooms from guillotine splits, doors, furniture.

    scene = generate_scene(20017)   # what `load_scene("test:17")` returns, named "test:17" there

A layout (rooms.py, walls.py) is drawn, its bare ground truth rasterised, and furniture added to it
piece by piece (furniture.py); a layout whose navigable space is split, or whose free area falls
outside `SceneConfig.free_area_m2`, is rejected and redrawn from the same generator. Layout
coordinates are whole ticks of 5 cm (lattice.py), so box faces fall on cell edges of a 5 cm grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.furniture import NavigableTracker, furnish
from upen_pipeline.sim.geodesic import clearance_cells
from upen_pipeline.sim.lattice import Rect, box_metres, metres, rect_metres, tick_range, ticks, uniform_ticks
from upen_pipeline.sim.rooms import Room, plan_rooms
from upen_pipeline.sim.scene import Scene, first_accepted, rasterize_boxes
from upen_pipeline.sim.walls import DOOR_MARGIN, Door, adjacencies, choose_doors, interior, wall_rects

_SLAB = 0.1  # floor / ceiling slab thickness (m)
_MAX_ATTEMPTS = 40


@dataclass(frozen=True)
class _Layout:
    """Everything about a building but its furniture (ticks, except `ceiling` in metres)."""

    shape: str
    blocks: list[Rect]
    rooms: list[Room]
    doors: list[Door]
    thickness: int
    ceiling: float

    @property
    def interiors(self) -> list[Rect]:
        return [interior(r.rect, self.thickness) for r in self.rooms]

    @property
    def num_rooms(self) -> int:
        return sum(r.kind == "room" for r in self.rooms)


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
    scene = first_accepted(lambda: _try_generate(rng, config, name or f"seed:{seed}"), _MAX_ATTEMPTS, seed)
    if scene is not None:
        return scene
    raise ValueError(
        f"scene '{name or seed}': no valid layout in {_MAX_ATTEMPTS} attempts; check the scene config "
        f"(free_area_m2={config.free_area_m2}, min_room_side={config.min_room_side})"
    )


def _draw_layout(rng: np.random.Generator, cfg: SceneConfig) -> _Layout | None:
    """Walls, ceiling, rooms and doors; None when there are under 3 rooms or they cannot all connect."""
    free_lo, free_hi = cfg.free_area_m2
    min_side = ticks(cfg.min_room_side)
    thickness = uniform_ticks(rng, *cfg.wall_thickness)
    ceiling = float(rng.uniform(*cfg.ceiling_height))
    door_range = tick_range(*cfg.door_width)
    area = rng.uniform(1.3 * free_lo, free_hi)
    shape, blocks, rooms = plan_rooms(rng, area, min_side)
    if sum(r.kind == "room" for r in rooms) < 3:
        return None
    doors = choose_doors(rng, rooms, adjacencies(rooms, door_range[1] + 2 * DOOR_MARGIN), door_range)
    if doors is None:
        return None
    return _Layout(shape, blocks, rooms, doors, thickness, ceiling)


def _layout_grid(blocks: list[Rect], resolution: float) -> GridSpec:
    """The grid `Scene.grid_spec` gives for this footprint (slabs 0.5 m beyond it, 0.5 m margin)."""
    x0, y0 = metres(min(b.x0 for b in blocks)) - 1.0, metres(min(b.y0 for b in blocks)) - 1.0
    x1, y1 = metres(max(b.x1 for b in blocks)) + 1.0, metres(max(b.y1 for b in blocks)) + 1.0
    return GridSpec(
        (x0, y0), resolution, (int(np.ceil((y1 - y0) / resolution)), int(np.ceil((x1 - x0) / resolution)))
    )


def _try_generate(rng: np.random.Generator, cfg: SceneConfig, name: str) -> Scene | None:
    layout = _draw_layout(rng, cfg)
    if layout is None:
        return None
    floor_boxes = np.array([box_metres(b, -_SLAB, 0.0) for b in layout.blocks])
    walls = wall_rects(layout.rooms, layout.doors, layout.thickness)
    wall_boxes = np.array([box_metres(w, 0.0, layout.ceiling) for w in walls])

    # Ground truth of the bare layout; furniture is added to it piece by piece.
    spec = _layout_grid(layout.blocks, cfg.gt_resolution)
    gt = np.full(spec.shape, UNKNOWN, dtype=np.uint8)
    gt[rasterize_boxes(spec, floor_boxes)] = FREE
    gt[rasterize_boxes(spec, wall_boxes)] = OCCUPIED
    interiors = layout.interiors
    room_boxes = [box_metres(i, 0.0, 0.0) for i in interiors]
    tracker = NavigableTracker(spec, gt, room_boxes, clearance_cells(spec.resolution))
    if not tracker.connected(tracker.navigable):
        return None
    pieces, dropped = furnish(rng, cfg, layout.rooms, interiors, layout.doors, tracker)
    free_area = float((tracker.gt == FREE).sum() * spec.cell_area)
    if not cfg.free_area_m2[0] <= free_area <= cfg.free_area_m2[1]:
        return None
    boxes, kinds = _scene_boxes(floor_boxes, wall_boxes, layout.ceiling, pieces)
    metadata = _metadata(layout, interiors, pieces, dropped, free_area)
    return Scene(
        name=name,
        boxes=np.asarray(boxes, dtype=float),
        kinds=kinds,
        floor_boxes=floor_boxes,
        ceiling_height=layout.ceiling,
        num_rooms=layout.num_rooms,
        source="procedural",
        metadata=metadata,
    )


def _scene_boxes(
    floor_boxes: np.ndarray, wall_boxes: np.ndarray, ceiling: float, pieces: list[dict]
) -> tuple[list[list[float]], list[str]]:
    """Floor and ceiling slabs 0.5 m beyond the footprint, the walls, then each piece's boxes.

    Each piece's "boxes" entry is replaced by "box_indices" into the returned list.
    """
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
    return boxes, kinds


def _metadata(
    layout: _Layout, interiors: list[Rect], pieces: list[dict], dropped: int, free_area: float
) -> dict:
    """The layout in metres (see `generate_scene`), without seed and attempts."""
    return {
        "style": "classic",
        "shape": layout.shape,
        "footprint": [rect_metres(b) for b in layout.blocks],
        "rooms": [
            {"kind": r.kind, "rect": rect_metres(r.rect), "interior": rect_metres(i)}
            for r, i in zip(layout.rooms, interiors, strict=True)
        ],
        "doors": [
            {
                "axis": d.axis,
                "coord": metres(d.coord),
                "span": [metres(d.lo), metres(d.hi)],
                "width": metres(d.hi - d.lo),
                "rooms": list(d.rooms),
            }
            for d in layout.doors
        ],
        "wall_thickness": metres(layout.thickness),
        "furniture": pieces,
        "furniture_dropped": dropped,
        "free_area_m2": free_area,
    }
