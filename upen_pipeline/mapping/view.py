"""What a policy may read of the agent's maps: one window of them, each layer computed on demand.

Policies never touch the map objects: they get a `MapView` over the window worth planning in (the
known part of the map plus a margin) and ask it for the layers their objective needs.
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.mapping.grid import window_spec

if TYPE_CHECKING:
    from upen_pipeline.mapping.mapper import Mapper

Window = tuple[slice, slice]


class MapView:
    """`bumps`: optional (H, W) bool over the whole map, cells where the robot's forward moves were
    blocked (the controller's); they block like observed obstacles in every layer a planner reads."""

    def __init__(self, mapper: Mapper, window: Window, bumps: np.ndarray | None = None):
        self.mapper, self.window, self.bumps = mapper, window, bumps

    @cached_property
    def spec(self) -> GridSpec:
        """The grid of this window (arrays of the view are indexed in it)."""
        return window_spec(self.mapper.spec, *self.window)

    @property
    def predicts(self) -> bool:
        return self.mapper.maps is not None

    @cached_property
    def occupied(self) -> np.ndarray:
        """(h, w) bool: cells the observations mark occupied and cells the robot bumped into (what the
        controller avoids): blocked for every planner, whatever the prediction says."""
        occupied = self.mapper.occupied[self.window]
        if self.bumps is None:
            return occupied
        return occupied | self.bumps[self.window]

    @cached_property
    def unobserved(self) -> np.ndarray:
        return ~self.mapper.observed.observed[self.window]

    @cached_property
    def unknown(self) -> np.ndarray:
        """Cells neither observed nor predicted: what the planners treat as unknown."""
        if not self.predicts:
            return self.unobserved
        return ~(self.mapper.maps.predicted[self.window] | self.mapper.observed.observed[self.window])

    @cached_property
    def beliefs(self) -> np.ndarray:
        """(N, 3, h, w) each member's belief."""
        return self.mapper.maps.member_probabilities(self.window)

    @cached_property
    def mean(self) -> np.ndarray:
        """(3, h, w) the ensemble's mean belief (the occupancy belief)."""
        return self.beliefs.mean(axis=0)

    @cached_property
    def variance(self) -> np.ndarray:
        """(h, w) variance across members of P(occupied) (the epistemic uncertainty)."""
        return self._member_variance(OCCUPIED)

    def _member_variance(self, label: int) -> np.ndarray:
        """(h, w) variance across members of the probability of class `label` (0 with one member)."""
        if len(self.beliefs) < 2:
            return np.zeros(self.occupied.shape)
        return self.beliefs[:, label].var(axis=0, ddof=1)

    @cached_property
    def floorless(self) -> np.ndarray:
        """(h, w) bool: unobserved cells where the depth's rays found no floor (the outside seen through
        a gap in a wall): blocked in `occupied`, and nothing to explore there."""
        return self.mapper.floorless(self.window)

    @cached_property
    def void(self) -> np.ndarray:
        """(h, w) bool: predicted, unobserved cells whose likeliest class is "outside the building"."""
        if not self.predicts:
            return np.zeros(self.occupied.shape, dtype=bool)
        predicted = self.mapper.maps.predicted[self.window] & self.unobserved
        return predicted & (self.mean.argmax(axis=0) == UNKNOWN)

    def blocked(self, occupancy: np.ndarray) -> np.ndarray:
        """P(occupied) for planning validity: 1 where the observations say occupied or the robot bumped,
        as the controller sees it, so that a prediction never opens a way the robot will then find
        blocked; and 1 where the prediction says outside the building (void is not traversable)."""
        return np.where(self.occupied | self.void, np.float32(1.0), occupancy)

    def known_blocked(self, occupancy: np.ndarray,
                      unknown: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """`occupancy` and the `unknown` mask a planner reads, with the observed obstacles and bumps
        made blocking in both: 1 in the occupancy, and never "unknown" (which planners may treat as free:
        a bump is knowledge, even where no depth return fell)."""
        hard = self.occupied
        return np.where(hard, np.float32(1.0), occupancy), None if unknown is None else unknown & ~hard

    def informative_variance(self, of: str = "occupied") -> np.ndarray:
        """The variance where exploring can inform: none outside the building (predicted void, or
        where rays found no floor).

        `of` "occupied": across members of P(occupied) (the paper's uncertainty map); "free": of
        P(free), the uncertainty whether a cell can be driven through. With a void class the two differ
        just outside the walls: members unsure between "wall" and "outside" disagree on P(occupied)
        along the whole outline of the building, which no exploration can resolve, but agree that the
        cells are not free."""
        variance = self.variance if of == "occupied" else self._member_variance(FREE)
        return np.where(self.void | self.floorless, np.float32(0.0), variance)

    def observed_probabilities(self) -> np.ndarray:
        """(3, h, w) the observations alone."""
        return self.mapper.observed.probabilities(self.window)

    def observed_classes(self) -> np.ndarray:
        """(h, w) uint8 labels of the observations alone (0 unknown, 1 occupied, 2 free)."""
        return self.mapper.observed.classes(self.window)

    def belief_classes(self) -> np.ndarray:
        """(h, w) uint8 labels of the fused map: observed labels where observed, else the ensemble
        mean's most likely class (0 where neither observed nor predicted, or predicted void)."""
        observed = self.observed_classes()
        if not self.predicts:
            return observed
        return np.where(self.unobserved, self.mean.argmax(axis=0).astype(np.uint8), observed)

    def around_observed(self, pose, margin: int = 12) -> MapView:
        """A view of the observed part of the map (plus `margin` cells) and the agent."""
        return MapView(self.mapper, self.mapper.observed_window(pose, margin), self.bumps)
