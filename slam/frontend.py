"""Per-step noisy-pose front end: odometry reading + depth frame -> corrected SE(2) pose.

Each step adds an odometry factor, registers the new cloud against the last usable frame (initialised
from odometry) and adds an ICP factor when the registration is trusted. Every ~0.5 m / 15 deg a
keyframe is stored; when the estimate comes back near an old keyframe, a scan-to-keyframe ICP that
agrees with the graph's own relative uncertainty closes the loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from slam import se2
from slam.icp import IcpConfig, IcpResult, depth_to_cloud, register
from slam.pose_graph import PoseGraph

# Per-step odometry error RMS (sqrt(mean^2 + std^2), so the bias is counted as noise) of the Active
# Neural SLAM mixtures UPEN uses (x m, y m, yaw rad), floored at 1 mm / 0.05 deg.
ANS_ODOMETRY_SIGMAS: dict[str, tuple[float, float, float]] = {
    "MOVE_FORWARD": (0.0031, 0.0025, np.deg2rad(0.05)),
    "TURN_LEFT": (0.0025, 0.0196, np.deg2rad(0.215)),
    "TURN_RIGHT": (0.0025, 0.0194, np.deg2rad(0.084)),
    "STOP": (0.001, 0.001, np.deg2rad(0.05)),
}
# Habitat's integer action ids.
_ACTION_IDS = {0: "STOP", 1: "MOVE_FORWARD", 2: "TURN_LEFT", 3: "TURN_RIGHT"}


@dataclass(frozen=True)
class FrontendConfig:
    """Front-end parameters (metres, radians)."""

    camera_height: float = 1.25
    min_depth: float = 0.1
    max_depth: float = 6.0  # farther points are sparse, and noisy on real sensors
    voxel: float = 0.1
    max_points: int = 3000  # per cloud; bounds the time when noisy depth thickens surfaces
    floor_height: float | None = 0.05  # drop points below this (None keeps the floor)
    depth_stride: int = 1
    icp: IcpConfig = field(default_factory=IcpConfig)
    # Added to the ICP covariance: scan-matching errors are correlated, residual-scaled information is not.
    icp_sigma_floor: tuple[float, float, float] = (0.002, 0.002, np.deg2rad(0.05))
    # Loop closures span many steps: a wrong one hurts more than a weak one helps, so floor them higher.
    loop_sigma_floor: tuple[float, float, float] = (0.01, 0.01, np.deg2rad(0.3))
    # In a degenerate view (facing a wall) still use ICP along the directions it constrains.
    use_partial_icp: bool = True
    # What each new frame is registered to: the previous usable frame, or the latest keyframe (drift
    # then accumulates once per keyframe, every ~0.5 m / 15 deg, instead of once per step).
    register_to: str = "keyframe"
    odometry_sigmas: dict[str, tuple[float, float, float]] = field(
        default_factory=lambda: dict(ANS_ODOMETRY_SIGMAS)
    )
    default_odometry_sigmas: tuple[float, float, float] = (0.01, 0.01, np.deg2rad(0.5))  # action=None
    robust_kernel: str = "huber"
    robust_threshold: float = 1.345
    keyframe_distance: float = 0.5
    keyframe_angle: float = np.deg2rad(15.0)
    loop_radius: float = 1.0
    loop_max_angle: float = np.deg2rad(30.0)  # heading difference that still leaves overlap (90 deg HFOV)
    loop_exclude_recent: int = 8  # the most recent keyframes are not loop candidates
    loop_cooldown: int = 10  # steps after a full loop closure before the next attempt (each costs ~3 ICPs)
    loop_icp: IcpConfig = field(
        default_factory=lambda: IcpConfig(
            max_correspondence_distances=(0.5, 0.25, 0.1),
            min_fitness=0.75,
            degeneracy_threshold=0.01,
            gate_min_sigmas=(0.05, 0.05, np.deg2rad(2.0)),
        )
    )

    def __post_init__(self) -> None:
        if self.register_to not in ("frame", "keyframe"):
            raise ValueError(f"FrontendConfig.register_to: 'frame' or 'keyframe', got {self.register_to!r}")
        if self.voxel <= 0 or self.max_depth <= self.min_depth:
            raise ValueError(
                "FrontendConfig: need voxel > 0 and max_depth > min_depth, "
                f"got {self.voxel}, {self.min_depth}-{self.max_depth}"
            )
        for name, sig in {**self.odometry_sigmas, "default": self.default_odometry_sigmas}.items():
            if len(sig) != 3 or min(sig) <= 0:
                raise ValueError(
                    f"FrontendConfig.odometry_sigmas[{name!r}]: need 3 positive sigmas, got {sig}"
                )


@dataclass
class SlamEstimate:
    """Result of one front-end step. Covariance is GTSAM's marginal: body frame, (x, y, theta)."""

    pose: np.ndarray
    covariance: np.ndarray
    icp_ok: bool
    loop_closed: bool
    timings: dict[str, float]  # ms per stage: cloud, icp, graph, loop, total
    index: int = 0  # step number (0 = reset pose)
    icp_reason: str = ""
    icp_partial: bool = False  # degenerate view, ICP used only along its constrained directions
    icp_fitness: float = 0.0
    keyframe: bool = False
    # Left transform that moved the previous pose's estimate during this step (pose_new = correction ⊕
    # pose_old); apply it to world-frame maps to re-anchor them. Near identity unless a loop closed.
    correction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    correction_m: float = 0.0
    correction_rad: float = 0.0


