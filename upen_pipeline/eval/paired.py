"""Runs paired episode by episode: what a change did to the same episodes.

The side-by-side table's mean ± 95% CI of each run carries the spread between floors (± 15 m^2 of
coverage over the 20 `test` floors), which hides most changes, while a single floor can swing by
30 m^2 when one early choice changes. Paired on the episodes both runs finished, the differences
from the first run (the reference) have an interval of their own, and the count of episodes that
came out higher, identical and lower shows whether a mean moved with most floors or with one:

    runs = [load_run(d) for d in (reference_dir, changed_dir)]
    for table in paired_tables(runs):
        print(table.markdown())

Runs pair only when their `run.json` names the same episode set (its digest): the same key on
another set can be another start pose.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from upen_pipeline.eval.report import Metric, Row, Run, Table
from upen_pipeline.eval.summary import mean_ci

# The first metric of each task is the one counted higher / identical / lower and shown per episode.
PAIRED_METRICS = {
    "explore": (Metric("Cov (m²)", "final_coverage_m2"), Metric("Map Acc (m²)", "final_map_accuracy_m2"),
                Metric("Coll/100 steps", "collisions_per_100_steps")),
    "pointnav": (Metric("SPL (%)", "spl", scale=100.0), Metric("Success (%)", "success", scale=100.0),
                 Metric("Coll/100 steps", "collisions_per_100_steps")),
}
LARGEST = 3  # episodes listed with the largest changes of the first metric
SAME = 1e-9  # a difference this small is none: the episode came out identical


def paired_tables(runs: Sequence[Run]) -> list[Table]:
    """Per task with two runs or more: each run against the first one of that task."""
    tables = []
    for task, metrics in PAIRED_METRICS.items():
        chosen = [r for r in runs if r.task == task]
        if len(chosen) >= 2:
            tables.append(_paired_table(chosen[0], chosen[1:], metrics))
    return tables


def _paired_table(reference: Run, runs: Sequence[Run], metrics: Sequence[Metric]) -> Table:
    first = metrics[0].label
    columns = (["Paired"] + [f"Δ {m.label}" for m in metrics]
               + [f"{first}: higher / identical / lower", f"{first}: ratio of means", "Largest changes"])
    title = f"Paired against {reference.path} ({reference.task}): Δ = run - reference, per episode"
    table = Table(f"paired-{reference.task}", title, columns)
    table.notes = [f"Δ: mean ± 95% CI (Student t) of the per-episode differences over the episodes both "
                   f"runs finished; identical: the same value to {SAME:g}."]
    digest = reference.episodes_digest
    for run in runs:
        other = run.episodes_digest
        if digest is None or other != digest:
            why = "no run.json" if digest is None or other is None else "another episode set"
            table.rows.append(Row(str(run.path), {"Paired": f"not paired: {why}"}))
            table.notes.append(f"{run.path}: not paired with {reference.path} ({why}: the episodes "
                               "behind equal keys may differ)")
            continue
        table.rows.append(Row(str(run.path), _paired_cells(reference, run, metrics, columns)))
    return table


def _paired_cells(reference: Run, run: Run, metrics: Sequence[Metric], columns: Sequence[str]) -> dict:
    cells: dict = {}
    for i, metric in enumerate(metrics):
        before, after = reference.by_episode(metric), run.by_episode(metric)
        keys = sorted(set(before) & set(after))
        delta = np.array([after[k] - before[k] for k in keys])
        cells[columns[1 + i]] = mean_ci(delta)
        if i == 0:
            cells["Paired"] = f"{len(keys)} episode{'' if len(keys) == 1 else 's'}"
            cells.update(zip(columns[-3:], _episode_counts(keys, delta, before, after), strict=True))
    return cells


def _episode_counts(keys: list[str], delta: np.ndarray, before: dict, after: dict) -> tuple[str, str, str]:
    """'higher / identical / lower', the ratio of the means, and the largest changes."""
    higher, lower = int((delta > SAME).sum()), int((delta < -SAME).sum())
    counts = f"{higher} / {len(keys) - higher - lower} / {lower}"
    mean_before = float(np.mean([before[k] for k in keys])) if keys else 0.0
    mean_after = float(np.mean([after[k] for k in keys])) if keys else 0.0
    ratio = f"{mean_after / mean_before:.3f}" if mean_before else "-"
    order = [j for j in np.argsort(-np.abs(delta), kind="stable")[:LARGEST] if abs(delta[j]) > SAME]
    largest = ", ".join(f"{keys[j]} {delta[j]:+.1f}" for j in order) or "-"
    return counts, ratio, largest
