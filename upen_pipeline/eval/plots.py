"""Metric-vs-step curves: one line per run (the mean over its episodes) and a 95% confidence band
clipped to the metric's range (PNG, Agg).

Exploration episodes carry `curve` = {"step": [...], "<metric>": [...]} (every eval.curve_every steps;
runs without curves fall back to their map snapshots); episodes are aligned on the step and a step's
band uses the episodes that reached it. Point-goal curves come from each episode's end: success
(SPL) at step t is the episode's success (SPL) if it ended by t, else 0, i.e. what a budget of t
steps would have scored.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from scipy import stats

from upen_pipeline.eval.summary import MIN_EPISODES_FOR_CI, metric_range

CURVE_LABELS = {
    "coverage_m2": "coverage (m²)",
    "map_accuracy_m2": "map accuracy (m²)",
    "iou_mean": "IoU (%)",
    "success": "success (%)",
    "spl": "SPL (%)",
}
CURVES = {"explore": ("coverage_m2", "map_accuracy_m2"), "pointnav": ("success", "spl")}
END_KEYS = {"success": 100.0, "spl": 100.0}  # from the episode's end (not its curve), and their scale
END_POINTS = 101  # steps sampled for the end-based curves: every 1 % of the horizon
# Runs that give the same curve stay visible on top of each other: each later run dashed another way
# and drawn thinner, so the earlier run's line shows around it.
LINE_STYLES = ("-", "--", ":", "-.")
LINE_WIDTHS = (3.2, 2.4, 1.8, 1.4)
Series = tuple[np.ndarray, np.ndarray]  # steps (S,), values (episodes, S)


def _look(i: int, place: int) -> tuple:
    """Colour and line style of the i-th run, width of the `place`-th line of its panel."""
    return (plt.get_cmap("tab10")(i % 10), LINE_STYLES[i % len(LINE_STYLES)],
            LINE_WIDTHS[min(place, len(LINE_WIDTHS) - 1)])


def episode_series(results: Sequence[dict], key: str, horizon: int | None = None) -> Series:
    """(steps (S,), values (E, S)) of metric `key`, one row per episode that has it; NaN where an
    episode has no value at a step. `horizon` (point-goal) is the last step, else the latest end."""
    if key in END_KEYS:
        return _end_series(results, key, horizon)
    pairs = [_curve_points(r, key) for r in results]
    steps = np.array(sorted({int(s) for p in pairs for s, _ in p}), dtype=int)
    column = {s: i for i, s in enumerate(steps)}
    values = np.full((len(pairs), len(steps)), np.nan)
    for e, p in enumerate(pairs):
        for step, value in p:
            if value is not None and np.isfinite(value):
                values[e, column[int(step)]] = value
    return steps, values[~np.isnan(values).all(axis=1)] if len(steps) else values[:, :0]


def _curve_points(result: dict, key: str) -> list[tuple]:
    """(step, value) of `key` from the episode's curve, else from its snapshots (runs without curves)."""
    curve = result.get("curve") or {}
    points = list(zip(curve.get("step", []), curve.get(key, []), strict=False))
    if points:
        return points
    snapshots = result.get("snapshots") or {}
    return sorted((int(step), snap[key]) for step, snap in snapshots.items() if key in snap)


def _end_series(results: Sequence[dict], key: str, horizon: int | None) -> Series:
    ended = [(int(r["steps"]), float(r[key])) for r in results
             if isinstance(r.get("steps"), (int, float)) and isinstance(r.get(key), (int, float))]
    if not ended:
        return np.zeros(0, dtype=int), np.zeros((0, 0))
    horizon = horizon or max(s for s, _ in ended)
    steps = np.unique(np.linspace(0, horizon, END_POINTS).round().astype(int))
    values = np.array([np.where(steps >= s, v, 0.0) for s, v in ended]) * END_KEYS[key]
    return steps, values


def band(steps: np.ndarray, values: np.ndarray, bounds=(-np.inf, np.inf)) -> dict:
    """Per step: mean, 95% t half-width (NaN with one episode), episode count and the clipped band."""
    n = np.isfinite(values).sum(axis=0)
    mean, half = np.full(len(steps), np.nan), np.full(len(steps), np.nan)
    for i in np.flatnonzero(n):
        v = values[np.isfinite(values[:, i]), i]
        mean[i] = v.mean()
        if len(v) > 1:
            half[i] = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return {"step": steps, "mean": mean, "ci95": half, "n": n.astype(int),
            "ci_low": np.clip(mean - half, *bounds), "ci_high": np.clip(mean + half, *bounds)}


