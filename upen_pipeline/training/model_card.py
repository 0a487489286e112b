"""The record of a trained ensemble: the report (metrics.json) and MODEL_CARD.md written from it."""

from __future__ import annotations

import json
from pathlib import Path

from upen_pipeline.config import Config
from upen_pipeline.mapping.predictor import Ensemble, GroupedUNet, read_metadata
from upen_pipeline.training.config import TrainConfig
from upen_pipeline.training.dataset import CropDataset
from upen_pipeline.training.evaluate import evaluate_ensemble, time_batched_call

METRICS_NAME, CARD_NAME = "metrics.json", "MODEL_CARD.md"
SCORES_HEAD = (
    "| prediction | accuracy % | IoU occupied % | IoU free % | mean IoU % |\n|---|---:|---:|---:|---:|"
)


def build_report(
    model: GroupedUNet,
    weights_path: Path,
    cfg: Config,
    tcfg: TrainConfig,
    metrics: dict,
    timing: dict,
    training: dict | None,
    data_seconds: float,
) -> dict:
    """Everything the model card states, as one JSON-able dict."""
    arch = model.arch
    return {
        "weights": weights_path.name,
        "payload_sha256": read_metadata(weights_path)["payload_sha256"] if weights_path.is_file() else "",
        "file_bytes": weights_path.stat().st_size if weights_path.is_file() else 0,
        "parameters": sum(p.numel() for p in model.parameters()),
        "architecture": {
            "members": model.members,
            "downsample": arch.downsample,
            "levels": arch.levels,
            "channels": arch.channels(),
            "crop": arch.crop_shape[0],
        },
        "data": {
            "train_scenes": tcfg.train_scenes,
            "val_scenes": tcfg.val_scenes,
            "store_every": tcfg.store_every,
            "episodes_per_scene": tcfg.episodes_per_scene,
            "steps_per_episode": tcfg.steps_per_episode,
            "scene_style": cfg.scene.style,
        },
        "train_config": tcfg.model_dump(mode="json"),
        "seed": cfg.seed,
        "training": training or {},
        "data_seconds": data_seconds,
        "metrics": metrics,
        "timing": timing,
    }


def recorded_training(weights_path: Path) -> tuple[dict, float]:
    """(training record, data seconds) of the metrics.json beside `weights_path`, if there is one:
    re-evaluating weights keeps how they were trained."""
    beside = weights_path.with_name(METRICS_NAME)
    if not beside.is_file():
        return {}, 0.0
    try:
        previous = json.loads(beside.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"metrics file '{beside}' is not valid JSON ({e})") from None
    return previous.get("training", {}), float(previous.get("data_seconds", 0.0))


def evaluate_and_document(
    model: GroupedUNet,
    weights_path: Path,
    cfg: Config,
    tcfg: TrainConfig,
    val: CropDataset,
    out_dir: Path,
    training: dict | None = None,
    data_seconds: float = 0.0,
) -> dict:
    """Evaluate on `val`, then write metrics.json and MODEL_CARD.md (for `weights_path`) into `out_dir`."""
    ensemble = Ensemble(model, threads=cfg.predictor.threads)
    metrics = evaluate_ensemble(ensemble, val, seed=cfg.seed)
    report = build_report(
        model, weights_path, cfg, tcfg, metrics, time_batched_call(ensemble), training, data_seconds
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / METRICS_NAME).write_text(json.dumps(report, indent=2, sort_keys=True))
    write_model_card(out_dir / CARD_NAME, report)
    return report


def _row(name: str, s: dict) -> str:
    return (
        f"| {name} | {100 * s['accuracy']:.1f} | {100 * s['iou_occupied']:.1f} | {100 * s['iou_free']:.1f} | "
        f"{100 * s['miou']:.1f} |"
    )


