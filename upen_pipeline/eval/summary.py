"""Per-run summary: mean and 95% confidence interval (Student t) of every numeric metric.

Each interval is also stored clipped to its metric's range (`metric_range`: a success rate cannot
exceed 1, an area cannot be negative) as `ci_low` / `ci_high`; `ci95` stays the t half-width.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from upen_pipeline.eval.metrics import STALL_LEFT_M2

EXPLORE_COLUMNS = ("final_coverage_m2", "final_coverage_percent", "final_map_accuracy_m2", "final_iou_mean",
                   "ate", "collisions_per_100_steps", "longest_stall_steps", "stalled_with_floor_left",
                   "ms_per_step")
POINTNAV_COLUMNS = ("success", "spl", "soft_spl", "distance_to_goal", "ate", "collisions_per_100_steps",
                    "longest_stall_steps", "ms_per_step")
MIN_EPISODES_FOR_CI = 3  # with 2 episodes a t-interval is wider than any metric's range: show n instead

# The range of each metric, by name: exact names first, then suffixes, then substrings. Summary keys
# carry prefixes (final_, T500_), so the rules look at the name's end or anywhere in it.
_UNIT = (0.0, 1.0)
_PERCENT = (0.0, 100.0)
_NON_NEGATIVE = (0.0, math.inf)
RANGE_BY_NAME = {"success": _UNIT, "spl": _UNIT, "soft_spl": _UNIT, "called_stop": _UNIT,
                 "variance_error_spearman": (-1.0, 1.0), "ate": _NON_NEGATIVE, "ate_final": _NON_NEGATIVE,
                 "collisions": _NON_NEGATIVE, "steps": _NON_NEGATIVE, "plans": _NON_NEGATIVE,
                 "plan_failures": _NON_NEGATIVE, "reanchors": _NON_NEGATIVE,
                 "collisions_per_100_steps": _NON_NEGATIVE, "longest_stall_steps": _NON_NEGATIVE,
                 "stalls_detected": _NON_NEGATIVE, "rescues": _NON_NEGATIVE, "wedge_probes": _NON_NEGATIVE,
                 "retraces": _NON_NEGATIVE, "lattice_threads": _NON_NEGATIVE,
                 "lattice_rethreads": _NON_NEGATIVE, "longer_searches": _NON_NEGATIVE,
                 "final_approaches": _NON_NEGATIVE, "stalled_with_floor_left": _UNIT}
RANGE_BY_SUFFIX = (("_percent", _PERCENT), ("_share", _UNIT), ("_fraction", _UNIT), ("_unobserved", _UNIT),
                   ("_m2", _NON_NEGATIVE), ("_s", _NON_NEGATIVE), ("_per_step", _NON_NEGATIVE),
                   ("_error_deg", (0.0, 180.0)), ("_distance", _NON_NEGATIVE), ("_to_goal", _NON_NEGATIVE),
                   ("_length", _NON_NEGATIVE))
RANGE_BY_SUBSTRING = (("iou_", _PERCENT),)
UNBOUNDED = (-math.inf, math.inf)


def metric_range(name: str, scale: float = 1.0) -> tuple[float, float]:
    """(lo, hi) a metric called `name` can take, times `scale` (> 0; e.g. 100 for success in %)."""
    bounds = RANGE_BY_NAME.get(name)
    if bounds is None:
        bounds = next((b for suffix, b in RANGE_BY_SUFFIX if name.endswith(suffix)), None)
    if bounds is None:
        bounds = next((b for part, b in RANGE_BY_SUBSTRING if part in name), UNBOUNDED)
    return bounds[0] * scale, bounds[1] * scale


def mean_ci(values, bounds: tuple[float, float] = UNBOUNDED) -> dict:
    """Mean, 95% t half-width `ci95` (NaN for one value), n, and the interval clipped to `bounds`."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) == 0:
        return {"mean": math.nan, "ci95": math.nan, "n": 0, "ci_low": math.nan, "ci_high": math.nan}
    mean = float(v.mean())
    half = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else math.nan
    low, high = np.clip([mean - half, mean + half], *bounds)  # NaN stays NaN
    return {"mean": mean, "ci95": half, "n": len(v), "ci_low": float(low), "ci_high": float(high)}


