"""Training crops in memory: uint8 storage, float batches, left-right mirror augmentation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from upen_pipeline.training.shards import read_shard


def quantise(probs: np.ndarray) -> np.ndarray:
    """Class probabilities -> uint8 (a quarter of the float32 size; shards stay small)."""
    return np.rint(np.clip(probs, 0.0, 1.0) * 255.0).astype(np.uint8)


def dequantise(q: torch.Tensor) -> torch.Tensor:
    """uint8 (B, 3, H, W) -> float32 distributions (renormalised: rounding breaks the sum)."""
    x = q.float()
    return x / x.sum(dim=1, keepdim=True).clamp_min(1.0)


def scene_of_samples(samples_per_shard: list[int]) -> np.ndarray:
    """The scene (shard) index of every sample, the shards' samples in order (one shard per scene)."""
    return np.repeat(np.arange(len(samples_per_shard)), samples_per_shard)


class CropDataset:
    """The samples of a list of shards, held in memory as uint8."""

    def __init__(self, paths: list[Path]):
        shards = [read_shard(p) for p in paths]
        if not shards or sum(len(s["gt"]) for s in shards) == 0:
            raise ValueError(f"no samples in the data shards ({len(paths)} files)")
        self.inputs = torch.from_numpy(np.concatenate([s["inputs"] for s in shards]))
        self.gt = torch.from_numpy(np.concatenate([s["gt"] for s in shards]))
        self.observed = torch.from_numpy(np.concatenate([s["observed"] for s in shards]))
        self.scene_of = scene_of_samples([len(s["gt"]) for s in shards])

    def __len__(self) -> int:
        return len(self.gt)

    def batch(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(float inputs (B, 3, H, W), int64 targets (B, H, W), bool observed (B, H, W))."""
        return dequantise(self.inputs[index]), self.gt[index].long(), self.observed[index].bool()


NO_TARGET = -100  # label of cells the loss ignores (torch's ignore_index)


def mirror(x: torch.Tensor, target: torch.Tensor, flip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror the `flip` samples left-right about the agent row (H//2); the row without a source
    becomes unknown in the input and unlabelled in the target.

    With an even crop, row r mirrors onto row H - r, so the flipped crop is shifted by one row.
    """
    if not bool(flip.any()):
        return x, target
    x, target = x.clone(), target.clone()
    fx = torch.roll(torch.flip(x[flip], dims=[-2]), shifts=1, dims=-2)
    ft = torch.roll(torch.flip(target[flip], dims=[-2]), shifts=1, dims=-2)
    fx[:, :, 0] = torch.tensor([1.0, 0.0, 0.0])[:, None]
    ft[:, 0] = NO_TARGET
    x[flip], target[flip] = fx, ft
    return x, target
