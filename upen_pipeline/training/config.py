"""The `train:` section of a training config and how it is loaded beside the pipeline config."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from upen_pipeline.config import Config, config_tree, parse_override, set_dotted, validate


class TrainConfig(BaseModel):
    """Data generation and optimisation settings (the `train:` section)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # data
    train_scenes: int = Field(60, ge=1)
    val_scenes: int = Field(10, ge=1)
    episodes_per_scene: int = Field(2, ge=1)
    steps_per_episode: int = Field(200, ge=1)
    store_every: int = Field(10, ge=1)
    min_goal_distance: float = Field(2.0, ge=0.0)  # geodesic, metres
    data_dir: str = "runs/train/data"  # shared by runs: shards live under data_dir/<fingerprint>
    workers: int = Field(2, ge=1)  # processes for data generation and for training members in parallel
    threads: int = Field(1, ge=1)  # torch threads per training process
    # optimisation
    bootstrap_fraction: float = Field(0.7, gt=0.0, le=1.0)
    # What a member's subset is drawn from: whole scenes (members then disagree on layouts only some of
    # them have seen: epistemic uncertainty), or single samples (the authors' dataset_percentage).
    subset_by: Literal["scene", "sample"] = "scene"
    batch_size: int = Field(16, ge=1)
    lr: float = Field(1e-3, gt=0.0)
    weight_decay: float = Field(0.0, ge=0.0)
    max_epochs: int = Field(30, ge=1)
    patience: int = Field(3, ge=1)
    mirror_augment: bool = True
    void_class: bool = True  # learn "outside the building" (GT unknown) as a class, not ignore it
    max_minutes: float | None = Field(None, gt=0.0)  # training time budget for all members together


def load_train_config(
    path: str | Path | None, overrides: list[str] | None = None
) -> tuple[Config, TrainConfig]:
    """(pipeline Config, TrainConfig) from a config with a `train:` section.

    `path` is a file or a packaged config name ('train'); 'train.x=v' overrides go to the train
    section, all others to the pipeline config.
    """
    overrides = list(overrides or [])
    tree, source = config_tree(path, [o for o in overrides if not o.startswith("train.")])
    train_tree = tree.pop("train", {}) or {}
    for text in overrides:
        if text.startswith("train."):
            key, value = parse_override(text[len("train.") :])
            set_dotted(train_tree, key, value)
    return validate(Config, tree, source), validate(TrainConfig, train_tree, source, prefix="train.")