def _head(report: dict) -> str:
    arch, crop = report["architecture"], report["architecture"]["crop"]
    return f"""# Occupancy-predictor ensemble (UPEN re-implementation)

File: `{report["weights"]}` (sha256 of the tensor payload `{report["payload_sha256"][:16]}...`,
{report["parameters"]:,} parameters in all, {report["file_bytes"] / 1e6:.2f} MB).

## What it does
Input: the egocentric {crop}x{crop} crop (5 cm cells, agent at cell ({crop // 2}, {crop // 2}) facing +col) \
of the observed
map, 3 class-probability channels (unknown, occupied, free). Output: per member, 3-class logits for
the whole crop; `Ensemble.predict` returns the softmax of all {arch["members"]} members from one batched call.
"""


def _architecture(report: dict) -> str:
    arch, timing = report["architecture"], report.get("timing", {})
    nan = float("nan")
    return f"""
## Architecture
A UNet per member: average-pool x{arch["downsample"]} ({arch["crop"] // arch["downsample"]}^2 cells of
{5 * arch["downsample"]} cm), {arch["levels"]} max-pool levels, channels {arch["channels"]}, two 3x3
conv+BN+ReLU per block, bilinear upsampling, skip concatenation, 1x1 head, bilinear upsampling of
the logits back to {arch["crop"]}^2. The members are packed into grouped convolutions (groups = members).
Why this size: with {timing.get("threads")} torch thread(s) the whole ensemble costs one call of
{timing.get("median_ms", nan):.1f} ms median ({timing.get("p90_ms", nan):.1f} ms p90)
per crop (measured by `--evaluate`, on a 2-core machine shared with other jobs, load average
{timing.get("load_average", nan):.1f}), so it can run at every step; pooling to
10 cm costs little since walls are 10-20 cm thick and the observed input is blurry far away.
"""


def _data_and_training(report: dict) -> str:
    data, tc, m = report["data"], report["train_config"], report["metrics"]
    training = report.get("training", {})
    members = "\n".join(
        f"- member {i}: {r['epoch']} epochs, best val loss {r['best_val']:.4f} at epoch {r['best_epoch']}, "
        f"stopped by {r.get('stop_reason')}, {r['seconds'] / 60:.1f} min"
        for i, r in enumerate(training.get("members", []))
    )
    process_min = training.get("train_seconds", 0) / 60
    wall_min = training.get("train_wall_seconds", 0) / 60
    return f"""
## Training data
Procedural `train` scenes, {data.get("scene_style", "classic")} style ({data["train_scenes"]} scenes,
{training.get("train_samples")} samples), validation on `val` scenes ({data["val_scenes"]} scenes,
{m["samples"]} samples). The robot drives to
random navigable goals with the agent's own controller on the GT obstacles and the real actions
(0.25 m forward, 10 deg turns); the observed map is built by the agent's own mapper at the true
pose, one sample every {data["store_every"]} steps; GT crop = the scene GT cropped at the same pose (nearest).

## Training
Cross-entropy over occupied/free/unknown logits, {_void_text(tc)}; Adam lr {tc["lr"]},
batch {tc["batch_size"]}, left-right mirror augmentation, early stopping (patience
{tc["patience"]}) on the validation loss. Each member: own init seed and own random
{int(100 * tc["bootstrap_fraction"])}% subset of the {_subset_unit(tc)} ({_subset_sizes(training)} samples).
Training: {process_min:.1f} process-minutes in {training.get("train_workers")} parallel
{training.get("train_threads")}-thread processes ({wall_min:.1f} min wall in the final invocation) on
2 shared cores; data generation {report.get("data_seconds", 0) / 60:.1f} min wall.
{members}
"""


def _subset_unit(tc: dict) -> str:
    return "samples" if tc.get("subset_by", "sample") == "sample" else "scenes"


def _subset_sizes(training: dict) -> str:
    sizes = training.get("subset_sizes", [training.get("subset_size")])
    return ", ".join(str(s) for s in sizes)


