"""Where the robot fits and how far apart places are: clearance, navigable cells, geodesic distances.

The robot's collision test (`robot.py`) and the navigable grid both come from one `ClearanceField`,
so a cell the episode generator calls navigable is one the robot can stand on. Every cell that is not
GT-free (occupied, or off the floor) counts as an obstacle.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import skfmm
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from upen_pipeline.config import Config, SceneConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE
from upen_pipeline.sim.scene import Scene

# Scenes are checked for this radius (m), fixed so that a robot config does not change the scene set.
ROBOT_RADIUS = 0.18
COLLISION_RESOLUTION = 0.025  # m: the finer GT the robot's collisions are checked against
GT_MARGIN = 0.5  # m: what `Scene.grid_spec` adds around the boxes by default
FIELD_CACHE_SIZE = 16  # distance fields kept per scene (one per goal cell)
# Peak bytes per cell, measured with tracemalloc on floor plans (and rounded up): the collision grid's
# clearance (EDT with its feature transform), and per GT cell the grids, the navigable labels, the
# cached distance fields (float64 each) and the scratch of the fast-marching solver and the metrics.
FINE_CELL_BYTES = 40
GT_CELL_BYTES = 48 + 8 * FIELD_CACHE_SIZE
_FOUR = ndimage.generate_binary_structure(2, 1)
_NEIGHBOURS8 = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


# Navigability on the GT grid alone, the rule `NavigableGrid` applies (clearance = EDT - one cell).
def clearance_cells(resolution: float, radius: float = ROBOT_RADIUS) -> float:
    """EDT value (cells, centre to nearest non-free centre) a cell needs to be navigable."""
    return (radius + resolution) / resolution


def navigable_mask(gt: np.ndarray, resolution: float, radius: float = ROBOT_RADIUS) -> np.ndarray:
    """Free cells with at least `radius` of clearance (one cell subtracted: a face may lie a cell beyond)."""
    free = np.pad(gt == FREE, 1, constant_values=False)
    edt = ndimage.distance_transform_edt(free)[1:-1, 1:-1]
    return edt >= clearance_cells(resolution, radius)


def navigable_components(navigable: np.ndarray) -> tuple[np.ndarray, int]:
    """4-connected components (the stricter connectivity, as `NavigableGrid` uses)."""
    return ndimage.label(navigable, structure=_FOUR)


class ClearanceField:
    """Distance (m) from a point to the nearest non-free GT cell, never more than the true distance.

    The EDT is taken between cell centres and sampled bilinearly; one cell is subtracted because a
    box face lies up to one cell beyond the last occupied centre, so the value is a lower bound
    (pessimistic by at most one cell) on the distance to the geometry the grid was rasterised from.
    """

    def __init__(self, gt: np.ndarray, spec: GridSpec):
        if gt.shape != spec.shape:
            raise ValueError(f"GT shape {gt.shape} does not match the grid spec shape {spec.shape}")
        self.spec = spec
        free = np.pad(gt == FREE, 1, constant_values=False)  # the grid's outside is an obstacle
        edt = ndimage.distance_transform_edt(free)[1:-1, 1:-1] * spec.resolution
        self.values = (edt - spec.resolution).astype(np.float64)

    @classmethod
    def from_scene(cls, scene: Scene, resolution: float, obstacle_height: float, ceiling_cut: float):
        gt, spec = scene.ground_truth(scene.grid_spec(resolution), obstacle_height, ceiling_cut)
        return cls(gt, spec)

    def __call__(self, xy) -> np.ndarray:
        """Clearance at world points (..., 2); far outside the grid it is -resolution (a collision)."""
        rc = self.spec.world_to_continuous(xy) - 0.5  # cell centres sit at integer coordinates
        flat = rc.reshape(-1, 2).T
        out = ndimage.map_coordinates(self.values, flat, order=1, mode="constant", cval=-self.spec.resolution)
        return out.reshape(rc.shape[:-1])


class NavigableGrid:
    """Navigable cells (free, with the robot's radius of clearance) and geodesic distances over them.

    Distance fields come from scikit-fmm (default) or an exact 8-connected Dijkstra, in metres, inf
    where unreachable, cached per goal cell.
    """

    def __init__(
        self,
        gt: np.ndarray,
        spec: GridSpec,
        robot_radius: float,
        clearance: ClearanceField | None = None,
        method: str = "fmm",
        cache_size: int = FIELD_CACHE_SIZE,
    ):
        if method not in ("fmm", "dijkstra"):
            raise ValueError(f"geodesic method must be 'fmm' or 'dijkstra', got '{method}'")
        if gt.shape != spec.shape:
            raise ValueError(f"GT shape {gt.shape} does not match the grid spec shape {spec.shape}")
        self.gt, self.spec, self.robot_radius, self.method = gt, spec, float(robot_radius), method
        self.clearance = clearance or ClearanceField(gt, spec)
        xs, ys = spec.cell_centers()
        centres = np.stack(np.meshgrid(xs, ys), axis=-1)
        self.navigable = (gt == FREE) & (self.clearance(centres) >= self.robot_radius)
        self._labels, _ = ndimage.label(self.navigable, structure=_FOUR)
        self._fields: OrderedDict = OrderedDict()
        self._cache_size = cache_size
        self._graph = None

    # ----- cells and components -------------------------------------------------------------
    def cell_of(self, xy) -> tuple[int, int] | None:
        r, c = self.spec.world_to_cell(np.asarray(xy, dtype=float)[:2])
        return (int(r), int(c)) if self.spec.contains((r, c)) else None

    def is_navigable(self, xy) -> bool:
        cell = self.cell_of(xy)
        return cell is not None and bool(self.navigable[cell])

    def component_mask(self, xy) -> np.ndarray:
        """The 4-connected navigable component containing `xy` (empty if it is not navigable)."""
        cell = self.cell_of(xy)
        if cell is None or not self.navigable[cell]:
            return np.zeros(self.spec.shape, dtype=bool)
        return self._labels == self._labels[cell]

    def largest_component(self) -> np.ndarray:
        counts = np.bincount(self._labels.ravel())
        counts[0] = 0
        if counts.sum() == 0:
            return np.zeros(self.spec.shape, dtype=bool)
        return self._labels == int(np.argmax(counts))

    def island_radius(self, xy) -> float:
        """Radius of the component around its centroid (habitat's island_radius); 0 if not navigable."""
        rows, cols = np.nonzero(self.component_mask(xy))
        if len(rows) == 0:
            return 0.0
        pts = self.spec.cell_to_world(np.stack([rows, cols], axis=-1))
        return float(np.max(np.linalg.norm(pts - pts.mean(axis=0), axis=-1)))

    def sample_navigable(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> np.ndarray:
        """Centre (x, y) of a navigable cell drawn uniformly (within `mask` when given)."""
        cand = self.navigable if mask is None else (self.navigable & mask)
        flat = np.flatnonzero(cand)
        if len(flat) == 0:
            raise ValueError(
                "no navigable cell to sample from (is the robot radius larger than every free space?)"
            )
        r, c = np.unravel_index(flat[rng.integers(len(flat))], self.spec.shape)
        return self.spec.cell_to_world(np.array([r, c]))

    # ----- distances -------------------------------------------------------------------------
    def distance_field(self, goal_xy) -> np.ndarray:
        """(H, W) geodesic distance (m) from every cell centre to `goal_xy`; inf where unreachable."""
        goal = np.asarray(goal_xy, dtype=float)[:2]
        cell = self.cell_of(goal)
        if cell is None or not self.navigable[cell]:
            raise ValueError(f"goal ({goal[0]:.3f}, {goal[1]:.3f}) is not on a navigable cell")
        key = (cell, round(goal[0], 4), round(goal[1], 4))
        if key in self._fields:
            self._fields.move_to_end(key)
            return self._fields[key]
        field = self._fmm_field(goal) if self.method == "fmm" else self._dijkstra_field(goal, cell)
        field.setflags(write=False)
        self._fields[key] = field
        if len(self._fields) > self._cache_size:
            self._fields.popitem(last=False)
        return field

    def _fmm_field(self, goal: np.ndarray) -> np.ndarray:
        # The zero level set is a small circle round the goal, so FMM starts from the exact point.
        res = self.spec.resolution
        seed_radius = 1.5 * res
        xs, ys = self.spec.cell_centers()
        phi = np.hypot(xs[None, :] - goal[0], ys[:, None] - goal[1]) - seed_radius
        dist = skfmm.distance(np.ma.MaskedArray(phi, ~self.navigable), dx=res)
        field = np.full(self.spec.shape, np.inf)
        reached = ~np.ma.getmaskarray(dist)
        field[reached] = np.asarray(dist)[reached] + seed_radius
        return field

    def _dijkstra_field(self, goal: np.ndarray, cell: tuple[int, int]) -> np.ndarray:
        graph, index = self._build_graph()
        d = dijkstra(graph, directed=False, indices=index[cell])
        field = np.full(self.spec.shape, np.inf)
        field[self.navigable] = d[index[self.navigable]]
        return field + np.linalg.norm(self.spec.cell_to_world(np.array(cell)) - goal)

    def _build_graph(self):
        if self._graph is None:
            h, w = self.spec.shape
            index = np.full((h, w), -1, dtype=np.int64)
            index[self.navigable] = np.arange(int(self.navigable.sum()))
            padded = np.pad(index, 1, constant_values=-1)
            rows, cols, weights = [], [], []
            for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:  # each undirected edge once
                other = padded[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
                both = (index >= 0) & (other >= 0)
                rows.append(index[both])
                cols.append(other[both])
                weights.append(np.full(int(both.sum()), np.hypot(dr, dc) * self.spec.resolution))
            n = int(self.navigable.sum())
            edges = (np.concatenate(rows), np.concatenate(cols))
            graph = coo_matrix((np.concatenate(weights), edges), shape=(n, n))
            self._graph = (graph.tocsr(), index)
        return self._graph

    def geodesic_distance(self, a_xy, b_xy) -> float:
        """Geodesic distance (m) from `a_xy` to the navigable goal `b_xy`; inf if unreachable.

        `a_xy` may lie anywhere: the value is the best of its 3x3 cell neighbourhood, field plus the
        straight hop to that cell's centre, so positions between navigable centres are handled.
        """
        return self.distance_from_field(self.distance_field(b_xy), a_xy)

    def distance_from_field(self, field: np.ndarray, xy) -> float:
        p = np.asarray(xy, dtype=float)[:2]
        r, c = self.spec.world_to_cell(p)
        h, w = self.spec.shape
        r0, r1, c0, c1 = max(r - 1, 0), min(r + 2, h), max(c - 1, 0), min(c + 2, w)
        if r0 >= r1 or c0 >= c1:
            return float("inf")
        rr, cc = np.mgrid[r0:r1, c0:c1]
        centres = self.spec.cell_to_world(np.stack([rr, cc], axis=-1))
        hop = np.linalg.norm(centres - p, axis=-1)
        return float(np.min(field[r0:r1, c0:c1] + hop))

    def shortest_path(self, a_xy, b_xy, max_cells: int | None = None) -> np.ndarray:
        """(N, 2) world waypoints from `a_xy` to `b_xy`: steepest descent over the 8 neighbours of the field.

        A staircase of cell centres (within 22.5 deg of the true direction), not a smoothed path.

        Empty when `b_xy` is unreachable from `a_xy`. Stops early after `max_cells` cells when given.
        """
        field = self.distance_field(b_xy)
        start = self.spec.world_to_cell(np.asarray(a_xy, dtype=float)[:2])
        cell = self._entry_cell(field, int(start[0]), int(start[1]))
        if cell is None:
            return np.zeros((0, 2))
        goal_cell = self.cell_of(b_xy)
        cells = [cell]
        limit = max_cells if max_cells is not None else field.size
        while cell != goal_cell and len(cells) < limit:
            cell = self._steepest_neighbour(field, cell)
            if cell is None:  # no downhill neighbour: a discretisation plateau next to the goal
                cell = cells[-1]
                break
            cells.append(cell)
        path = self.spec.cell_to_world(np.array(cells))
        if cell == goal_cell:
            path = np.vstack([path, np.asarray(b_xy, dtype=float)[None, :2]])
        return path

    def _entry_cell(self, field: np.ndarray, r: int, c: int) -> tuple[int, int] | None:
        """The start cell, or, when it is off the grid or unreachable (a start between centres), its
        3x3 neighbour with the smallest distance; None when none is reachable."""
        h, w = self.spec.shape
        if 0 <= r < h and 0 <= c < w and np.isfinite(field[r, c]):
            return r, c
        best, cell = np.inf, None
        for dr, dc in [(0, 0)] + _NEIGHBOURS8:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and field[rr, cc] < best:
                best, cell = field[rr, cc], (rr, cc)
        return cell

    def _steepest_neighbour(self, field: np.ndarray, cell: tuple[int, int]) -> tuple[int, int] | None:
        """The neighbour with the steepest descent per metre (so diagonals are not favoured), if any."""
        h, w = self.spec.shape
        r, c = cell
        best, nxt = 0.0, None
        for dr, dc in _NEIGHBOURS8:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w:
                slope = (field[rr, cc] - field[r, c]) / np.hypot(dr, dc)
                if slope < best:
                    best, nxt = slope, (rr, cc)
        return nxt


@dataclass
class SceneGeometry:
    """Everything the simulator needs about a scene's truth: GT map, collision clearance, navigable grid."""

    scene: Scene
    gt: np.ndarray
    spec: GridSpec
    clearance: ClearanceField
    navigable: NavigableGrid

    @classmethod
    def from_scene(cls, scene: Scene, config: Config | None = None,
                   collision_resolution: float = COLLISION_RESOLUTION):
        """GT at `config.scene.gt_resolution`; collisions against a finer GT (`collision_resolution`)."""
        config = config or Config()
        band = (config.mapping.obstacle_height, config.mapping.ceiling_cut)
        gt, spec = scene.ground_truth(scene.grid_spec(config.scene.gt_resolution), *band)
        fine = min(collision_resolution, config.scene.gt_resolution)
        clearance = ClearanceField.from_scene(scene, fine, *band)
        navigable = NavigableGrid(gt, spec, config.robot.radius, clearance=clearance)
        return cls(scene, gt, spec, clearance, navigable)


def geometry_memory_bytes(width_m: float, height_m: float, config: SceneConfig,
                          collision_resolution: float = COLLISION_RESOLUTION) -> float:
    """Estimated peak bytes of the `SceneGeometry` (and its distance fields) of a scene whose boxes span
    `width_m` x `height_m`, from the grid sizes alone: callers check it before any grid is allocated."""
    def cells(resolution: float) -> float:
        margin = 2 * GT_MARGIN
        return np.ceil((width_m + margin) / resolution) * np.ceil((height_m + margin) / resolution)

    fine = min(collision_resolution, config.gt_resolution)
    return float(cells(config.gt_resolution) * GT_CELL_BYTES + cells(fine) * FINE_CELL_BYTES)


def format_bytes(n: float) -> str:
    """'12.3 GiB', or MiB below a tenth of a GiB."""
    return f"{n / 2**30:.1f} GiB" if n >= 0.1 * 2**30 else f"{n / 2**20:.1f} MiB"
