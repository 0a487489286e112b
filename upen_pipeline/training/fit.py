"""Fitting the ensemble: each member a 1-member GroupedUNet with its own init seed and data subset.

Cross-entropy (GT-unknown, i.e. outside the building, learnt as the void class unless
`train.void_class` is off), Adam, mirror augmentation, validation every epoch with
early stopping; the best epochs are packed into one grouped ensemble. A checkpoint after every epoch
makes a killed run continue exactly where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from upen_pipeline.config import Config
from upen_pipeline.map_classes import UNKNOWN
from upen_pipeline.mapping.predictor import GroupedUNet, architecture_from_config, init_model, pack_members
from upen_pipeline.training.checkpoint import (
    MemberState,
    load_member_state,
    optimizer_state,
    save_member_state,
)
from upen_pipeline.training.config import TrainConfig
from upen_pipeline.training.dataset import NO_TARGET, CropDataset, mirror, scene_of_samples
from upen_pipeline.training.shards import count_samples

MIN_IMPROVEMENT = 1e-4  # validation-loss gain that counts as better (early stopping)


def loss_targets(target: torch.Tensor, void_class: bool) -> torch.Tensor:
    """The labels the loss sees: with `void_class`, GT-unknown (outside the building) is a class to
    predict, as the paper's predictor does; without, it is ignored."""
    return target if void_class else torch.where(target == UNKNOWN, NO_TARGET, target)


def masked_cross_entropy(logits: torch.Tensor, target: torch.Tensor,
                         void_class: bool = False) -> torch.Tensor:
    """Mean cross-entropy over the labelled cells; logits (B, 3, H, W)."""
    return F.cross_entropy(logits, loss_targets(target, void_class), ignore_index=NO_TARGET)


def train_steps(
    model: GroupedUNet, optimizer: torch.optim.Optimizer, x: torch.Tensor, target: torch.Tensor,
    void_class: bool = False,
) -> float:
    """One optimisation step of a 1-member model on a batch; returns the loss."""
    model.train()
    loss = masked_cross_entropy(model(x)[:, 0], target, void_class)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


@torch.inference_mode()
def validation_loss(model: GroupedUNet, data: CropDataset, batch_size: int = 32,
                    void_class: bool = False) -> float:
    """Cross-entropy per labelled cell over all of `data`."""
    model.eval()
    total, count = 0.0, 0
    for start in range(0, len(data), batch_size):
        x, target, _ = data.batch(torch.arange(start, min(start + batch_size, len(data))))
        target = loss_targets(target, void_class)
        labelled = int((target != NO_TARGET).sum())
        if labelled:
            total += float(F.cross_entropy(model(x)[:, 0], target, ignore_index=NO_TARGET, reduction="sum"))
            count += labelled
    return total / max(count, 1)


def member_subset(scene_of: np.ndarray, fraction: float, seed: int, member_index: int,
                  by: str = "scene") -> np.ndarray:
    """The member's own random subset of sample indices, drawn without replacement: `fraction` of the
    scenes (all their samples) with by='scene', or of the samples (the authors' dataset_percentage)."""
    rng = np.random.default_rng([seed, 7919, member_index])
    if by == "sample":
        n = len(scene_of)
        return np.sort(rng.choice(n, size=max(1, int(np.rint(fraction * n))), replace=False))
    scenes = np.unique(scene_of)
    chosen = rng.choice(scenes, size=max(1, int(np.rint(fraction * len(scenes)))), replace=False)
    return np.flatnonzero(np.isin(scene_of, chosen))


def run_id(cfg: Config, tcfg: TrainConfig, fingerprint: str, n_train: int) -> str:
    """Identity of a training run: a checkpoint is resumed only when this matches."""
    arch = architecture_from_config(cfg.predictor, cfg.mapping)
    settings = tcfg.model_dump(exclude={"max_minutes", "workers", "threads", "data_dir"})
    payload = [fingerprint, arch.to_json(), cfg.predictor.members, cfg.seed, n_train, settings]
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


def member_checkpoint(checkpoint_dir: Path, member_index: int) -> Path:
    return Path(checkpoint_dir) / f"member{member_index}.safetensors"


@dataclass
class MemberResult:
    record: dict
    best_state: dict[str, torch.Tensor]


def _fresh_record() -> dict:
    return {"epoch": 0, "best_val": float("inf"), "best_epoch": -1, "bad_epochs": 0, "done": False,
            "stop_reason": None, "history": [], "seconds": 0.0, "samples_seen": 0}


def _log(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr)


