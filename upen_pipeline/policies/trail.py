"""Where the robot has driven: the one way the agent knows for sure that it fits.

The map inflates every obstacle by the robot's radius plus half a cell (a face may lie that much
nearer than its cell's centre). A gap the robot squeezed through with less to spare than that half
cell can be open on the map when the robot plans through it and closed once more of its sides is in
the map: on `test:17` the robot passed between a round bin and a wall into a corner, and there no
planner grew a path out for the last 800 steps of the episode, and the controller's turns and probes
found no gap. The way in is still open: every forward move swept a disk the same way back, so turning
round at each place the robot stood and driving to the one before retraces it exactly (with a
noise-free actuation).
"""

from __future__ import annotations

import numpy as np


class Trail:
    """The places (x, y) the robot's centre stood at, in the order it drove them (turns add none)."""

    def __init__(self):
        self.places: list[np.ndarray] = []

    def clear(self) -> None:
        self.places = []

    def add(self, xy) -> None:
        """The robot stands at `xy` (m) after a move."""
        self.places.append(np.asarray(xy, dtype=float)[:2].copy())

    def way_back(self, distance_m: float, loop_m: float = 0.1) -> list[np.ndarray]:
        """The places to drive back to, nearest first, until one lies `distance_m` (straight line) from
        the last place or the trail ends. Loops are cut out: back at a place already on the way (within
        `loop_m`), the way goes on from there, so a trail of back-and-forth leads away all the same."""
        if not self.places:
            return []
        here, out = self.places[-1], []
        for place in self.places[-2::-1]:
            if np.hypot(*(place - here)) < loop_m:
                out = []  # back where the retrace starts
                continue
            near = [i for i, p in enumerate(out) if np.hypot(*(p - place)) < loop_m]
            out = out[:near[0]] if near else out
            out.append(place.copy())
            if np.hypot(*(place - here)) >= distance_m:
                break
        return out
