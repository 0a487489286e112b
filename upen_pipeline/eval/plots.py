"""Metric-vs-step curves per method: the mean over episodes and a 95% confidence band (PNG, Agg).

Each episode result carries `curve` = {"step": [...], "<metric>": [...]} (every eval.curve_every
steps). Episodes are aligned on the step; a step's band uses the episodes that reached it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

CURVE_LABELS = {
    "coverage_m2": "coverage (m²)",
    "map_accuracy_m2": "map accuracy (m²)",
    "iou_mean": "IoU (%)",
}


def curve_band(results: Sequence[dict], key: str) -> dict:
    """Per step: mean, 95% CI half-width (NaN with one episode) and episode count of metric `key`."""
    by_step: dict[int, list[float]] = {}
    for r in results:
        curve = r.get("curve") or {}
        for step, value in zip(curve.get("step", []), curve.get(key, []), strict=False):
            if value is not None and np.isfinite(value):
                by_step.setdefault(int(step), []).append(float(value))
    steps = np.array(sorted(by_step), dtype=int)
    mean, half, n = [], [], []
    for s in steps:
        v = np.asarray(by_step[s])
        mean.append(v.mean())
        n.append(len(v))
        spread = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else np.nan
        half.append(spread)
    return {"step": steps, "mean": np.asarray(mean), "ci95": np.asarray(half), "n": np.asarray(n, dtype=int)}


def plot_curves(groups: Mapping[str, Sequence[dict]], key: str, path: str | Path,
                title: str = "") -> Path | None:
    """One line (mean) and band (95% CI) per group of episode results; None when no group has a curve."""
    if key not in CURVE_LABELS:
        raise ValueError(f"curve metric '{key}' is not one of {', '.join(CURVE_LABELS)}")
    bands = {label: curve_band(results, key) for label, results in groups.items()}
    bands = {label: b for label, b in bands.items() if len(b["step"])}
    if not bands:
        return None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    for label, b in bands.items():
        line, = ax.plot(b["step"], b["mean"], label=f"{label} (n={int(b['n'].max())})")
        ok = np.isfinite(b["ci95"])
        if ok.any():
            ax.fill_between(b["step"][ok], (b["mean"] - b["ci95"])[ok], (b["mean"] + b["ci95"])[ok],
                            color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel("step")
    ax.set_ylabel(CURVE_LABELS[key])
    ax.set_title(title or f"{CURVE_LABELS[key]} vs step (mean, 95% CI band)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