class MemberTrainer:
    """Trains member k with early stopping, resuming from its checkpoint when that is of this run."""

    def __init__(self, k: int, cfg: Config, tcfg: TrainConfig, checkpoint: Path, run: str,
                 progress: bool = True):
        self.k, self.cfg, self.tcfg, self.run, self.progress = k, cfg, tcfg, run, progress
        self.checkpoint = checkpoint
        arch = architecture_from_config(cfg.predictor, cfg.mapping)
        self.model = init_model(arch, seed=cfg.seed * 1000 + k)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
        self.record, self.best_state = _fresh_record(), None
        if checkpoint.is_file():
            self._resume(load_member_state(checkpoint))

    def _resume(self, saved: MemberState) -> None:
        if saved.run_id != self.run:
            _log(self.progress, f"member {self.k}: checkpoint {self.checkpoint} is from another "
                                "configuration, starting afresh")
            return
        self.record, self.best_state = saved.record, saved.best
        self.model.load_state_dict(saved.model)
        self.optimizer.load_state_dict(optimizer_state(self.optimizer, saved.optimizer))
        _log(self.progress, f"member {self.k}: resuming after epoch {self.record['epoch'] - 1} "
                            f"from {self.checkpoint}")

    def train(self, train: CropDataset, val: CropDataset, budget_s: float | None,
              after_epoch=None) -> MemberResult:
        """Epochs until early stopping, `max_epochs` or the time budget (the member's total seconds,
        checked between batches); after_epoch(k, epoch) runs once each epoch's checkpoint is on disk."""
        subset = member_subset(train.scene_of, self.tcfg.bootstrap_fraction, self.cfg.seed, self.k,
                               self.tcfg.subset_by)
        subset = torch.from_numpy(subset)
        while not self.record["done"]:
            started = time.perf_counter()
            epoch = self.record["epoch"]
            losses, out_of_time = self._fit_epoch(train, subset, epoch, budget_s, started)
            val_loss = float("inf")
            if losses:
                val_loss = validation_loss(self.model, val, void_class=self.tcfg.void_class)
            self._close_epoch(epoch, losses, val_loss)
            self.record["seconds"] += time.perf_counter() - started
            self._log_epoch()
            self._decide_stop(out_of_time, budget_s)
            self._save()
            if after_epoch is not None:
                after_epoch(self.k, epoch)
        return MemberResult(self.record, self.best_state)

    def _fit_epoch(self, train: CropDataset, subset: torch.Tensor, epoch: int, budget_s: float | None,
                   started: float) -> tuple[list[float], bool]:
        """One pass over the member's subset; (losses, whether the time budget ran out)."""
        tcfg, seconds_before = self.tcfg, self.record["seconds"]
        # Seeded per epoch, so a resumed run shuffles exactly as an uninterrupted one.
        gen = torch.Generator().manual_seed(self.cfg.seed * 1_000_003 + self.k * 1009 + epoch)
        order = subset[torch.randperm(len(subset), generator=gen)]
        flips = torch.rand(len(order), generator=gen) < 0.5
        losses: list[float] = []
        starts = range(0, max(len(order) - tcfg.batch_size, 0) + 1, tcfg.batch_size)
        desc = f"member {self.k} epoch {epoch}"
        with tqdm(starts, desc=desc, unit="batch", leave=False, disable=not self.progress) as bar:
            for start in bar:
                if budget_s is not None and seconds_before + time.perf_counter() - started >= budget_s:
                    return losses, True
                index = order[start: start + tcfg.batch_size]
                x, target, _ = train.batch(index)
                if tcfg.mirror_augment:
                    x, target = mirror(x, target, flips[start: start + tcfg.batch_size])
                if (loss_targets(target, tcfg.void_class) != NO_TARGET).any():
                    losses.append(train_steps(self.model, self.optimizer, x, target, tcfg.void_class))
                    self.record["samples_seen"] += len(index)
                    bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}")
        return losses, False

    def _close_epoch(self, epoch: int, losses: list[float], val_loss: float) -> None:
        record = self.record
        train_loss = float(np.mean(losses)) if losses else None
        record["history"].append({"epoch": epoch, "batches": len(losses), "val_loss": val_loss,
                                  "train_loss": train_loss})
        record["epoch"] = epoch + 1
        if val_loss < record["best_val"] - MIN_IMPROVEMENT:
            record.update(best_val=val_loss, best_epoch=epoch, bad_epochs=0)
            self.best_state = {n: t.clone() for n, t in self.model.state_dict().items()}
        else:
            record["bad_epochs"] += 1

    def _log_epoch(self) -> None:
        last = self.record["history"][-1]
        train_loss = float("nan") if last["train_loss"] is None else last["train_loss"]
        _log(self.progress, f"member {self.k} epoch {last['epoch']}: {last['batches']} batches, train loss "
                            f"{train_loss:.4f}, val loss {last['val_loss']:.4f}, "
                            f"{self.record['seconds']:.0f} s in all")

    def _decide_stop(self, out_of_time: bool, budget_s: float | None) -> None:
        record, tcfg = self.record, self.tcfg
        reasons = [("patience", record["bad_epochs"] >= tcfg.patience),
                   ("max_epochs", record["epoch"] >= tcfg.max_epochs),
                   ("time_budget", out_of_time or (budget_s is not None and record["seconds"] >= budget_s))]
        record["stop_reason"] = next((name for name, hit in reasons if hit), None)
        record["done"] = record["stop_reason"] is not None
        if record["done"] and self.best_state is None:  # not even one batch fitted: keep what there is
            self.best_state = {n: t.clone() for n, t in self.model.state_dict().items()}

    def _save(self) -> None:
        state = MemberState(self.run, self.record, self.model.state_dict(),
                            self.optimizer.state_dict()["state"], self.best_state)
        save_member_state(self.checkpoint, state)


