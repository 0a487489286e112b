"""Unknown regions of the observed map and their areas: the unseen rest of a building (a room, a
corridor, the outside) against a pocket behind or under furniture, enclosed by observed floor.

Looking into a pocket from where the robot can stand shows nothing new, so the coverage rescue
prefers frontiers that open onto a region of at least `MIN_OPENING_M2`.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import UNKNOWN

MIN_OPENING_M2 = 4.0  # unknown at least this large: a room or a corridor, not a pocket


def unknown_regions(classes: np.ndarray, spec: GridSpec,
                    where: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(labels, area_m2): the 4-connected unknown regions of the labels `classes` (a pocket leaks
    through no corner), only over the cells of `where` when given (e.g. where the robot fits), and
    each label's area (label 0, every other cell, has area 0)."""
    unknown = classes == UNKNOWN
    labels, _ = ndimage.label(unknown if where is None else unknown & where)
    area = np.bincount(labels.ravel()) * spec.cell_area
    area[0] = 0.0
    return labels, area