def _flatten(result: dict) -> dict:
    flat = {k: v for k, v in result.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    flat.update({k: float(v) for k, v in result.items() if isinstance(v, bool)})
    for step, snap in (result.get("snapshots") or {}).items():
        flat.update({f"T{step}_{k}": v for k, v in snap.items()})
    return flat


def summarize(results: list[dict], config, command: str = "") -> dict:
    ok = [r for r in results if r.get("status") == "ok"]
    flats = [_flatten(r) for r in ok]
    keys = sorted({k for f in flats for k in f})
    return {
        "command": command,
        "task": config.eval.task,
        "method": config.policy.method,
        "planner": config.planner.name,
        "slam_mode": config.slam.mode,
        "episodes": len(results),
        "failed": len(results) - len(ok),
        "metrics": {k: mean_ci([f.get(k) for f in flats], metric_range(k)) for k in keys},
        **decisions(ok),
    }


def decisions(results: list[dict]) -> dict:
    """What decided the plans over all episodes: replans per mode (and shares), how often sigma
    changed the chosen point-goal path, which objective the planner minimised, where exploration
    candidates came from (tree / goals) and whether the planner was reproducible (false for PRM)."""
    out = _mode_counts(results, "plan_modes", "plan_mode_shares")
    if any("plan_modes_floor_left" in r for r in results):  # exploration: while floor was left to find
        out.update(_mode_counts(results, "plan_modes_floor_left", "plan_mode_shares_floor_left"))
    ucb = sum(r.get("ucb_replans", 0) for r in results)
    if ucb:
        out["sigma_decisive_share"] = sum(r.get("sigma_decisive", 0) for r in results) / ucb
    objectives = sorted({r["planner_objective"] for r in results if "planner_objective" in r})
    if objectives:
        out["planner_objective"] = objectives
    sources = sorted({r["candidates_from"] for r in results if "candidates_from" in r})
    if sources:
        out["candidates_from"] = sources
    flags = [r["planner_deterministic"] for r in results if "planner_deterministic" in r]
    if flags:
        out["planner_deterministic"] = all(flags)
    cuts = [r["time_cut_solves"] for r in results if "time_cut_solves" in r]
    if cuts:  # solves that time, not the iteration bound, ended: those episodes may not reproduce
        out["time_cut_solves"] = sum(cuts)
        out["episodes_with_time_cuts"] = sum(c > 0 for c in cuts)
    return out


def _mode_counts(results: list[dict], key: str, shares_key: str) -> dict:
    """The replans per mode of `key` summed over `results`, and each mode's share of them."""
    modes: dict[str, int] = {}
    for r in results:
        for mode, count in (r.get(key) or {}).items():
            modes[mode] = modes.get(mode, 0) + count
    total = sum(modes.values())
    return {key: dict(sorted(modes.items())),
            shares_key: {m: c / total for m, c in sorted(modes.items())} if total else {}}


def fmt(stat: dict, digits: int = 2) -> str:
    """'mean ± half-width'; 'mean [low, high]' where the range clips the interval; 'mean (n = 2)' below
    `MIN_EPISODES_FOR_CI` values; '-' without any."""
    if not stat or stat.get("n", 0) == 0:
        return "-"
    mean, half = stat["mean"], stat.get("ci95", math.nan)
    if stat["n"] < MIN_EPISODES_FOR_CI or math.isnan(half):
        return f"{mean:.{digits}f} (n = {stat['n']})"
    low, high = stat.get("ci_low", mean - half), stat.get("ci_high", mean + half)
    if math.isclose(high - mean, half, abs_tol=1e-12) and math.isclose(mean - low, half, abs_tol=1e-12):
        return f"{mean:.{digits}f} ± {half:.{digits}f}"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def format_summary(summary: dict) -> str:
    """A one-row markdown table of a run summary: the task's headline metrics, mean ± 95% CI."""
    columns = POINTNAV_COLUMNS if summary["task"] == "pointnav" else EXPLORE_COLUMNS
    m = summary["metrics"]
    columns = [c for c in columns if c in m]
    head = f"| method | episodes | {' | '.join(columns)} |"
    rule = "|" + "---|" * (len(columns) + 2)
    ok = summary["episodes"] - summary["failed"]
    label = f"{summary['method']} ({summary['planner']}, {summary['slam_mode']})"
    row = f"| {label} | {ok}/{summary['episodes']} | "
    row += " | ".join(fmt(m[c]) for c in columns) + " |"
    return f"{head}\n{rule}\n{row}" + modes_note(summary) + reproducibility_note(summary)


def modes_note(summary: dict) -> str:
    """A line under the table: the shares of the replans each mode decided, over the run and, for
    exploration, while floor was left to find ("" for a run without replans)."""
    def shares(key: str) -> str:
        top = sorted((summary.get(key) or {}).items(), key=lambda item: -item[1])
        return ", ".join(f"{mode} {100 * share:.0f} %" for mode, share in top[:4])

    if not summary.get("plan_mode_shares"):
        return ""
    note = f"\nreplans: {shares('plan_mode_shares')}"
    if summary.get("plan_mode_shares_floor_left"):
        note += f"\nreplans while floor was left (>= {STALL_LEFT_M2:g} m^2 in reach unobserved): "
        note += shares("plan_mode_shares_floor_left")
    return note


def reproducibility_note(summary: dict) -> str:
    """Lines under the table when the run may not reproduce exactly ("" otherwise): a planner that
    stops on time alone (PRM), or solves that time, not the iteration bound, ended."""
    notes = []
    if summary.get("planner_deterministic") is False:
        notes.append(f"note: {summary['planner']} stops on time alone: its paths vary from run to run")
    cut, episodes = summary.get("time_cut_solves", 0), summary.get("episodes_with_time_cuts", 0)
    if cut:
        notes.append(f"note: time ended {cut} planner solves in {episodes} of {summary['episodes']} episodes "
                     "(planner.time_limit / planner.replan_budget on this machine's speed and load): "
                     "those episodes may not reproduce exactly")
    return "".join(f"\n{n}" for n in notes)



def write_scalars(results: Sequence[dict], log_dir: str | Path) -> Path:
    """TensorBoard scalars: every summary key of each finished episode, at its index in `results`.

    Needs the `tensorboard` package (`pip install 'upen-pipeline[tensorboard]'`); without it a
    RuntimeError says so (`check_tensorboard` tells before a run starts).
    """
    writer_class = check_tensorboard()
    log_dir = Path(log_dir)
    with writer_class(log_dir=str(log_dir)) as writer:
        for index, result in enumerate(results):
            if result.get("status") != "ok":
                continue
            for key, value in sorted(_flatten(result).items()):
                if math.isfinite(value):
                    writer.add_scalar(key, value, global_step=index)
    return log_dir


def check_tensorboard():
    """torch's SummaryWriter, or a RuntimeError naming the extra to install."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise RuntimeError("--tensorboard needs the tensorboard package: "
                           "pip install 'upen-pipeline[tensorboard]'") from None
    return SummaryWriter
