"""Log-odds fusion: observed map, ensemble member maps, mean / variance, window-only updates."""

import numpy as np
import pytest

from upen_pipeline.config import MappingConfig, PredictorConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.mapping.fusion import EnsembleMaps, ObservedMap

SPEC = GridSpec((-5.0, -5.0), 0.05, (200, 200))
MAPPING = MappingConfig(crop_shape=(21, 21))
PREDICTOR = PredictorConfig(members=3)


def one_hot(labels):
    return np.eye(3, dtype=np.float32)[labels].transpose(2, 0, 1)


def soft(labels, confidence=0.8):
    """(3, h, w) distributions with `confidence` on each cell's label and the rest split evenly."""
    probs = np.full((3, *labels.shape), (1 - confidence) / 2, dtype=np.float32)
    np.put_along_axis(probs, labels[None], confidence, axis=0)
    return probs


def softmax(logits, axis=0):
    e = np.exp(logits - logits.max(axis=axis, keepdims=True))
    return e / e.sum(axis=axis, keepdims=True)


def cell_pose(r, c, yaw=0.0):
    x, y = SPEC.cell_to_world([r, c])
    return (x, y, yaw)


def test_single_observation_lands_on_the_right_cells():
    labels = np.zeros((21, 21), dtype=np.int64)
    labels[10, 15] = 1  # 5 cells ahead: occupied
    labels[12, 10] = 2  # 2 cells to the left: free
    observed = labels > 0
    probs = np.where(observed, soft(labels, 0.9), one_hot(labels))
    m = ObservedMap(SPEC, MAPPING)
    m.update(probs, observed, cell_pose(100, 100, np.pi / 2), order=0)  # facing +y: ahead = +row
    assert m.observed.sum() == 2 and m.observed[105, 100] and m.observed[100, 98]  # left of +y is -x
    classes = m.classes()
    assert classes[105, 100] == 1 and classes[100, 98] == 2
    assert np.count_nonzero(classes) == 2
    p = m.probabilities()
    # One observation at weight 1: the cell distribution is the observation itself.
    assert np.allclose(p[:, 105, 100], [0.05, 0.9, 0.05], atol=1e-5)
    never = ~m.observed
    assert np.all(p[0][never] == 1) and np.all(p[1:, never] == 0)


def test_repeated_evidence_sharpens_and_clamp_keeps_it_revisable():
    labels = np.full((21, 21), 2, dtype=np.int64)
    observed = np.ones((21, 21), dtype=bool)
    pose = cell_pose(100, 100)
    m = ObservedMap(SPEC, MAPPING)
    m.update(soft(labels, 0.6), observed, pose, order=0)
    first = m.probabilities()[2, 100, 100]
    for _ in range(30):
        m.update(soft(labels, 0.6), observed, pose, order=0)
    p = m.probabilities()[:, 100, 100]
    assert p[2] > first and p[2] > 0.999
    assert p.min() >= np.exp(-MAPPING.logodds_clamp) / (1 + 2 * np.exp(-MAPPING.logodds_clamp)) - 1e-7

    def updates_to_flip(config):
        m = ObservedMap(SPEC, config)
        for _ in range(30):
            m.update(soft(labels, 0.8), observed, pose, order=0)
        occupied = np.ones_like(labels)
        for n in range(1, 100):
            m.update(soft(occupied, 0.8), observed, pose, order=0)
            if m.classes()[100, 100] == 1:
                return n
        return 100

    assert updates_to_flip(MAPPING) <= 5  # clamp 8, each contrary update moves log(0.8/0.1) = 2.1
    assert updates_to_flip(MAPPING.model_copy(update={"logodds_clamp": 1000.0})) >= 30


def test_observation_weight_tempers_the_update():
    labels = np.full((21, 21), 1, dtype=np.int64)
    observed = np.ones((21, 21), dtype=bool)
    m = ObservedMap(SPEC, MAPPING.model_copy(update={"observation_weight": 0.5}))
    m.update(soft(labels, 0.8), observed, cell_pose(100, 100), order=0)
    expected = softmax(0.5 * np.log(np.array([0.1, 0.8, 0.1])))
    assert np.allclose(m.probabilities()[:, 100, 100], expected, atol=1e-5)


def test_unobserved_ego_cells_do_not_touch_the_map():
    labels = np.full((21, 21), 2, dtype=np.int64)
    observed = np.zeros((21, 21), dtype=bool)
    observed[:, 11:] = True  # only the half ahead of the agent
    m = ObservedMap(SPEC, MAPPING)
    m.update(
        np.where(observed, soft(labels), one_hot(np.zeros_like(labels))), observed, cell_pose(100, 100, 0.4)
    )
    rows, cols = np.nonzero(m.observed)
    centres = SPEC.cell_to_world(np.stack([rows, cols], -1)) - np.array(cell_pose(100, 100)[:2])
    ahead = centres @ np.array([np.cos(0.4), np.sin(0.4)])
    assert ahead.min() > 0.0 and 0.9 * 210 < m.observed.sum() < 1.1 * 210
    assert np.all(m.classes()[m.observed] == 2)


