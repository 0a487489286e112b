"""How far the robot's forward moves land beside the line they were aimed along.

A noisy base lands each forward move some centimetres left or right of its heading (the LoCoBot's
actuation at the paper's multiplier: 2 cm to the right on average, 8 cm RMS), so a path that keeps the
controller's usual comfort margin from a wall grazes it every few moves, and a robot touching a wall
bumps on about every other turn as well (a turn shifts it too). The controller widens the room its
paths keep by what it measures here: the RMS of the sideways part of its own forward moves, as the
pose estimate saw them. With exact actuation that is 0 and nothing changes.
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.geometry import between

ROUND_OFF_M = 1e-3  # smaller offsets are the pose's round-off (GPS observations are float32), not drift


class LateralDrift:
    """Running RMS of the sideways offset (m) of the forward moves that moved (the controller leaves
    out blocked moves and corrections of the estimate that jump farther than a move goes)."""

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self.moves, self._sum_sq = 0, 0.0

    def add(self, before, after) -> None:
        """A forward move from pose `before` to pose `after` (x, y, yaw): its offset to the left of
        `before`'s heading counts, whichever side."""
        sideways = float(between(np.asarray(before, dtype=float), np.asarray(after, dtype=float))[1])
        if abs(sideways) < ROUND_OFF_M:
            sideways = 0.0
        self.moves += 1
        self._sum_sq += sideways * sideways

    @property
    def rms(self) -> float:
        return float(np.sqrt(self._sum_sq / self.moves)) if self.moves else 0.0
