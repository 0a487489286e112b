import json

import numpy as np
import pytest
from scipy import stats

from upen_pipeline.sim.noise import ANS_GMM_PATH, ActuationNoise, OdometryNoise

N = 10_000
ACTIONS = {1: "fwd", 2: "left", 3: "right"}


def analytic_moments(model: dict) -> tuple[np.ndarray, np.ndarray]:
    """Mixture mean and std from the JSON's weights / means / covariances, heading in radians."""
    w = np.asarray(model["weights"])
    mu = np.asarray(model["means"])
    var = np.array([np.diag(c) for c in model["covariances"]])
    mean = w @ mu
    std = np.sqrt(w @ (var + mu**2) - mean**2)
    to_rad = np.array([1.0, 1.0, np.pi / 180.0])
    return mean * to_rad, std * to_rad


@pytest.mark.parametrize("action", [1, 2, 3])
def test_odometry_samples_match_the_mixture_moments(action):
    model = json.loads(ANS_GMM_PATH.read_text())[ACTIONS[action]]
    mean, std = analytic_moments(model)
    np.testing.assert_allclose(std, np.asarray(model["mixture_std"]) * [1, 1, np.pi / 180], rtol=1e-6)
    samples = OdometryNoise(seed=0).sample(action, size=N)
    assert samples.shape == (N, 3)
    # mean within 4 standard errors, std within 5 %
    assert np.all(np.abs(samples.mean(axis=0) - mean) < 4 * std / np.sqrt(N))
    np.testing.assert_allclose(samples.std(axis=0), std, rtol=0.05)


def test_odometry_heading_is_converted_from_degrees():
    left = OdometryNoise(seed=1).sample(2, size=N)
    # the file's mean heading error for a left turn is 0.198 deg = 3.46e-3 rad, not 0.198 rad
    assert left[:, 2].mean() == pytest.approx(np.deg2rad(0.19807911438897408), abs=1e-4)
    assert np.abs(left[:, 2]).max() < 0.02


def test_odometry_noise_level_scales_and_stop_is_exact():
    base = OdometryNoise(noise_level=1.0, seed=3).sample(1, size=N)
    double = OdometryNoise(noise_level=2.0, seed=3).sample(1, size=N)
    np.testing.assert_allclose(double, 2.0 * base)
    assert not OdometryNoise(seed=0).sample(0).any()
    reading = OdometryNoise(noise_level=0.0, seed=0).corrupt(1, [0.25, 0.0, 0.0])
    np.testing.assert_array_equal(reading, [0.25, 0.0, 0.0])


def test_odometry_is_deterministic_per_seed():
    a, b = OdometryNoise(seed=7).sample(3, size=5), OdometryNoise(seed=7).sample(3, size=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(OdometryNoise(seed=7).sample(3), OdometryNoise(seed=8).sample(3))
    with pytest.raises(ValueError, match="noise_level"):
        OdometryNoise(noise_level=-1)


def truncated(mean, variance, lower=None):
    std = np.sqrt(variance)
    a = -3.0 if lower is None else max(-3.0, (lower - mean) / std)
    return stats.truncnorm(a, 3.0, loc=mean, scale=std)


def check(samples, dist, scale):
    m, s = scale * dist.mean(), scale * dist.std()
    assert abs(samples.mean() - m) < 4 * s / np.sqrt(len(samples))
    assert samples.std() == pytest.approx(s, rel=0.05)


def test_actuation_forward_matches_the_locobot_proportional_model():
    m, a = 0.5, 0.25
    d = ActuationNoise(multiplier=m, seed=0).noisy_delta(a, 0.0, size=20_000)
    check(d[:, 0] - a, truncated(0.017, 0.007, lower=-0.95 * a), m)  # along: overshoot on average
    check(-d[:, 1], truncated(0.042, 0.023), m)  # perpendicular: towards the robot's right (-y)
    check(d[:, 2], truncated(0.031, 0.026), m)  # rotation during a move: CCW
    assert d[:, 0].mean() > a and d[:, 1].mean() < 0
    assert np.all(np.abs(d[:, 2] - m * 0.031) <= m * 3 * np.sqrt(0.026) + 1e-12)  # cut at 3 sigma


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_actuation_turns_overshoot_in_the_commanded_direction(sign):
    m, t = 0.5, np.deg2rad(10.0)
    d = ActuationNoise(multiplier=m, seed=1).noisy_delta(0.0, sign * t, size=20_000)
    rot = truncated(0.043, 0.017, lower=-0.95 * t)  # the 5 % floor is active for a 10 degree turn
    check(sign * (d[:, 2] - sign * t), rot, m)
    check(d[:, 0], truncated(0.001, 0.001), m)
    check(-d[:, 1], truncated(0.005, 0.004), m)
    assert np.all(sign * d[:, 2] >= 0.05 * t - 1e-12)


def test_actuation_keeps_five_percent_of_the_motion_even_at_large_multipliers():
    d = ActuationNoise(multiplier=3.0, seed=2).noisy_delta(0.25, 0.0, size=20_000)
    assert d[:, 0].min() >= 0.05 * 0.25 - 1e-12
    assert not ActuationNoise(seed=0).noisy_delta(0.0, 0.0).any()  # STOP
    with pytest.raises(ValueError, match="not both"):
        ActuationNoise(seed=0).noisy_delta(0.25, 0.1)


def test_actuation_is_deterministic_per_seed():
    a = ActuationNoise(seed=5).noisy_delta(0.25, 0.0, size=10)
    b = ActuationNoise(seed=5).noisy_delta(0.25, 0.0, size=10)
    np.testing.assert_array_equal(a, b)