def test_updates_only_the_touched_window():
    rng = np.random.default_rng(0)
    m = ObservedMap(SPEC, MAPPING)
    m.logodds[:] = -rng.random(m.logodds.shape).astype(np.float32)
    m.observed[:] = True
    before = m.logodds.copy()
    labels = rng.integers(1, 3, size=(21, 21))
    rows, cols = m.update(soft(labels), np.ones((21, 21), bool), (1.0, -2.0, 0.8))
    outside = np.ones(SPEC.shape, dtype=bool)
    outside[rows, cols] = False
    assert np.array_equal(m.logodds[:, outside], before[:, outside])
    assert not np.array_equal(m.logodds[:, rows, cols], before[:, rows, cols])
    assert (rows.stop - rows.start) <= 21 * 1.5 and (cols.stop - cols.start) <= 21 * 1.5


def test_fuse_window_updates_exactly_the_given_cells():
    m = ObservedMap(SPEC, MAPPING)
    probs = np.zeros((3, 2, 3), dtype=np.float32)
    probs[0] = 1.0
    observed = np.zeros((2, 3), dtype=bool)
    probs[:, 0, 1] = (0.1, 0.8, 0.1)
    probs[:, 1, 2] = (0.2, 0.0, 0.8)
    observed[0, 1] = observed[1, 2] = True
    m.fuse_window(slice(10, 12), slice(20, 23), probs, observed)
    assert np.argwhere(m.observed).tolist() == [[10, 21], [11, 22]]
    p = m.probabilities()
    assert np.allclose(p[:, 10, 21], [0.1, 0.8, 0.1], atol=1e-5)
    clamped = softmax(np.clip(np.log([0.2, 1e-6, 0.8]) - np.log(0.8), -MAPPING.logodds_clamp, 0))
    assert np.allclose(p[:, 11, 22], clamped, atol=1e-6) and p[1, 11, 22] > 2e-4  # 0 -> log-odds clamp
    assert m.classes()[10, 21] == 1 and m.classes()[11, 22] == 2
    with pytest.raises(ValueError, match="does not match"):
        m.fuse_window(slice(10, 13), slice(20, 23), probs, observed)
    with pytest.raises(ValueError, match="outside the map"):
        m.fuse_window(slice(199, 201), slice(20, 23), probs, observed)


def test_egocentric_crop_of_the_observed_map():
    labels = np.zeros((21, 21), dtype=np.int64)
    labels[10, 14:18] = 1
    labels[11:15, 10] = 2
    observed = labels > 0
    m = ObservedMap(SPEC, MAPPING)
    pose = cell_pose(50, 60, np.pi / 2)
    m.update(np.where(observed, one_hot(labels), one_hot(labels * 0)), observed, pose, order=0)
    back = m.egocentric(pose, order=0)
    assert back.shape == (3, 21, 21)
    assert np.array_equal(back.argmax(0), labels)
    edge = m.egocentric((-4.98, -4.98, 0.0), order=0)  # partly outside the map -> unknown there
    assert np.allclose(edge[:, 0, 0], [1, 0, 0])


def test_ensemble_mean_and_variance_match_hand_computation():
    rng = np.random.default_rng(3)
    ens = EnsembleMaps(SPEC, PREDICTOR)
    member_probs = rng.dirichlet([1.0, 1.0, 1.0], size=(3, 21, 21)).transpose(0, 3, 1, 2).astype(np.float32)
    ens.update(member_probs, cell_pose(100, 100), order=0)
    # One update from uniform: each member's belief is softmax(w * log q), clamped.
    logq = np.log(np.maximum(member_probs, 1e-6))
    logits = np.clip(
        PREDICTOR.prediction_weight * (logq - logq.max(1, keepdims=True)), -PREDICTOR.prediction_clamp, 0
    )
    beliefs = softmax(logits, axis=1)
    window = (slice(90, 111), slice(90, 111))
    assert np.allclose(ens.member_probabilities(window), beliefs, atol=1e-5)
    assert np.allclose(ens.mean(window), beliefs.mean(0), atol=1e-5)
    assert np.allclose(ens.variance(window), beliefs[:, 1].var(0, ddof=1), atol=1e-6)
    mean, var = ens.mean_and_variance()
    assert mean.shape == (3, 200, 200) and var.shape == (200, 200)
    assert np.all(mean[0, :90] == 1) and np.all(var[:90] == 0)  # nothing known there
    # prediction_weight < 1: beliefs are less confident than a single prediction.
    assert np.all(beliefs.max(1) <= member_probs.max(1) + 1e-6)


