"""Training of the occupancy-predictor ensemble: data generation, training, evaluation, model card.

    python -m upen_pipeline.train --config configs/train.yaml [--workers 2] [--max-minutes 30]
    python -m upen_pipeline.train --evaluate [--weights path.safetensors]

Data (as the paper): the robot walks geodesic shortest paths between random navigable points of
procedural scenes with the real action set (turn until the heading to a look-ahead point on the path
is within half a turn step, else move forward), the observed map is accumulated along the walk
(depth rendering -> ground projection -> ObservedMap fusion at the true pose), and every
`store_every` steps one (egocentric observed-map crop, GT crop at the same pose) pair is stored.
Shards (one per scene) are written deterministically, so the same seed gives byte-identical files.

Training: each ensemble member is a 1-member GroupedUNet trained with its own init seed on its own
random 70 % subset of the training samples (cross-entropy, GT-unknown cells ignored, Adam, mirror
augmentation), validated every epoch with early stopping; the best epochs are packed into one grouped
ensemble. A checkpoint after every epoch makes a killed run continue where it stopped.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import math
import os
import sys
import time
import zipfile
import zlib
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field
from tqdm import tqdm

from upen_pipeline.config import Config, config_tree, parse_override, set_dotted, validate
from upen_pipeline.geometry import wrap_angle
from upen_pipeline.mapping.predictor import (
    Architecture,
    Ensemble,
    GroupedUNet,
    architecture_from_config,
    init_model,
    load_weights,
    pack_members,
    resolve_weights_path,
    save_weights,
)

UNKNOWN, OCCUPIED, FREE = 0, 1, 2
SHARD_KEYS = ("inputs", "gt", "observed", "poses", "episode", "step")


class TrainConfig(BaseModel):
    """The `train:` section of configs/train.yaml."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # data
    train_scenes: int = Field(60, ge=1)
    val_scenes: int = Field(10, ge=1)
    episodes_per_scene: int = Field(2, ge=1)
    steps_per_episode: int = Field(200, ge=1)
    store_every: int = Field(10, ge=1)
    min_goal_distance: float = Field(2.0, ge=0.0)  # geodesic, metres
    lookahead: float = Field(0.5, gt=0.0)  # metres along the path the heading aims at
    data_dir: str = "runs/train/data"
    workers: int = Field(2, ge=1)  # processes for data generation and for training members in parallel
    threads: int = Field(1, ge=1)  # torch threads per training process
    # optimisation
    bootstrap_fraction: float = Field(0.7, gt=0.0, le=1.0)
    batch_size: int = Field(16, ge=1)
    lr: float = Field(1e-3, gt=0.0)
    weight_decay: float = Field(0.0, ge=0.0)
    max_epochs: int = Field(30, ge=1)
    patience: int = Field(3, ge=1)
    mirror_augment: bool = True
    max_minutes: float | None = Field(None, gt=0.0)  # training time budget for all members together
    checkpoint: str = "runs/train/checkpoint.pt"
    out: str = "upen_pipeline/weights/occupancy_ensemble.safetensors"


def load_train_config(path: str | Path | None, overrides: list[str] | None = None) -> tuple[Config, TrainConfig]:
    """(pipeline Config, TrainConfig) from a YAML with a `train:` section; 'train.x=v' overrides go to it."""
    overrides = list(overrides or [])
    tree, source = config_tree(path, [o for o in overrides if not o.startswith("train.")])
    train_tree = tree.pop("train", {}) or {}
    for text in overrides:
        if text.startswith("train."):
            key, value = parse_override(text[len("train."):])
            set_dotted(train_tree, key, value)
    return validate(Config, tree, source), validate(TrainConfig, train_tree, source, prefix="train.")


# ----------------------------------------------------------------------------------------------
# Data generation