def _train_member_task(task) -> MemberResult:
    k, cfg_dict, tcfg_dict, checkpoint, train_paths, val_paths, run, budget_s, progress = task
    cfg, tcfg = Config.model_validate(cfg_dict), TrainConfig.model_validate(tcfg_dict)
    torch.set_num_threads(tcfg.threads)
    trainer = MemberTrainer(k, cfg, tcfg, Path(checkpoint), run, progress)
    return trainer.train(CropDataset(train_paths), CropDataset(val_paths), budget_s)


def train_ensemble(cfg: Config, tcfg: TrainConfig, train_paths: list[Path], val_paths: list[Path],
                   fingerprint: str, checkpoint_dir: Path, progress: bool = True,
                   after_epoch=None) -> tuple[GroupedUNet, dict]:
    """Train every member (checkpoints in `checkpoint_dir`) and pack the best epochs into one ensemble.

    Members train in `tcfg.workers` processes of `tcfg.threads` threads (on a shared 2-core machine
    two 1-thread processes beat one 2-thread process by far); `tcfg.max_minutes` is the wall-clock
    budget of the whole ensemble, shared out evenly. With one worker everything runs in this process
    and after_epoch(member, epoch) is called after each checkpoint.
    """
    members = cfg.predictor.members
    workers = max(1, min(tcfg.workers, members))
    budget_s = None if tcfg.max_minutes is None else tcfg.max_minutes * 60.0 * workers / members
    per_shard = [count_samples([p]) for p in train_paths]  # each shard's small `step` array, read once
    n_train, n_val = sum(per_shard), count_samples(val_paths)
    scene_of = scene_of_samples(per_shard)
    run = run_id(cfg, tcfg, fingerprint, n_train)
    checkpoints = [member_checkpoint(checkpoint_dir, k) for k in range(members)]
    wall_started = time.perf_counter()
    if workers == 1:
        torch.set_num_threads(tcfg.threads)
        train, val = CropDataset(train_paths), CropDataset(val_paths)
        trainers = [MemberTrainer(k, cfg, tcfg, checkpoints[k], run, progress) for k in range(members)]
        results = [trainer.train(train, val, budget_s, after_epoch) for trainer in trainers]
    else:
        shared = (cfg.model_dump(mode="json"), tcfg.model_dump(mode="json"))
        tasks = [(k, *shared, str(checkpoints[k]), train_paths, val_paths, run, budget_s, progress)
                 for k in range(members)]
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(_train_member_task, tasks))
    summary = {
        "members": [r.record for r in results],
        "train_seconds": float(sum(r.record["seconds"] for r in results)),
        # this invocation only (not the earlier parts of a resumed run)
        "train_wall_seconds": time.perf_counter() - wall_started,
        "train_workers": workers,
        "train_threads": tcfg.threads,
        "train_samples": n_train,
        "val_samples": n_val,
        "subset_sizes": [len(member_subset(scene_of, tcfg.bootstrap_fraction, cfg.seed, k, tcfg.subset_by))
                         for k in range(members)],
    }
    return pack_members([_single(cfg, r.best_state) for r in results]).eval(), summary


def _single(cfg: Config, state: dict[str, torch.Tensor]) -> GroupedUNet:
    model = GroupedUNet(architecture_from_config(cfg.predictor, cfg.mapping), members=1)
    model.load_state_dict(state)
    return model
