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
    ObservedMap,
    _check_probs,
    _full,
    _local,
    _softmax,
    _TouchedBox,
)
from upen_pipeline.mapping.grid import paste_window

Window = tuple[slice, slice]


class AveragedEnsembleMaps:
    """Member maps as running averages of predicted (occupied, free) probabilities; mean and variance.

    The same interface as `fusion.EnsembleMaps`: `update`, `member_probabilities`, `mean`,
    `variance`, `mean_and_variance`, `predicted`, `touched`.
    """

    def __init__(self, global_spec: GridSpec, config: PredictorConfig, members: int | None = None,
                 observed: ObservedMap | None = None):
        members = config.members if members is None else int(members)
        if members < 1:
            raise ValueError(f"members must be >= 1, got {members}")
        if observed is not None and observed.spec != global_spec:
            raise ValueError(f"observed map spec {observed.spec} differs from global_spec {global_spec}")
        self.spec, self.config, self.members, self.observed = global_spec, config, members, observed
        self.average = np.zeros((members, 2, *global_spec.shape), dtype=np.float32)  # P(occupied), P(free)
        self.weight = np.zeros(global_spec.shape, dtype=np.float32)
        self.predicted = np.zeros(global_spec.shape, dtype=bool)
        self.touched = _TouchedBox()

    def update(self, member_probs, pose, order: int = 1, weight: float = 1.0) -> Window:
        """Average the members' egocentric predictions (N, 3, h, w) made at `pose` into their maps.

        `weight`: how many predictions this one stands for (re-anchoring replays one for several)."""
        member_probs = _check_probs(member_probs, "member_probs")
        if member_probs.ndim != 4 or member_probs.shape[0] != self.members:
            raise ValueError(
                f"member_probs must have shape ({self.members}, 3, h, w), got {member_probs.shape}"
            )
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

    def member_probabilities(self, window: Window | None = None) -> np.ndarray:
        """(N, 3, H, W) float32 beliefs: the observations where observed, else each member's average."""
        window = window or _full(self.spec)
        shape = (window[0].stop - window[0].start, window[1].stop - window[1].start)
        probs = np.empty((self.members, 3, *shape), dtype=np.float32)
        probs[:] = _UNKNOWN[None, :, None, None]
        sub = self._known_part(window)
        if sub is not None:
            local = _local(sub, window)
            probs[:, :, local[0], local[1]] = self._beliefs(sub)
        return probs

    def mean(self, window: Window | None = None) -> np.ndarray:
        """(3, H, W) average over members of their probability maps."""
        return self.member_probabilities(window).mean(axis=0)

    def variance(self, window: Window | None = None) -> np.ndarray:
        """(H, W) unbiased (ddof=1) variance across members of P(occupied)."""
        return self.mean_and_variance(window)[1]

    def mean_and_variance(self, window: Window | None = None) -> tuple[np.ndarray, np.ndarray]:
        if self.members < 2:
            raise ValueError(f"variance across members needs >= 2 members, this ensemble has {self.members}")
        beliefs = self.member_probabilities(window)
        return beliefs.mean(axis=0), beliefs[:, 1].var(axis=0, ddof=1)

    def _known_part(self, window: Window) -> Window | None:
        return self.touched.within(*window, self.observed.touched if self.observed is not None else None)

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