def data_fingerprint(cfg: Config, tcfg: TrainConfig) -> str:
    """Hash of every setting the samples depend on (shards live under data_dir/<hash>)."""
    keys = ("episodes_per_scene", "steps_per_episode", "store_every", "min_goal_distance", "lookahead")
    payload = {
        "seed": cfg.seed,
        "scene": cfg.scene.model_dump(mode="json"),
        "sensor": cfg.sensor.model_dump(mode="json"),
        "robot": cfg.robot.model_dump(mode="json"),
        "mapping": cfg.mapping.model_dump(mode="json"),
        "walk": {k: getattr(tcfg, k) for k in keys},
        "version": 1,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


def shard_dir(cfg: Config, tcfg: TrainConfig) -> Path:
    return Path(tcfg.data_dir) / data_fingerprint(cfg, tcfg)


def shard_path(directory: Path, scene_name: str) -> Path:
    return directory / f"{scene_name.replace(':', '_')}.npz"


def write_shard(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """A compressed .npz with fixed zip timestamps and member order: same arrays, same bytes."""
    tmp = path.with_suffix(".npz.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key in sorted(arrays):
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, buffer.getvalue())
    tmp.replace(path)


def read_shard(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in SHARD_KEYS}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
        raise ValueError(f"data shard '{path}' is damaged or incomplete ({str(e).splitlines()[0]})") from None
    return arrays


def quantise(probs: np.ndarray) -> np.ndarray:
    return np.rint(np.clip(probs, 0.0, 1.0) * 255.0).astype(np.uint8)


def dequantise(q: torch.Tensor) -> torch.Tensor:
    """uint8 (B, 3, H, W) -> float32 distributions (renormalised: rounding breaks the sum)."""
    x = q.float()
    return x / x.sum(dim=1, keepdim=True).clamp_min(1.0)


class PathFollower:
    """Discrete actions along a waypoint path: turn until aligned within half a turn step, then forward."""

    def __init__(self, path: np.ndarray, turn_rad: float, lookahead_m: float):
        self.path, self.turn, self.index = path, turn_rad, 0
        spacing = np.linalg.norm(np.diff(path, axis=0), axis=1).mean() if len(path) > 1 else 1.0
        self.lookahead = max(1, int(np.rint(lookahead_m / max(spacing, 1e-6))))

    def action(self, pose: np.ndarray):
        from upen_pipeline.sim.robot import Action

        window = self.path[self.index: self.index + 4 * self.lookahead]
        self.index += int(np.argmin(np.linalg.norm(window - pose[:2], axis=1)))
        target = self.path[min(self.index + self.lookahead, len(self.path) - 1)]
        error = wrap_angle(math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])
        if abs(error) > self.turn / 2 + 1e-9:
            return Action.TURN_LEFT if error > 0 else Action.TURN_RIGHT
        return Action.MOVE_FORWARD


def _new_goal(nav, pose, component, rng, min_distance: float):
    """A navigable goal in the robot's component at least `min_distance` (geodesic) away, and the path."""
    for _ in range(20):
        goal = nav.sample_navigable(rng, component)
        path = nav.shortest_path(pose[:2], goal)
        if len(path) > 1 and nav.geodesic_distance(pose[:2], goal) >= min_distance:
            return goal, path
    return None, None


def _start_robot(geometry, robot_cfg, rng):
    """A Robot at a random collision-free pose of the scene's largest navigable component."""
    from upen_pipeline.sim.robot import Robot

    component = geometry.navigable.largest_component()
    for _ in range(50):
        xy = geometry.navigable.sample_navigable(rng, component)
        pose = np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)])
        try:
            return Robot(geometry.clearance, robot_cfg, pose=pose)
        except ValueError:  # navigable on the 5 cm grid but touching geometry on the finer collision grid
            continue
    raise ValueError(f"scene '{geometry.scene.name}': found no collision-free start pose")


def generate_scene_samples(scene_name: str, cfg: Config, tcfg: TrainConfig) -> dict[str, np.ndarray]:
    """All stored (input crop, GT crop) pairs of one scene; deterministic given cfg.seed and the name."""
    from upen_pipeline.mapping.fusion import ObservedMap
    from upen_pipeline.mapping.grid import crop
    from upen_pipeline.mapping.projection import DepthProjector
    from upen_pipeline.sim.geodesic import SceneGeometry
    from upen_pipeline.sim.renderer import DepthRenderer
    from upen_pipeline.sim.scenes import load_scene

    rng = np.random.default_rng([cfg.seed, zlib.crc32(scene_name.encode())])
    scene = load_scene(scene_name, cfg.scene)
    geometry = SceneGeometry.from_scene(scene, cfg)
    renderer = DepthRenderer(scene, cfg.sensor, seed=int(rng.integers(2**31)))
    projector = DepthProjector(cfg.sensor, cfg.mapping)
    nav, crop_shape, turn = geometry.navigable, tuple(cfg.mapping.crop_shape), math.radians(cfg.robot.turn_deg)
    out: dict[str, list] = {k: [] for k in SHARD_KEYS}

    for episode in range(tcfg.episodes_per_scene):
        observed = ObservedMap(geometry.spec, cfg.mapping)
        robot = _start_robot(geometry, cfg.robot, rng)
        pose = robot.pose
        component = nav.component_mask(pose[:2])
        follower, stuck = None, 0
        for step in range(tcfg.steps_per_episode + 1):
            if step > 0:
                if follower is None or np.linalg.norm(pose[:2] - follower.path[-1]) < cfg.robot.forward_step or stuck >= 2:
                    _, path = _new_goal(nav, pose, component, rng, tcfg.min_goal_distance)
                    if path is None:
                        break
                    follower, stuck = PathFollower(path, turn, tcfg.lookahead), 0
                result = robot.step(follower.action(pose))
                stuck = stuck + 1 if result.collided else 0
                pose = result.pose
            projection = projector.project(renderer.render(pose))
            observed.update(projection.probs, projection.observed, pose)
            if step > 0 and step % tcfg.store_every == 0:
                out["inputs"].append(quantise(observed.egocentric(pose, crop_shape)))
                out["gt"].append(crop(geometry.gt[None], geometry.spec, pose, crop_shape, order=0, fill=UNKNOWN)[0])
                seen = crop(observed.observed[None].astype(np.uint8), geometry.spec, pose, crop_shape, order=0, fill=0)
                out["observed"].append(seen[0])
                out["poses"].append(pose.copy())
                out["episode"].append(episode)
                out["step"].append(step)
    h, w = crop_shape
    empty = {"inputs": (0, 3, h, w), "gt": (0, h, w), "observed": (0, h, w), "poses": (0, 3), "episode": (0,), "step": (0,)}
    dtypes = {"inputs": np.uint8, "gt": np.uint8, "observed": np.uint8, "poses": np.float64, "episode": np.int32,
              "step": np.int32}
    return {k: (np.stack(v).astype(dtypes[k]) if v else np.zeros(empty[k], dtypes[k])) for k, v in out.items()}


