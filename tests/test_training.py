"""Training stages: deterministic data from the agent's own Mapper and controller, GT alignment, loss
masking, pickle-free resumable checkpoints, metrics, and a run that leaves the shipped weights alone."""

from __future__ import annotations

import hashlib
import math
import pickle
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from scipy import ndimage

from upen_pipeline.config import RobotConfig
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.mapping.grid import crop
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.mapping.predictor import Architecture, init_model, pack_members, save_weights
from upen_pipeline.training.checkpoint import MemberState, load_member_state, save_member_state
from upen_pipeline.training.config import load_train_config
from upen_pipeline.training.data import generate_split, shard_dir
from upen_pipeline.training.dataset import NO_TARGET, CropDataset, dequantise, mirror, quantise
from upen_pipeline.training.evaluate import class_scores, expected_calibration_error
from upen_pipeline.training.fit import masked_cross_entropy, member_checkpoint, train_ensemble, train_steps
from upen_pipeline.training.model_card import evaluate_and_document
from upen_pipeline.training.run_dir import PACKAGE_WEIGHTS_DIR, RunDirectory, install
from upen_pipeline.training.shards import read_shard, write_shard
from upen_pipeline.training.walk import GoalWalker, SceneWalks

TINY_DATA = ["sensor.width=64", "sensor.height=64", "train.episodes_per_scene=1",
             "train.steps_per_episode=24", "train.store_every=6", "train.workers=1"]
TINY_MODEL = ["predictor.members=2", "predictor.base_channels=4", "mapping.crop_shape=[32,32]",
              "predictor.threads=1"]


def _load(overrides):
    return load_train_config("train", overrides)


def _tiny_config(tmp_path, extra=()):
    return _load(TINY_DATA + [f"train.data_dir={tmp_path / 'data'}", *extra])


@pytest.fixture(scope="module")
def tiny_shards(tmp_path_factory):
    """One scene generated twice into separate directories."""
    shards = []
    for run in ("a", "b"):
        cfg, tcfg = _tiny_config(tmp_path_factory.mktemp(run))
        shards.append(generate_split("train", 1, cfg, tcfg, progress=False)[0])
    return cfg, tcfg, shards


# -- data ----------------------------------------------------------------------------------------


def test_tiny_generation_is_byte_identical(tiny_shards):
    _, _, (a, b) = tiny_shards
    assert a != b and a.read_bytes() == b.read_bytes()
    arrays = read_shard(a)
    assert len(arrays["gt"]) == 4 and list(arrays["step"]) == [6, 12, 18, 24]
    assert arrays["inputs"].shape == (4, 3, 160, 160) and arrays["inputs"].dtype == np.uint8


