"""Coverage rescue: when exploring reveals little for a while, go to the observed map's frontiers.

The predicted maps can hide floor: members that agree a wing is outside the building give it no
variance and no frontier, and it blocks planning, so neither UPEN nor FBE on the fused map is drawn
there, while the robot keeps moving (no progress stall) and seeing specks of the rooms it knows.
The rescue watches the observed area alone: when it grew by less than `min_area_m2` over `window`
steps, every replan goes to the nearest frontier of the observed map (which no prediction can hide)
from which the robot can drive into a large unknown region, until the observed area has grown by
`area_m2`; then the method's own policy decides again.
Plans it makes are recorded as `rescue: frontier`.

When no such frontier can be reached under the usual margin, the rescue looks again at once with the
tight one (`policies/tight_passage.py`): a stalled explorer is most often shut out of a wing by a gap
a few centimetres wider than the robot, which the usual inflation closes (on a floor cut from a scan,
UPEN and FBE covered 29 % of one floor, with 34 m^2 behind such gaps, and 99.9 / 91.8 % with it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.frontier import FrontierPolicy
from upen_pipeline.policies.progress import ProgressConfig, ProgressMonitor
from upen_pipeline.policies.tight_passage import TightPassage
from upen_pipeline.policies.unknown_regions import MIN_OPENING_M2, unknown_regions

CROSS = ((1, 0), (-1, 0), (0, 1), (0, -1))


class OpeningFrontiers(FrontierPolicy):
    """Frontier cells of the observed map from which the robot can drive into an unknown region of at
    least `MIN_OPENING_M2`, and no others: with none under the usual margin the rescue searches with
    the tight one, and with none there either it ends (the method's policy decides). A stalled
    explorer is surrounded by frontiers it cannot resolve: unknown pockets behind and under
    furniture, enclosed by observed floor, which the nearest-first search would visit one after
    another; a doorway opens onto the unknown rest of the building.

    The region is measured where the robot fits (unknown cells farther than the robot's margin from
    every observed obstacle), and the frontier cell must be such a place too. Counted over every
    unknown cell, a gap between the fragments of a ragged wall joined a frontier to the whole unseen
    wing behind the wall: on a floor cut from a scan the rescue sent the robot to four such gaps
    beside it, one after another, while the doorway into that wing was 5 m away (a stall of 357
    steps with 47 m^2 left).

    Frontiers given up stay given up for the rest of the rescue, and for the rescues after it until
    the observed map has grown by a rescue's `area_m2` (`CoverageRescue`): when only those are left,
    the rescue ends. Forgetting them, as FBE does, sent the robot back to the only opening frontier
    there was, in a strip narrower than itself, for 90 more steps."""

    forgets_unreachable = False

    def _worth_visiting(self, clusters: list[np.ndarray], classes: np.ndarray, traversable: np.ndarray,
                        spec: GridSpec) -> list[np.ndarray]:
        labels, area = unknown_regions(classes, spec, where=traversable)
        wide_region = area >= MIN_OPENING_M2
        shape = np.array(classes.shape) - 1
        opening = []
        for cells in clusters:
            opens = np.zeros(len(cells), dtype=bool)
            for step in CROSS:
                beside = np.clip(cells + step, 0, shape)
                opens |= wide_region[labels[beside[:, 0], beside[:, 1]]]
            opens &= traversable[cells[:, 0], cells[:, 1]]
            if opens.any():
                opening.append(cells[opens])
        return opening


@dataclass(frozen=True)
class RescueConfig:
    window: int  # steps; 0: never rescue
    min_area_m2: float  # observed-area growth over `window` below which the rescue starts
    area_m2: float  # growth since the start that ends it

    @classmethod
    def from_policy(cls, policy) -> RescueConfig:
        """The rescue `PolicyConfig` `policy` configures (its `rescue_*` fields)."""
        return cls(policy.rescue_window, policy.rescue_min_area_m2, policy.rescue_area_m2)


class CoverageRescue:
    """Call `update` once per step; `active` says whether replans belong to `policy` now."""

    def __init__(self, config: RescueConfig, clearance_m: float, tight_m: float):
        self.config = config
        # A progress monitor that counts new map only: moving about a known place is no progress here.
        self.monitor = ProgressMonitor(ProgressConfig(config.window, np.inf, config.min_area_m2,
                                                      max_bumps=config.window + 1))
        # On the observed map. A rescue is already the last resort: the tight search comes at the
        # first miss, not after TIGHT_AFTER.
        self.policy = TightPassage(OpeningFrontiers(clearance_m), OpeningFrontiers(tight_m), tight_m, after=1)
        self.reset()

    def reset(self) -> None:
        self.monitor.reset()
        self.policy.reset()
        self.until_m2: float | None = None  # the observed area that ends the current rescue
        self.rescues = 0
        self._started_m2 = self._last_m2 = 0.0
        self._revealed_m2 = 0.0  # new map seen during the rescues that have ended
        self._forgot_at_m2 = -np.inf  # the observed area when the given-up frontiers were last forgotten

    @property
    def revealed_m2(self) -> float:
        """The observed area the rescues of this episode added (is the rescue finding anything?)."""
        running = self._last_m2 - self._started_m2 if self.active else 0.0
        return self._revealed_m2 + max(running, 0.0)

    @property
    def active(self) -> bool:
        return self.until_m2 is not None

    def update(self, covered_m2: float) -> bool:
        """Record this step's observed area (m^2); True when a rescue starts at this step."""
        self._last_m2 = float(covered_m2)
        if self.active and covered_m2 >= self.until_m2:
            self.stop()
        if not self.monitor.update(np.zeros(2), covered_m2, False):
            return False
        if self.active:  # a whole window of rescue revealed nothing either: hand back
            self.stop()
            return False
        self.until_m2 = covered_m2 + self.config.area_m2
        self._started_m2 = float(covered_m2)
        self.rescues += 1
        # Frontiers given up stay given up until the map has grown by what ends a rescue: on a clean
        # imported floor the second rescue, 1.3 m^2 of new map after the first, went back to the same
        # four frontiers the first had given up, for 100 steps.
        if covered_m2 - self._forgot_at_m2 >= self.config.area_m2:
            self.policy.reset()
            self._forgot_at_m2 = float(covered_m2)
        return True

    def stop(self) -> None:
        """End the rescue (also when no frontier is left to rescue with): the method's policy decides."""
        if self.active:
            self._revealed_m2 += max(self._last_m2 - self._started_m2, 0.0)
        self.until_m2 = None
