"""Bump marks: squares of the map where forward moves were blocked, each for a limited time.

What blocked the robot may have been a map error that later observations correct, so a mark expires
`lifetime` steps after it was made. The per-step field reads only the window it needs.
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.geometry import GridSpec


class BumpMarks:
    def __init__(self, spec: GridSpec, radius_m: float, lifetime: int):
        self.spec, self.lifetime = spec, lifetime
        self.half = max(1, int(np.ceil(radius_m / spec.resolution)))  # cells either side of the centre
        self._marks: list[tuple[int, slice, slice]] = []  # (step made, rows, cols)

    def clear(self) -> None:
        self._marks = []

    def mark(self, xy, step: int) -> None:
        """A square of half-width `radius_m` around world point `xy`, made at `step`."""
        rc, r = self.spec.world_to_cell(np.asarray(xy, dtype=float)), self.half
        rows = slice(max(rc[0] - r, 0), min(rc[0] + r + 1, self.spec.shape[0]))
        cols = slice(max(rc[1] - r, 0), min(rc[1] + r + 1, self.spec.shape[1]))
        self._marks.append((step, rows, cols))

    def mask(self, step: int, rows: slice | None = None, cols: slice | None = None) -> np.ndarray:
        """(h, w) bool: the marks alive at `step` in the window `rows`, `cols` (default the whole map)."""
        rows = slice(0, self.spec.shape[0]) if rows is None else rows
        cols = slice(0, self.spec.shape[1]) if cols is None else cols
        self._marks = [m for m in self._marks if step - m[0] < self.lifetime]
        out = np.zeros((rows.stop - rows.start, cols.stop - cols.start), dtype=bool)
        for _, r, c in self._marks:
            r0, r1 = max(r.start, rows.start) - rows.start, min(r.stop, rows.stop) - rows.start
            c0, c1 = max(c.start, cols.start) - cols.start, min(c.stop, cols.stop) - cols.start
            if r1 > r0 and c1 > c0:
                out[r0:r1, c0:c1] = True
        return out