def _style_text(style: str) -> str:
    if style == "realistic":
        return ("the realistic style: angled walls, open plan, small rooms, dense rotated and round "
                "furniture, statistics matched to real floors")
    return "the classic style: axis-aligned rooms, corridors, box furniture"


def _void_text(tc: dict) -> str:
    if tc.get("void_class", False):
        return "GT-unknown cells (outside the building) learnt as the void class"
    return "GT-unknown cells ignored"


def _metrics(report: dict) -> str:
    m = report["metrics"]
    hidden, allk = m["hidden"], m["all_known_cells"]
    member_rows = "\n".join(_row(f"member {i}", s) for i, s in enumerate(hidden["members"]))
    return f"""
## Validation metrics ({m["samples"]} `val` crops)
Hidden cells: the crop cells the observed map does not cover but the GT knows
({m["hidden_cells"]:,} cells, {100 * m["hidden_occupied_fraction"]:.1f}% occupied). Accuracy counts an
unknown prediction as wrong; IoU per class, mean IoU = mean of occupied and free.

{SCORES_HEAD}
{_row("ensemble mean", hidden["ensemble_mean"])}
{_row("no prediction (unknown stays unknown)", hidden["no_prediction"])}
{_row("all unobserved = free", hidden["all_free"])}
{member_rows}

All GT-known crop cells ({allk["cells"]:,}; observed and hidden):

{SCORES_HEAD}
{_row("ensemble mean (network everywhere)", allk["ensemble_mean"])}
{_row("observed map only", allk["observed_only"])}
{_row("observed map, unobserved = free", allk["observed_unobserved_free"])}
{_outside(m)}"""


def _outside(m: dict) -> str:
    out = m.get("outside")
    if not out or not out["cells"]:
        return ""
    return (f"\nUnobserved crop cells outside the building ({out['cells']:,}): "
            f"{100 * out['predicted_void']:.1f}% predicted void (outside), "
            f"{100 * out['predicted_free']:.1f}% predicted free.\n")


def _uncertainty_and_limits(report: dict) -> str:
    m = report["metrics"]
    hidden, unc = m["hidden"], m["uncertainty"]
    mean, free, none = hidden["ensemble_mean"], hidden["all_free"], hidden["no_prediction"]
    beats = mean["accuracy"] > max(free["accuracy"], 0) and mean["miou"] > max(free["miou"], none["miou"])
    return f"""
Calibration: expected calibration error of the mean's P(occupied) on hidden cells (10 bins):
{100 * m["calibration"]["ece_occupied"]:.2f}%.

Is the ensemble variance informative? Spearman rank correlation between the per-cell variance of
P(occupied) across members and the mean's absolute error: {unc["spearman_variance_vs_abs_error"]:.3f}
(vs misclassification: {unc["spearman_variance_vs_misclassified"]:.3f}). Error rate in the
top-variance decile {100 * unc["error_rate_top_variance_decile"]:.1f}% vs bottom decile
{100 * unc["error_rate_bottom_variance_decile"]:.1f}% (all hidden cells {100 * unc["error_rate_all"]:.1f}%).

Beats both references on hidden cells (accuracy and mean IoU): {"yes" if beats else "NO"}.

## Limitations
Trained only on procedural scenes ({_style_text(report["data"].get("scene_style", "classic"))}), with
the true pose and noise-free depth; real scans (ragged edges, clutter of other shapes), noisy depth or
drifting poses are out of distribution.
Small data set and short training (CPU budget), so expect overconfidence on unusual layouts.

Reproduce: `make train` (packaged config `train`; writes into `runs/train`), then
`python -m upen_pipeline.cli.train --install` to ship the result;
`python -m upen_pipeline.cli.train --evaluate` re-evaluates the shipped weights.
"""


def write_model_card(path: Path, report: dict) -> None:
    """MODEL_CARD.md from the report (architecture, data, training, measured metrics)."""
    sections = (_head, _architecture, _data_and_training, _metrics, _uncertainty_and_limits)
    path.write_text("".join(section(report) for section in sections))
