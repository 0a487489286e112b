"""Per-run summary: mean and 95% confidence interval (Student t) of every numeric metric."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

EXPLORE_COLUMNS = ("final_coverage_m2", "final_coverage_percent", "final_map_accuracy_m2", "final_iou_mean",
                   "ate", "ms_per_step")
POINTNAV_COLUMNS = ("success", "spl", "soft_spl", "distance_to_goal", "ate", "ms_per_step")


def mean_ci(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) == 0:
        return {"mean": math.nan, "ci95": math.nan, "n": 0}
    half = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else math.nan
    return {"mean": float(v.mean()), "ci95": half, "n": len(v)}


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
        "metrics": {k: mean_ci([f.get(k) for f in flats]) for k in keys},
        **decisions(ok),
    }


def decisions(results: list[dict]) -> dict:
    """What decided the plans over all episodes: replans per mode (and shares), how often sigma
    changed the chosen point-goal path, which objective the planner minimised, where exploration
    candidates came from (tree / goals) and whether the planner was reproducible (false for PRM)."""
    modes: dict[str, int] = {}
    for r in results:
        for mode, count in (r.get("plan_modes") or {}).items():
            modes[mode] = modes.get(mode, 0) + count
    total = sum(modes.values())
    out = {"plan_modes": dict(sorted(modes.items())),
           "plan_mode_shares": {m: c / total for m, c in sorted(modes.items())} if total else {}}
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
    return out


def fmt(stat: dict, digits: int = 2) -> str:
    if not stat or stat.get("n", 0) == 0:
        return "-"
    if math.isnan(stat["ci95"]):
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['ci95']:.{digits}f}"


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
    return f"{head}\n{rule}\n{row}"
