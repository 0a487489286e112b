"""Motion noise models: what the odometry reports (ANS mixtures) and what the wheels do (PyRobot LoCoBot).

Both return agent-frame deltas (dx forward, dy left, dyaw CCW) in metres / radians and draw only from
the `np.random.Generator` they own, so a seed fixes every sample. Actions are the integer codes of
`robot.Action` (1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT; anything else, STOP included, is noise-free).
Depth noise lives with the renderer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import ndtr, ndtri

ANS_GMM_PATH = Path(__file__).resolve().parent / "data" / "ans_odometry_noise_gmm.json"
_ACTION_MODEL = {1: "fwd", 2: "left", 3: "right"}


def _generator(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


@dataclass(frozen=True)
class GaussianMixture:
    """A full-covariance Gaussian mixture over agent-frame errors (x m, y m, yaw rad)."""

    weights: np.ndarray  # (K,)
    means: np.ndarray  # (K, 3)
    covariances: np.ndarray  # (K, 3, 3)

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        component = rng.choice(len(self.weights), size=size, p=self.weights)
        chol = np.linalg.cholesky(self.covariances)
        z = rng.standard_normal((size, 3))
        return self.means[component] + np.einsum("nij,nj->ni", chol[component], z)


def load_ans_mixtures(path: str | Path = ANS_GMM_PATH) -> dict[str, GaussianMixture]:
    """The ANS odometry mixtures per model ('fwd', 'left', 'right'), heading converted to radians."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"odometry noise file '{path}' does not exist")
    data = json.loads(path.read_text())
    to_si = np.diag([1.0, 1.0, np.pi / 180.0])  # the file's heading column is in degrees
    mixtures = {}
    for name in _ACTION_MODEL.values():
        if name not in data:
            raise ValueError(f"odometry noise file '{path}' has no '{name}' model")
        m = data[name]
        weights = np.asarray(m["weights"], dtype=float)
        mixtures[name] = GaussianMixture(
            weights=weights / weights.sum(),
            means=np.asarray(m["means"], dtype=float) @ to_si,
            covariances=to_si @ np.asarray(m["covariances"], dtype=float) @ to_si,
        )
    return mixtures


class OdometryNoise:
    """Active Neural SLAM odometry (sensor) noise: an agent-frame error added to each step's motion.

    One error is drawn from the mixture of the action that was commanded (as ANS and UPEN do, also when
    the move was blocked), scaled by `noise_level`.
    """

    def __init__(self, noise_level: float = 1.0, seed=None, path: str | Path = ANS_GMM_PATH):
        if noise_level < 0:
            raise ValueError(f"odometry noise_level must be >= 0, got {noise_level}")
        self.noise_level = float(noise_level)
        self.mixtures = load_ans_mixtures(path)
        self.rng = _generator(seed)

    def sample(self, action: int, size: int | None = None) -> np.ndarray:
        """Error (dx, dy, dyaw) for one step, or (size, 3) errors."""
        n = 1 if size is None else int(size)
        model = _ACTION_MODEL.get(int(action))
        if model is None:
            errors = np.zeros((n, 3))
        else:
            errors = self.noise_level * self.mixtures[model].sample(self.rng, n)
        return errors[0] if size is None else errors

    def corrupt(self, action: int, true_delta) -> np.ndarray:
        """The odometry reading of a step whose true agent-frame motion was `true_delta`."""
        return np.asarray(true_delta, dtype=float) + self.sample(action)


@dataclass(frozen=True)
class TruncatedGaussian:
    """Independent per-axis Gaussians, given by mean and VARIANCE (as habitat-sim's tables are)."""

    mean: tuple[float, ...]
    variance: tuple[float, ...]

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.asarray(self.variance, dtype=float))

    def sample(
        self, rng: np.random.Generator, size: int, lower: list[float | None] | None = None
    ) -> np.ndarray:
        """(size, k) draws, each axis cut at +-3 sigma and, where given, below at `lower` (inverse-CDF)."""
        mean, std = np.asarray(self.mean, dtype=float), self.std
        a = np.full(len(mean), -3.0)
        if lower is not None:
            for i, bound in enumerate(lower):
                if bound is not None:
                    a[i] = max(a[i], (bound - mean[i]) / std[i])
        lo, hi = ndtr(a), ndtr(np.full(len(mean), 3.0))
        u = rng.uniform(lo, hi, size=(size, len(mean)))
        return mean + std * ndtri(u)


