"""Validation metrics of an ensemble on crops: hidden-cell accuracy / IoU, calibration, uncertainty, timing.

"Hidden" cells are the crop cells the observed map does not cover but the GT knows: the cells the
predictor exists for. References: no prediction (unknown stays unknown) and all unobserved = free.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch

from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.mapping.predictor import Ensemble
from upen_pipeline.training.dataset import CropDataset

SPEARMAN_CELLS = 300_000  # cells sampled for the rank correlations (they sort everything)


def class_scores(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """Accuracy (an unknown prediction counts as wrong) and IoU of occupied / free over the given cells."""
    scores = {"accuracy": float(np.mean(pred == gt)) if len(gt) else float("nan")}
    for name, k in (("occupied", OCCUPIED), ("free", FREE)):
        union = np.sum((pred == k) | (gt == k))
        scores[f"iou_{name}"] = float(np.sum((pred == k) & (gt == k)) / union) if union else float("nan")
    scores["miou"] = float(np.nanmean([scores["iou_occupied"], scores["iou_free"]]))
    return scores


def expected_calibration_error(
    prob: np.ndarray, label: np.ndarray, bins: int = 10
) -> tuple[float, list[dict]]:
    """ECE of a binary probability (equal-width bins) and the reliability table."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(prob, edges[1:-1]), 0, bins - 1)
    ece, table = 0.0, []
    for b in range(bins):
        sel = which == b
        if sel.any():
            conf, freq = float(prob[sel].mean()), float(label[sel].mean())
            ece += sel.mean() * abs(conf - freq)
            table.append(
                {
                    "bin": [float(edges[b]), float(edges[b + 1])],
                    "cells": int(sel.sum()),
                    "mean_prob": conf,
                    "frequency": freq,
                }
            )
    return float(ece), table


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


def _labels(probs: np.ndarray, class_axis: int) -> np.ndarray:
    """Occupied where P(occupied) >= P(free), else free."""
    occ, free = np.take(probs, OCCUPIED, axis=class_axis), np.take(probs, FREE, axis=class_axis)
    return np.where(occ >= free, OCCUPIED, FREE)


class _Cells:
    """Per-cell values gathered batch by batch, concatenated at the end."""

    def __init__(self):
        self.lists: dict[str, list[np.ndarray]] = {}

    def add(self, **values: np.ndarray) -> None:
        for key, value in values.items():
            self.lists.setdefault(key, []).append(value)

    def __getitem__(self, key: str) -> np.ndarray:
        return np.concatenate(self.lists[key], axis=-1)


def _gather(ensemble: Ensemble, data: CropDataset, batch_size: int) -> tuple[_Cells, _Cells, _Cells]:
    """(hidden-cell values, all-GT-known-cell values, unobserved-outside-cell labels) over the data set."""
    hidden_cells, known_cells, outside_cells = _Cells(), _Cells(), _Cells()
    for start in range(0, len(data), batch_size):
        x, target, seen = data.batch(torch.arange(start, min(start + batch_size, len(data))))
        probs = ensemble.predict(x.numpy())  # (B, N, 3, H, W)
        mean = probs.mean(axis=1)
        pred = _labels(mean, 1)
        target, seen, x = target.numpy(), seen.numpy(), x.numpy()
        gt_known = target != UNKNOWN
        hidden = gt_known & ~seen
        outside_cells.add(label=mean.argmax(axis=1)[~gt_known & ~seen])  # void: outside the building
        variance = (
            probs[:, :, OCCUPIED].var(axis=1, ddof=1)[hidden]
            if ensemble.members > 1
            else np.zeros(int(hidden.sum()), np.float32)
        )
        hidden_cells.add(
            gt=target[hidden],
            pred=pred[hidden],
            pocc=mean[:, OCCUPIED][hidden],
            var=variance,
            members=_labels(probs, 2).transpose(1, 0, 2, 3)[:, hidden],
        )
        observed_label = _labels(x, 1)
        known_cells.add(
            gt=target[gt_known],
            ensemble=pred[gt_known],
            observed_only=np.where(seen, observed_label, UNKNOWN)[gt_known],
            observed_free=np.where(seen, observed_label, FREE)[gt_known],
        )
    return hidden_cells, known_cells, outside_cells


def _uncertainty(var: np.ndarray, abs_error: np.ndarray, wrong: np.ndarray, seed: int) -> dict[str, float]:
    """Does the ensemble variance rank the errors? (rank correlations on a sample, decile error rates)"""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(var), size=min(len(var), SPEARMAN_CELLS), replace=False)
    order = np.argsort(var, kind="stable")
    decile = max(1, len(order) // 10)
    return {
        "spearman_variance_vs_abs_error": spearman(var[pick], abs_error[pick]),
        "spearman_variance_vs_misclassified": spearman(var[pick], wrong[pick]),
        "error_rate_top_variance_decile": float(wrong[order[-decile:]].mean()),
        "error_rate_bottom_variance_decile": float(wrong[order[:decile]].mean()),
        "error_rate_all": float(wrong.mean()),
    }


def _share(labels: np.ndarray, label: int) -> float:
    """Fraction of `labels` equal to `label` (nan when there are none)."""
    return float((labels == label).mean()) if len(labels) else float("nan")


@torch.inference_mode()
def evaluate_ensemble(ensemble: Ensemble, data: CropDataset, batch_size: int = 8, seed: int = 0) -> dict:
    """Metrics on the hidden cells of `data` (and, for reference, on every GT-known cell)."""
    hidden, known, outside = _gather(ensemble, data, batch_size)
    outside_labels = outside["label"] if outside.lists else np.zeros(0, np.int64)
    gt, pred = hidden["gt"], hidden["pred"]
    is_occ = (gt == OCCUPIED).astype(np.float64)
    ece, reliability = expected_calibration_error(hidden["pocc"], is_occ)
    k_gt = known["gt"]
    return {
        "samples": len(data),
        "hidden_cells": len(gt),
        "hidden_occupied_fraction": float(is_occ.mean()),
        "hidden": {
            "ensemble_mean": class_scores(pred, gt),
            "members": [class_scores(m, gt) for m in hidden["members"]],
            "no_prediction": class_scores(np.full_like(gt, UNKNOWN), gt),
            "all_free": class_scores(np.full_like(gt, FREE), gt),
        },
        "all_known_cells": {
            "cells": len(k_gt),
            "ensemble_mean": class_scores(known["ensemble"], k_gt),
            "observed_only": class_scores(known["observed_only"], k_gt),
            "observed_unobserved_free": class_scores(known["observed_free"], k_gt),
        },
        "outside": {  # unobserved crop cells outside the building (GT unknown): should be void
            "cells": len(outside_labels),
            "predicted_void": _share(outside_labels, UNKNOWN),
            "predicted_free": _share(outside_labels, FREE),
        },
        "calibration": {"ece_occupied": ece, "reliability": reliability},
        "uncertainty": _uncertainty(
            hidden["var"], np.abs(hidden["pocc"] - is_occ), (pred != gt).astype(np.float64), seed
        ),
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
    return {
        "median_ms": float(np.median(times) * 1e3),
        "p90_ms": float(np.percentile(times, 90) * 1e3),
        "threads": torch.get_num_threads(),
        "members": ensemble.members,
        "load_average": float(os.getloadavg()[0]),
    }