def test_gt_crops_agree_with_the_scene_gt(tiny_shards):
    from upen_pipeline.sim.catalog import load_scene
    from upen_pipeline.sim.geodesic import SceneGeometry

    cfg, _, (path, _) = tiny_shards
    arrays = read_shard(path)
    geometry = SceneGeometry.from_scene(load_scene("train:0", cfg.scene), cfg)
    res, (h, w) = cfg.mapping.resolution, cfg.mapping.crop_shape
    rows, cols = np.mgrid[0:h, 0:w]
    forward, left = (cols - w // 2) * res, (rows - h // 2) * res  # ego cell centres, agent at (h//2, w//2)
    for pose, gt_crop in zip(arrays["poses"], arrays["gt"], strict=True):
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
    _, _, (path, _) = tiny_shards
    arrays = read_shard(path)
    inputs, seen = arrays["inputs"].astype(float) / 255.0, arrays["observed"].astype(bool)
    assert seen.any(axis=(1, 2)).all()
    # never observed -> unknown. The input crop is bilinear and the mask nearest (which can skip an
    # isolated observed global cell of a rotated lattice), so test cells away from observed ones.
    far = np.stack([ndimage.binary_erosion(~s, np.ones((5, 5), bool), border_value=1) for s in seen])
    assert far.sum() > 1000 and np.mean(inputs[:, 0][far] > 0.99) > 0.999
    assert (1.0 - inputs[:, 0][seen]).mean() > 0.3  # observed cells carry class evidence (few rays at 64x64)
    assert seen.sum(axis=(1, 2))[-1] >= seen.sum(axis=(1, 2))[0] * 0.5  # the map accumulates along the walk


def test_observed_input_is_what_the_agents_mapper_builds(tiny_shards):
    """Replaying the walk's frames into a Mapper (the agent's fusion) gives the stored crops exactly."""
    cfg, tcfg, (path, _) = tiny_shards
    arrays = read_shard(path)
    walks = SceneWalks("train:0", cfg, tcfg)
    mapper = Mapper(cfg, ensemble=None, record=False, spec=walks.geometry.spec)
    stored = {int(s): i for i, s in enumerate(arrays["step"])}
    shape = tuple(cfg.mapping.crop_shape)
    for frame in walks.frames():
        mapper.integrate(frame.step, frame.depth, frame.pose)
        if frame.step in stored:
            i = stored[frame.step]
            np.testing.assert_array_equal(arrays["poses"][i], frame.pose)
            np.testing.assert_array_equal(
                arrays["inputs"][i], quantise(mapper.observed.egocentric(frame.pose, shape))
            )
            seen = crop(
                mapper.observed.observed[None].astype(np.uint8), mapper.spec, frame.pose, shape, order=0
            )[0]
            np.testing.assert_array_equal(arrays["observed"][i], seen)
    assert len(stored) == 4


def test_walk_moves_by_single_actions(tiny_shards):
    cfg, tcfg, _ = tiny_shards
    tcfg = tcfg.model_copy(update={"steps_per_episode": 80})
    frames = list(SceneWalks("train:0", cfg, tcfg).frames())
    assert [f.step for f in frames] == list(range(tcfg.steps_per_episode + 1))
    poses = np.array([f.pose for f in frames])
    moved = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    turned = np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2]))))
    turn = math.radians(cfg.robot.turn_deg)
    for m, t in zip(moved, turned, strict=True):
        assert (m <= cfg.robot.forward_step + 1e-9 and t < 1e-9) or (m < 1e-12 and abs(t - turn) < 1e-9)
    assert moved.sum() > 2.0  # it drives, not only turns


def test_goal_walker_drives_the_controller_to_far_goals():
    """A hand-built 1.5 m x 6 m room: the walker's goals are >= 3 m away and the controller gets there."""
    from upen_pipeline.sim.geodesic import NavigableGrid
    from upen_pipeline.sim.robot import Robot

    spec = GridSpec((0.0, 0.0), 0.05, (30, 120))
    gt = np.full(spec.shape, FREE, np.uint8)
    gt[[0, -1], :], gt[:, [0, -1]] = OCCUPIED, OCCUPIED
    navigable = NavigableGrid(gt, spec, 0.18)
    geometry = SimpleNamespace(spec=spec, gt=gt, navigable=navigable)
    robot = Robot(navigable.clearance, RobotConfig(), pose=(0.5, 0.75, 0.0))
    walker = GoalWalker(geometry, _load([])[0], 3.0, navigable.largest_component(), np.random.default_rng(0))
    pose, goals, reached = robot.pose, [], 0
    for _ in range(300):
        walker.notice(pose)
        previous = walker.goal
        action = walker.action(pose)
        if walker.goal is not previous:  # a new goal: was the last one reached?
            reached += previous is not None and np.hypot(*(previous - pose[:2])) <= 0.15
            goals.append((walker.goal, pose[:2].copy()))
        pose = robot.step(action).pose
    assert len(goals) >= 3 and reached >= 2
    for goal, start in goals:
        assert navigable.is_navigable(goal) and navigable.geodesic_distance(start, goal) >= 3.0


