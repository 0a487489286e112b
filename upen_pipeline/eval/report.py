"""Paper-style tables (mean ± 95% CI) from stored runs, as markdown and JSON.

A run is a directory written by `upen-run` / `eval.run_dir.run_config` (config.yaml, episodes.jsonl and, once
finished, summary.json with the exact command). Tables are rebuilt from those files alone, so a run
that was killed half-way still reports what it finished:

    runs = [load_run(d) for d in dirs]
    table = map_quality_table(runs, snapshot=500)     # the paper's Table I
    print(table.markdown())

Methods are rows, labelled as the method registry labels them, in a given order (the suite passes the
paper's) or else baselines first and methods that predict last; settings (noise-free, noisy with
odometry / slam poses) or episode sets are column groups, as the paper lays Tables I-III out. The
runs of one row may differ only in what picks their columns: runs of one method whose configs differ
in any other setting that changes results (seed, steps, a1, ...) are refused, not shown as one row.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from upen_pipeline.config import Config, load_yaml
from upen_pipeline.eval.run_dir import first_difference, flatten_config, stored_identity
from upen_pipeline.eval.runner import read_results
from upen_pipeline.eval.summary import fmt, mean_ci, metric_range
from upen_pipeline.policies.registry import Method, get_method, method_names

DEFAULT_PLANNER = Config().planner.name
LOCAL_POLICY_NOTE = ("Every method drives with the classical local controller where the paper uses DD-PPO "
                     "(FBE + DD-PPO -> FBE, UPEN + DD-PPO -> UPEN).")
DIRECT_NOTE = ("Direct plans to the final goal on the observed map only (unknown = free): the paper's "
               "vanilla DD-PPO row. Success: STOP within the success radius (geodesic).")


@dataclass(frozen=True)
class Metric:
    """One column: `key` of an episode result, or of its snapshot at step T when `snapshot` is set."""

    label: str
    key: str
    scale: float = 1.0
    snapshot: bool = False
    estimated_pose_only: bool = False  # e.g. ATE: meaningless (always 0) with true poses


@dataclass
class Run:
    path: Path
    config: dict
    results: list[dict]
    command: str
    episodes_digest: str | None = None  # run.json's digest of the episode set (None: not recorded)

    @property
    def ok(self) -> list[dict]:
        return [r for r in self.results if r.get("status") == "ok"]

    @property
    def errors(self) -> list[str]:
        return [f"{r.get('key')}: {r.get('error')}" for r in self.results if r.get("status") != "ok"]

    @property
    def task(self) -> str:
        return self.config["eval"]["task"]

    @property
    def method(self) -> str:
        return self.config["policy"]["method"]

    @property
    def planner(self) -> str:
        return self.config["planner"]["name"]

    @property
    def episode_set(self) -> str:
        return self.config["eval"]["episode_set"]

    @property
    def slam_mode(self) -> str:
        return self.config["slam"]["mode"]

    @property
    def noisy(self) -> bool:
        noise = self.config["noise"]
        return bool(noise["actuation"] or noise["odometry"] or self.config["sensor"].get("depth_noise"))

    @property
    def setting(self) -> str:
        """'noise-free', or 'noisy, <pose source>' (the paper's column groups)."""
        if not self.noisy:
            return "noise-free" if self.slam_mode == "gt" else f"noise-free, {self.slam_mode} poses"
        return f"noisy, {self.slam_mode} poses"

    @property
    def row_label(self) -> str:
        """The registry's label of the method (its raw name when it is not registered), and the planner
        when it is not the default one."""
        method = registered_method(self.method)
        label = (method.label if method is not None else "") or self.method
        return label if self.planner == DEFAULT_PLANNER else f"{label} ({self.planner})"

    def values(self, metric: Metric, snapshot: int | None = None) -> list[float]:
        return [v for r in self.ok if (v := _value(r, metric, snapshot)) is not None]

    def by_episode(self, metric: Metric, snapshot: int | None = None) -> dict[str, float]:
        """{episode key: value} over the finished episodes that report `metric`."""
        return {r["key"]: v for r in self.ok if (v := _value(r, metric, snapshot)) is not None}

    def stat(self, metric: Metric, snapshot: int | None = None) -> dict:
        """Mean and 95% CI over the ok episodes, the interval clipped to the metric's (scaled) range."""
        return mean_ci(self.values(metric, snapshot), metric_range(metric.key, metric.scale))

    def status_line(self) -> str:
        line = f"{self.path.name}: {len(self.ok)}/{len(self.results)} episodes ok"
        errors = self.errors
        if errors:
            unique = sorted({e.split(": ", 1)[-1] for e in errors})
            line += f"; {len(errors)} failed: " + " | ".join(unique[:3])
        return line


def _value(result: dict, metric: Metric, snapshot: int | None) -> float | None:
    """`metric` of one episode result (scaled; a bool as 0 / 1), or None where it has none."""
    source = result
    if metric.snapshot:
        source = (result.get("snapshots") or {}).get(str(snapshot)) or {}
    v = source.get(metric.key)
    return float(v) * metric.scale if isinstance(v, (bool, int, float)) else None


def registered_method(name: str) -> Method | None:
    """The registry's method called `name`, or None (runs of a method that is no longer registered)."""
    try:
        return get_method(name)
    except ValueError:
        return None


def load_run(path: str | Path) -> Run:
    """A run directory -> Run; a missing directory or config.yaml is one clear error."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"run directory '{path}' does not exist")
    config_path = path / "config.yaml"
    if not config_path.is_file():
        raise FileNotFoundError(f"run directory '{path}' has no config.yaml (not a run directory of "
                                "upen-run)")
    config = Config.model_validate(load_yaml(config_path)).model_dump(mode="json")
    command = ""
    summary = path / "summary.json"
    if summary.is_file():
        try:
            command = json.loads(summary.read_text()).get("command", "")
        except json.JSONDecodeError:
            command = ""
    if not command and (path / "command.txt").is_file():
        command = (path / "command.txt").read_text().strip()
    return Run(path, config, read_results(path / "episodes.jsonl"), command, _episodes_digest(path))


def _episodes_digest(path: Path) -> str | None:
    """The episode set's digest that the run directory's run.json records, or None."""
    try:
        return stored_identity(path).get("episodes_sha256")
    except (OSError, ValueError):
        return None


# ----------------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------------
@dataclass
class Row:
    label: str
    cells: dict  # column -> stat dict {mean, ci95, n} | number | str | None


@dataclass
class Table:
    key: str
    title: str
    columns: list[str]
    rows: list[Row] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def markdown(self, digits: int = 2) -> str:
        lines = [f"### {self.title}", "", "| | " + " | ".join(self.columns) + " |",
                 "|---|" + "---|" * len(self.columns)]
        for row in self.rows:
            cells = [_format_cell(row.cells.get(c), digits) for c in self.columns]
            lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
        if not self.rows:
            lines.append("| (no runs) |" + " |" * len(self.columns))
        lines += [""] + [f"- {n}" for n in self.notes]
        return "\n".join(lines).rstrip() + "\n"

    def to_dict(self) -> dict:
        return {"key": self.key, "title": self.title, "columns": self.columns,
                "rows": [{"label": r.label, "cells": {c: r.cells.get(c) for c in self.columns}}
                         for r in self.rows],
                "notes": self.notes}


def _format_cell(cell, digits: int) -> str:
    if cell is None:
        return "-"
    if isinstance(cell, dict):
        return fmt(cell, digits)
    if isinstance(cell, int):  # bool is an int too
        return str(cell)
    if isinstance(cell, float):
        return "-" if math.isnan(cell) else f"{cell:.{digits}f}"
    return str(cell)


def _method_rank(run: Run, order: Sequence[str] = ()) -> tuple:
    """Methods named in `order` first, in that order; then in the registry's order (baselines first),
    unregistered names last."""
    if run.method in order:
        place = (0, order.index(run.method))
    else:
        names = method_names()
        index = names.index(run.method) if run.method in names else 0
        place = (1, run.method not in names, index, run.method)
    return (*place, run.planner != DEFAULT_PLANNER, run.planner)


def _setting_rank(setting: str) -> tuple:
    # The paper's column order: noisy first, noise-free last; odometry before slam.
    return (setting.startswith("noise-free"), "slam" in setting, setting)


# What may differ between the runs of one row: the keys that name the row, and (prefixes of) the keys
# that pick a run's column group: the setting (noise, pose source, whether the true pose is observed),
# Table III also the episode set.
ROW_KEYS = ("policy.method", "planner.name")
SETTING_KEYS = ("noise.", "slam.", "sensor.depth_noise", "sensor.depth_dropout", "sensor.pose_observation")


def _check_row(first: Run, run: Run, column_keys: Sequence[str]) -> None:
    """One row compares settings of one method: `run` may differ from `first` only in `column_keys`."""
    a, b = flatten_config(first.config), flatten_config(run.config)
    key = first_difference(a, b, (*ROW_KEYS, *column_keys))
    if key is not None:
        raise ValueError(f"row '{run.row_label}' would mix runs of different settings: '{first.path}' has "
                         f"{key}={a.get(key, '(not set)')}, '{run.path}' has {key}={b.get(key, '(not set)')}")


def grouped_table(
    key: str,
    title: str,
    runs: Sequence[Run],
    metrics: Sequence[Metric],
    group_of,
    group_rank=lambda g: g,
    snapshot: int | None = None,
    order: Sequence[str] = (),
    column_keys: Sequence[str] = SETTING_KEYS,
) -> Table:
    """Methods as rows (`order` first, see `_method_rank`), `group_of(run)` as column groups, one column
    per metric and group. Runs of one row whose configs differ in more than `column_keys` (dotted key
    prefixes) and the keys that never change results are a ValueError naming the first such key."""
    groups = sorted({group_of(r) for r in runs}, key=group_rank)
    columns, where = [], {}
    for g in groups:
        estimated = any(r.slam_mode != "gt" for r in runs if group_of(r) == g)
        for m in metrics:
            if m.estimated_pose_only and not estimated:
                continue
            if not any(r.values(m, snapshot) for r in runs if group_of(r) == g):
                continue  # e.g. a metric that runs older than it never recorded
            name = f"{m.label} [{g}]"
            columns.append(name)
            where[(g, m.label)] = name
    table = Table(key, title, columns)
    by_row: dict[str, Row] = {}
    first_of_row: dict[str, Run] = {}
    for run in sorted(runs, key=lambda r: _method_rank(r, order)):
        _check_row(first_of_row.setdefault(run.row_label, run), run, column_keys)
        row = by_row.setdefault(run.row_label, Row(run.row_label, {}))
        g = group_of(run)
        for m in metrics:
            column = where.get((g, m.label))
            if column is None:
                continue
            if column in row.cells:
                raise ValueError(f"two runs give row '{run.row_label}', column '{column}': {run.path}")
            row.cells[column] = run.stat(m, snapshot)
    table.rows = list(by_row.values())
    table.notes = [r.status_line() for r in sorted(runs, key=lambda r: (_method_rank(r, order), str(r.path)))]
    return table


OBSERVED_ACCURACY_NOTE = ("Obs Acc (m²): the same map accuracy for the observed-only map (no prediction), so "
                          "Map Acc - Obs Acc is the correct area the predictor adds.")
UNCERTAINTY_NOTE = ("Uncertain (%): share of the predicted, unobserved cells inside the building whose "
                    "member variance of P(occupied) exceeds 0.01; ρ(var, err): Spearman correlation of that "
                    "variance with the mean belief's absolute error there; Free outside: area the belief "
                    "calls free outside the building.")
ATE_NOTE = ("ATE (m): RMS translation error over the whole episode of the poses the agent mapped and acted "
            "with at each step; ATE final: of the whole trajectory as the pose graph estimates it at the end "
            "(the usual SLAM figure; equal to ATE for odometry).")
MAP_METRICS = (
    Metric("Map Acc (m²)", "map_accuracy_m2", snapshot=True),
    Metric("IoU (%)", "iou_mean", snapshot=True),
    Metric("Obs Acc (m²)", "map_accuracy_observed_m2", snapshot=True),
    Metric("ATE (m)", "ate", estimated_pose_only=True),
    Metric("ATE final (m)", "ate_final", estimated_pose_only=True),
    # The uncertainty on the maps the planner reads (eval/uncertainty.py), for methods with an ensemble.
    Metric("Uncertain (%)", "uncertain_fraction_unobserved", scale=100.0, snapshot=True),
    Metric("ρ(var, err)", "variance_error_spearman", snapshot=True),
    Metric("Free outside (m²)", "predicted_free_outside_m2", snapshot=True),
    Metric("Floor called outside (m²)", "free_predicted_outside_m2", snapshot=True),
)
COVERAGE_METRICS = (
    Metric("Cov (m²)", "coverage_m2", snapshot=True),
    Metric("Cov (%)", "coverage_percent", snapshot=True),
)
POINTNAV_METRICS = (
    Metric("Success (%)", "success", scale=100.0),
    Metric("SPL (%)", "spl", scale=100.0),
    Metric("ATE (m)", "ate", estimated_pose_only=True),
)

# How the agent drove, for either task: blocked forward moves, and its longest spell without new coverage.
BEHAVIOUR_METRICS = (
    Metric("Coll/100 steps", "collisions_per_100_steps"),
    Metric("Longest stall (steps)", "longest_stall_steps"),
    # Episodes whose longest stall ran over STALL_STEPS while over STALL_LEFT_M2 of the floor in reach was
    # unmapped (eval/metrics.py).
    Metric("Stalled (%)", "stalled_with_floor_left", scale=100.0),
)


def _explore(runs: Sequence[Run]) -> list[Run]:
    return [r for r in runs if r.task == "explore"]


def map_quality_table(runs: Sequence[Run], snapshot: int = 500, order: Sequence[str] = ()) -> Table:
    """Table I: map accuracy and IoU at step `snapshot` (ATE beside the noisy settings)."""
    runs = _explore(runs)
    table = grouped_table("I", f"Table I: exploration, map quality at T = {snapshot}", runs, MAP_METRICS,
                          lambda r: r.setting, _setting_rank, snapshot, order)
    table.notes[:0] = [LOCAL_POLICY_NOTE, OBSERVED_ACCURACY_NOTE, UNCERTAINTY_NOTE, ATE_NOTE]
    return table


def coverage_table(runs: Sequence[Run], snapshot: int = 1000, order: Sequence[str] = ()) -> Table:
    """Table II: covered area (m² and % of the navigable-and-visible area) at step `snapshot`."""
    runs = _explore(runs)
    return grouped_table("II", f"Table II: exploration, area coverage at T = {snapshot}", runs,
                         COVERAGE_METRICS, lambda r: r.setting, _setting_rank, snapshot, order)


def pointnav_table(runs: Sequence[Run], key: str = "III", title: str = "",
                   order: Sequence[str] = ()) -> Table:
    """Table III: point-goal success and SPL per episode set (and setting)."""
    runs = [r for r in runs if r.task == "pointnav"]

    def group(r: Run) -> str:
        return r.episode_set if r.setting == "noise-free" else f"{r.episode_set}, {r.setting}"

    def rank(g: str) -> tuple:
        return ("hard" in g.split(",")[0], "noisy" in g, "slam" in g, g)

    steps = sorted({r.config["eval"]["steps"] for r in runs})
    title = title or f"Table III: point-goal navigation (T = {'/'.join(map(str, steps)) or '-'})"
    table = grouped_table(key, title, runs, POINTNAV_METRICS, group, rank, order=order,
                          column_keys=(*SETTING_KEYS, "eval.episode_set"))
    table.notes[:0] = [LOCAL_POLICY_NOTE, DIRECT_NOTE]
    return table


def episode_stats_table(stats: dict[str, dict]) -> Table:
    """Table IV: episode statistics per episode set (`sim.episodes.table_iv_stats` of each)."""
    columns = ["Episodes", "Scenes", "Avg GD (m)", "Avg GEDR", "Min GEDR"]
    title = "Table IV: point-goal episode statistics (geodesic distance, geodesic / Euclidean)"
    table = Table("IV", title, columns)
    for name, s in stats.items():
        table.rows.append(Row(name, {"Episodes": s["count"], "Scenes": s["scenes"],
                                     "Avg GD (m)": s["avg_geodesic"], "Avg GEDR": s["avg_gedr"],
                                     "Min GEDR": s["min_gedr"]}))
        if s.get("difficulty"):
            table.notes.append(f"{name}: difficulty counts {s['difficulty']}")
    return table


def comparison_tables(runs: Sequence[Run]) -> list[Table]:
    """Runs side by side, one row per run directory (one table per task)."""
    tables = []
    for task in ("explore", "pointnav"):
        chosen = [r for r in runs if r.task == task]
        if not chosen:
            continue
        metrics: list[tuple[str, Metric, int | None]] = []
        if task == "explore":
            steps = sorted({int(s) for r in chosen for e in r.ok for s in (e.get("snapshots") or {})})
            for t in steps:
                metrics += [(f"{m.label} T={t}", m, t) for m in MAP_METRICS[:2] + COVERAGE_METRICS]
        else:
            metrics += [(m.label, m, None) for m in POINTNAV_METRICS[:2]]
            metrics.append(("SoftSPL (%)", Metric("SoftSPL (%)", "soft_spl", 100.0), None))
        metrics += [("ATE (m)", Metric("ATE (m)", "ate"), None),
                    *[(m.label, m, None) for m in BEHAVIOUR_METRICS],
                    ("ms/step", Metric("ms/step", "ms_per_step"), None)]
        columns = ["Method", "Planner", "Setting", "Set", "Episodes"] + [name for name, _, _ in metrics]
        table = Table(f"compare-{task}", f"Runs compared: {task}", columns)
        for r in chosen:
            cells = {"Method": r.method, "Planner": r.planner, "Setting": r.setting, "Set": r.episode_set,
                     "Episodes": f"{len(r.ok)}/{len(r.results)}"}
            cells.update({name: r.stat(m, t) for name, m, t in metrics})
            table.rows.append(Row(str(r.path), cells))
        table.notes = [r.status_line() for r in chosen]
        tables.append(table)
    return tables
