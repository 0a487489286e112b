"""Frontier-based exploration (Yamauchi 1997) on the agent's own observed map, never the GT.

Frontiers are free cells next to unknown cells, grouped 8-connected. The goal is the frontier
reachable by the shortest geodesic over the traversable map (observed obstacles and the robot's
bumps block it); frontiers the controller could not reach are blacklisted so the agent does not keep
returning to them. The search never ends while a reachable frontier of the observed map remains:
the fused map's frontiers first (`on_belief`), then the observed map's, and when only blacklisted
ones are left the blacklist is forgotten, every time that happens.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy
from upen_pipeline.policies.progress import UnreachablePlaces
from upen_pipeline.policies.traversable import free_space, geodesic_distance


@dataclass
class FrontierConfig:
    min_cluster_cells: int = 12
    min_distance: float = 1.0  # prefer frontiers at least this far (m), as ROS frontier_exploration
    blacklist_radius: float = 0.5


def frontier_clusters(classes: np.ndarray, min_cells: int) -> list[np.ndarray]:
    """(K_i, 2) cell arrays of frontier clusters: free cells with an unknown 4-neighbour."""
    free, unknown = classes == FREE, classes == UNKNOWN
    cross = ndimage.generate_binary_structure(2, 1)
    frontier = free & ndimage.binary_dilation(unknown, structure=cross)
    labels, n = ndimage.label(frontier, structure=np.ones((3, 3)))
    if n == 0:
        return []
    cells = np.argwhere(labels > 0)
    order = np.argsort(labels[cells[:, 0], cells[:, 1]], kind="stable")
    cells = cells[order]
    counts = np.bincount(labels[cells[:, 0], cells[:, 1]])[1:]
    groups = np.split(cells, np.cumsum(counts)[:-1])
    return [g for g in groups if len(g) >= min_cells]


class FrontierPolicy(Policy):
    name = "frontier"
    forgets_unreachable = True  # when only blacklisted frontiers are left, forget the blacklist

    def __init__(self, robot_radius: float = 0.18, config: FrontierConfig | None = None,
                 on_belief: bool = False):
        """`on_belief`: frontiers of the fused map (observed + predicted, as UPEN sees it) instead of
        the observed map alone."""
        self.robot_radius, self.config, self.on_belief = robot_radius, config or FrontierConfig(), on_belief
        self.reset()

    def reset(self) -> None:
        self.blacklist, self.forgotten = UnreachablePlaces(self.config.blacklist_radius), 0

    def stats(self) -> dict:
        return {"frontier_blacklist_resets": self.forgotten}

    def mark_unreachable(self, xy: np.ndarray) -> None:
        self.blacklist.add(xy)

    def plan(self, view, pose, goal, seed) -> Plan | None:
        """Nearest reachable frontier of the known part of the map.

        When every frontier left is blacklisted, the blacklist is forgotten and the search runs again:
        the map has changed since those goals failed, and stopping while a frontier remains is a stall.
        """
        plan = self._search(view, pose)
        if plan is None and self.blacklist and self.forgets_unreachable:
            self.blacklist.clear()
            self.forgotten += 1
            plan = self._search(view, pose)
        return plan

    def _search(self, view, pose) -> Plan | None:
        """The fused map's nearest frontier (`on_belief`), else the observed map's: a prediction that
        fills the unseen rest of a room leaves no frontier on the fused map, yet seeing it is coverage."""
        if self.on_belief and view.predicts:
            # Predicted void (outside the building) is no frontier: nothing there to explore.
            classes = np.where(view.void | view.floorless, np.uint8(OCCUPIED), view.belief_classes())
            plan = self.nearest(classes, view.occupied, pose, view.spec)
            if plan is not None:
                return plan
        known = view.around_observed(pose)
        # Nor is the outside seen through a gap in a wall: rays found no floor there.
        classes = np.where(known.floorless, np.uint8(OCCUPIED), known.observed_classes())
        return self.nearest(classes, known.occupied, pose, known.spec)

    def nearest(self, classes: np.ndarray, occupied: np.ndarray, pose: np.ndarray,
                spec: GridSpec) -> Plan | None:
        """Nearest reachable frontier on the grid `spec` (a window of the map) that the arrays cover."""
        clusters = frontier_clusters(classes, self.config.min_cluster_cells)
        if not clusters:
            return None
        agent_rc = np.clip(spec.world_to_cell(pose[:2]), 0, np.array(classes.shape) - 1)
        traversable = free_space(occupied, self.robot_radius / spec.resolution, [agent_rc])
        clusters = self._worth_visiting(clusters, classes, traversable, spec)
        if not clusters:
            return None
        # Frontier cells sit on free cells that the inflation may have removed: reach them from a neighbour.
        geodesic = geodesic_distance(traversable, agent_rc, spec.resolution)
        distance = ndimage.grey_erosion(geodesic, size=(5, 5))
        goal = self._choose(clusters, distance, spec)
        if goal is None:
            return None
        return Plan(stg=goal, path=np.array([pose[:2], goal]), candidates=[], scores=[], reason="frontier",
                    give_up=lambda: self.mark_unreachable(goal), source=self)

    def _worth_visiting(self, clusters: list[np.ndarray], classes: np.ndarray, traversable: np.ndarray,
                        spec: GridSpec) -> list[np.ndarray]:
        """The frontier cells the search chooses among: all of them (a subclass may prefer some);
        `traversable`: where the robot fits, unknown cells included."""
        return clusters

    def _choose(self, clusters, distance: np.ndarray, spec: GridSpec) -> np.ndarray | None:
        """The nearest frontier cell at least `min_distance` away (else the nearest one), not blacklisted."""
        best, best_cost, fallback, fallback_cost = None, np.inf, None, np.inf
        for cells in clusters:
            d = distance[cells[:, 0], cells[:, 1]]
            keep = np.isfinite(d)
            if self.blacklist and keep.any():
                keep &= self.blacklist.allows(spec.cell_to_world(cells))
            if not keep.any():
                continue
            d = np.where(keep, d, np.inf)
            i = int(np.argmin(d))
            if d[i] < fallback_cost:
                fallback, fallback_cost = spec.cell_to_world(cells[i]), d[i]
            far = np.where(d >= self.config.min_distance, d, np.inf)
            j = int(np.argmin(far))
            if far[j] < best_cost:  # nearest frontier cell that is worth the trip
                best, best_cost = spec.cell_to_world(cells[j]), far[j]
        return best if best is not None else fallback
