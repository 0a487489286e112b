"""Uncertainty quality on hand-built member maps with known answers."""

from types import SimpleNamespace

import numpy as np
import pytest

from upen_pipeline.config import load_config
from upen_pipeline.eval.uncertainty import uncertainty_quality
from upen_pipeline.map_classes import FREE, UNKNOWN
from upen_pipeline.mapping.mapper import Mapper


def mapper_with(member_occupancy: np.ndarray, cfg):
    """A mapper whose 4 members predicted, at the origin, P(occupied) `member_occupancy` (4, h, w)
    and P(free) = 1 - P(occupied) on the whole crop."""
    mapper = Mapper(cfg, ensemble=SimpleNamespace(members=4))
    probs = np.stack([np.zeros_like(member_occupancy), member_occupancy, 1.0 - member_occupancy], axis=1)
    mapper.maps.update(probs.astype(np.float32), np.zeros(3))
    return mapper


@pytest.fixture
def cfg():
    return load_config(None, ["mapping.global_shape=[64,64]", "mapping.crop_shape=[32,32]"])


def test_known_shares_correlation_and_free_area_outside(cfg):
    h = w = 32
    occupancy = np.full((4, h, w), 0.1, np.float32)
    occupancy[:, :, 16:] = np.array([0.0, 0.6, 0.0, 0.6])[:, None, None]  # members disagree on the right half
    mapper = mapper_with(occupancy, cfg)
    gt = np.full(mapper.spec.shape, FREE, np.uint8)
    gt[:16, :] = UNKNOWN  # the lower quarter of the map lies outside the building
    truth = SimpleNamespace(gt_map=gt, spec=mapper.spec, start_pose=np.zeros(3))
    q = uncertainty_quality(mapper, truth)
    predicted = mapper.maps.predicted
    inside = predicted & (gt != UNKNOWN)
    right = np.zeros_like(predicted)
    right[:, 32:] = True  # crop columns 16.. land on map columns 32.. (the crop is centred on the map)
    expected = (inside & right).sum() / inside.sum()
    assert q["uncertain_fraction_unobserved"] == pytest.approx(expected, abs=0.02)
    # The disagreement sits where the mean belief errs most (0.3 vs 0.1 against an all-free GT): rho > 0.
    assert q["variance_error_spearman"] > 0.5
    # Outside (GT unknown) and believed free: the predicted lower rows of the crop.
    believed_free = predicted & (gt == UNKNOWN)
    assert q["predicted_free_outside_m2"] == pytest.approx(believed_free.sum() * mapper.spec.cell_area)


def test_observed_cells_do_not_count_and_agreeing_members_are_certain(cfg):
    mapper = mapper_with(np.full((4, 32, 32), 0.2, np.float32), cfg)
    truth = SimpleNamespace(gt_map=np.full(mapper.spec.shape, FREE, np.uint8), spec=mapper.spec,
                            start_pose=np.zeros(3))
    q = uncertainty_quality(mapper, truth)
    assert q["uncertain_fraction_unobserved"] == 0.0  # no disagreement anywhere
    assert np.isnan(q["variance_error_spearman"])  # constant variance: no ranking to correlate
    assert q["predicted_free_outside_m2"] == 0.0
    assert q["free_predicted_outside_m2"] == 0.0


def test_floor_the_members_call_outside_is_measured(cfg):
    mapper = Mapper(cfg, ensemble=SimpleNamespace(members=4))
    probs = np.zeros((4, 3, 32, 32), np.float32)
    probs[:, FREE] = 1.0
    probs[:, :, :, 16:] = 0.0
    probs[:, UNKNOWN, :, 16:] = 1.0  # the right half of the crop: "outside the building", all agree
    mapper.maps.update(probs, np.zeros(3))
    gt = np.full(mapper.spec.shape, FREE, np.uint8)
    gt[:, 40:] = UNKNOWN  # but the building ends 8 columns further right
    truth = SimpleNamespace(gt_map=gt, spec=mapper.spec, start_pose=np.zeros(3))
    q = uncertainty_quality(mapper, truth)
    void = mapper.maps.predicted.copy()
    void[:, :32] = False  # crop columns 16.. land on map columns 32..
    expected = (void & (gt == FREE)).sum() * mapper.spec.cell_area  # map columns 32..39 of the crop's rows
    assert expected > 0 and q["free_predicted_outside_m2"] == pytest.approx(expected)
    assert q["predicted_free_outside_m2"] == 0.0  # nothing believed free lies outside
