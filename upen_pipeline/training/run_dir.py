"""Where a training run writes (its run directory), and installing its result into the package.

A run writes only into its own directory; the shipped weights change only by `install`.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from upen_pipeline.mapping.predictor import DEFAULT_WEIGHTS
from upen_pipeline.training.model_card import CARD_NAME, METRICS_NAME

PACKAGE_WEIGHTS_DIR = DEFAULT_WEIGHTS.parent


@dataclass(frozen=True)
class RunDirectory:
    root: Path

    def __post_init__(self):
        object.__setattr__(self, "root", Path(self.root))

    @property
    def weights(self) -> Path:
        return self.root / DEFAULT_WEIGHTS.name

    @property
    def metrics(self) -> Path:
        return self.root / METRICS_NAME

    @property
    def card(self) -> Path:
        return self.root / CARD_NAME

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def finished(self) -> bool:
        """Whether the run holds its packed weights with their metrics and card."""
        return all(p.is_file() for p in (self.weights, self.metrics, self.card))

    def check_outside(self, directory: Path) -> None:
        """A run directory inside `directory` (the package's weights) would write there: refuse it."""
        if self.root.resolve().is_relative_to(directory.resolve()):
            raise ValueError(
                f"run directory '{self.root}' lies inside '{directory}'; train elsewhere and use --install"
            )


def install(run: RunDirectory, target_dir: Path = PACKAGE_WEIGHTS_DIR) -> list[Path]:
    """Copy the run's weights, metrics.json and MODEL_CARD.md into `target_dir`; returns the copies.

    Every file is checked first, and each copy goes through a temporary file, so a failed
    install never leaves a half-written file or weights without their card.
    """
    sources = [run.weights, run.metrics, run.card]
    missing = [str(p) for p in sources if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"cannot install run '{run.root}': missing {', '.join(missing)}")
    target_dir.mkdir(parents=True, exist_ok=True)
    copies = []
    for source in sources:
        target = target_dir / source.name
        tmp = target.with_name(target.name + ".tmp")
        shutil.copyfile(source, tmp)
        tmp.chmod(0o644)
        tmp.replace(target)
        copies.append(target)
    return copies