@dataclass(frozen=True)
class MotionNoiseModel:
    translation: TruncatedGaussian  # (along the motion, perpendicular to it, to the right)
    rotation: TruncatedGaussian  # (CCW yaw,)


# habitat-sim pyrobot_noisy_controls: LoCoBot, Proportional controller.
LOCOBOT_PROPORTIONAL = {
    "linear": MotionNoiseModel(
        TruncatedGaussian((0.017, 0.042), (0.007, 0.023)), TruncatedGaussian((0.031,), (0.026,))
    ),
    "rotational": MotionNoiseModel(
        TruncatedGaussian((0.001, 0.005), (0.001, 0.004)), TruncatedGaussian((0.043,), (0.017,))
    ),
}
MIN_FRACTION = 0.05  # a commanded motion always keeps at least 5 % of its amount


class ActuationNoise:
    """What the LoCoBot really does for a commanded move or turn, as habitat-sim's pyrobot noisy controls.

    Interpretation of habitat-sim (`_noisy_action_impl`), in our agent frame:
    - A move forward of `a` m is "linear" motion, a turn of `t` rad "rotational"; each draws a
      translation noise (along, perpendicular) and a rotation noise from its own table, every axis an
      independent Gaussian (std = sqrt of the tabled variance) truncated at +-3 sigma, then multiplied
      by `multiplier`.
    - Linear motion: the along draw is also truncated below at -0.95 |a|, so the robot always advances
      at least 5 % of the command (habitat cuts the raw draw; we divide the cut by max(multiplier, 1) so
      the 5 % also holds for multipliers > 1; identical to habitat for the 0.5 used here). Rotational
      motion: the rotation draw is cut below at -0.95 |t| the same way.
    - Noise is multiplied by the sign of the command (sign(0) counts as +), so forward moves and both
      turns overshoot on average; the perpendicular offset and the translation during a turn go along
      habitat's +x axis, the robot's RIGHT (our -y); the rotation during a forward move is CCW (+yaw).
    - The translation happens first, in the start frame, then the heading changes: exactly
      `geometry.compose(pose, delta)` with delta = (a + n_along, -n_perp, t + n_rot).
    """

    def __init__(self, multiplier: float = 0.5, seed=None, model: dict[str, MotionNoiseModel] | None = None):
        if multiplier < 0:
            raise ValueError(f"actuation multiplier must be >= 0, got {multiplier}")
        self.multiplier = float(multiplier)
        self.model = model or LOCOBOT_PROPORTIONAL
        self.rng = _generator(seed)

    def noisy_delta(self, forward: float, turn: float, size: int | None = None) -> np.ndarray:
        """True agent-frame motion (dx, dy, dyaw) for a command of `forward` m or `turn` rad (not both)."""
        n = 1 if size is None else int(size)
        if forward != 0.0 and turn != 0.0:
            raise ValueError(f"a command moves or turns, not both (forward={forward}, turn={turn})")
        if forward == 0.0 and turn == 0.0:  # STOP: the robot does not move
            out = np.zeros((n, 3))
            return out[0] if size is None else out
        m = self.multiplier
        cut_scale = 1.0 / max(m, 1.0)
        if turn == 0.0:
            motion = self.model["linear"]
            lowest = -(1 - MIN_FRACTION) * abs(forward) * cut_scale
            trans = motion.translation.sample(self.rng, n, [lowest, None])
            rot = motion.rotation.sample(self.rng, n)
        else:
            motion = self.model["rotational"]
            trans = motion.translation.sample(self.rng, n)
            rot = motion.rotation.sample(self.rng, n, [-(1 - MIN_FRACTION) * abs(turn) * cut_scale])
        sign_f = 1.0 if forward + 1e-8 >= 0 else -1.0
        sign_t = 1.0 if turn + 1e-8 >= 0 else -1.0
        out = np.stack(
            [forward + sign_f * m * trans[:, 0], -sign_f * m * trans[:, 1], turn + sign_t * m * rot[:, 0]],
            axis=-1,
        )
        return out[0] if size is None else out
