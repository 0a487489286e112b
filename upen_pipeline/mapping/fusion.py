"""Log-odds fusion of ground projections (observed map) and of ensemble predictions (member maps).

Representation: per cell, per class k, the log-odds l_k = log p_k - log p_max against the most
likely class, so max_k l_k = 0 and p = softmax(l). A new distribution q at weight w updates

    l <- clip(l + w * (log q - max log q) - max(...), -clamp, 0)

i.e. a tempered Bayes product (w < 1 discounts correlated evidence), and the clamp bounds the
confidence so a cell can still flip after enough contrary evidence. Only the global window an
observation touches is read and written: the one `grid.paste_window` finds for an egocentric grid,
or the one `DepthProjector.project_to_map` binned the points into (`ObservedMap.fuse_window`).

Observations (`ObservedMap`, clamp `mapping.logodds_clamp`) and predictions (`EnsembleMaps`, clamp
`predictor.prediction_clamp` < `logodds_clamp`) are stored separately. A member's belief is
softmax(l_obs + l_pred_i): a prediction shifts any class log-ratio by at most prediction_clamp, so
an observed class leading by more than that is never overturned; unobserved cells follow the
predictions, observed-but-unpredicted cells the observations. Cells with neither are (1, 0, 0).
"""

from __future__ import annotations

import numpy as np

from upen_pipeline.config import MappingConfig, PredictorConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.mapping.grid import crop, footprint_window, paste_window, window_spec

_EPS = np.float32(1e-6)  # floor on probabilities before the log (a softmax may underflow to 0)
_UNKNOWN = np.array([1.0, 0.0, 0.0], dtype=np.float32)
Window = tuple[slice, slice]


def _full(spec: GridSpec) -> Window:
    return slice(0, spec.shape[0]), slice(0, spec.shape[1])


class _TouchedBox:
    """Bounding box of every window written so far: outside it a map is still at its prior."""

    def __init__(self):
        self.box: tuple[int, int, int, int] | None = None  # r0, r1, c0, c1

    def add(self, rows: slice, cols: slice) -> None:
        if rows.stop <= rows.start or cols.stop <= cols.start:
            return
        new = (rows.start, rows.stop, cols.start, cols.stop)
        b = self.box or new
        self.box = (min(b[0], new[0]), max(b[1], new[1]), min(b[2], new[2]), max(b[3], new[3]))

    def within(self, rows: slice, cols: slice, other: _TouchedBox | None = None) -> Window | None:
        """The part of the window [rows, cols] inside this box (or the union with `other`), or None."""
        boxes = [b for b in (self.box, other.box if other else None) if b is not None]
        if not boxes:
            return None
        r0, r1 = max(rows.start, min(b[0] for b in boxes)), min(rows.stop, max(b[1] for b in boxes))
        c0, c1 = max(cols.start, min(b[2] for b in boxes)), min(cols.stop, max(b[3] for b in boxes))
        return (slice(r0, r1), slice(c0, c1)) if r0 < r1 and c0 < c1 else None


def _local(sub: Window, window: Window) -> Window:
    """`sub` (absolute slices inside `window`) in the coordinates of `window`."""
    return (
        slice(sub[0].start - window[0].start, sub[0].stop - window[0].start),
        slice(sub[1].start - window[1].start, sub[1].stop - window[1].start),
    )


def normalized_log(probs: np.ndarray, class_axis: int) -> np.ndarray:
    """log p - max log p along the class axis, float32, with p floored at 1e-6."""
    logp = np.log(np.maximum(np.asarray(probs, dtype=np.float32), _EPS))
    return logp - logp.max(axis=class_axis, keepdims=True)


def _fuse_inplace(
    logodds: np.ndarray, evidence: np.ndarray, weight: float, clamp: float, class_axis: int
) -> None:
    logodds += np.float32(weight) * evidence
    logodds -= logodds.max(axis=class_axis, keepdims=True)
    np.clip(logodds, -clamp, 0.0, out=logodds)