def test_shard_round_trip_and_damage(tmp_path):
    arrays = {"inputs": np.zeros((2, 3, 4, 4), np.uint8), "gt": np.ones((2, 4, 4), np.uint8),
              "observed": np.zeros((2, 4, 4), np.uint8), "poses": np.zeros((2, 3)),
              "episode": np.zeros(2, np.int32), "step": np.arange(2, dtype=np.int32)}
    path = tmp_path / "s.npz"
    write_shard(path, arrays)
    back = read_shard(path)
    for key, value in arrays.items():
        np.testing.assert_array_equal(back[key], value)
    path.write_bytes(path.read_bytes()[:50])
    with pytest.raises(ValueError, match="damaged or incomplete"):
        read_shard(path)


def test_shard_dir_depends_on_walk_settings(tmp_path):
    cfg, tcfg = _tiny_config(tmp_path)
    cfg2, tcfg2 = _tiny_config(tmp_path, ["train.store_every=3"])
    cfg3, tcfg3 = _tiny_config(tmp_path, ["train.train_scenes=5"])
    assert shard_dir(cfg, tcfg) != shard_dir(cfg2, tcfg2)
    assert shard_dir(cfg, tcfg) == shard_dir(cfg3, tcfg3)  # scene count only adds shards


# -- dataset, loss, steps ------------------------------------------------------------------------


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
    assert mt[0, 0].eq(NO_TARGET).all() and torch.equal(  # the row without a source: no label
        mx[0, :, 0], torch.tensor([1.0, 0, 0])[:, None].expand(3, w)
    )
    same_x, same_t = mirror(x, target, torch.tensor([False]))
    assert torch.equal(same_x, x) and torch.equal(same_t, target)


def test_void_class_is_learnt_only_when_asked():
    logits = torch.zeros(1, 3, 2, 2)
    logits[0, FREE] = 5.0  # confident "free" everywhere
    target = torch.tensor([[[FREE, FREE], [UNKNOWN, UNKNOWN]]])
    ignored = masked_cross_entropy(logits, target, void_class=False)
    learnt = masked_cross_entropy(logits, target, void_class=True)
    assert float(ignored) < 0.02 < float(learnt)  # outside cells called free cost only with the void class


def test_class_scores_and_calibration_known_answers():
    gt = np.array([1, 1, 2, 2])
    scores = class_scores(np.array([1, 2, 2, 0]), gt)
    assert scores["accuracy"] == 0.5
    assert scores["iou_occupied"] == 0.5 and scores["iou_free"] == pytest.approx(1 / 3)
    assert class_scores(np.zeros(4, int), gt)["miou"] == 0.0
    prob = np.array([0.05] * 10 + [0.95] * 10)
    label = np.array([0] * 10 + [1] * 10, float)
    assert expected_calibration_error(prob, label)[0] == pytest.approx(0.05)
    assert expected_calibration_error(np.ones(5), np.zeros(5))[0] == pytest.approx(1.0)


# -- config --------------------------------------------------------------------------------------


def test_train_config_errors_name_the_key():
    with pytest.raises(ValueError, match="unknown config key 'train.epochz'"):
        _load(["train.epochz=3"])
    with pytest.raises(ValueError, match="'mapping.resolution'"):
        _load(["mapping.resolution=-1"])


def test_training_never_names_a_package_path_for_its_output():
    # The weights go into the run directory; only --install writes into the package.
    with pytest.raises(ValueError, match="unknown config key 'train.out'"):
        load_train_config("train", ["train.out=upen_pipeline/weights/x.safetensors"])


# -- checkpoints, fitting ------------------------------------------------------------------------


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