def curve_band(results: Sequence[dict], key: str, horizon: int | None = None) -> dict:
    """`band` of metric `key` over `results`, clipped to the metric's range (see `episode_series`)."""
    steps, values = episode_series(results, key, horizon)
    return band(steps, values, metric_range(key, END_KEYS.get(key, 1.0)))


def _draw(ax: Axes, b: dict, label: str, key: str, color, style: str, width: float) -> None:
    """The mean line and, where at least `MIN_EPISODES_FOR_CI` episodes give the step, its band."""
    step = "post" if key in END_KEYS else None  # an end-based curve jumps when an episode ends
    line, = ax.plot(b["step"], b["mean"], label=f"{label} (n = {int(b['n'].max())})", color=color,
                    linestyle=style, linewidth=width, drawstyle=f"steps-{step}" if step else "default")
    ok = np.isfinite(b["ci_low"]) & np.isfinite(b["ci_high"]) & (b["n"] >= MIN_EPISODES_FOR_CI)
    if ok.any():
        ax.fill_between(b["step"], b["ci_low"], b["ci_high"], where=ok, step=step, color=line.get_color(),
                        alpha=0.18, linewidth=0)


def _style(ax: Axes, key: str) -> None:
    ax.set_xlabel("step")
    ax.set_ylabel(CURVE_LABELS[key])
    lo, hi = metric_range(key, END_KEYS.get(key, 1.0))
    if np.isfinite(hi):
        ax.set_ylim(lo, hi * 1.02)
    elif np.isfinite(lo):
        ax.set_ylim(bottom=lo)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)


def plot_curves(groups: Mapping[str, Sequence[dict]], key: str, path: str | Path,
                title: str = "") -> Path | None:
    """One line (mean) and band (95% CI) per group of episode results; None when no group has a curve."""
    if key not in CURVE_LABELS:
        raise ValueError(f"curve metric '{key}' is not one of {', '.join(CURVE_LABELS)}")
    bands = {label: curve_band(results, key) for label, results in groups.items()}
    bands = {label: b for label, b in bands.items() if len(b["step"])}
    if not bands:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    for i, (label, b) in enumerate(bands.items()):
        _draw(ax, b, label, key, *_look(i, i))
    _style(ax, key)
    ax.set_title(title or f"{CURVE_LABELS[key]} vs step (mean, 95% CI band)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def curves_figure(by_task: Mapping[str, Mapping[str, Sequence[dict]]],
                  horizons: Mapping[str, int] | None = None) -> Figure | None:
    """Runs side by side: a row of panels per task (`CURVES`), one line per run label in each panel,
    one colour and line style per label; `horizons` (label -> step budget) ends point-goal curves.

    `by_task` maps a task to {run label: episode results}; None when no run has a curve.
    """
    horizons = horizons or {}
    rows = [(task, runs) for task, runs in by_task.items() if task in CURVES and runs]
    labels = list(dict.fromkeys(label for _, runs in rows for label in runs))
    index = {label: i for i, label in enumerate(labels)}
    panels = [(task, key, {label: curve_band(results, key, horizons.get(label))
                           for label, results in runs.items()})
              for task, runs in rows for key in CURVES[task]]
    if not any(len(b["step"]) for _, _, bands in panels for b in bands.values()):
        return None
    fig, axes = plt.subplots(len(rows), 2, figsize=(11, 3.9 * len(rows) + 0.5), dpi=110, squeeze=False,
                             constrained_layout=True)
    for ax, (task, key, bands) in zip(axes.flat, panels, strict=True):
        for place, (label, b) in enumerate(bands.items()):
            if len(b["step"]):
                _draw(ax, b, label, key, *_look(index[label], place))
        _style(ax, key)
        ax.set_title(f"{'exploration' if task == 'explore' else 'point-goal'}: {CURVE_LABELS[key]} vs step")
        ax.legend(loc="best", fontsize=8, framealpha=0.85)
    fig.suptitle("mean over episodes; shaded: 95% confidence interval clipped to the metric's range "
                 f"(none below {MIN_EPISODES_FOR_CI} episodes)", fontsize=9)
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write `fig` as PNG to `path` (creating its folder) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
