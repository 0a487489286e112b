"""What a scene is: axis-aligned boxes, from which both the render mesh and the GT grid are made.

Procedural scenes (`procedural.py`) and imported floor plans (`floorplans.py`) both produce a `Scene`, so
the depth the agent sees and the ground truth it is scored against come from the same geometry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN

# Box corner offsets and the 12 outward-facing triangles of a unit cube.
_CORNERS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float
)
_FACES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # bottom
        [4, 5, 6], [4, 6, 7],  # top
        [0, 1, 5], [0, 5, 4],  # -y
        [2, 3, 7], [2, 7, 6],  # +y
        [1, 2, 6], [1, 6, 5],  # +x
        [3, 0, 4], [3, 4, 7],  # -x
    ],
    dtype=np.int64,
)


def boxes_to_mesh(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 6) boxes [x0, y0, z0, x1, y1, z1] -> vertices (8N, 3) float32, triangles (12N, 3) uint32."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 6)
    lo, size = boxes[:, None, :3], (boxes[:, 3:] - boxes[:, :3])[:, None, :]
    vertices = (lo + _CORNERS[None] * size).reshape(-1, 3)
    triangles = (_FACES[None] + 8 * np.arange(len(boxes))[:, None, None]).reshape(-1, 3)
    return vertices.astype(np.float32), triangles.astype(np.uint32)


def rasterize_boxes(spec: GridSpec, boxes: np.ndarray) -> np.ndarray:
    """Boolean (H, W): cells whose centre lies inside the x-y footprint of any of the boxes."""
    mask = np.zeros(spec.shape, dtype=bool)
    xs, ys = spec.cell_centers()
    for x0, y0, _, x1, y1, _ in np.asarray(boxes, dtype=float).reshape(-1, 6):
        c0, c1 = np.searchsorted(xs, x0, side="left"), np.searchsorted(xs, x1, side="left")
        r0, r1 = np.searchsorted(ys, y0, side="left"), np.searchsorted(ys, y1, side="left")
        mask[r0:r1, c0:c1] = True
    return mask


@dataclass
class Scene:
    """A static indoor scene.

    boxes: (N, 6) [x0, y0, z0, x1, y1, z1] in metres, world frame, floor top at z = 0.
    kinds: one label per box ("floor", "ceiling", "wall", "furniture", "low", "table-top", ...).
    floor_boxes: boxes of the walkable floor (their footprint is where the GT can be free).
    """

    name: str
    boxes: np.ndarray
    kinds: list[str]
    floor_boxes: np.ndarray
    ceiling_height: float
    num_rooms: int = 1
    source: str = "procedural"
    metadata: dict = field(default_factory=dict)

    def mesh_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices and triangles of the whole scene (floor, walls, ceiling, furniture)."""
        return boxes_to_mesh(self.boxes)

    def bounds_xy(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        b = self.boxes
        lo, hi = b[:, :2].min(axis=0) - margin, b[:, 3:5].max(axis=0) + margin
        return (lo[0], lo[1], hi[0], hi[1])

    def grid_spec(self, resolution: float = 0.05, margin: float = 0.5) -> GridSpec:
        x0, y0, x1, y1 = self.bounds_xy(margin)
        shape = (int(np.ceil((y1 - y0) / resolution)), int(np.ceil((x1 - x0) / resolution)))
        return GridSpec((x0, y0), resolution, shape)

    def ground_truth(
        self, spec: GridSpec | None = None, obstacle_height: float = 0.25, ceiling_cut: float = 2.25
    ) -> tuple[np.ndarray, GridSpec]:
        """GT 2-D map (H, W) uint8: 1 where geometry spans the obstacle band, 2 on other floor, 0 elsewhere.

        The band [obstacle_height, ceiling_cut] above the floor is the one the depth projection labels
        occupied, so the GT and the agent's observations classify the same geometry the same way.
        """
        spec = spec or self.grid_spec()
        b = self.boxes
        in_band = (b[:, 5] > obstacle_height) & (b[:, 2] < ceiling_cut)
        occupied = rasterize_boxes(spec, b[in_band])
        floor = rasterize_boxes(spec, self.floor_boxes)
        gt = np.full(spec.shape, UNKNOWN, dtype=np.uint8)
        gt[floor] = FREE
        gt[occupied] = OCCUPIED
        return gt, spec


def first_accepted(draw: Callable[[], Scene | None], attempts: int, seed: int) -> Scene | None:
    """Rejection sampling of a generator: the first scene `draw()` accepts within `attempts` tries,
    with `seed` and the attempt count in its metadata; None when every draw was rejected."""
    for attempt in range(1, attempts + 1):
        scene = draw()
        if scene is not None:
            scene.metadata.update(seed=int(seed), attempts=attempt)
            return scene
    return None