def test_checkpoint_round_trip_needs_no_pickle(tmp_path, monkeypatch):
    """Saved and loaded without pickle; the restored optimizer takes exactly the same next step."""
    model = init_model(Architecture(base_channels=4, crop_shape=(32, 32)), seed=0)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    x, target = torch.rand(2, 3, 32, 32), torch.randint(0, 3, (2, 32, 32))
    train_steps(model, optimizer, x, target)
    best = {k: v.clone() for k, v in model.state_dict().items()}
    record = {"epoch": 1, "best_val": float("inf"), "history": [{"epoch": 0, "val_loss": 0.5}], "done": False}
    path = tmp_path / "member0.safetensors"
    save_member_state(
        path, MemberState("run-1", record, model.state_dict(), optimizer.state_dict()["state"], best)
    )

    def no_pickle(*args, **kwargs):
        raise AssertionError("the checkpoint must load without pickle")

    monkeypatch.setattr(pickle, "loads", no_pickle)
    monkeypatch.setattr(pickle, "load", no_pickle)
    monkeypatch.setattr(torch, "load", no_pickle)
    back = load_member_state(path)
    monkeypatch.undo()
    assert back.run_id == "run-1" and back.record == record
    for key, value in model.state_dict().items():
        assert torch.equal(back.model[key], value) and torch.equal(back.best[key], best[key])
    restored = init_model(Architecture(base_channels=4, crop_shape=(32, 32)), seed=1)
    restored.load_state_dict(back.model)
    restored_opt = torch.optim.Adam(restored.parameters(), lr=1e-2)
    restored_opt.load_state_dict(
        {"state": back.optimizer, "param_groups": restored_opt.state_dict()["param_groups"]}
    )
    train_steps(model, optimizer, x, target)
    train_steps(restored, restored_opt, x, target)
    for key, value in model.state_dict().items():
        assert torch.equal(restored.state_dict()[key], value)
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(ValueError, match="damaged"):
        load_member_state(path)


def test_training_resumes_after_a_kill_and_matches_an_uninterrupted_run(tmp_path):
    train, val = _synthetic_shard(tmp_path, "train", 8, 0), _synthetic_shard(tmp_path, "val", 4, 1)
    assert len(CropDataset(train)) == 8
    cfg, tcfg = _load(
        ["train.workers=1", *TINY_MODEL, "train.batch_size=4", "train.max_epochs=2", "train.patience=5"]
    )
    reference, _ = train_ensemble(cfg, tcfg, train, val, "fp", tmp_path / "a", progress=False)

    class Killed(Exception):
        pass

    def kill_after_first_epoch(member, epoch):
        if (member, epoch) == (1, 0):
            raise Killed

    with pytest.raises(Killed):
        train_ensemble(
            cfg, tcfg, train, val, "fp", tmp_path / "b", progress=False, after_epoch=kill_after_first_epoch
        )
    assert member_checkpoint(tmp_path / "b", 1).is_file()
    epochs_run = []
    resumed, summary = train_ensemble(cfg, tcfg, train, val, "fp", tmp_path / "b", progress=False,
                                      after_epoch=lambda m, e: epochs_run.append((m, e)))
    assert epochs_run == [(1, 1)]  # only the missing epoch ran
    assert [m["epoch"] for m in summary["members"]] == [2, 2]
    for key, value in reference.state_dict().items():
        torch.testing.assert_close(resumed.state_dict()[key], value)


def test_evaluation_writes_metrics_and_model_card(tmp_path):
    val = CropDataset(_synthetic_shard(tmp_path, "val", 4, 1))
    cfg, tcfg = _load(["predictor.base_channels=4", "mapping.crop_shape=[32,32]", "predictor.threads=1"])
    arch = Architecture(base_channels=4, crop_shape=(32, 32))
    model = pack_members([init_model(arch, seed=s) for s in range(3)]).eval()
    weights = tmp_path / "w.safetensors"
    save_weights(model, weights)
    report = evaluate_and_document(model, weights, cfg, tcfg, val, tmp_path / "run")
    m = report["metrics"]
    assert m["hidden_cells"] == int(((val.gt != UNKNOWN) & ~val.observed.bool()).sum())
    assert m["hidden"]["no_prediction"]["accuracy"] == 0.0 and m["hidden"]["no_prediction"]["miou"] == 0.0
    free_share = float((val.gt[(val.gt != UNKNOWN) & ~val.observed.bool()] == FREE).float().mean())
    assert m["hidden"]["all_free"]["accuracy"] == pytest.approx(free_share)
    assert len(m["hidden"]["members"]) == 3 and 0.0 <= m["calibration"]["ece_occupied"] <= 1.0
    assert (tmp_path / "run" / "metrics.json").is_file() and not (tmp_path / "metrics.json").exists()
    card = (tmp_path / "run" / "MODEL_CARD.md").read_text()
    assert "all unobserved = free" in card and f"{m['hidden_cells']:,}" in card


