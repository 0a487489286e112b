"""Realistic procedural scenes: building floors shaped like real ones, seeded.

    scene = generate_realistic_scene(20017)   # what `load_scene("test:17")` returns with style "realistic"

The building (realistic_layout.py: footprint, angled and open-plan partitions, small rooms, doors) and
its furniture (realistic_furniture.py: dense, small, rotated and round pieces) are drawn as rasters at
`SceneConfig.gt_resolution`; every mask is then covered exactly with boxes (walls at full height, each
piece at its own height), so the ground truth and the rendered depth agree cell for cell. An angled
wall is a staircase of 5 cm cells, like the cross-section of a real scan.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from upen_pipeline.config import SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.floorplans import mask_to_boxes
from upen_pipeline.sim.geodesic import navigable_components, navigable_mask
from upen_pipeline.sim.realistic_furniture import PIECES, Furnisher
from upen_pipeline.sim.realistic_layout import Layout, draw_layout
from upen_pipeline.sim.scene import Scene, first_accepted

_SLAB = 0.1  # floor / ceiling slab thickness (m)
_MAX_ATTEMPTS = 20
_DOOR_KEEPOUT = 0.6  # m around a door's opening kept free of furniture


def generate_realistic_scene(seed: int, config: SceneConfig | None = None, name: str | None = None) -> Scene:
    """One realistic scene; the same seed and config give identical boxes.

    `scene.metadata` (metres): style 'realistic', seed, attempts, shape ('rect' / 'L' / 'T' / 'U'),
    footprint_m2, free_area_m2, rooms (kind 'room' / 'small', area_m2, interior = bounding box of its
    floor), doors (centre, width, angle of the wall), walls (partition count by kind), wall_axes (rad),
    furniture (name, room, height, centre, size, angle, box_indices into scene.boxes), furniture_dropped.
    """
    config = config or SceneConfig()
    rng = np.random.default_rng(seed)
    label = name or f"seed:{seed}"
    scene = first_accepted(lambda: _try_generate(rng, config, label), _MAX_ATTEMPTS, seed)
    if scene is not None:
        return scene
    raise ValueError(
        f"scene '{label}': no connected realistic layout in {_MAX_ATTEMPTS} attempts; check the scene config "
        f"(footprint_m2={config.footprint_m2}, door_width={config.door_width}, "
        f"inner_wall_thickness={config.inner_wall_thickness})"
    )


def _connected(layout: Layout) -> bool:
    """The bare building's navigable space is one component that reaches every room."""
    gt = np.where(layout.footprint, FREE, UNKNOWN).astype(np.uint8)
    gt[layout.walls] = OCCUPIED
    navigable = navigable_mask(gt, layout.spec.resolution)
    _, n = navigable_components(navigable)
    return n == 1 and all((navigable & room).any() for room in layout.rooms)


def _door_keepout(layout: Layout) -> np.ndarray:
    doors = np.zeros(layout.spec.shape, dtype=bool)
    for door in layout.doors:
        window, cells = door.pop("cells")
        doors[window] |= cells
    if not doors.any():
        return doors
    return ndimage.distance_transform_edt(~doors) * layout.spec.resolution <= _DOOR_KEEPOUT


def _try_generate(rng: np.random.Generator, cfg: SceneConfig, name: str) -> Scene | None:
    layout = draw_layout(rng, cfg)
    footprint_m2 = float(layout.footprint.sum() * layout.spec.cell_area)
    if not cfg.footprint_m2[0] <= footprint_m2 <= cfg.footprint_m2[1] or not _connected(layout):
        return None
    furnisher = Furnisher(rng, layout, _door_keepout(layout))
    furnisher.furnish(cfg.furniture_density)
    ceiling = float(rng.uniform(*cfg.ceiling_height))
    boxes, kinds, furniture = _scene_boxes(layout, furnisher.parts, ceiling)
    free = layout.footprint & ~layout.walls & ~furnisher.occupied
    metadata = {
        "style": "realistic",
        "shape": layout.shape,
        "footprint_m2": footprint_m2,
        "free_area_m2": float(free.sum() * layout.spec.cell_area),
        "rooms": [_room_record(room, layout.spec) for room in layout.rooms],
        "doors": layout.doors,
        "walls": {kind: sum(p.kind == kind for p in layout.partitions) for kind in ("wall", "stub", "open")},
        "wall_axes": [float(a) for a in layout.axes],
        "wall_thickness": [float(v) for v in cfg.inner_wall_thickness],
        "furniture": furniture,
        "furniture_dropped": furnisher.dropped,
    }
    return Scene(name=name, boxes=boxes, kinds=kinds, floor_boxes=boxes[: kinds.count("floor")],
                 ceiling_height=ceiling, num_rooms=len(layout.rooms), source="procedural", metadata=metadata)


def mask_boxes(mask: np.ndarray, spec: GridSpec, z0: float, z1: float) -> np.ndarray:
    """`mask_to_boxes` on the mask's bounding window only (same boxes, far fewer rows to scan)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return np.zeros((0, 6))
    r0, c0 = int(rows[0]), int(cols[0])
    sub = mask[r0 : rows[-1] + 1, c0 : cols[-1] + 1]
    origin = (spec.origin_xy[0] + c0 * spec.resolution, spec.origin_xy[1] + r0 * spec.resolution)
    return mask_to_boxes(sub, GridSpec(origin, spec.resolution, sub.shape), z0, z1)


def _scene_boxes(layout: Layout, parts: list, ceiling: float) -> tuple[np.ndarray, list[str], list[dict]]:
    """Floor (the footprint), a ceiling slab 0.5 m beyond it, the walls, then each piece's boxes."""
    spec = layout.spec
    floor = mask_boxes(layout.footprint, spec, -_SLAB, 0.0)
    lo, hi = floor[:, :2].min(axis=0) - 0.5, floor[:, 3:5].max(axis=0) + 0.5
    walls = mask_boxes(layout.walls, spec, 0.0, ceiling)
    chunks = [floor, np.array([[lo[0], lo[1], ceiling, hi[0], hi[1], ceiling + _SLAB]]), walls]
    kinds = ["floor"] * len(floor) + ["ceiling"] + ["wall"] * len(walls)
    furniture, count = [], sum(len(c) for c in chunks)
    for part_name, mask, height, record in parts:
        boxes = mask_boxes(mask, spec, 0.0, height)
        low = part_name in PIECES and PIECES[part_name][1] == "low"
        chunks.append(boxes)
        kinds += ["low" if low else part_name] * len(boxes)
        indices = list(range(count, count + len(boxes)))
        furniture.append(dict(record, height=round(height, 3), box_indices=indices))
        count += len(boxes)
    return np.concatenate(chunks).astype(float), kinds, furniture


def _room_record(room: np.ndarray, spec: GridSpec) -> dict:
    area = float(room.sum() * spec.cell_area)
    rows, cols = np.flatnonzero(room.any(axis=1)), np.flatnonzero(room.any(axis=0))
    (ox, oy), res = spec.origin_xy, spec.resolution
    x0, x1 = ox + cols[0] * res, ox + (cols[-1] + 1) * res
    y0, y1 = oy + rows[0] * res, oy + (rows[-1] + 1) * res
    return {"kind": "small" if area < 6.0 else "room", "area_m2": round(area, 3),
            "interior": [round(float(v), 6) for v in (x0, y0, x1, y1)]}
