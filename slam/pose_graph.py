"""Incremental SE(2) pose graph on GTSAM iSAM2: odometry, ICP and loop-closure factors.

Factors are queued by the `add_*` methods and folded in by `update()` (one iSAM2 update per step);
the query methods flush pending factors first, so the graph can never be read stale.
Covariances are GTSAM's: 3x3 in the pose's BODY frame, tangent order (x, y, theta).
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from slam import se2

_ROBUST_KERNELS = {
    "huber": gtsam.noiseModel.mEstimator.Huber,
    "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
}


def _pose2(v: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(v[0]), float(v[1]), float(v[2]))


def _array(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


def _check_matrix(m, name: str, positive_definite: bool = True) -> np.ndarray:
    m = np.asarray(m, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: expected a finite 3x3 matrix, got shape {m.shape}")
    m = 0.5 * (m + m.T)
    if positive_definite and np.linalg.eigvalsh(m)[0] <= 0:
        raise ValueError(f"{name}: matrix is not positive definite (eigenvalues {np.linalg.eigvalsh(m)})")
    return m


class PoseGraph:
    """iSAM2 graph over poses X(0..N-1) with a prior on X(0).

    Parameters
    ----------
    initial_pose : (3,) world pose of X(0).
    prior_sigmas : sigmas (x, y, theta) of the prior on X(0).
    robust_kernel : "huber" or "cauchy", used for ICP and loop-closure factors.
    robust_threshold : kernel parameter in whitened units (sigmas).
    """

    def __init__(
        self,
        initial_pose=(0.0, 0.0, 0.0),
        prior_sigmas=(1e-3, 1e-3, 1e-4),
        robust_kernel: str = "huber",
        robust_threshold: float = 1.345,
        relinearize_threshold: float = 0.01,
        relinearize_skip: int = 1,
    ) -> None:
        if robust_kernel not in _ROBUST_KERNELS:
            raise ValueError(
                f"robust_kernel: expected one of {sorted(_ROBUST_KERNELS)}, got {robust_kernel!r}"
            )
        self._kernel = _ROBUST_KERNELS[robust_kernel].Create(robust_threshold)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_threshold)
        params.relinearizeSkip = relinearize_skip
        self._isam = gtsam.ISAM2(params)
        self._graph = gtsam.NonlinearFactorGraph()
        self._values = gtsam.Values()
        first = se2.as_pose(initial_pose, "initial_pose")
        self._size = 1
        self._pending: dict[int, np.ndarray] = {0: first}  # initial guesses not yet in iSAM2
        prior = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(prior_sigmas, dtype=float))
        self._graph.add(gtsam.PriorFactorPose2(X(0), _pose2(first), prior))
        self._values.insert(X(0), _pose2(first))
        self.num_factors = {"odometry": 0, "icp": 0, "loop_closure": 0}
        self.update()

    def __len__(self) -> int:
        return self._size

    def _check_index(self, k: int, name: str = "k") -> int:
        if not 0 <= k < self._size:
            raise ValueError(f"{name}: pose index {k} outside the graph's poses 0..{self._size - 1}")
        return int(k)

    def _current(self, k: int) -> np.ndarray:
        if k in self._pending:
            return self._pending[k]
        return _array(self._isam.calculateEstimatePose2(X(k)))

    def _robust(self, information: np.ndarray) -> gtsam.noiseModel.Base:
        return gtsam.noiseModel.Robust.Create(
            self._kernel, gtsam.noiseModel.Gaussian.Information(information)
        )

    def add_odometry(self, k: int, delta, covariance, initial_guess=None) -> None:
        """Add pose k (must be the next index) with a Gaussian between-factor from pose k-1.

        `initial_guess` (world pose) defaults to pose k-1 ⊕ delta. Pass the scan-matched pose when there
        is one: iSAM2 relinearises once per update, so a robust ICP factor whose residual starts many
        sigmas out (biased odometry) would be down-weighted and only partly applied.
        """
        if k != self._size:
            raise ValueError(f"k: odometry must add the next pose {self._size}, got {k}")
        delta = se2.as_pose(delta, "delta")
        covariance = _check_matrix(covariance, "covariance")
        noise = gtsam.noiseModel.Gaussian.Covariance(covariance)
        self._graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), _pose2(delta), noise))
        if initial_guess is None:
            guess = se2.compose(self._current(k - 1), delta)
        else:
            guess = se2.as_pose(initial_guess, "initial_guess")
        self._values.insert(X(k), _pose2(guess))
        self._pending[k] = guess
        self._size += 1
        self.num_factors["odometry"] += 1

    def add_icp(self, i: int, j: int, delta, information) -> None:
        """Robust between-factor: pose j measured in the frame of pose i by scan matching."""
        self._add_between(i, j, delta, information, "icp")

    def add_loop_closure(self, i: int, j: int, delta, information) -> None:
        """Robust between-factor closing a loop from an old pose i to pose j."""
        self._add_between(i, j, delta, information, "loop_closure")

    def _add_between(self, i: int, j: int, delta, information, kind: str) -> None:
        i, j = self._check_index(i, "i"), self._check_index(j, "j")
        if i == j:
            raise ValueError(f"i, j: a between-factor needs two different poses, got {i} and {j}")
        delta = se2.as_pose(delta, "delta")
        information = _check_matrix(information, "information")
        self._graph.add(gtsam.BetweenFactorPose2(X(i), X(j), _pose2(delta), self._robust(information)))
        self.num_factors[kind] += 1

    def update(self, extra_iterations: int = 0) -> None:
        """Fold the queued factors into iSAM2.

        `extra_iterations` relinearise further (after loop closures).
        """
        self._isam.update(self._graph, self._values)
        for _ in range(extra_iterations):
            self._isam.update()
        self._graph = gtsam.NonlinearFactorGraph()
        self._values = gtsam.Values()
        self._pending = {}

    def _flush(self) -> None:
        if self._graph.size() or self._values.size():
            self.update()

    def estimate(self, k: int) -> np.ndarray:
        """Current estimate (x, y, yaw) of pose k."""
        self._flush()
        return self._current(self._check_index(k))

    def trajectory(self) -> np.ndarray:
        """(N, 3) current estimates of all poses."""
        return self.estimates(range(self._size))

    def estimates(self, indices) -> np.ndarray:
        """(len(indices), 3) current estimates of the given poses (one back-substitution for all)."""
        self._flush()
        est = self._isam.calculateEstimate()
        return np.array([_array(est.atPose2(X(self._check_index(k)))) for k in indices]).reshape(-1, 3)

    def covariance(self, k: int) -> np.ndarray:
        """3x3 marginal covariance of pose k (body frame, x-y-theta)."""
        self._flush()
        return np.asarray(self._isam.marginalCovariance(X(self._check_index(k))))

    def relative_covariance(self, i: int, j: int) -> np.ndarray:
        """Covariance of between(pose i, pose j) in the frame of pose j, from the joint marginal."""
        self._flush()
        i, j = self._check_index(i, "i"), self._check_index(j, "j")
        joint = self._isam.jointMarginalCovariance([X(i), X(j)])
        s_ii, s_jj, s_ij = joint.at(X(i), X(i)), joint.at(X(j), X(j)), joint.at(X(i), X(j))
        A = se2.adjoint(se2.inverse(se2.between(self._current(i), self._current(j))))
        cov = s_jj + A @ s_ii @ A.T - A @ s_ij - s_ij.T @ A.T
        return 0.5 * (cov + cov.T)