# -- run directory and command line --------------------------------------------------------------


def _package_weights_state() -> dict[str, tuple[str, int]]:
    files = [p for p in sorted(PACKAGE_WEIGHTS_DIR.iterdir()) if p.is_file()]
    return {p.name: (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns) for p in files}


def test_a_tiny_run_writes_only_its_run_directory(tmp_path, capsys):
    from upen_pipeline.cli.train import main

    before = _package_weights_state()
    run = tmp_path / "run"
    sets = [*TINY_DATA, *TINY_MODEL, f"train.data_dir={tmp_path / 'data'}", "train.train_scenes=1",
            "train.val_scenes=1", "train.batch_size=2", "train.max_epochs=1"]
    argv = ["--config", "train", "--out", str(run), "--quiet"] + [a for s in sets for a in ("--set", s)]
    assert main(argv) == 0
    out = RunDirectory(run)
    assert out.weights.is_file() and out.metrics.is_file() and out.card.is_file()
    checkpoints = sorted(p.name for p in out.checkpoints.iterdir())
    assert checkpoints == ["member0.safetensors", "member1.safetensors"]
    # re-evaluate the run's own weights
    assert main(argv + ["--evaluate", "--weights", str(out.weights)]) == 0
    assert main(["--out", str(PACKAGE_WEIGHTS_DIR / "run"), "--quiet"]) == 2  # never a run in the package
    assert "lies inside" in capsys.readouterr().err
    assert _package_weights_state() == before
    assert not (PACKAGE_WEIGHTS_DIR / "run").exists()


def test_install_copies_weights_metrics_and_card(tmp_path):
    run = RunDirectory(tmp_path / "run")
    run.root.mkdir()
    for path, text in ((run.weights, b"weights"), (run.metrics, b"{}"), (run.card, b"# card")):
        path.write_bytes(text)
    copies = install(run, tmp_path / "package")
    assert sorted(p.name for p in copies) == sorted(["MODEL_CARD.md", "metrics.json", run.weights.name])
    for copy in copies:
        assert copy.read_bytes() == (run.root / copy.name).read_bytes()
    run.card.unlink()
    with pytest.raises(FileNotFoundError, match="missing"):
        install(run, tmp_path / "other")
    assert not (tmp_path / "other").exists()  # nothing copied when the run is incomplete


def test_install_of_a_finished_run_ships_it_without_training_again(tmp_path, monkeypatch):
    import functools

    from upen_pipeline.cli import train as train_cli

    run = RunDirectory(tmp_path / "run")
    run.root.mkdir()
    for path, text in ((run.weights, b"weights"), (run.metrics, b"{}"), (run.card, b"# card")):
        path.write_bytes(text)
    monkeypatch.setattr(train_cli, "install", functools.partial(install, target_dir=tmp_path / "package"))
    monkeypatch.setattr(train_cli, "generate_split", lambda *a, **k: pytest.fail("must not train again"))
    assert train_cli.main(["--out", str(run.root), "--install", "--quiet"]) == 0
    assert (tmp_path / "package" / run.weights.name).read_bytes() == b"weights"


@pytest.mark.slow
def test_parallel_generation_matches_serial(tmp_path):
    shards = {}
    for workers in (1, 2):
        cfg, tcfg = _tiny_config(tmp_path / f"w{workers}", [f"train.workers={workers}"])
        shards[workers] = generate_split("train", 2, cfg, tcfg, progress=False)
    for serial, parallel in zip(shards[1], shards[2], strict=True):
        assert serial.read_bytes() == parallel.read_bytes()