def test_observations_dominate_predictions():
    observed_map = ObservedMap(SPEC, MAPPING)
    ens = EnsembleMaps(SPEC, PREDICTOR, observed=observed_map)
    pose = cell_pose(100, 100)
    free = np.full((21, 21), 2, dtype=np.int64)
    seen = np.zeros((21, 21), dtype=bool)
    seen[:, 11:] = True  # the half ahead is observed free, the rest never observed
    for _ in range(3):
        observed_map.update(soft(free, 0.8), seen, pose, order=0)
    occupied = np.ones((3, 21, 21), dtype=np.int64)
    confident = np.stack([soft(o, 0.98) for o in occupied])
    for _ in range(50):
        ens.update(confident, pose, order=0)
    mean = ens.mean()
    ahead, behind = (100, 105), (100, 95)
    assert mean[:, ahead[0], ahead[1]].argmax() == 2  # observed free beats 50 confident "occupied"
    assert mean[:, behind[0], behind[1]].argmax() == 1  # unobserved: the prediction decides
    assert mean[1, ahead[0], ahead[1]] < 0.05
    # Without observations the same cell follows the predictions.
    alone = EnsembleMaps(SPEC, PREDICTOR)
    alone.update(confident, pose, order=0)
    assert alone.mean()[:, ahead[0], ahead[1]].argmax() == 1
    # Members that disagree only where nothing was observed: variance is larger there.
    split = np.stack([soft(np.full((21, 21), k), 0.9) for k in (1, 2, 1)])
    ens2 = EnsembleMaps(SPEC, PREDICTOR, observed=observed_map)
    ens2.update(split, pose, order=0)
    v = ens2.variance()
    assert v[behind] > 10 * v[ahead]


def test_ensemble_window_only_and_bad_inputs():
    ens = EnsembleMaps(SPEC, PREDICTOR)
    rng = np.random.default_rng(4)
    ens.logodds[:] = -rng.random(ens.logodds.shape).astype(np.float32)
    before = ens.logodds.copy()
    probs = rng.dirichlet([1, 1, 1], size=(3, 21, 21)).transpose(0, 3, 1, 2)
    rows, cols = ens.update(probs, (0.5, 0.5, 2.0))
    outside = np.ones(SPEC.shape, dtype=bool)
    outside[rows, cols] = False
    assert np.array_equal(ens.logodds[:, :, outside], before[:, :, outside])
    with pytest.raises(ValueError, match=r"member_probs must have shape \(3, 3, h, w\)"):
        ens.update(probs[:2], (0, 0, 0))
    with pytest.raises(ValueError, match="NaN"):
        ens.update(np.full((3, 3, 21, 21), np.nan), (0, 0, 0))
    with pytest.raises(ValueError, match="2 members"):
        EnsembleMaps(SPEC, PREDICTOR, members=1).variance()
    with pytest.raises(ValueError, match="prediction_clamp"):
        EnsembleMaps(
            SPEC, PREDICTOR.model_copy(update={"prediction_clamp": 9.0}), observed=ObservedMap(SPEC, MAPPING)
        )
    with pytest.raises(ValueError, match="observed mask"):
        ObservedMap(SPEC, MAPPING).update(np.ones((3, 21, 21)), np.ones((20, 21), bool), (0, 0, 0))


def test_full_map_queries_equal_brute_force():
    """Queries skip never-written cells; the answer must equal the softmax over the whole grid."""
    rng = np.random.default_rng(5)
    observed_map = ObservedMap(SPEC, MAPPING)
    ens = EnsembleMaps(SPEC, PREDICTOR, observed=observed_map)
    for pose in [(-3.0, -2.0, 0.3), (2.5, 1.0, -1.2), (0.0, 3.5, 2.9)]:
        labels = rng.integers(0, 3, size=(21, 21))
        observed_map.update(soft(labels), labels > 0, pose)
        ens.update(
            rng.dirichlet([1, 1, 1], size=(3, 21, 21)).transpose(0, 3, 1, 2), (pose[0] + 0.4, pose[1], 0.0)
        )
    known_obs = observed_map.observed
    brute_obs = np.where(known_obs, softmax(observed_map.logodds, 0), np.array([1, 0, 0])[:, None, None])
    assert np.allclose(observed_map.probabilities(), brute_obs, atol=1e-6)
    logits = ens.logodds + observed_map.logodds[None]
    known = ens.predicted | known_obs
    beliefs = np.where(known, softmax(logits, 1), np.array([1, 0, 0])[None, :, None, None])
    mean, var = ens.mean_and_variance()
    assert np.allclose(mean, beliefs.mean(0), atol=1e-6)
    assert np.allclose(var, beliefs[:, 1].var(0, ddof=1), atol=1e-6)
    window = (slice(20, 90), slice(100, 180))
    assert np.allclose(ens.member_probabilities(window), beliefs[:, :, 20:90, 100:180], atol=1e-6)
    assert np.allclose(observed_map.probabilities(window), brute_obs[:, 20:90, 100:180], atol=1e-6)


def test_observed_area_counts_each_cell_once_however_often_it_is_seen():
    m = ObservedMap(SPEC, MAPPING)
    probs = np.full((3, 4, 4), 1.0 / 3, dtype=np.float32)
    observed = np.zeros((4, 4), dtype=bool)
    observed[:2] = True
    m.fuse_window(slice(0, 4), slice(0, 4), probs, observed)
    m.fuse_window(slice(1, 5), slice(0, 4), probs, observed)  # rows 1-2: row 1 again, row 2 new
    assert m.observed_cells == np.count_nonzero(m.observed) == 12
    assert m.observed_m2 == pytest.approx(12 * SPEC.cell_area)