def _generate_task(task: tuple[str, str, dict, dict]) -> tuple[str, int]:
    scene_name, path, cfg_dict, tcfg_dict = task
    torch.set_num_threads(1)
    arrays = generate_scene_samples(scene_name, Config.model_validate(cfg_dict), TrainConfig.model_validate(tcfg_dict))
    write_shard(Path(path), arrays)
    return scene_name, len(arrays["gt"])


def generate_split(split: str, count: int, cfg: Config, tcfg: TrainConfig, workers: int | None = None,
                   progress: bool = True) -> list[Path]:
    """Write the shards of `count` scenes of `split` (existing complete shards are kept); returns their paths."""
    from upen_pipeline.sim.scenes import resolve_scenes

    directory = shard_dir(cfg, tcfg)
    directory.mkdir(parents=True, exist_ok=True)
    names = resolve_scenes(split, count)
    paths = [shard_path(directory, n) for n in names]
    todo = [(n, str(p), cfg.model_dump(mode="json"), tcfg.model_dump(mode="json"))
            for n, p in zip(names, paths) if not p.is_file()]
    workers = workers or tcfg.workers
    started = time.perf_counter()
    bar = tqdm(total=len(todo), desc=f"data {split}", unit="scene", disable=not progress or not todo)
    if workers <= 1 or len(todo) <= 1:
        for task in todo:
            _generate_task(task)
            bar.update()
    else:  # spawn: Open3D and torch are not fork-safe
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            for _ in pool.map(_generate_task, todo):
                bar.update()
    bar.close()
    if todo:  # keep the cost of making the data next to it (the model card reports it)
        timing_path = directory / "generation_seconds.json"
        timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
        timing[split] = timing.get(split, 0.0) + time.perf_counter() - started
        timing_path.write_text(json.dumps(timing, indent=1, sort_keys=True))
    return paths


def generation_seconds(cfg: Config, tcfg: TrainConfig) -> float:
    path = shard_dir(cfg, tcfg) / "generation_seconds.json"
    return float(sum(json.loads(path.read_text()).values())) if path.is_file() else 0.0


def count_samples(paths: list[Path]) -> int:
    total = 0
    for path in paths:
        try:
            with np.load(path, allow_pickle=False) as data:
                total += len(data["step"])
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            raise ValueError(f"data shard '{path}' is damaged or incomplete ({str(e).splitlines()[0]})") from None
    return total