def _softmax(logits: np.ndarray, class_axis: int) -> np.ndarray:
    # Logits are sums of clamped log-odds in [-(clamp_obs + clamp_pred), 0]: exp cannot under/overflow.
    e = np.exp(logits)
    return e / e.sum(axis=class_axis, keepdims=True)


def _check_probs(probs, name: str, shape_tail: tuple[int, ...] | None = None) -> np.ndarray:
    probs = np.asarray(probs)
    if probs.ndim < 3 or probs.shape[-3] != 3:
        raise ValueError(f"{name} must have shape (..., 3, h, w), got {probs.shape}")
    if shape_tail is not None and probs.shape[-2:] != shape_tail:
        raise ValueError(f"{name} spatial shape {probs.shape[-2:]} does not match {shape_tail}")
    if not np.all(np.isfinite(probs)):
        raise ValueError(f"{name} contains NaN or inf")
    return probs


class ObservedMap:
    """Global map of ground-projected observations: per-class log-odds and the ever-observed mask.

    `logodds` (3, H, W) and `observed` (H, W) are readable; write them only through `update` /
    `fuse_window`, which also track the touched bounding box that queries restrict themselves to.
    """

    def __init__(self, global_spec: GridSpec, config: MappingConfig):
        self.spec, self.config = global_spec, config
        self.logodds = np.zeros((3, *global_spec.shape), dtype=np.float32)
        self.observed = np.zeros(global_spec.shape, dtype=bool)
        self.observed_cells = 0  # count of `observed`, kept by the one writer: no full-map count per step
        self.touched = _TouchedBox()

    @property
    def observed_m2(self) -> float:
        """Area (m^2) of the cells observed so far (what exploration coverage counts)."""
        return self.observed_cells * self.spec.cell_area

    def update(self, probs, observed, pose, order: int = 1) -> Window:
        """Fuse one egocentric projection (3, h, w) with its observed mask (h, w) taken at `pose`.

        A global cell is updated when at least half of its resampled support comes from observed
        ego cells; its distribution is the observed-only (normalised) resampling. Returns the window.
        Rotating an ego grid costs up to half a cell at obstacle edges: prefer `fuse_window` with
        `DepthProjector.project_to_map`, which bins the points in map cells directly.
        """
        probs, observed = self._check(probs, observed)
        mask = observed.astype(np.float32)
        stacked = np.concatenate([probs.astype(np.float32) * mask, mask[None]], axis=0)
        rows, cols, resampled, valid = paste_window(stacked, pose, self.spec, order)
        support = resampled[3]
        hit = valid & (support >= 0.5)
        if hit.any():
            self._fuse_cells(rows, cols, hit, resampled[:3, hit] / support[hit])
        return rows, cols

    def fuse_window(self, rows: slice, cols: slice, probs, observed) -> Window:
        """Fuse distributions (3, h, w) already on the map window [rows, cols]; only `observed` cells."""
        probs, observed = self._check(probs, observed)
        if observed.shape != (rows.stop - rows.start, cols.stop - cols.start):
            raise ValueError(f"window {rows}, {cols} does not match the probs shape {probs.shape}")
        H, W = self.spec.shape
        if rows.start < 0 or cols.start < 0 or rows.stop > H or cols.stop > W:
            raise ValueError(f"window {rows}, {cols} lies outside the map of shape {self.spec.shape}")
        if observed.any():
            self._fuse_cells(rows, cols, observed, probs[:, observed])
        return rows, cols

    def _check(self, probs, observed) -> tuple[np.ndarray, np.ndarray]:
        probs = _check_probs(probs, "probs")
        observed = np.asarray(observed, dtype=bool)
        if probs.ndim != 3 or observed.shape != probs.shape[1:]:
            raise ValueError(f"observed mask {observed.shape} must match probs (3, h, w) {probs.shape}")
        return probs, observed

    def _fuse_cells(self, rows: slice, cols: slice, hit: np.ndarray, q: np.ndarray) -> None:
        """Bayes-update the `hit` cells of window [rows, cols] with their distributions q (3, K)."""
        window = self.logodds[:, rows, cols]
        cells = window[:, hit]
        _fuse_inplace(
            cells, normalized_log(q, 0), self.config.observation_weight, self.config.logodds_clamp, 0
        )
        window[:, hit] = cells
        seen = self.observed[rows, cols]
        self.observed_cells += int(np.count_nonzero(hit & ~seen))
        seen |= hit
        self.touched.add(rows, cols)

    def probabilities(self, window: Window | None = None) -> np.ndarray:
        """(3, H, W) float32 class probabilities; exactly (1, 0, 0) where never observed."""
        window = window or _full(self.spec)
        probs = np.empty((3, window[0].stop - window[0].start, window[1].stop - window[1].start), np.float32)
        probs[:] = _UNKNOWN[:, None, None]
        sub = self.touched.within(*window)  # only cells ever written need the softmax
        if sub is not None:
            part = _softmax(self.logodds[:, sub[0], sub[1]], 0)
            part[:, ~self.observed[sub]] = _UNKNOWN[:, None]
            local = _local(sub, window)
            probs[:, local[0], local[1]] = part
        return probs

    def classes(self, window: Window | None = None) -> np.ndarray:
        """(H, W) uint8 labels: 0 where never observed, else the likelier of occupied (1) and free (2).

        An observed cell was hit by points, so "unknown" is no answer for it: its unknown share only
        says how little evidence there is (a far cell hit by one point ties unknown with free).
        """
        rows, cols = window or _full(self.spec)
        probs = self.probabilities(window)
        labels = np.where(probs[1] >= probs[2], 1, 2).astype(np.uint8)
        labels[~self.observed[rows, cols]] = 0
        return labels

    def egocentric(self, pose, crop_shape: tuple[int, int] | None = None, order: int = 1) -> np.ndarray:
        """Egocentric crop (3, h, w) of the probabilities at `pose` (the predictor input m'_t).

        Computes probabilities only on the window the crop reads; outside the map is (1, 0, 0).
        """
        shape = tuple(crop_shape or self.config.crop_shape)
        rows, cols = footprint_window(pose, shape, self.spec, pad=1)
        if rows.stop == rows.start or cols.stop == cols.start:
            return np.broadcast_to(_UNKNOWN[:, None, None], (3, *shape)).copy()
        return crop(
            self.probabilities((rows, cols)), window_spec(self.spec, rows, cols), pose, shape, order, _UNKNOWN
        )


