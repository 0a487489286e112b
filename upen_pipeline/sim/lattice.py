"""The layout lattice of procedural scenes: integer ticks of `TICK` (5 cm) and rectangles on it.

Room, wall, door and furniture coordinates are whole ticks, so box faces fall on cell edges of a
5 cm ground-truth grid and door widths are exact there. Conversions to metres round to 6 decimals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TICK = 0.05  # layout lattice (m)


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle [x0, x1) x [y0, y1) in ticks."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def w(self) -> int:
        return self.x1 - self.x0

    @property
    def h(self) -> int:
        return self.y1 - self.y0

    @property
    def area(self) -> int:
        return self.w * self.h

    def overlaps(self, other: Rect, gap: int = 0) -> bool:
        return (
            self.x0 < other.x1 + gap
            and other.x0 < self.x1 + gap
            and self.y0 < other.y1 + gap
            and other.y0 < self.y1 + gap
        )

    def inside(self, other: Rect) -> bool:
        return self.x0 >= other.x0 and self.y0 >= other.y0 and self.x1 <= other.x1 and self.y1 <= other.y1


def ticks(metres: float) -> int:
    return round(metres / TICK)


def tick_range(lo_m: float, hi_m: float) -> tuple[int, int]:
    """Integer ticks inside [lo_m, hi_m] (inclusive)."""
    lo, hi = int(np.ceil(lo_m / TICK - 1e-9)), int(np.floor(hi_m / TICK + 1e-9))
    return lo, max(lo, hi)


def uniform_ticks(rng: np.random.Generator, lo_m: float, hi_m: float) -> int:
    """A whole number of ticks drawn uniformly from those inside [lo_m, hi_m]."""
    lo, hi = tick_range(lo_m, hi_m)
    return int(rng.integers(lo, hi + 1))


def metres(n_ticks: int) -> float:
    """Ticks -> metres, rounded so that e.g. 408 ticks is 20.4 and not 20.400000000000002."""
    return round(n_ticks * TICK, 6)


def rect_metres(rect: Rect) -> list[float]:
    """[x0, y0, x1, y1] in metres."""
    return [metres(rect.x0), metres(rect.y0), metres(rect.x1), metres(rect.y1)]


def box_metres(rect: Rect, z0: float, z1: float) -> list[float]:
    """The box [x0, y0, z0, x1, y1, z1] (metres) standing on `rect` from height z0 to z1."""
    return [metres(rect.x0), metres(rect.y0), z0, metres(rect.x1), metres(rect.y1), z1]
