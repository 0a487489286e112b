"""Depth frame -> robot-frame point cloud, and planar ICP between two clouds with an SE(2) information matrix.

The clouds live in the ROBOT frame (x forward, y left, z up, floor at z = 0), so the 3-D ICP transform
is directly the robot motion; its planar part (dx, dy, yaw) is the SE(2) `between` measurement.
The information matrix comes from point-to-plane Jacobians: Open3D's own
``get_information_matrix_from_point_clouds`` is point-to-point, whose translation block is N*I for
any scene, so it cannot see that a flat wall leaves the motion along the wall unconstrained.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from scipy.stats import chi2

from slam import se2
from slam.threads import single_threaded

_REG = o3d.pipelines.registration

# Camera axes (x right, y down, z forward) expressed in robot axes (x forward, y left, z up).
_R_ROBOT_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# Rows/cols of the 6-D tangent (rx, ry, rz, tx, ty, tz) that make the SE(2) tangent (x, y, theta).
_SE2_OF_SE3 = [3, 4, 2]
_OUT_OF_PLANE = [0, 1, 5]  # roll, pitch, z


@dataclass(frozen=True)
class IcpConfig:
    """Parameters of one registration (distances in metres, angles in radians)."""

    method: str = "generalized"  # or "point_to_plane" (faster, but slides off degenerate scenes)
    # Correspondence gates, run coarse to fine; the first must exceed the initial guess's error. One
    # 0.2 m stage was as accurate as (0.3, 0.15) on odometry 3 cm / 1 deg off, at ~25 % less time.
    max_correspondence_distances: tuple[float, ...] = (0.2,)
    max_iterations: int = 20
    relative_change: float = 1e-6  # stop when fitness and rmse change by less than this (relative)
    min_points: int = 150
    min_fitness: float = 0.45  # turning brings new surfaces into view, so overlap can be low
    # The information is scaled by 1 / sigma^2, sigma = max(rms residual, rmse_floor). "point_to_plane"
    # takes the rms distance along the normals (what the information models); "inlier_rmse" Open3D's
    # Euclidean rmse, which voxel sampling inflates to several cm and so drowns accurate close-range ICP.
    residual_sigma: str = "point_to_plane"
    rmse_floor: float = 0.005
    # Degenerate when an eigenvalue of the (x, y, lever_arm * theta) information is below
    # degeneracy_threshold * the largest: a flat wall leaves one direction unconstrained.
    degeneracy_threshold: float = 0.005
    lever_arm: float = 1.0  # metres per radian when comparing rotational with translational information
    # The robot drives on a flat floor: a weak prior on (roll, pitch, z) keeps the 6x6 invertible
    # when no horizontal surface is seen.
    planar_prior_sigmas: tuple[float, float, float] = (np.deg2rad(1.0), np.deg2rad(1.0), 0.02)
    # Odometry consistency: Mahalanobis^2 of (icp ⊖ init) w.r.t. (odometry cov + diag(gate_min_sigmas^2))
    # must stay below the chi-square quantile for the constrained directions.
    gate_probability: float = 0.999
    gate_min_sigmas: tuple[float, float, float] = (0.02, 0.02, np.deg2rad(1.0))
    vague_sigma: float = 10.0  # sigma given to unconstrained directions of a partial measurement

    def __post_init__(self) -> None:
        if self.method not in ("point_to_plane", "generalized"):
            raise ValueError(
                f"IcpConfig.method: expected 'point_to_plane' or 'generalized', got {self.method!r}"
            )
        if not self.max_correspondence_distances or min(self.max_correspondence_distances) <= 0:
            raise ValueError(
                "IcpConfig.max_correspondence_distances: need positive values, "
                f"got {self.max_correspondence_distances}"
            )
        if self.residual_sigma not in ("point_to_plane", "inlier_rmse"):
            raise ValueError(
                "IcpConfig.residual_sigma: expected 'point_to_plane' or 'inlier_rmse', "
                f"got {self.residual_sigma!r}"
            )
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"IcpConfig.gate_probability: must be in (0, 1), got {self.gate_probability}")


@dataclass
class IcpResult:
    """Outcome of `register`. `delta` is source (frame k+1) relative to target (frame k).

    `ok` means a full SE(2) measurement. `partial` means the scene is degenerate but the constrained
    directions passed every check: `delta` then keeps the initial guess along the unconstrained
    directions and `information` gives them `vague_sigma`.
    """

    delta: np.ndarray  # (3,) dx, dy, dyaw
    information: np.ndarray  # (3, 3) in (x, y, theta), GTSAM right-perturbation convention
    fitness: float
    inlier_rmse: float
    num_correspondences: int
    ok: bool
    reason: str  # "ok" or why the registration is not trusted
    eigenvalue_ratios: np.ndarray = field(default_factory=lambda: np.zeros(3))  # ascending, / largest
    weakest_direction: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (x, y, lever_arm*theta)
    mahalanobis2: float = float("nan")  # squared distance to the initial guess (constrained directions)
    partial: bool = False

    @property
    def covariance(self) -> np.ndarray:
        return np.linalg.inv(self.information)


def camera_intrinsic(
    K: np.ndarray, width: int, height: int, stride: int = 1
) -> o3d.camera.PinholeCameraIntrinsic:
    """Open3D intrinsics of the image subsampled as depth[s//2::s, s//2::s].

    Rays go through pixel centres (u + 0.5) while Open3D unprojects at u, hence the half-pixel shift:
    strided pixel j is original pixel s*j + s//2, so (j - cx') / fx' = (s*j + s//2 + 0.5 - cx) / fx.
    """
    offset = stride // 2
    return o3d.camera.PinholeCameraIntrinsic(
        width,
        height,
        K[0, 0] / stride,
        K[1, 1] / stride,
        (K[0, 2] - offset - 0.5) / stride,
        (K[1, 2] - offset - 0.5) / stride,
    )


def robot_from_camera(camera_height: float) -> np.ndarray:
    """4x4 transform taking camera-frame points to the robot frame."""
    T = np.eye(4)
    T[:3, :3] = _R_ROBOT_CAM
    T[2, 3] = camera_height
    return T


def depth_to_cloud(
    depth: np.ndarray,
    K: np.ndarray,
    camera_height: float,
    min_depth: float = 0.2,
    max_depth: float = 10.0,
    voxel: float = 0.1,
    floor_height: float | None = 0.05,
    normal_radius_factor: float = 2.5,
    normal_max_nn: int = 10,
    stride: int = 1,
    refine_below: int = 400,
    max_points: int = 3000,
) -> o3d.geometry.PointCloud:
    """Unproject a z-depth image (metres, 0 / non-finite = invalid) to a robot-frame cloud with normals.

    Points below `floor_height` are dropped (None keeps them): the floor says nothing about (x, y, yaw).
    `stride` > 1 subsamples pixels before unprojection (cheaper; the voxel grid is coarser anyway).
    A cloud with fewer than `refine_below` points (a wall right in front) is re-sampled at voxel / 2, / 4;
    one with more than `max_points` (noisy depth thickens surfaces) at a coarser voxel, to bound the cost.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an (H, W) image, got shape {depth.shape}")
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f"K: expected a 3x3 intrinsics matrix, got shape {K.shape}")
    if voxel <= 0 or stride < 1:
        raise ValueError(f"voxel, stride: need voxel > 0 and stride >= 1, got {voxel}, {stride}")
    offset = stride // 2
    d = np.asarray(depth[offset::stride, offset::stride], dtype=np.float32)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d >= min_depth) & (d <= max_depth)
        if floor_height is not None:
            # No pitch: a pixel's height is camera_height - d * (v + 0.5 - cy) / fy (image rows point down).
            rows = np.arange(offset, depth.shape[0], stride)[: d.shape[0]]
            down = ((rows + 0.5 - K[1, 2]) / K[1, 1]).astype(np.float32)
            valid &= camera_height - d * down[:, None] >= floor_height
    d = np.where(valid, d, np.float32(0.0))
    h, w = d.shape
    cam_from_robot = np.linalg.inv(robot_from_camera(camera_height))
    dense = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(d),
        camera_intrinsic(K, w, h, stride),
        cam_from_robot,
        depth_scale=1.0,
        depth_trunc=max_depth,
    )
    cloud = dense.voxel_down_sample(voxel)
    for _ in range(2):  # down to voxel / 4 when a close wall fills the view
        if not 0 < len(cloud.points) < refine_below:
            break
        voxel = voxel / 2
        cloud = dense.voxel_down_sample(voxel)
    if len(cloud.points) > max_points:  # surfaces: points ~ 1 / voxel^2
        voxel = voxel * 1.05 * np.sqrt(len(cloud.points) / max_points)
        cloud = dense.voxel_down_sample(voxel)
    if len(cloud.points) >= 3:
        # Normal signs do not matter: point-to-plane, GICP and the information use n n^T only.
        cloud.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius_factor * voxel, max_nn=normal_max_nn)
        )
    return cloud