@dataclass
class _Frame:
    index: int
    cloud: o3d.geometry.PointCloud


class SlamFrontend:
    """Odometry + ICP + loop closures on an iSAM2 pose graph.

    Parameters
    ----------
    K : 3x3 camera intrinsics of the depth frames.
    config : front-end parameters.
    """

    def __init__(self, K: np.ndarray, config: FrontendConfig | None = None) -> None:
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(
                f"K: expected finite 3x3 intrinsics with positive focal lengths, got {K.tolist()}"
            )
        self.K = K
        self.config = config or FrontendConfig()
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self, initial_pose=(0.0, 0.0, 0.0), depth: np.ndarray | None = None) -> SlamEstimate:
        """Start a new trajectory at `initial_pose`, optionally with the depth frame seen there."""
        c = self.config
        self.graph = PoseGraph(
            initial_pose, robust_kernel=c.robust_kernel, robust_threshold=c.robust_threshold
        )
        self._k = 0
        self._reference: _Frame | None = None  # last frame with a usable cloud
        self._keyframes: list[_Frame] = []
        self._last_loop_step = -(10**9)
        timings = {}
        if depth is not None:
            cloud = self._cloud(depth, timings)
            if len(cloud.points) >= c.icp.min_points:
                self._reference = _Frame(0, cloud)
            self._maybe_keyframe(_Frame(0, cloud))
        return SlamEstimate(self.graph.estimate(0), self.graph.covariance(0), False, False, timings, index=0)

    def step(self, odometry_delta, depth: np.ndarray, action=None) -> SlamEstimate:
        """Advance one step.

        odometry_delta : (dx, dy, dyaw) reading since the previous step, in that pose's agent frame.
        depth : (H, W) z-depth in metres seen at the new pose; 0 / NaN / inf pixels are invalid.
        action : the action that produced the motion (name, Enum, habitat id or None); picks the odometry
            covariance.
        """
        t_start = time.perf_counter()
        delta = se2.as_pose(odometry_delta, "odometry_delta")
        odo_cov = self.odometry_covariance(action)
        timings: dict[str, float] = {}
        cloud = self._cloud(depth, timings)

        k = self._k + 1
        prev_before = self.graph.estimate(k - 1)
        t0 = time.perf_counter()
        result = self._register_to_reference(k, cloud, delta, odo_cov)
        use_icp = result.ok or (result.partial and self.config.use_partial_icp)
        timings["icp"] = _ms(t0)

        t0 = time.perf_counter()
        if use_icp:
            # Start pose k at the scan-matched pose (see PoseGraph.add_odometry).
            guess = se2.compose(self.graph.estimate(self._reference.index), result.delta)
            self.graph.add_odometry(k, delta, odo_cov, initial_guess=guess)
            info = self._floored_information(result, self.config.icp_sigma_floor)
            self.graph.add_icp(self._reference.index, k, result.delta, info)
        else:
            self.graph.add_odometry(k, delta, odo_cov)

        self.graph.update()
        self._k = k
        timings["graph"] = _ms(t0)
        by_frame = self.config.register_to == "frame" or self._reference is None
        if by_frame and len(cloud.points) >= self.config.icp.min_points:
            self._reference = _Frame(k, cloud)

        t0 = time.perf_counter()
        is_keyframe = self._maybe_keyframe(_Frame(k, cloud))
        if is_keyframe and self.config.register_to == "keyframe":
            self._reference = self._keyframes[-1]
        loop_closed = is_keyframe and self._try_loop_closure(k, cloud)
        timings["loop"] = _ms(t0)

        pose = self.graph.estimate(k)
        correction = se2.compose(self.graph.estimate(k - 1), se2.inverse(prev_before))
        moved = self.graph.estimate(k - 1) - prev_before
        timings["total"] = _ms(t_start)
        return SlamEstimate(
            pose=pose,
            covariance=self.graph.covariance(k),
            icp_ok=result.ok,
            loop_closed=loop_closed,
            timings=timings,
            index=k,
            icp_reason=result.reason,
            icp_partial=use_icp and not result.ok,
            icp_fitness=result.fitness,
            keyframe=is_keyframe,
            correction=correction,
            correction_m=float(np.hypot(moved[0], moved[1])),
            correction_rad=float(abs(se2.wrap(moved[2]))),
        )

    def keyframes(self) -> list[tuple[int, np.ndarray]]:
        """(step index, corrected pose) of every keyframe."""
        return [(f.index, self.graph.estimate(f.index)) for f in self._keyframes]

    def trajectory(self) -> np.ndarray:
        """(N, 3) corrected poses of all steps so far (index 0 = reset pose)."""
        return self.graph.trajectory()

    def odometry_covariance(self, action=None) -> np.ndarray:
        """Diagonal odometry covariance for an action name, Enum, habitat id (0-3) or None."""
        c = self.config
        if action is None:
            return np.diag(np.square(c.default_odometry_sigmas))
        name = getattr(action, "name", action)
        if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
            name = _ACTION_IDS.get(int(name), name)
        key = str(name).upper()
        if key not in c.odometry_sigmas:
            raise ValueError(
                f"action: unknown action {action!r}; expected one of {sorted(c.odometry_sigmas)} or None"
            )
        return np.diag(np.square(c.odometry_sigmas[key]))

    # ------------------------------------------------------------------ stages
    def _cloud(self, depth: np.ndarray, timings: dict[str, float]) -> o3d.geometry.PointCloud:
        t0 = time.perf_counter()
        depth = np.asarray(depth)
        if depth.ndim != 2:
            raise ValueError(f"depth: expected an (H, W) image in metres, got shape {depth.shape}")
        h, w = depth.shape
        if not (0 < self.K[0, 2] < w and 0 < self.K[1, 2] < h):
            raise ValueError(
                f"depth: shape {depth.shape} does not match K (principal point {self.K[:2, 2].tolist()})"
            )
        c = self.config
        cloud = depth_to_cloud(
            depth,
            self.K,
            c.camera_height,
            c.min_depth,
            c.max_depth,
            c.voxel,
            c.floor_height,
            stride=c.depth_stride,
            max_points=c.max_points,
        )
        timings["cloud"] = _ms(t0)
        return cloud

    def _register_to_reference(self, k, cloud, delta, odo_cov) -> IcpResult:
        """ICP of frame k against the last usable frame, initialised from the odometry chain."""
        ref = self._reference
        if ref is None:
            return IcpResult(
                delta, np.eye(3) * 1e-9, 0.0, 0.0, 0, False, "no reference frame with valid depth"
            )
        steps = k - ref.index
        # Odometry since the reference: the graph's estimate of k-1 then this step's reading.
        init = se2.compose(se2.between(self.graph.estimate(ref.index), self.graph.estimate(k - 1)), delta)
        return register(cloud, ref.cloud, init, self.config.icp, odometry_covariance=steps * odo_cov)

    @staticmethod
    def _floored_information(result: IcpResult, sigma_floor) -> np.ndarray:
        info = np.linalg.inv(result.covariance + np.diag(np.square(sigma_floor)))
        return 0.5 * (info + info.T)

    def _maybe_keyframe(self, frame: _Frame) -> bool:
        """Keep frames with enough points every keyframe_distance / keyframe_angle of travel."""
        if len(frame.cloud.points) < self.config.loop_icp.min_points:
            return False
        if self._keyframes:
            d = se2.between(self.graph.estimate(self._keyframes[-1].index), self.graph.estimate(frame.index))
            if (
                np.hypot(d[0], d[1]) < self.config.keyframe_distance
                and abs(d[2]) < self.config.keyframe_angle
            ):
                return False
        self._keyframes.append(frame)
        return True

    def _try_loop_closure(self, k: int, cloud: o3d.geometry.PointCloud) -> bool:
        """Match the new keyframe against the nearest old keyframe; add a factor when consistent."""
        c = self.config
        candidates = self._keyframes[: max(0, len(self._keyframes) - 1 - c.loop_exclude_recent)]
        if not candidates or k - self._last_loop_step < c.loop_cooldown:
            return False
        pose = self.graph.estimate(k)
        poses = self.graph.estimates([f.index for f in candidates])
        dist = np.hypot(poses[:, 0] - pose[0], poses[:, 1] - pose[1])
        near = (dist <= c.loop_radius) & (np.abs(se2.wrap(poses[:, 2] - pose[2])) <= c.loop_max_angle)
        if not near.any():
            return False
        best_i = int(np.argmin(np.where(near, dist, np.inf)))
        best = candidates[best_i]
        init = se2.between(poses[best_i], pose)
        rel_cov = self.graph.relative_covariance(best.index, k)
        result = register(cloud, best.cloud, init, c.loop_icp, odometry_covariance=rel_cov)
        if not (result.ok or (result.partial and c.use_partial_icp)):
            return False
        info = self._floored_information(result, c.loop_sigma_floor)
        self.graph.add_loop_closure(best.index, k, result.delta, info)
        self.graph.update(extra_iterations=2)
        if result.ok:  # a partial closure leaves directions uncorrected: keep looking
            self._last_loop_step = k
        return True


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