class CropDataset:
    """Samples of a list of shards held in memory (uint8)."""

    def __init__(self, paths: list[Path]):
        shards = [read_shard(p) for p in paths]
        if not shards or sum(len(s["gt"]) for s in shards) == 0:
            raise ValueError(f"no samples in the data shards ({len(paths)} files)")
        self.inputs = torch.from_numpy(np.concatenate([s["inputs"] for s in shards]))
        self.gt = torch.from_numpy(np.concatenate([s["gt"] for s in shards]))
        self.observed = torch.from_numpy(np.concatenate([s["observed"] for s in shards]))

    def __len__(self) -> int:
        return len(self.gt)

    def batch(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(float inputs (B, 3, H, W), int64 targets (B, H, W), bool observed (B, H, W))."""
        return dequantise(self.inputs[index]), self.gt[index].long(), self.observed[index].bool()


# ----------------------------------------------------------------------------------------------
# Training


def mirror(x: torch.Tensor, target: torch.Tensor, flip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror the selected samples left-right about the agent row (H//2); the row without a source becomes unknown.

    With an even crop, row r mirrors onto row H - r, so the flipped crop is shifted by one row.
    """
    if not bool(flip.any()):
        return x, target
    x, target = x.clone(), target.clone()
    fx = torch.roll(torch.flip(x[flip], dims=[-2]), shifts=1, dims=-2)
    ft = torch.roll(torch.flip(target[flip], dims=[-2]), shifts=1, dims=-2)
    fx[:, :, 0] = torch.tensor([1.0, 0.0, 0.0])[:, None]
    ft[:, 0] = UNKNOWN
    x[flip], target[flip] = fx, ft
    return x, target


def masked_cross_entropy(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy over cells whose GT is known (GT-unknown cells are ignored); logits (B, 3, H, W)."""
    return F.cross_entropy(logits, target, ignore_index=UNKNOWN)


def train_steps(model: GroupedUNet, optimizer: torch.optim.Optimizer, x: torch.Tensor, target: torch.Tensor) -> float:
    """One optimisation step of a 1-member model on a batch; returns the loss."""
    model.train()
    loss = masked_cross_entropy(model(x)[:, 0], target)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


@torch.inference_mode()
def validation_loss(model: GroupedUNet, data: CropDataset, batch_size: int = 32) -> float:
    model.eval()
    total, count = 0.0, 0
    for start in range(0, len(data), batch_size):
        x, target, _ = data.batch(torch.arange(start, min(start + batch_size, len(data))))
        known = int((target != UNKNOWN).sum())
        if known:
            total += float(F.cross_entropy(model(x)[:, 0], target, ignore_index=UNKNOWN, reduction="sum"))
            count += known
    return total / max(count, 1)


def member_subset(n_samples: int, fraction: float, seed: int, member_index: int) -> np.ndarray:
    """The member's own random subset (without replacement, as the authors' dataset_percentage)."""
    rng = np.random.default_rng([seed, 7919, member_index])
    return np.sort(rng.choice(n_samples, size=max(1, int(np.rint(fraction * n_samples))), replace=False))


def _save_checkpoint(path: Path, state: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def run_id(cfg: Config, tcfg: TrainConfig, fingerprint: str, n_train: int) -> str:
    """Identity of a training run: a checkpoint is resumed only when this matches."""
    arch = architecture_from_config(cfg.predictor, cfg.mapping)
    settings = tcfg.model_dump(exclude={"max_minutes", "workers", "threads", "out", "checkpoint", "data_dir"})
    payload = [fingerprint, arch.to_json(), cfg.predictor.members, cfg.seed, n_train, settings]
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


def member_checkpoint(tcfg: TrainConfig, member_index: int) -> Path:
    path = Path(tcfg.checkpoint)
    return path.with_name(f"{path.stem}_member{member_index}{path.suffix}")


def train_member(k: int, cfg: Config, tcfg: TrainConfig, train: CropDataset, val: CropDataset, run: str,
                 budget_s: float | None, progress: bool = True, after_epoch=None) -> dict:
    """Train member k (own init seed, own subset) with early stopping; resumes from its checkpoint.

    Returns the member's record (history, best epoch, best state). `budget_s` bounds the member's
    total training seconds (checked between batches); after_epoch(k, epoch) runs once each epoch's
    checkpoint is on disk.
    """
    torch.set_num_threads(tcfg.threads)
    arch = architecture_from_config(cfg.predictor, cfg.mapping)
    ckpt = member_checkpoint(tcfg, k)
    model = init_model(arch, seed=cfg.seed * 1000 + k)
    optimizer = torch.optim.Adam(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    record = {"epoch": 0, "best_val": float("inf"), "best_epoch": -1, "bad_epochs": 0, "done": False,
              "stop_reason": None, "history": [], "best_state": None, "seconds": 0.0, "samples_seen": 0}
    if ckpt.is_file():
        saved = torch.load(ckpt, weights_only=False)
        if saved.get("run_id") == run:
            record = saved["record"]
            model.load_state_dict(saved["model"])
            optimizer.load_state_dict(saved["optimizer"])
            if progress:
                print(f"member {k}: resuming after epoch {record['epoch'] - 1} from {ckpt}", file=sys.stderr)
        elif progress:
            print(f"member {k}: checkpoint {ckpt} is from another configuration, starting afresh", file=sys.stderr)
    subset = torch.from_numpy(member_subset(len(train), tcfg.bootstrap_fraction, cfg.seed, k))
    while not record["done"]:
        started = time.perf_counter()
        epoch = record["epoch"]
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + k * 1009 + epoch)  # per-epoch: resumable
        order = subset[torch.randperm(len(subset), generator=gen)]
        flips = torch.rand(len(order), generator=gen) < 0.5
        losses, out_of_time = [], False
        starts = range(0, max(len(order) - tcfg.batch_size, 0) + 1, tcfg.batch_size)
        bar = tqdm(starts, desc=f"member {k} epoch {epoch}", unit="batch", leave=False, disable=not progress)
        for start in bar:
            if budget_s is not None and record["seconds"] + time.perf_counter() - started >= budget_s:
                out_of_time = True
                break
            index = order[start: start + tcfg.batch_size]
            x, target, _ = train.batch(index)
            if tcfg.mirror_augment:
                x, target = mirror(x, target, flips[start: start + tcfg.batch_size])
            if (target != UNKNOWN).any():
                losses.append(train_steps(model, optimizer, x, target))
                record["samples_seen"] += len(index)
                bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}")
        bar.close()
        val_loss = validation_loss(model, val) if losses else float("inf")
        record["history"].append({"epoch": epoch, "batches": len(losses), "val_loss": val_loss,
                                  "train_loss": float(np.mean(losses)) if losses else None})
        record["epoch"] = epoch + 1
        if val_loss < record["best_val"] - 1e-4:
            record.update(best_val=val_loss, best_epoch=epoch, bad_epochs=0,
                          best_state={n: t.clone() for n, t in model.state_dict().items()})
        else:
            record["bad_epochs"] += 1
        record["seconds"] += time.perf_counter() - started
        reasons = [("patience", record["bad_epochs"] >= tcfg.patience), ("max_epochs", record["epoch"] >= tcfg.max_epochs),
                   ("time_budget", out_of_time or (budget_s is not None and record["seconds"] >= budget_s))]
        record["stop_reason"] = next((name for name, hit in reasons if hit), None)
        record["done"] = record["stop_reason"] is not None
        if record["done"] and record["best_state"] is None:  # not even one batch fitted: keep what there is
            record["best_state"] = {n: t.clone() for n, t in model.state_dict().items()}
        _save_checkpoint(ckpt, {"run_id": run, "record": record, "model": model.state_dict(),
                                "optimizer": optimizer.state_dict()})
        if progress:
            train_loss = record["history"][-1]["train_loss"]
            print(f"member {k} epoch {epoch}: {len(losses)} batches, train loss "
                  f"{float('nan') if train_loss is None else train_loss:.4f}, val loss {val_loss:.4f}, "
                  f"{record['seconds']:.0f} s in all", file=sys.stderr)
        if after_epoch is not None:
            after_epoch(k, epoch)
    return record


def _train_member_task(task) -> dict:
    k, cfg_dict, tcfg_dict, train_paths, val_paths, run, budget_s, progress = task
    cfg, tcfg = Config.model_validate(cfg_dict), TrainConfig.model_validate(tcfg_dict)
    return train_member(k, cfg, tcfg, CropDataset(train_paths), CropDataset(val_paths), run, budget_s, progress)


def train_ensemble(cfg: Config, tcfg: TrainConfig, train_paths: list[Path], val_paths: list[Path], fingerprint: str,
                   progress: bool = True, after_epoch=None) -> tuple[GroupedUNet, dict]:
    """Train every member and pack the best epochs into one grouped ensemble.

    Members train in `tcfg.workers` processes of `tcfg.threads` threads (on a shared 2-core machine
    two 1-thread processes beat one 2-thread process by far); `tcfg.max_minutes` is the wall-clock
    budget of the whole ensemble, shared out evenly. With one worker everything runs in this process
    and after_epoch(member, epoch) is called after each checkpoint.
    """
    members = cfg.predictor.members
    workers = max(1, min(tcfg.workers, members))
    budget_s = None if tcfg.max_minutes is None else tcfg.max_minutes * 60.0 * workers / members
    n_train, n_val = count_samples(train_paths), count_samples(val_paths)
    run = run_id(cfg, tcfg, fingerprint, n_train)
    wall_started = time.perf_counter()
    if workers == 1:
        train, val = CropDataset(train_paths), CropDataset(val_paths)
        records = [train_member(k, cfg, tcfg, train, val, run, budget_s, progress, after_epoch)
                   for k in range(members)]
    else:
        tasks = [(k, cfg.model_dump(mode="json"), tcfg.model_dump(mode="json"), train_paths, val_paths, run,
                  budget_s, progress) for k in range(members)]
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            records = list(pool.map(_train_member_task, tasks))
    arch = architecture_from_config(cfg.predictor, cfg.mapping)
    singles = []
    for record in records:
        single = GroupedUNet(arch, members=1)
        single.load_state_dict(record["best_state"])
        singles.append(single)
    summary = {
        "members": [{key: v for key, v in r.items() if key != "best_state"} for r in records],
        "train_seconds": float(sum(r["seconds"] for r in records)),
        "train_wall_seconds": time.perf_counter() - wall_started,  # this invocation only (not earlier resumed parts)
        "train_workers": workers,
        "train_threads": tcfg.threads,
        "train_samples": n_train,
        "val_samples": n_val,
        "subset_size": len(member_subset(n_train, tcfg.bootstrap_fraction, cfg.seed, 0)),
    }
    return pack_members(singles).eval(), summary


# ----------------------------------------------------------------------------------------------
# Evaluation


def _class_scores(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """Accuracy (an unknown prediction counts as wrong) and IoU of occupied / free over the given cells."""
    scores = {"accuracy": float(np.mean(pred == gt)) if len(gt) else float("nan")}
    for name, k in (("occupied", OCCUPIED), ("free", FREE)):
        union = np.sum((pred == k) | (gt == k))
        scores[f"iou_{name}"] = float(np.sum((pred == k) & (gt == k)) / union) if union else float("nan")
    scores["miou"] = float(np.nanmean([scores["iou_occupied"], scores["iou_free"]]))
    return scores


def expected_calibration_error(prob: np.ndarray, label: np.ndarray, bins: int = 10) -> tuple[float, list[dict]]:
    """ECE of a binary probability (equal-width bins) and the reliability table."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(prob, edges[1:-1]), 0, bins - 1)
    ece, table = 0.0, []
    for b in range(bins):
        sel = which == b
        if sel.any():
            conf, freq = float(prob[sel].mean()), float(label[sel].mean())
            ece += sel.mean() * abs(conf - freq)
            table.append({"bin": [float(edges[b]), float(edges[b + 1])], "cells": int(sel.sum()),
                          "mean_prob": conf, "frequency": freq})
    return float(ece), table


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


@torch.inference_mode()
def evaluate_ensemble(ensemble: Ensemble, data: CropDataset, batch_size: int = 8, seed: int = 0) -> dict:
    """Metrics on crop cells the observed map does not cover but the GT knows ("hidden" cells)."""
    hidden_gt, hidden_pred, hidden_pocc, hidden_var, member_pred = [], [], [], [], []
    known = {"gt": [], "ensemble": [], "observed_only": [], "observed_free": []}
    for start in range(0, len(data), batch_size):
        x, target, seen = data.batch(torch.arange(start, min(start + batch_size, len(data))))
        probs = ensemble.predict(x.numpy())  # (B, N, 3, H, W)
        mean = probs.mean(axis=1)
        pred = np.where(mean[:, OCCUPIED] >= mean[:, FREE], OCCUPIED, FREE)
        target, seen, x = target.numpy(), seen.numpy(), x.numpy()
        gt_known = target != UNKNOWN
        hidden = gt_known & ~seen
        hidden_gt.append(target[hidden])
        hidden_pred.append(pred[hidden])
        hidden_pocc.append(mean[:, OCCUPIED][hidden])
        hidden_var.append(probs[:, :, OCCUPIED].var(axis=1, ddof=1)[hidden]
                          if ensemble.members > 1 else np.zeros(int(hidden.sum()), np.float32))
        member_labels = np.where(probs[:, :, OCCUPIED] >= probs[:, :, FREE], OCCUPIED, FREE)  # (B, N, H, W)
        member_pred.append(member_labels.transpose(1, 0, 2, 3)[:, hidden])
        observed_label = np.where(x[:, OCCUPIED] >= x[:, FREE], OCCUPIED, FREE)
        known["gt"].append(target[gt_known])
        known["ensemble"].append(pred[gt_known])
        known["observed_only"].append(np.where(seen, observed_label, UNKNOWN)[gt_known])
        known["observed_free"].append(np.where(seen, observed_label, FREE)[gt_known])
    gt = np.concatenate(hidden_gt)
    pred = np.concatenate(hidden_pred)
    pocc = np.concatenate(hidden_pocc)
    var = np.concatenate(hidden_var)
    members = np.concatenate(member_pred, axis=1)
    is_occ = (gt == OCCUPIED).astype(np.float64)
    abs_error = np.abs(pocc - is_occ)
    wrong = (pred != gt).astype(np.float64)
    ece, reliability = expected_calibration_error(pocc, is_occ)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(gt), size=min(len(gt), 300_000), replace=False)
    order = np.argsort(var, kind="stable")
    decile = max(1, len(order) // 10)
    k_gt = np.concatenate(known["gt"])
    return {
        "samples": len(data),
        "hidden_cells": len(gt),
        "hidden_occupied_fraction": float(is_occ.mean()),
        "hidden": {
            "ensemble_mean": _class_scores(pred, gt),
            "members": [_class_scores(m, gt) for m in members],
            "no_prediction": _class_scores(np.full_like(gt, UNKNOWN), gt),
            "all_free": _class_scores(np.full_like(gt, FREE), gt),
        },
        "all_known_cells": {
            "cells": len(k_gt),
            "ensemble_mean": _class_scores(np.concatenate(known["ensemble"]), k_gt),
            "observed_only": _class_scores(np.concatenate(known["observed_only"]), k_gt),
            "observed_unobserved_free": _class_scores(np.concatenate(known["observed_free"]), k_gt),
        },
        "calibration": {"ece_occupied": ece, "reliability": reliability},
        "uncertainty": {
            "spearman_variance_vs_abs_error": spearman(var[pick], abs_error[pick]),
            "spearman_variance_vs_misclassified": spearman(var[pick], wrong[pick]),
            "error_rate_top_variance_decile": float(wrong[order[-decile:]].mean()),
            "error_rate_bottom_variance_decile": float(wrong[order[:decile]].mean()),
            "error_rate_all": float(wrong.mean()),
        },
    }


def time_batched_call(ensemble: Ensemble, repeats: int = 20) -> dict[str, float]:
    """Median / p90 wall time of one batched ensemble call on one crop (all members at once)."""
    crop = np.full((3, *ensemble.arch.crop_shape), 1.0 / 3.0, np.float32)
    for _ in range(3):
        ensemble.predict(crop)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        ensemble.predict(crop)
        times.append(time.perf_counter() - t)
    return {"median_ms": float(np.median(times) * 1e3), "p90_ms": float(np.percentile(times, 90) * 1e3),
            "threads": torch.get_num_threads(), "members": ensemble.members,
            "load_average": float(os.getloadavg()[0])}


# ----------------------------------------------------------------------------------------------
# Model card


def _row(name: str, s: dict) -> str:
    return (f"| {name} | {100 * s['accuracy']:.1f} | {100 * s['iou_occupied']:.1f} | {100 * s['iou_free']:.1f} | "
            f"{100 * s['miou']:.1f} |")


def write_model_card(path: Path, report: dict) -> None:
    """MODEL_CARD.md from the report (architecture, data, training, measured metrics)."""
    m, arch = report["metrics"], report["architecture"]
    hidden, allk, unc = m["hidden"], m["all_known_cells"], m["uncertainty"]
    head = "| prediction | accuracy % | IoU occupied % | IoU free % | mean IoU % |\n|---|---:|---:|---:|---:|"
    training = report.get("training", {})
    member_lines = "\n".join(
        f"- member {i}: {r['epoch']} epochs, best val loss {r['best_val']:.4f} at epoch {r['best_epoch']}, "
        f"stopped by {r.get('stop_reason')}, {r['seconds'] / 60:.1f} min"
        for i, r in enumerate(training.get("members", [])))
    timing = report.get("timing", {})
    beats = (hidden["ensemble_mean"]["accuracy"] > max(hidden["all_free"]["accuracy"], 0)
             and hidden["ensemble_mean"]["miou"] > max(hidden["all_free"]["miou"], hidden["no_prediction"]["miou"]))
    text = f"""# Occupancy-predictor ensemble (UPEN re-implementation)

File: `{report['weights']}` (sha256 of the tensor payload `{report['payload_sha256'][:16]}...`,
{report['parameters']:,} parameters in all, {report['file_bytes'] / 1e6:.2f} MB).

## What it does
Input: the egocentric {arch['crop']}x{arch['crop']} crop (5 cm cells, agent at cell ({arch['crop'] // 2}, \
{arch['crop'] // 2}) facing +col) of the observed
map, 3 class-probability channels (unknown, occupied, free). Output: per member, 3-class logits for
the whole crop; `Ensemble.predict` returns the softmax of all {arch['members']} members from one batched call.

## Architecture
A UNet per member: average-pool x{arch['downsample']} ({arch['crop'] // arch['downsample']}^2 cells of
{5 * arch['downsample']} cm), {arch['levels']} max-pool levels, channels {arch['channels']}, two 3x3
conv+BN+ReLU per block, bilinear upsampling, skip concatenation, 1x1 head, bilinear upsampling of
the logits back to {arch['crop']}^2. The members are packed into grouped convolutions (groups = members).
Why this size: with {timing.get('threads')} torch thread(s) the whole ensemble costs one call of
{timing.get('median_ms', float('nan')):.1f} ms median ({timing.get('p90_ms', float('nan')):.1f} ms p90)
per crop (measured by `--evaluate`, on a 2-core machine shared with other jobs, load average
{timing.get('load_average', float('nan')):.1f}), so it can run at every step; pooling to
10 cm costs little since walls are 10-20 cm thick and the observed input is blurry far away.

## Training data
Procedural `train` scenes ({report['data']['train_scenes']} scenes, {training.get('train_samples')} samples),
validation on `val` scenes ({report['data']['val_scenes']} scenes, {m['samples']} samples). Walks along geodesic
shortest paths between random navigable points with the real actions (0.25 m forward, 10 deg turns),
observed map accumulated by depth projection + log-odds fusion at the true pose, one sample every
{report['data']['store_every']} steps; GT crop = the scene GT cropped at the same pose (nearest).

## Training
Cross-entropy over occupied/free/unknown logits, GT-unknown cells ignored; Adam lr {report['train_config']['lr']},
batch {report['train_config']['batch_size']}, left-right mirror augmentation, early stopping (patience
{report['train_config']['patience']}) on the validation loss. Each member: own init seed and own random
{int(100 * report['train_config']['bootstrap_fraction'])}% subset ({training.get('subset_size')} samples).
Training: {training.get('train_seconds', 0) / 60:.1f} process-minutes in {training.get('train_workers')} parallel
{training.get('train_threads')}-thread processes ({training.get('train_wall_seconds', 0) / 60:.1f} min wall in the final invocation) on
2 shared cores; data generation {report.get('data_seconds', 0) / 60:.1f} min wall.
{member_lines}

## Validation metrics ({m['samples']} `val` crops)
Hidden cells: the crop cells the observed map does not cover but the GT knows
({m['hidden_cells']:,} cells, {100 * m['hidden_occupied_fraction']:.1f}% occupied). Accuracy counts an
unknown prediction as wrong; IoU per class, mean IoU = mean of occupied and free.

{head}
{_row('ensemble mean', hidden['ensemble_mean'])}
{_row('no prediction (unknown stays unknown)', hidden['no_prediction'])}
{_row('all unobserved = free', hidden['all_free'])}
""" + "\n".join(_row(f"member {i}", s) for i, s in enumerate(hidden["members"])) + f"""

All GT-known crop cells ({allk['cells']:,}; observed and hidden):

{head}
{_row('ensemble mean (network everywhere)', allk['ensemble_mean'])}
{_row('observed map only', allk['observed_only'])}
{_row('observed map, unobserved = free', allk['observed_unobserved_free'])}

Calibration: expected calibration error of the mean's P(occupied) on hidden cells (10 bins):
{100 * m['calibration']['ece_occupied']:.2f}%.

Is the ensemble variance informative? Spearman rank correlation between the per-cell variance of
P(occupied) across members and the mean's absolute error: {unc['spearman_variance_vs_abs_error']:.3f}
(vs misclassification: {unc['spearman_variance_vs_misclassified']:.3f}). Error rate in the
top-variance decile {100 * unc['error_rate_top_variance_decile']:.1f}% vs bottom decile
{100 * unc['error_rate_bottom_variance_decile']:.1f}% (all hidden cells {100 * unc['error_rate_all']:.1f}%).

Beats both references on hidden cells (accuracy and mean IoU): {'yes' if beats else 'NO'}.

## Limitations
Trained only on procedural box-world scenes (axis-aligned rooms, corridors, box furniture), with the
true pose and noise-free depth; real buildings, noisy depth or drifting poses are out of distribution.
Small data set and short training (CPU budget), so expect overconfidence on unusual layouts.

Reproduce: `make train` (config `configs/train.yaml`), `python -m upen_pipeline.train --evaluate`.
"""
    path.write_text(text)


def _report(model: GroupedUNet, weights_path: Path, cfg: Config, tcfg: TrainConfig, metrics: dict, timing: dict,
            training: dict | None, data_seconds: float) -> dict:
    from upen_pipeline.mapping.predictor import read_metadata

    arch: Architecture = model.arch
    return {
        "weights": weights_path.name,
        "payload_sha256": read_metadata(weights_path)["payload_sha256"] if weights_path.is_file() else "",
        "file_bytes": weights_path.stat().st_size if weights_path.is_file() else 0,
        "parameters": sum(p.numel() for p in model.parameters()),
        "architecture": {"members": model.members, "downsample": arch.downsample, "levels": arch.levels,
                         "channels": arch.channels(), "crop": arch.crop_shape[0]},
        "data": {"train_scenes": tcfg.train_scenes, "val_scenes": tcfg.val_scenes, "store_every": tcfg.store_every,
                 "episodes_per_scene": tcfg.episodes_per_scene, "steps_per_episode": tcfg.steps_per_episode},
        "train_config": tcfg.model_dump(mode="json"),
        "seed": cfg.seed,
        "training": training or {},
        "data_seconds": data_seconds,
        "metrics": metrics,
        "timing": timing,
    }


def evaluate_and_document(model: GroupedUNet, weights_path: Path, cfg: Config, tcfg: TrainConfig, val: CropDataset,
                          training: dict | None = None, data_seconds: float = 0.0) -> dict:
    """Evaluate on `val`, then write metrics.json and MODEL_CARD.md beside the weights."""
    ensemble = Ensemble(model, threads=cfg.predictor.threads)
    metrics = evaluate_ensemble(ensemble, val, seed=cfg.seed)
    timing = time_batched_call(ensemble)
    report = _report(model, weights_path, cfg, tcfg, metrics, timing, training, data_seconds)
    json_path = weights_path.with_name("metrics.json")
    if training is None and json_path.is_file():  # --evaluate alone keeps the training record
        previous = json.loads(json_path.read_text())
        report["training"], report["data_seconds"] = previous.get("training", {}), previous.get("data_seconds", 0.0)
    json_path.write_text(json.dumps(report, indent=2, sort_keys=True))
    write_model_card(weights_path.with_name("MODEL_CARD.md"), report)
    return report


# ----------------------------------------------------------------------------------------------
# Command line


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except (ValueError, FileNotFoundError) as e:  # bad input: one clear line, no traceback
        print(f"error: {e}", file=sys.stderr)
        return 2


def _main(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="python -m upen_pipeline.train", description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="train", help="YAML with a train: section (default configs/train.yaml)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override, e.g. train.lr=5e-4 or predictor.members=2")
    parser.add_argument("--workers", type=int, help="processes for data generation and for training members")
    parser.add_argument("--max-minutes", type=float, help="training time budget for all members together")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--generate-only", action="store_true", help="write the data shards and stop")
    parser.add_argument("--evaluate", action="store_true", help="only evaluate the weights on val, update the card")
    parser.add_argument("--weights", help="weights to evaluate (default: train.out)")
    parser.add_argument("--fresh", action="store_true", help="delete the member checkpoints and train afresh")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    overrides = list(args.set)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.max_minutes is not None:
        overrides.append(f"train.max_minutes={args.max_minutes}")
    if args.workers is not None:
        overrides.append(f"train.workers={args.workers}")
    try:
        cfg, tcfg = load_train_config(args.config, overrides)
    except (ValueError, FileNotFoundError) as e:
        parser.error(str(e))
    progress = not args.quiet
    started = time.perf_counter()
    val_paths = generate_split("val", tcfg.val_scenes, cfg, tcfg, progress=progress)
    if args.evaluate:
        weights = resolve_weights_path(args.weights) if args.weights else Path(tcfg.out)
        model = load_weights(weights)
        report = evaluate_and_document(model, weights, cfg, tcfg, CropDataset(val_paths))
        print(json.dumps({"hidden": report["metrics"]["hidden"]["ensemble_mean"], "timing": report["timing"]}))
        return 0
    train_paths = generate_split("train", tcfg.train_scenes, cfg, tcfg, progress=progress)
    data_seconds = time.perf_counter() - started
    if args.generate_only:
        print(f"data in {shard_dir(cfg, tcfg)} ({data_seconds:.0f} s)")
        return 0
    if args.fresh:
        for k in range(cfg.predictor.members):
            member_checkpoint(tcfg, k).unlink(missing_ok=True)
    model, summary = train_ensemble(cfg, tcfg, train_paths, val_paths, data_fingerprint(cfg, tcfg), progress)
    val_data = CropDataset(val_paths)
    data_seconds = generation_seconds(cfg, tcfg) or data_seconds
    out = Path(tcfg.out)
    training_record = {"config": tcfg.model_dump(mode="json"), "seed": cfg.seed,
                       "data_fingerprint": data_fingerprint(cfg, tcfg), **summary}
    save_weights(model, out, training=training_record)
    report = evaluate_and_document(model, out, cfg, tcfg, val_data, summary, data_seconds)
    print(json.dumps({"weights": str(out), "hidden": report["metrics"]["hidden"]["ensemble_mean"],
                      "timing": report["timing"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