def _se3_adjoint(T: np.ndarray) -> np.ndarray:
    """6x6 adjoint of a 4x4 transform in (rot, trans) tangent order."""
    R, t = T[:3, :3], T[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[3:, :3] = tx @ R
    Ad[3:, 3:] = R
    return Ad


def point_to_plane_information(
    target_points: np.ndarray, target_normals: np.ndarray, T: np.ndarray
) -> np.ndarray:
    """Unit-noise 6x6 information (rot, trans), right perturbation of T, from point-to-plane residuals.

    Residual n.(T p - q) with left perturbation exp(xi) T has Jacobian [q x n, n]; the adjoint moves it
    to the right (body) perturbation that GTSAM's BetweenFactor uses.
    """
    J = np.hstack([np.cross(target_points, target_normals), target_normals])
    info_left = J.T @ J
    Ad = _se3_adjoint(T)
    return Ad.T @ info_left @ Ad


def planar_information(info6: np.ndarray, prior_sigmas: tuple[float, float, float]) -> np.ndarray:
    """Marginal (x, y, theta) information of a 6x6 (rot, trans) one plus a prior on (roll, pitch, z)."""
    info = info6.copy()
    info[_OUT_OF_PLANE, _OUT_OF_PLANE] += 1.0 / np.square(prior_sigmas)
    # A vague prior (100 m / 100 rad) in the plane keeps an unconstrained direction finite, not singular.
    info[_SE2_OF_SE3, _SE2_OF_SE3] += 1e-4
    cov6 = np.linalg.inv(info)
    cov3 = cov6[np.ix_(_SE2_OF_SE3, _SE2_OF_SE3)]
    info3 = np.linalg.inv(cov3)
    return 0.5 * (info3 + info3.T)


@dataclass(frozen=True)
class Conditioning:
    """Eigen-analysis of an (x, y, theta) information matrix with theta scaled by a lever arm."""

    ratios: np.ndarray  # ascending eigenvalues / largest
    vectors: np.ndarray  # columns: unit eigenvectors in (x, y, lever_arm * theta)
    eigenvalues: np.ndarray
    lever_arm: float

    def constrained(self, threshold: float) -> np.ndarray:
        return self.ratios >= threshold

    def describe_weakest(self) -> str:
        v = self.vectors[:, 0]
        if abs(v[2]) > np.hypot(v[0], v[1]):
            return "rotation"
        return f"translation along ({v[0]:+.2f}, {v[1]:+.2f}) in the robot frame"


def conditioning(info3: np.ndarray, lever_arm: float = 1.0) -> Conditioning:
    """Eigen-decompose S^-1 info S^-1 with S = diag(1, 1, lever_arm), so all directions are in metres."""
    s_inv = np.diag([1.0, 1.0, 1.0 / lever_arm])
    eigenvalues, vectors = np.linalg.eigh(s_inv @ info3 @ s_inv)
    eigenvalues = np.maximum(eigenvalues, 0.0)
    return Conditioning(eigenvalues / max(eigenvalues[-1], 1e-300), vectors, eigenvalues, lever_arm)


def _degeneracy_reason(cond: Conditioning, threshold: float) -> str:
    if cond.ratios[0] >= threshold:
        return ""
    return f"degenerate {cond.describe_weakest()} (eigenvalue ratio {cond.ratios[0]:.2g} < {threshold})"


@dataclass(frozen=True)
class _Fit:
    """Overlap statistics of a registration: correspondences (source idx, target idx), fitness, rmse."""

    corr: np.ndarray
    fitness: float
    rmse: float

    @property
    def n(self) -> int:
        return len(self.corr)

    @staticmethod
    def of(result) -> _Fit:
        return _Fit(np.asarray(result.correspondence_set), float(result.fitness), float(result.inlier_rmse))


def _evaluate(source, target, delta: np.ndarray, config: IcpConfig) -> _Fit:
    d = config.max_correspondence_distances[-1]
    return _Fit.of(_REG.evaluate_registration(source, target, d, se2.to_matrix3d(delta)))


def _planar_information_at(source, target, T: np.ndarray, fit: _Fit, config: IcpConfig) -> np.ndarray:
    """(x, y, theta) information of the correspondences of `fit` at transform T, scaled by 1 / sigma^2."""
    if fit.n == 0:
        return np.eye(3) * 1e-9
    q = np.asarray(target.points)[fit.corr[:, 1]]
    n = np.asarray(target.normals)[fit.corr[:, 1]]
    info6 = point_to_plane_information(q, n, T)
    if config.residual_sigma == "inlier_rmse":
        rmse = fit.rmse
    else:  # the residuals the information models: distances along the target normals
        p = np.asarray(source.points)[fit.corr[:, 0]] @ T[:3, :3].T + T[:3, 3]
        rmse = float(np.sqrt(np.mean(np.sum(n * (p - q), axis=1) ** 2)))
    sigma = max(rmse, config.rmse_floor)
    return planar_information(info6 / sigma**2, config.planar_prior_sigmas)


def _estimation(method: str):
    if method == "generalized":
        return _REG.TransformationEstimationForGeneralizedICP()
    return _REG.TransformationEstimationPointToPlane()


def _failed(init_delta: np.ndarray, reason: str, fitness=0.0, rmse=0.0, n=0) -> IcpResult:
    return IcpResult(init_delta.copy(), np.eye(3) * 1e-9, fitness, rmse, n, False, reason)


def _run_icp(source, target, init_delta: np.ndarray, config: IcpConfig):
    T = se2.to_matrix3d(init_delta)
    estimation = _estimation(config.method)
    criteria = _REG.ICPConvergenceCriteria(
        relative_fitness=config.relative_change,
        relative_rmse=config.relative_change,
        max_iteration=config.max_iterations,
    )
    icp = _REG.registration_generalized_icp if config.method == "generalized" else _REG.registration_icp
    result = None
    for distance in config.max_correspondence_distances:
        result = icp(source, target, distance, T, estimation, criteria)
        T = np.asarray(result.transformation)
    return T, result


def register(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    init_delta: np.ndarray,
    config: IcpConfig = IcpConfig(),
    odometry_covariance: np.ndarray | None = None,
) -> IcpResult:
    """Align `source` (frame k+1) to `target` (frame k) starting from the planar guess `init_delta`.

    `odometry_covariance` (3x3, x-y-theta) widens the consistency gate around `init_delta`.
    Returns the SE(2) measurement with its information and whether it can be trusted (`ok`, `reason`).
    Open3D runs it on one thread: the same inputs give bit-identical results (`slam.threads`).
    """
    with single_threaded():
        return _register(source, target, init_delta, config, odometry_covariance)


def _register(source, target, init_delta, config: IcpConfig, odometry_covariance) -> IcpResult:
    init_delta = se2.as_pose(init_delta, "init_delta")
    ns, nt = len(source.points), len(target.points)
    if min(ns, nt) < config.min_points:
        return _failed(init_delta, f"too few points (source {ns}, target {nt} < {config.min_points})")
    if not target.has_normals():
        raise ValueError("target: point cloud has no normals (build it with depth_to_cloud)")

    T, result = _run_icp(source, target, init_delta, config)
    if not np.all(np.isfinite(T)):
        return _failed(init_delta, "ICP diverged (non-finite transform)")
    delta = se2.from_matrix(T)
    fit = _Fit.of(result)
    # If ICP slid off the overlap, judge the scene's conditioning where it started.
    at = fit if fit.n >= config.min_points else _evaluate(source, target, init_delta, config)
    info3 = _planar_information_at(
        source, target, T if at is fit else se2.to_matrix3d(init_delta), at, config
    )
    cond = conditioning(info3, config.lever_arm)
    keep = cond.constrained(config.degeneracy_threshold)
    scale = np.array([1.0, 1.0, config.lever_arm])
    degenerate = _degeneracy_reason(cond, config.degeneracy_threshold)

    # Residual w.r.t. the initial guess in the constrained directions (metres).
    V = cond.vectors[:, keep]
    err_kept = V.T @ (se2.between(init_delta, delta) * scale)
    if degenerate:
        # ICP is free to slide along unconstrained directions: keep the initial guess there and judge
        # the overlap at that remapped pose (a slide off the overlap would otherwise fail on fitness).
        delta = se2.compose(init_delta, (V @ err_kept) / scale)
        fit = _evaluate(source, target, delta, config)
        eig = np.where(keep, cond.eigenvalues, 1.0 / config.vague_sigma**2)
        info3 = scale[:, None] * (cond.vectors @ np.diag(eig) @ cond.vectors.T) * scale[None, :]

    gate_cov = np.diag(np.square(config.gate_min_sigmas))
    if odometry_covariance is not None:
        gate_cov = gate_cov + np.asarray(odometry_covariance, dtype=float)
    gate_kept = V.T @ (scale[:, None] * gate_cov * scale[None, :]) @ V
    maha2 = float(err_kept @ np.linalg.solve(gate_kept, err_kept))
    gate = float(chi2.ppf(config.gate_probability, df=int(keep.sum())))

    problems = [degenerate] if degenerate else []
    if fit.n < config.min_points:
        problems.append(f"too few correspondences ({fit.n} < {config.min_points})")
    elif fit.fitness < config.min_fitness:
        problems.append(f"low fitness {fit.fitness:.2f} < {config.min_fitness}")
    elif maha2 > gate:
        problems.append(f"disagrees with the initial guess (Mahalanobis^2 {maha2:.1f} > {gate:.1f})")
    usable = len(problems) == (1 if degenerate else 0)  # nothing wrong beyond the degeneracy itself
    return IcpResult(
        delta=delta,
        information=0.5 * (info3 + info3.T),
        fitness=fit.fitness,
        inlier_rmse=fit.rmse,
        num_correspondences=fit.n,
        ok=usable and not degenerate,
        reason="; ".join(problems) or "ok",
        eigenvalue_ratios=cond.ratios,
        weakest_direction=cond.vectors[:, 0],
        mahalanobis2=maha2,
        partial=usable and bool(degenerate),
    )
