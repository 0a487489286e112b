"""Per-member running averages of the ensemble's predictions: epistemic uncertainty that keeps its
meaning over time.

Fusing every prediction into log-odds (`fusion.EnsembleMaps`) multiplies correlated evidence: after a
few dozen steps all members sit at the same clamp and agree everywhere, so their variance is exactly
zero even where the agent has never looked. Here each member keeps, per cell, the weighted average
of the probabilities it predicted for that cell:

    avg_i <- avg_i + (w / W) * (p_i - avg_i),   W <- min(W + w, memory)

so a member's belief is what it typically says about a cell, never more confident than its own
predictions, and the spread across members is their real disagreement. `memory` bounds the
effective number of predictions averaged, so later predictions (made with more of the map observed
around them) keep a share of at least w / memory. Observed cells are certain: every member's belief
there is the observed distribution, so their variance is 0. Cells neither observed nor predicted
are (1, 0, 0).
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.config import PredictorConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.mapping.fusion import (
    _UNKNOWN,
    MemberMaps,
    ObservedMap,
    _softmax,
)
from upen_pipeline.mapping.grid import paste_window

Window = tuple[slice, slice]


class AveragedEnsembleMaps(MemberMaps):
    """Member maps as running averages of predicted (occupied, free) probabilities; mean and variance
    (the reading side is `fusion.MemberMaps`, shared with the log-odds maps)."""

    def __init__(self, global_spec: GridSpec, config: PredictorConfig, members: int | None = None,
                 observed: ObservedMap | None = None):
        super().__init__(global_spec, config, members, observed)
        self.average = np.zeros((self.members, 2, *global_spec.shape), np.float32)  # P(occupied), P(free)
        self.weight = np.zeros(global_spec.shape, dtype=np.float32)

    def update(self, member_probs, pose, order: int = 1, weight: float = 1.0) -> Window:
        """Average the members' egocentric predictions (N, 3, h, w) made at `pose` into their maps.

        `weight`: how many predictions this one stands for (re-anchoring replays one for several)."""
        member_probs = self._check_prediction(member_probs)
        n, _, h, w = member_probs.shape
        # Bilinear resampling keeps each distribution summing to 1, so two channels carry all of it.
        patch = np.asarray(member_probs[:, 1:], dtype=np.float32).reshape(n * 2, h, w)
        rows, cols, resampled, valid = paste_window(patch, pose, self.spec, order)
        if valid.any():
            total = self.weight[rows, cols]
            new_total = np.minimum(total + np.float32(weight), np.float32(self.config.memory))
            share = np.where(valid, np.float32(weight) / new_total, np.float32(0.0))
            window = self.average[:, :, rows, cols]  # a view: averaged in place
            window += share * (resampled.reshape(n, 2, *valid.shape) - window)
            self.weight[rows, cols] = np.where(valid, new_total, total)
            self.predicted[rows, cols] |= valid
            self.touched.add(rows, cols)
        return rows, cols

    def _beliefs(self, sub: Window) -> np.ndarray:
        rows, cols = sub
        occupied_free = self.average[:, :, rows, cols]
        probs = np.empty((self.members, 3, *occupied_free.shape[2:]), dtype=np.float32)
        probs[:, 1:] = occupied_free
        probs[:, 0] = np.clip(1.0 - occupied_free.sum(axis=1), 0.0, 1.0)
        probs[:, :, ~self.predicted[rows, cols]] = _UNKNOWN[None, :, None]
        if self.observed is not None:
            seen = self.observed.observed[rows, cols]
            observed = _softmax(self.observed.logodds[:, rows, cols], 0)
            probs[:, :, seen] = observed[None, :, seen]  # observed cells are certain: no disagreement
        return probs