class MemberMaps:
    """The reading side of per-member maps, shared by every fusion: beliefs, mean and variance.

    Subclasses hold `spec`, `members`, `observed`, `predicted`, `touched` and define `_beliefs(sub)`:
    the (N, 3, h, w) member beliefs on a window inside the known part.
    """

    def __init__(self, global_spec: GridSpec, config: PredictorConfig, members: int | None,
                 observed: ObservedMap | None):
        members = config.members if members is None else int(members)
        if members < 1:
            raise ValueError(f"members must be >= 1, got {members}")
        if observed is not None and observed.spec != global_spec:
            raise ValueError(f"observed map spec {observed.spec} differs from global_spec {global_spec}")
        self.spec, self.config, self.members, self.observed = global_spec, config, members, observed
        self.predicted = np.zeros(global_spec.shape, dtype=bool)
        self.touched = _TouchedBox()

    def _check_prediction(self, member_probs) -> np.ndarray:
        member_probs = _check_probs(member_probs, "member_probs")
        if member_probs.ndim != 4 or member_probs.shape[0] != self.members:
            raise ValueError(
                f"member_probs must have shape ({self.members}, 3, h, w), got {member_probs.shape}"
            )
        return member_probs

    def member_probabilities(self, window: Window | None = None) -> np.ndarray:
        """(N, 3, H, W) float32 member beliefs; (1, 0, 0) where neither observed nor predicted."""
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
        return self._mean_and_variance(window, with_variance=False)[0]

    def variance(self, window: Window | None = None) -> np.ndarray:
        """(H, W) unbiased (ddof=1) variance across members of P(occupied)."""
        return self.mean_and_variance(window)[1]

    def mean_and_variance(self, window: Window | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Both from one pass over the members (what a planner needs)."""
        if self.members < 2:
            raise ValueError(f"variance across members needs >= 2 members, this ensemble has {self.members}")
        return self._mean_and_variance(window, with_variance=True)

    def _mean_and_variance(self, window: Window | None, with_variance: bool):
        window = window or _full(self.spec)
        shape = (window[0].stop - window[0].start, window[1].stop - window[1].start)
        mean = np.empty((3, *shape), dtype=np.float32)
        mean[:] = _UNKNOWN[:, None, None]
        variance = np.zeros(shape, dtype=np.float32)  # all members agree outside the known part
        sub = self._known_part(window)
        if sub is not None:
            local = _local(sub, window)
            beliefs = self._beliefs(sub)
            mean[:, local[0], local[1]] = beliefs.mean(axis=0)
            if with_variance:
                variance[local] = beliefs[:, 1].var(axis=0, ddof=1)
        return mean, variance

    def _known_part(self, window: Window) -> Window | None:
        return self.touched.within(*window, self.observed.touched if self.observed is not None else None)


class EnsembleMaps(MemberMaps):
    """Per-member global maps of the ensemble's predictions, fused in log-odds; mean and variance.

    Parameters
    ----------
    global_spec : the global map grid (same frame as the poses given to `update`).
    config : prediction_weight, prediction_clamp (and members when `members` is None).
    members : ensemble size N.
    observed : the ObservedMap whose log-odds are added to every member's belief (None: predictions only).
    """

    def __init__(
        self,
        global_spec: GridSpec,
        config: PredictorConfig,
        members: int | None = None,
        observed: ObservedMap | None = None,
    ):
        super().__init__(global_spec, config, members, observed)
        if observed is not None and config.prediction_clamp >= observed.config.logodds_clamp:
            raise ValueError(
                f"prediction_clamp ({config.prediction_clamp}) must be < mapping.logodds_clamp "
                f"({observed.config.logodds_clamp}) so observations dominate predictions"
            )
        self.logodds = np.zeros((self.members, 3, *global_spec.shape), dtype=np.float32)

    def update(self, member_probs, pose, order: int = 1, weight: float = 1.0) -> Window:
        """Fuse the members' egocentric predictions (N, 3, h, w) made at `pose`; returns the window.

        `weight`: how many predictions this one stands for (re-anchoring replays one for several)."""
        member_probs = self._check_prediction(member_probs)
        n, _, h, w = member_probs.shape
        # Evidence only matters up to a per-cell constant (the fuse renormalises by the max), so two
        # log-ratios against class 0 carry all of it: a third fewer channels to resample. Logs are
        # taken on the small patch, then resampled (linear, so the ratios stay exact).
        logp = np.log(np.maximum(np.asarray(member_probs, dtype=np.float32), _EPS))
        ratios = (logp[:, 1:] - logp[:, :1]).reshape(n * 2, h, w)
        rows, cols, resampled, valid = paste_window(ratios, pose, self.spec, order)
        if valid.any():
            window = self.logodds[:, :, rows, cols]  # a view: fused in place
            # Cells outside the footprint get 0 evidence; renormalising normalised log-odds is a no-op.
            w = self.config.prediction_weight * weight
            window[:, 1:] += np.float32(w) * resampled.reshape(n, 2, *valid.shape)
            window -= window.max(axis=1, keepdims=True)
            np.clip(window, -self.config.prediction_clamp, 0.0, out=window)
            self.predicted[rows, cols] |= valid
            self.touched.add(rows, cols)
        return rows, cols

    def _beliefs(self, sub: Window) -> np.ndarray:
        rows, cols = sub
        logits = self.logodds[:, :, rows, cols]
        known = self.predicted[rows, cols]
        if self.observed is not None:
            logits = logits + self.observed.logodds[None, :, rows, cols]
            known = known | self.observed.observed[rows, cols]
        probs = _softmax(logits, 1)
        probs[:, :, ~known] = _UNKNOWN[None, :, None]
        return probs
