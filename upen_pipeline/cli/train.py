"""`upen-train` (`python -m upen_pipeline.cli.train`): predictor training data, the ensemble, its model card.

    python -m upen_pipeline.cli.train --config train [--out runs/train] [--workers 2] [--max-minutes 30]
    python -m upen_pipeline.cli.train --install     # ship the run's result (training first if unfinished)
    python -m upen_pipeline.cli.train --evaluate [--weights path.safetensors]

Everything goes into the run directory (--out): weights, metrics.json, MODEL_CARD.md and the member
checkpoints (a killed run continues where it stopped); data shards are shared by runs under
train.data_dir. Only --install copies the weights, metrics and card into the package. Exit status 2
on bad input.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from upen_pipeline.config import Config, config_names
from upen_pipeline.mapping.predictor import load_weights, resolve_weights_path, save_weights
from upen_pipeline.training.config import TrainConfig, load_train_config
from upen_pipeline.training.data import data_fingerprint, generate_split, generation_seconds, shard_dir
from upen_pipeline.training.dataset import CropDataset
from upen_pipeline.training.fit import member_checkpoint, train_ensemble
from upen_pipeline.training.model_card import evaluate_and_document, recorded_training
from upen_pipeline.training.run_dir import PACKAGE_WEIGHTS_DIR, RunDirectory, install


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="upen-train", description=__doc__.splitlines()[0])
    p.add_argument(
        "--config",
        default="train",
        help=f"YAML with a train: section, or a packaged config ({', '.join(config_names())})",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override, e.g. train.lr=5e-4 or predictor.members=2",
    )
    p.add_argument("--out", default="runs/train", help="run directory (default runs/train)")
    p.add_argument(
        "--install",
        action="store_true",
        help="copy the run's weights, metrics and model card into the package",
    )
    p.add_argument("--workers", type=int, help="processes for data generation and for training members")
    p.add_argument("--max-minutes", type=float, help="training time budget for all members together")
    p.add_argument("--seed", type=int)
    p.add_argument("--generate-only", action="store_true", help="write the data shards and stop")
    p.add_argument(
        "--evaluate",
        action="store_true",
        help="only evaluate weights on the val crops; the report goes into the run directory",
    )
    p.add_argument("--weights", help="weights to evaluate (default: the shipped ensemble)")
    p.add_argument(
        "--fresh", action="store_true", help="delete the run's member checkpoints and train afresh"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def _overrides(args: argparse.Namespace) -> list[str]:
    overrides = list(args.set)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.max_minutes is not None:
        overrides.append(f"train.max_minutes={args.max_minutes}")
    if args.workers is not None:
        overrides.append(f"train.workers={args.workers}")
    return overrides


def evaluate(
    args: argparse.Namespace, cfg: Config, tcfg: TrainConfig, run: RunDirectory, val: CropDataset
) -> dict:
    """Evaluate the given (default: shipped) weights; a copy of them joins the report in the run directory."""
    source = resolve_weights_path(args.weights or "default")
    model = load_weights(source)
    if tuple(model.arch.crop_shape) != tuple(cfg.mapping.crop_shape):
        raise ValueError(
            f"weights file '{source}' takes {model.arch.crop_shape} crops, the config's "
            f"mapping.crop_shape is {tuple(cfg.mapping.crop_shape)}"
        )
    training, data_seconds = recorded_training(source)
    run.root.mkdir(parents=True, exist_ok=True)
    if not (run.weights.is_file() and run.weights.samefile(source)):
        shutil.copyfile(source, run.weights)
    return evaluate_and_document(model, run.weights, cfg, tcfg, val, run.root, training, data_seconds)


def train(args: argparse.Namespace, cfg: Config, tcfg: TrainConfig, run: RunDirectory, val_paths: list[Path],
          started: float) -> dict | None:
    """Data, members, packed weights and report in the run directory; None with --generate-only."""
    progress = not args.quiet
    train_paths = generate_split("train", tcfg.train_scenes, cfg, tcfg, progress=progress)
    data_seconds = time.perf_counter() - started
    if args.generate_only:
        print(f"data in {shard_dir(cfg, tcfg)} ({data_seconds:.0f} s)")
        return None
    if args.fresh:
        for k in range(cfg.predictor.members):
            member_checkpoint(run.checkpoints, k).unlink(missing_ok=True)
    fingerprint = data_fingerprint(cfg, tcfg)
    model, summary = train_ensemble(cfg, tcfg, train_paths, val_paths, fingerprint, run.checkpoints, progress)
    record = {"config": tcfg.model_dump(mode="json"), "seed": cfg.seed, "data_fingerprint": fingerprint,
              **summary}
    save_weights(model, run.weights, training=record)
    data_seconds = generation_seconds(cfg, tcfg) or data_seconds
    val = CropDataset(val_paths)
    return evaluate_and_document(model, run.weights, cfg, tcfg, val, run.root, summary, data_seconds)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.weights and not args.evaluate:
        parser.error("--weights only goes with --evaluate")
    cfg, tcfg = load_train_config(args.config, _overrides(args))
    run = RunDirectory(Path(args.out))
    run.check_outside(PACKAGE_WEIGHTS_DIR)
    if args.install and run.finished and not (args.evaluate or args.fresh):
        # Ship what the run made (and its card describes); training again would change it.
        print(json.dumps({"run": str(run.root), "installed": [str(p) for p in install(run)]}))
        return 0
    started = time.perf_counter()
    val_paths = generate_split("val", tcfg.val_scenes, cfg, tcfg, progress=not args.quiet)
    if args.evaluate:
        report = evaluate(args, cfg, tcfg, run, CropDataset(val_paths))
    else:
        report = train(args, cfg, tcfg, run, val_paths, started)
        if report is None:
            return 0
    installed = [str(p) for p in install(run)] if args.install else []
    print(json.dumps({"run": str(run.root), "installed": installed,
                      "hidden": report["metrics"]["hidden"]["ensemble_mean"], "timing": report["timing"]}))
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except (ValueError, FileNotFoundError) as e:  # bad input: one clear line, no traceback
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
