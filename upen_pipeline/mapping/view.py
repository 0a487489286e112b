"""What a policy may read of the agent's maps: one window of them, each layer computed on demand.

Policies never touch the map objects: they get a `MapView` over the window worth planning in (the
known part of the map plus a margin) and ask it for the layers their objective needs.
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from upen_pipeline.geometry import GridSpec
from upen_pipeline.mapping.grid import window_spec

if TYPE_CHECKING:
    from upen_pipeline.mapping.mapper import Mapper

Window = tuple[slice, slice]


class MapView:
    def __init__(self, mapper: Mapper, window: Window):
        self.mapper, self.window = mapper, window

    @cached_property
    def spec(self) -> GridSpec:
        """The grid of this window (arrays of the view are indexed in it)."""
        return window_spec(self.mapper.spec, *self.window)

    @property
    def predicts(self) -> bool:
        return self.mapper.maps is not None

    @cached_property
    def occupied(self) -> np.ndarray:
        """(h, w) bool: cells the observations mark occupied (what the controller avoids)."""
        return self.mapper.occupied[self.window]

    @cached_property
    def unobserved(self) -> np.ndarray:
        return ~self.mapper.observed.observed[self.window]

    @cached_property
    def unknown(self) -> np.ndarray:
        """Cells neither observed nor predicted: what the planners treat as unknown."""
        if not self.predicts:
            return self.unobserved
        return ~(self.mapper.maps.predicted[self.window] | self.mapper.observed.observed[self.window])

    def blocked(self, occupancy: np.ndarray) -> np.ndarray:
        """P(occupied) for planning validity: 1 where the observations say occupied, as the controller
        sees it, so that a prediction never opens a way the robot will then find blocked."""
        return np.where(self.occupied, np.float32(1.0), occupancy)

    def mean_and_variance(self) -> tuple[np.ndarray, np.ndarray]:
        """(3, h, w) ensemble mean belief and (h, w) variance across members of P(occupied)."""
        return self.mapper.maps.mean_and_variance(self.window)

    def member_probabilities(self) -> np.ndarray:
        """(N, 3, h, w) each member's belief."""
        return self.mapper.maps.member_probabilities(self.window)

    def observed_probabilities(self) -> np.ndarray:
        """(3, h, w) the observations alone."""
        return self.mapper.observed.probabilities(self.window)

    def observed_classes(self) -> np.ndarray:
        """(h, w) uint8 labels of the observations alone (0 unknown, 1 occupied, 2 free)."""
        return self.mapper.observed.classes(self.window)

    def belief_classes(self) -> np.ndarray:
        """(h, w) uint8 labels of the fused map: observed labels where observed, else the ensemble
        mean's most likely class."""
        observed = self.observed_classes()
        if not self.predicts:
            return observed
        predicted = self.mapper.maps.mean(self.window).argmax(axis=0).astype(np.uint8)
        return np.where(self.unobserved, predicted, observed)

    def around_observed(self, pose, margin: int = 12) -> MapView:
        """A view of the observed part of the map (plus `margin` cells) and the agent."""
        return MapView(self.mapper, self.mapper.observed_window(pose, margin))
