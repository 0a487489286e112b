"""The agent's maps, built one way for everyone: live episodes, training data and the benchmark.

Each depth frame is ground-projected straight into map cells (no resampling of a rotated egocentric
grid) and fused into the observed map; cells the observations call occupied, and those where rays
found no floor, are kept as the blocked mask the controller and the planners honour. With an
ensemble, each prediction of the egocentric crop is fused into the members' maps. With a pose
estimate that revises its past (`record=True`), every frame and keyframe prediction is kept so the
maps can be rebuilt at corrected poses.
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.config import Config
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import OCCUPIED
from upen_pipeline.mapping.anchoring import MapAnchors
from upen_pipeline.mapping.floor_gaps import FloorGaps
from upen_pipeline.mapping.fusion import EnsembleMaps, ObservedMap
from upen_pipeline.mapping.member_average import AveragedEnsembleMaps
from upen_pipeline.mapping.projection import DepthProjector
from upen_pipeline.mapping.view import MapView, Window


class Mapper:
    """Observed map, ensemble maps, blocked cells and the re-anchoring record of one episode.

    Parameters
    ----------
    config : the pipeline configuration (mapping, predictor, slam sections).
    ensemble : the occupancy predictor (an `Ensemble`), or None for observations only.
    record : keep frames and keyframe predictions for `reanchor` (a pose graph revises the past).
    spec : the map grid; default `mapping.global_shape` cells centred on the origin (the agent's start);
        `auto` without a scene is the paper's 768 x 768 (the episode runner sizes it to the building).
    """

    def __init__(self, config: Config, ensemble=None, record: bool = False, spec: GridSpec | None = None):
        self.config, self.ensemble, self.record = config, ensemble, record
        m = config.mapping
        self.spec = spec or GridSpec.centered(m.shape_for(None), m.resolution)
        self.projector = DepthProjector(config.sensor, m)
        self.reset()

    def reset(self) -> None:
        self._new_maps()
        s = self.config.slam
        self.anchors = None
        if self.record:
            self.anchors = MapAnchors(s.reanchor_distance, np.deg2rad(s.reanchor_angle_deg))

    def _new_maps(self) -> None:
        self.observed = ObservedMap(self.spec, self.config.mapping)
        self.maps = None
        if self.ensemble is not None:
            maps = AveragedEnsembleMaps if self.config.predictor.fusion == "average" else EnsembleMaps
            self.maps = maps(
                self.spec, self.config.predictor, members=self.ensemble.members, observed=self.observed
            )
        self.occupied = np.zeros(self.spec.shape, dtype=bool)
        self.floor_gaps = FloorGaps(self.spec, self.config.sensor, self.config.mapping)

    # -- writing -------------------------------------------------------------------------------
    def integrate(self, step: int, depth: np.ndarray, pose) -> None:
        """Fuse the depth frame (H, W) seen at map-frame `pose`."""
        if self.anchors is not None:
            depth = self.anchors.add_frame(step, depth, pose)
        self._fuse_frame(depth, pose)

    def _fuse_frame(self, depth: np.ndarray, pose) -> None:
        seen = self.projector.project_to_map(depth, pose, self.spec)
        if seen.observed.any():
            rows, cols = self.observed.fuse_window(seen.rows, seen.cols, seen.probs, seen.observed)
            self.occupied[rows, cols] = self.observed.classes((rows, cols)) == OCCUPIED
        gaps = self.floor_gaps.add(depth, pose)
        if gaps is not None:  # no floor: as blocked as an obstacle (observed cells keep their class)
            self.occupied[gaps] |= self.floorless(gaps)

    def predict(self, step: int, pose, keyframe: bool = False) -> np.ndarray:
        """Run the ensemble on the egocentric crop at `pose` and fuse its (N, 3, h, w) prediction."""
        prediction = self.ensemble.predict(self.observed.egocentric(pose))
        self.maps.update(prediction, pose)
        if self.anchors is not None:
            self.anchors.add_prediction(step, prediction, keep=keyframe)
        return prediction

    def reanchor(self, trajectory: np.ndarray) -> bool:
        """Rebuild the maps with everything at its corrected pose when `trajectory` moved a stored
        pose by more than the tolerance; returns whether it did."""
        if self.anchors is None or not self.anchors.needs_replay(trajectory):
            return False
        self.rebuild(trajectory)
        return True

    def rebuild(self, trajectory: np.ndarray) -> None:
        """Fuse every stored frame and keyframe prediction again, at its pose in `trajectory`."""
        self._new_maps()
        fuse_prediction = None
        if self.maps is not None:

            def fuse_prediction(probs, pose, stands_for):
                self.maps.update(probs, pose, weight=stands_for)

        self.anchors.replay(trajectory, self._fuse_frame, fuse_prediction)

    # -- reading -------------------------------------------------------------------------------
    def floorless(self, window: Window) -> np.ndarray:
        """(h, w) bool: unobserved cells where rays found no floor (`floor_gaps.py`)."""
        return self.floor_gaps.floorless(window, self.observed.observed[window])

    @property
    def floorless_m2(self) -> float:
        """Area (m^2) of the map where rays found no floor (the outside seen through gaps in walls)."""
        everywhere = (slice(0, self.spec.shape[0]), slice(0, self.spec.shape[1]))
        return float(self.floorless(everywhere).sum() * self.spec.cell_area)

    def belief_classes(self) -> np.ndarray:
        """(H, W) labels of the agent's map: the ensemble mean where it predicts, else the observations."""
        observed = self.observed.classes()
        if self.maps is None:
            return observed
        # Observed cells keep their observed label: predictions only fill in what was not seen.
        predicted = self.maps.mean().argmax(axis=0).astype(np.uint8)
        return np.where(self.observed.observed, observed, predicted)

    def view(self, window: Window) -> MapView:
        return MapView(self, window)

    def planning_window(self, pose, goal=None) -> Window:
        """The box of every cell the agent knows (observed or predicted), its own cell and the goal's,
        plus `planner.window_margin`: outside it the map is uniform unknown, so planners gain nothing
        from sampling there, and every map query, inflation and search shrinks to the box."""
        boxes = [self.observed.touched.box, self.maps.touched.box if self.maps is not None else None]
        margin = round(self.config.planner.window_margin / self.spec.resolution)
        return self._box_around(pose, boxes, [goal] if goal is not None else [], margin)

    def observed_window(self, pose, margin: int = 12) -> Window:
        """The bounding box of every observed cell and the agent (plus a margin)."""
        return self._box_around(pose, [self.observed.touched.box], [], margin)

    def _box_around(self, pose, boxes, points_xy, margin: int) -> Window:
        """The cell box holding the (r0, r1, c0, c1) `boxes` (None: empty), the agent and `points_xy`
        (clipped to the map), grown by `margin` cells and clipped to the map. The touched boxes are
        exactly the bounding boxes of the cells written, so no scan of the map is needed."""
        cells = [self.spec.world_to_cell(np.asarray(pose)[:2])]
        cells += [np.clip(self.spec.world_to_cell(xy), 0, np.array(self.spec.shape) - 1) for xy in points_xy]
        lo, hi = np.min(cells, axis=0), np.max(cells, axis=0) + 1
        for box in boxes:
            if box is not None:
                lo, hi = np.minimum(lo, [box[0], box[2]]), np.maximum(hi, [box[1], box[3]])
        lo, hi = np.maximum(lo - margin, 0), np.minimum(hi + margin, self.spec.shape)
        return slice(int(lo[0]), int(hi[0])), slice(int(lo[1]), int(hi[1]))
