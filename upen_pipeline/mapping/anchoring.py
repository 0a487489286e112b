"""Re-anchoring the maps on a corrected trajectory (the noisy-pose setting with `slam`).

Every step's observation is fused at the pose the front end estimated at that moment. A loop
closure later moves those poses, and the map would keep the old, wrong placement of everything seen
before it. `MapAnchors` keeps what is needed to redo the fusion: each step's depth frame (millimetre
uint16, zlib-compressed: ~25 KB a frame) and, at keyframes, the ensemble's egocentric prediction
(float16, pooled 2x: ~150 KB), each with the pose it was fused at. When the corrected trajectory has
moved any stored pose by more than the tolerance, `replay` rebuilds the observed map frame by frame
(the same projection and fusion as live, so an unmoved trajectory rebuilds the same map) and the
prediction maps from the keyframe predictions, each weighted by the live predictions it stands for.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from upen_pipeline.geometry import wrap_angle


@dataclass(frozen=True)
class _Frame:
    step: int
    depth: bytes  # zlib of uint16 millimetres
    shape: tuple[int, int]


@dataclass(frozen=True)
class _Prediction:
    step: int
    probs: np.ndarray  # (N, 3, h/2, w/2) float16, 2x2 mean-pooled
    stands_for: int  # live predictions (this one included) since the previous stored one


def _pool2(x: np.ndarray) -> np.ndarray:
    n, c, h, w = x.shape
    return x.reshape(n, c, h // 2, 2, w // 2, 2).mean(axis=(3, 5))


class MapAnchors:
    """The per-step record that lets the maps be rebuilt at corrected poses.

    Parameters
    ----------
    tolerance_m, tolerance_rad : a stored pose must move more than this for `needs_replay`.
    """

    def __init__(self, tolerance_m: float = 0.05, tolerance_rad: float = np.deg2rad(1.0)):
        if tolerance_m <= 0 or tolerance_rad <= 0:
            raise ValueError(f"re-anchoring tolerances must be > 0, got {tolerance_m} m, {tolerance_rad} rad")
        self.tolerance_m, self.tolerance_rad = float(tolerance_m), float(tolerance_rad)
        self.frames: list[_Frame] = []
        self.fused_at: list[np.ndarray] = []  # per frame: the pose it was last fused at
        self.predictions: list[_Prediction] = []
        self._since_stored = 0
        self.replays = 0

    def __len__(self) -> int:
        return len(self.frames)

    def nbytes(self) -> int:
        return sum(len(f.depth) for f in self.frames) + sum(p.probs.nbytes for p in self.predictions)

    def add_frame(self, step: int, depth: np.ndarray, pose) -> np.ndarray:
        """Store the frame fused at `pose`; returns the depth as stored, which the caller must fuse
        (millimetres, as a real depth sensor delivers them) so that a replay rebuilds exactly."""
        d = np.asarray(depth, dtype=np.float32)
        mm = np.clip(np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0.0), 0, 65535).astype("<u2")
        self.frames.append(_Frame(int(step), zlib.compress(mm.tobytes(), 1), d.shape))
        self.fused_at.append(np.asarray(pose, dtype=float).copy())
        return mm.astype(np.float32) / 1000.0

    def add_prediction(self, step: int, member_probs: np.ndarray, keep: bool) -> None:
        """Count a live prediction; store it when `keep` (a keyframe), standing for those since the last."""
        self._since_stored += 1
        probs = np.asarray(member_probs)
        if keep and probs.shape[-2] % 2 == 0 and probs.shape[-1] % 2 == 0:
            pooled = _pool2(probs).astype(np.float16)
            self.predictions.append(_Prediction(int(step), pooled, self._since_stored))
            self._since_stored = 0

    def depth(self, frame: _Frame) -> np.ndarray:
        mm = np.frombuffer(zlib.decompress(frame.depth), dtype="<u2").reshape(frame.shape)
        return mm.astype(np.float32) / 1000.0  # the same arithmetic as add_frame's return

    def deviation(self, trajectory: np.ndarray) -> tuple[float, float]:
        """Largest (distance m, angle rad) between a stored frame's fused pose and its corrected pose."""
        if not self.frames:
            return 0.0, 0.0
        old = np.array(self.fused_at)
        new = np.asarray(trajectory)[[f.step for f in self.frames]]
        return (float(np.hypot(*(new[:, :2] - old[:, :2]).T).max()),
                float(np.abs(wrap_angle(new[:, 2] - old[:, 2])).max()))

    def needs_replay(self, trajectory: np.ndarray) -> bool:
        dist, angle = self.deviation(trajectory)
        return dist > self.tolerance_m or angle > self.tolerance_rad

    def replay(self, trajectory: np.ndarray, fuse_frame: Callable, fuse_prediction: Callable | None) -> None:
        """Re-fuse everything at `trajectory[step]`, in the original order.

        fuse_frame(depth, pose) and fuse_prediction(member_probs, pose, weight_factor) write into maps
        the caller has just reset.
        """
        for i, frame in enumerate(self.frames):
            pose = np.asarray(trajectory[frame.step], dtype=float)
            fuse_frame(self.depth(frame), pose)
            self.fused_at[i] = pose.copy()
        if fuse_prediction is not None:
            for p in self.predictions:
                probs = p.probs.astype(np.float32).repeat(2, axis=2).repeat(2, axis=3)
                fuse_prediction(probs, np.asarray(trajectory[p.step], dtype=float), p.stands_for)
        self.replays += 1
