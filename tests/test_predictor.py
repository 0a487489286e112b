"""The grouped UNet ensemble: equivalence to separate models, inference shapes, safetensors I/O."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from upen_pipeline.config import load_config
from upen_pipeline.mapping.predictor import (
    DEFAULT_WEIGHTS,
    Architecture,
    Ensemble,
    GroupedUNet,
    init_model,
    load_ensemble,
    load_weights,
    member,
    pack_members,
    read_metadata,
    save_weights,
)

ARCH = Architecture()


def _members(count: int = 3) -> list[GroupedUNet]:
    """Members with distinct random weights AND non-trivial BatchNorm statistics."""
    models = []
    for seed in range(count):
        model = init_model(ARCH, seed=seed)
        gen = torch.Generator().manual_seed(100 + seed)
        with torch.no_grad():
            for mod in model.modules():
                if isinstance(mod, torch.nn.BatchNorm2d):
                    mod.running_mean.copy_(torch.rand(mod.num_features, generator=gen) - 0.5)
                    mod.running_var.copy_(torch.rand(mod.num_features, generator=gen) + 0.5)
                    mod.weight.copy_(torch.rand(mod.num_features, generator=gen) + 0.5)
                    mod.bias.copy_(torch.rand(mod.num_features, generator=gen) - 0.5)
        models.append(model.eval())
    return models


def _crop(seed: int = 0, batch: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    shape = (3, 160, 160) if batch is None else (batch, 3, 160, 160)
    logits = rng.normal(size=shape).astype(np.float32)
    e = np.exp(logits)
    return e / e.sum(axis=-3, keepdims=True)


def test_grouped_ensemble_equals_separate_models():
    singles = _members(3)
    packed = pack_members(singles).eval()
    x = torch.from_numpy(_crop(batch=2))
    with torch.no_grad():
        grouped = packed(x.repeat(1, 3, 1, 1))
        for i, single in enumerate(singles):
            np.testing.assert_allclose(grouped[:, i], single(x)[:, 0], atol=1e-4)
    assert not torch.allclose(grouped[:, 0], grouped[:, 1])  # members really differ


def test_grouped_members_take_their_own_inputs_and_gradients():
    singles = _members(2)
    packed = pack_members(singles).train()
    x = torch.from_numpy(_crop(batch=2))
    other = torch.from_numpy(_crop(seed=5, batch=2))
    out = packed(torch.cat([x, other], dim=1))  # member 0 sees x, member 1 sees `other`
    out[:, 0].sum().backward()
    grads = [p.grad for p in packed.parameters() if p.grad is not None]
    w = packed.encoder[0].layers[0].weight.grad
    assert grads and w[: w.shape[0] // 2].abs().sum() > 0
    assert w[w.shape[0] // 2:].abs().sum() == 0  # member 1 gets no gradient from member 0's loss
    packed.eval()  # the training pass moved the BN statistics: compare with the extracted member
    with torch.no_grad():
        packed_out = packed(torch.cat([x, other], 1))[:, 1]
        np.testing.assert_allclose(packed_out, member(packed, 1)(other)[:, 0], atol=1e-4)


def test_member_extraction_inverts_packing():
    singles = _members(3)
    packed = pack_members(singles)
    back = member(packed, 2)
    for key, value in singles[2].state_dict().items():
        torch.testing.assert_close(back.state_dict()[key], value)
    with pytest.raises(ValueError, match="out of range"):
        member(packed, 3)


def test_predict_shapes_and_probabilities_sum_to_one():
    ens = Ensemble(pack_members(_members(4)), threads=1)
    single = ens.predict(_crop())
    batch = ens.predict(_crop(batch=2))
    assert single.shape == (4, 3, 160, 160) and single.dtype == np.float32
    assert batch.shape == (2, 4, 3, 160, 160)
    np.testing.assert_allclose(single.sum(axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(batch[0], single, atol=1e-5)  # batching does not mix crops
    assert (single >= 0).all()


def test_fused_inference_matches_training_graph():
    packed = pack_members(_members(2)).eval()
    crop = _crop(batch=1)
    with torch.no_grad():
        reference = torch.softmax(packed(torch.from_numpy(crop).repeat(1, 2, 1, 1)), dim=2).numpy()
    for channels_last in (False, True):
        got = Ensemble(packed, threads=1, channels_last=channels_last).predict(crop)
        np.testing.assert_allclose(got, reference, atol=1e-5)


def test_predict_rejects_bad_crops():
    ens = Ensemble(pack_members(_members(1)), threads=1)
    with pytest.raises(ValueError, match=r"crop must be \(3, 160, 160\)"):
        ens.predict(np.zeros((3, 80, 80), np.float32))
    bad = _crop()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ens.predict(bad)


def test_architecture_validates_crop_divisibility():
    with pytest.raises(ValueError, match="divisible"):
        Architecture(crop_shape=(100, 100))


@pytest.fixture
def saved(tmp_path):
    model = pack_members(_members(2))
    path = tmp_path / "ens.safetensors"
    save_weights(model, path, training={"lr": 1e-3}, metrics={"acc": 0.5})
    return model, path


def test_safetensors_round_trip(saved):
    model, path = saved
    loaded = load_weights(path, expected=ARCH, members=2)
    for key, value in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[key], value, rtol=0, atol=0)
    meta = read_metadata(path)
    assert meta["members"] == "2" and '"lr": 0.001' in meta["training"] and len(meta["payload_sha256"]) == 64
    assert not path.with_suffix(".safetensors.tmp").exists()


def test_flipped_payload_bytes_fail_the_checksum(saved):
    _, path = saved
    data = bytearray(path.read_bytes())
    data[-100] ^= 0xFF  # inside the last tensor
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="checksum"):
        load_weights(path)


def test_flipped_header_bytes_are_reported(saved):
    _, path = saved
    data = bytearray(path.read_bytes())
    data[12:20] = b"\x00\xff" * 4  # inside the JSON header
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="damaged|not an upen"):
        load_weights(path)


def test_truncated_file_is_reported(saved):
    _, path = saved
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError, match="damaged|truncated") as info:
        load_weights(path)
    assert "\n" not in str(info.value)


def test_wrong_architecture_and_members_are_reported(tmp_path, saved):
    _, path = saved
    with pytest.raises(ValueError, match="base_channels 8 in file != 16 expected"):
        load_weights(path, expected=Architecture(base_channels=16))
    with pytest.raises(ValueError, match="2 ensemble members, the config asks for 4"):
        load_weights(path, members=4)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_weights(tmp_path / "missing.safetensors")


def test_tensors_not_matching_their_metadata_are_reported(tmp_path):
    from safetensors.torch import load_file, save_file

    from upen_pipeline.mapping.predictor import payload_sha256

    small = pack_members([init_model(Architecture(base_channels=4), seed=0)])
    path = tmp_path / "small.safetensors"
    save_weights(small, path)
    meta = read_metadata(path)
    meta["architecture"] = ARCH.to_json()  # claims base 8, holds base-4 tensors
    tensors = load_file(str(path))
    assert meta["payload_sha256"] == payload_sha256(tensors)
    save_file(tensors, str(path), metadata=meta)
    with pytest.raises(ValueError, match="does not match its architecture metadata"):
        load_weights(path)


def test_load_ensemble_from_config_path(saved):
    _, path = saved
    cfg = load_config(overrides=[f"predictor.weights={path}", "predictor.members=2", "predictor.threads=1"])
    ens = load_ensemble(cfg)
    assert ens.members == 2 and ens.predict(_crop()).shape == (2, 3, 160, 160)
    cfg = load_config(
        overrides=[f"predictor.weights={path}", "predictor.members=2", "predictor.base_channels=32"]
    )
    with pytest.raises(ValueError, match="base_channels"):
        load_ensemble(cfg)


def test_shipped_weights_load_and_predict():
    assert DEFAULT_WEIGHTS.is_file(), f"shipped weights {DEFAULT_WEIGHTS} are missing"
    cfg = load_config(overrides=["predictor.threads=1"])
    ens = load_ensemble(cfg)
    crop = np.full((3, 160, 160), 1.0 / 3.0, np.float32)
    crop[:, 70:90, 80:120] = np.array([0.0, 0.0, 1.0], np.float32)[:, None, None]  # observed free ahead
    probs = ens.predict(crop)
    assert probs.shape == (cfg.predictor.members, 3, 160, 160)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-5)
    mean = probs.mean(axis=0)
    assert mean[2, 75:85, 90:110].mean() > 0.5  # observed free stays free
