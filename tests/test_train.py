"""Training pipeline: deterministic data generation, GT alignment, loss masking, resumable training, metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import ndimage

from upen_pipeline.mapping.predictor import Architecture, init_model
from upen_pipeline.train import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    CropDataset,
    _class_scores,
    dequantise,
    expected_calibration_error,
    generate_split,
    load_train_config,
    masked_cross_entropy,
    mirror,
    quantise,
    read_shard,
    shard_dir,
    train_ensemble,
    train_steps,
    write_shard,
)

TINY_DATA = ["sensor.width=64", "sensor.height=64", "train.episodes_per_scene=1", "train.steps_per_episode=24",
             "train.store_every=6", "train.workers=1"]


def _tiny_config(tmp_path, extra=()):
    return load_train_config("train", TINY_DATA + [f"train.data_dir={tmp_path / 'data'}", *extra])


@pytest.fixture(scope="module")
def tiny_shards(tmp_path_factory):
    """One scene generated twice into separate directories."""
    shards = []
    for run in ("a", "b"):
        cfg, tcfg = _tiny_config(tmp_path_factory.mktemp(run))
        shards.append(generate_split("train", 1, cfg, tcfg, progress=False)[0])
    return cfg, shards


def test_tiny_generation_is_byte_identical(tiny_shards):
    _, (a, b) = tiny_shards
    assert a != b and a.read_bytes() == b.read_bytes()
    arrays = read_shard(a)
    assert len(arrays["gt"]) == 4 and list(arrays["step"]) == [6, 12, 18, 24]
    assert arrays["inputs"].shape == (4, 3, 160, 160) and arrays["inputs"].dtype == np.uint8


def test_gt_crops_agree_with_the_scene_gt(tiny_shards):
    from upen_pipeline.sim.geodesic import SceneGeometry
    from upen_pipeline.sim.scenes import load_scene

    cfg, (path, _) = tiny_shards
    arrays = read_shard(path)
    geometry = SceneGeometry.from_scene(load_scene("train:0", cfg.scene), cfg)
    res, (h, w) = cfg.mapping.resolution, cfg.mapping.crop_shape
    rows, cols = np.mgrid[0:h, 0:w]
    forward, left = (cols - w // 2) * res, (rows - h // 2) * res  # ego cell centres, agent at (h//2, w//2)
    for pose, gt_crop in zip(arrays["poses"], arrays["gt"]):
        x, y, yaw = pose
        wx = x + math.cos(yaw) * forward - math.sin(yaw) * left
        wy = y + math.sin(yaw) * forward + math.cos(yaw) * left
        rc = geometry.spec.world_to_cell(np.stack([wx, wy], axis=-1))
        inside = geometry.spec.contains(rc)
        expected = np.full((h, w), UNKNOWN, np.uint8)
        expected[inside] = geometry.gt[rc[inside][:, 0], rc[inside][:, 1]]
        assert np.mean(expected == gt_crop) > 0.999  # cell-edge rounding may differ on a handful
        assert gt_crop[h // 2, w // 2] == FREE  # the robot stands on free floor
        assert (gt_crop == OCCUPIED).any()


def test_observed_mask_matches_the_input(tiny_shards):
    _, (path, _) = tiny_shards
    arrays = read_shard(path)
    inputs, seen = arrays["inputs"].astype(float) / 255.0, arrays["observed"].astype(bool)
    assert seen.any(axis=(1, 2)).all()
    # never observed -> unknown. The input crop is bilinear and the mask nearest (which can skip an
    # isolated observed global cell of a rotated lattice), so test cells away from observed ones.
    far = np.stack([ndimage.binary_erosion(~s, np.ones((5, 5), bool), border_value=1) for s in seen])
    assert far.sum() > 1000 and np.mean(inputs[:, 0][far] > 0.99) > 0.999
    assert (1.0 - inputs[:, 0][seen]).mean() > 0.3  # observed cells carry class evidence (few rays at 64x64)
    assert seen.sum(axis=(1, 2))[-1] >= seen.sum(axis=(1, 2))[0] * 0.5  # the map accumulates along the walk


def test_shard_round_trip_and_damage(tmp_path):
    arrays = {"inputs": np.zeros((2, 3, 4, 4), np.uint8), "gt": np.ones((2, 4, 4), np.uint8),
              "observed": np.zeros((2, 4, 4), np.uint8), "poses": np.zeros((2, 3)), "episode": np.zeros(2, np.int32),
              "step": np.arange(2, dtype=np.int32)}
    path = tmp_path / "s.npz"
    write_shard(path, arrays)
    back = read_shard(path)
    for key, value in arrays.items():
        np.testing.assert_array_equal(back[key], value)
    path.write_bytes(path.read_bytes()[:50])
    with pytest.raises(ValueError, match="damaged or incomplete"):
        read_shard(path)


def test_quantisation_keeps_distributions():
    p = np.array([0.2, 0.3, 0.5], np.float32)[:, None, None] * np.ones((1, 2, 2), np.float32)
    x = dequantise(torch.from_numpy(quantise(p))[None])
    torch.testing.assert_close(x.sum(dim=1), torch.ones(1, 2, 2))
    assert float((x[0] - torch.from_numpy(p)).abs().max()) < 3e-3


def test_loss_ignores_gt_unknown_cells():
    gen = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 3, 8, 8, generator=gen)
    target = torch.randint(1, 3, (2, 8, 8), generator=gen)
    target[:, :4] = UNKNOWN
    base = masked_cross_entropy(logits, target)
    changed = logits.clone()
    changed[:, :, :4] = torch.randn(2, 3, 4, 8, generator=gen) * 10  # only GT-unknown cells change
    torch.testing.assert_close(masked_cross_entropy(changed, target), base)
    changed[:, OCCUPIED, 5] += 3.0  # a known cell changes: the loss must move
    assert not torch.isclose(masked_cross_entropy(changed, target), base)
    expected = torch.nn.functional.cross_entropy(logits[:, :, 4:], target[:, 4:])
    torch.testing.assert_close(base, expected)


def test_a_few_steps_reduce_the_loss_and_leave_unknown_cells_out():
    arch = Architecture(base_channels=4, crop_shape=(32, 32))
    model = init_model(arch, seed=0)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    target = torch.full((4, 32, 32), FREE, dtype=torch.long)
    target[:, :, 20:22] = OCCUPIED  # a wall ahead of the agent
    target[:, :6] = UNKNOWN
    x = torch.zeros(4, 3, 32, 32)
    x[:, 0] = 1.0  # everything unobserved except the cells near the agent
    x[:, :, 10:22, 14:20] = torch.tensor([0.0, 0.0, 1.0])[:, None, None]
    losses = [train_steps(model, optimizer, x, target) for _ in range(25)]
    assert losses[-1] < 0.5 * losses[0]
    model.eval()
    logits = model(x)[:, 0].detach().requires_grad_(True)
    masked_cross_entropy(logits, target).backward()
    assert logits.grad[:, :, :6].abs().max() == 0  # GT-unknown rows get no gradient
    assert logits.grad[:, :, 6:].abs().sum() > 0


def test_mirror_reflects_about_the_agent_row():
    h = w = 8
    x = torch.zeros(1, 3, h, w)
    x[0, 2, h // 2 + 2, 5] = 1.0  # a free cell 2 rows to the agent's left
    target = torch.zeros(1, h, w, dtype=torch.long)
    target[0, h // 2 + 2, 5] = OCCUPIED
    mx, mt = mirror(x, target, torch.tensor([True]))
    assert mx[0, 2, h // 2 - 2, 5] == 1.0 and mt[0, h // 2 - 2, 5] == OCCUPIED  # now 2 rows to the right
    assert mt[0, 0].eq(UNKNOWN).all() and torch.equal(mx[0, :, 0], torch.tensor([1.0, 0, 0])[:, None].expand(3, w))
    same_x, same_t = mirror(x, target, torch.tensor([False]))
    assert torch.equal(same_x, x) and torch.equal(same_t, target)


def test_class_scores_and_calibration_known_answers():
    gt = np.array([1, 1, 2, 2])
    scores = _class_scores(np.array([1, 2, 2, 0]), gt)
    assert scores["accuracy"] == 0.5
    assert scores["iou_occupied"] == 0.5 and scores["iou_free"] == pytest.approx(1 / 3)
    assert _class_scores(np.zeros(4, int), gt)["miou"] == 0.0
    prob = np.array([0.05] * 10 + [0.95] * 10)
    label = np.array([0] * 10 + [1] * 10, float)
    assert expected_calibration_error(prob, label)[0] == pytest.approx(0.05)
    assert expected_calibration_error(np.ones(5), np.zeros(5))[0] == pytest.approx(1.0)


def test_train_config_errors_name_the_key():
    with pytest.raises(ValueError, match="unknown config key 'train.epochz'"):
        load_train_config("train", ["train.epochz=3"])
    with pytest.raises(ValueError, match="'mapping.resolution'"):
        load_train_config("train", ["mapping.resolution=-1"])


def _synthetic_shard(tmp_path, name: str, count: int, seed: int):
    rng = np.random.default_rng(seed)
    gt = np.full((count, 32, 32), FREE, np.uint8)
    for i in range(count):
        gt[i, :, rng.integers(18, 28)] = OCCUPIED
    gt[:, :4] = UNKNOWN
    probs = np.zeros((count, 3, 32, 32), np.float32)
    probs[:, 0] = 1.0
    seen = np.zeros((count, 32, 32), np.uint8)
    seen[:, 10:22, 16:30] = 1
    onehot = np.eye(3, dtype=np.float32)[gt].transpose(0, 3, 1, 2)
    probs = np.where(seen[:, None] == 1, onehot, probs)
    path = tmp_path / f"{name}.npz"
    write_shard(path, {"inputs": quantise(probs), "gt": gt, "observed": seen, "poses": np.zeros((count, 3)),
                       "episode": np.zeros(count, np.int32), "step": np.arange(count, dtype=np.int32)})
    return [path]


def test_training_resumes_after_a_kill_and_matches_an_uninterrupted_run(tmp_path):
    train, val = _synthetic_shard(tmp_path, "train", 8, 0), _synthetic_shard(tmp_path, "val", 4, 1)
    assert len(CropDataset(train)) == 8
    overrides = ["train.workers=1", "predictor.members=2", "predictor.base_channels=4", "mapping.crop_shape=[32,32]",
                 "predictor.threads=1", "train.batch_size=4", "train.max_epochs=2", "train.patience=5"]
    cfg, tcfg = load_train_config("train", overrides + [f"train.checkpoint={tmp_path / 'a.pt'}"])
    reference, _ = train_ensemble(cfg, tcfg, train, val, "fp", progress=False)

    class Killed(Exception):
        pass

    def kill_after_first_epoch(member, epoch):
        if (member, epoch) == (1, 0):
            raise Killed

    cfg, tcfg = load_train_config("train", overrides + [f"train.checkpoint={tmp_path / 'b.pt'}"])
    with pytest.raises(Killed):
        train_ensemble(cfg, tcfg, train, val, "fp", progress=False, after_epoch=kill_after_first_epoch)
    epochs_run = []
    resumed, summary = train_ensemble(cfg, tcfg, train, val, "fp", progress=False,
                                      after_epoch=lambda m, e: epochs_run.append((m, e)))
    assert epochs_run == [(1, 1)]  # only the missing epoch ran
    assert [m["epoch"] for m in summary["members"]] == [2, 2]
    for key, value in reference.state_dict().items():
        torch.testing.assert_close(resumed.state_dict()[key], value)


def test_shard_dir_depends_on_walk_settings(tmp_path):
    cfg, tcfg = _tiny_config(tmp_path)
    cfg2, tcfg2 = _tiny_config(tmp_path, ["train.store_every=3"])
    cfg3, tcfg3 = _tiny_config(tmp_path, ["train.train_scenes=5"])
    assert shard_dir(cfg, tcfg) != shard_dir(cfg2, tcfg2)
    assert shard_dir(cfg, tcfg) == shard_dir(cfg3, tcfg3)  # scene count only adds shards


def test_evaluation_writes_metrics_and_model_card(tmp_path):
    from upen_pipeline.mapping.predictor import pack_members, save_weights
    from upen_pipeline.train import evaluate_and_document

    val = CropDataset(_synthetic_shard(tmp_path, "val", 4, 1))
    cfg, tcfg = load_train_config("train", ["predictor.base_channels=4", "mapping.crop_shape=[32,32]",
                                            "predictor.threads=1"])
    arch = Architecture(base_channels=4, crop_shape=(32, 32))
    model = pack_members([init_model(arch, seed=s) for s in range(3)]).eval()
    weights = tmp_path / "w.safetensors"
    save_weights(model, weights)
    report = evaluate_and_document(model, weights, cfg, tcfg, val)
    m = report["metrics"]
    assert m["hidden_cells"] == int(((val.gt != UNKNOWN) & ~val.observed.bool()).sum())
    assert m["hidden"]["no_prediction"]["accuracy"] == 0.0 and m["hidden"]["no_prediction"]["miou"] == 0.0
    free_share = float((val.gt[(val.gt != UNKNOWN) & ~val.observed.bool()] == FREE).float().mean())
    assert m["hidden"]["all_free"]["accuracy"] == pytest.approx(free_share)
    assert len(m["hidden"]["members"]) == 3 and 0.0 <= m["calibration"]["ece_occupied"] <= 1.0
    assert (tmp_path / "metrics.json").is_file()
    card = (tmp_path / "MODEL_CARD.md").read_text()
    assert "all unobserved = free" in card and f"{m['hidden_cells']:,}" in card


@pytest.mark.slow
def test_parallel_generation_matches_serial(tmp_path):
    shards = {}
    for workers in (1, 2):
        cfg, tcfg = _tiny_config(tmp_path / f"w{workers}", [f"train.workers={workers}"])
        shards[workers] = generate_split("train", 2, cfg, tcfg, progress=False)
    for serial, parallel in zip(shards[1], shards[2]):
        assert serial.read_bytes() == parallel.read_bytes()
