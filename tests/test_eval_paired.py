"""Runs paired episode by episode against the first one: known differences on hand-written runs."""

import json

import pytest
from scipy import stats

from upen_pipeline.cli import report as report_cli
from upen_pipeline.config import dump_config, load_config
from upen_pipeline.eval import report
from upen_pipeline.eval.paired import paired_tables


def write_run(root, name, coverage: dict, digest: str | None = "set-a", method="upen", failed=(),
              task="explore"):
    """A run directory whose episodes (by key) covered `coverage` m^2 (point-goal: reached with that SPL);
    `digest`: run.json's episode set."""
    d = root / name
    d.mkdir()
    (d / "config.yaml").write_text(dump_config(load_config(task, [f"policy.method={method}"])))
    lines = [{"key": k, "status": "ok", "final_coverage_m2": v, "final_map_accuracy_m2": 2 * v,
              "spl": v, "success": v > 0, "collisions_per_100_steps": 0.5} for k, v in coverage.items()]
    lines += [{"key": k, "status": "error", "error": "RuntimeError: boom"} for k in failed]
    (d / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    if digest is not None:
        (d / "run.json").write_text(json.dumps({"format": 2, "task": task, "episodes_sha256": digest}))
    return d


def row(table, path):
    return next(r for r in table.rows if r.label == str(path)).cells


def test_differences_are_paired_on_the_episodes_both_runs_finished(tmp_path):
    ref = write_run(tmp_path, "ref", {"a": 10.0, "b": 20.0, "c": 30.0}, failed=["d"])
    new = write_run(tmp_path, "new", {"a": 12.0, "b": 20.0, "c": 27.0, "d": 99.0})
    (table,) = paired_tables([report.load_run(ref), report.load_run(new)])
    cells = row(table, new)
    assert cells["Paired"] == "3 episodes"  # d failed in the reference: left out
    delta = cells["Δ Cov (m²)"]
    half = stats.t.ppf(0.975, 2) * stats.tstd([2.0, 0.0, -3.0]) / 3 ** 0.5
    assert delta["mean"] == pytest.approx(-1 / 3) and delta["ci95"] == pytest.approx(half)
    assert cells["Δ Map Acc (m²)"]["mean"] == pytest.approx(-2 / 3)
    assert cells["Δ Coll/100 steps"]["mean"] == 0.0
    assert cells["Cov (m²): higher / identical / lower"] == "1 / 1 / 1"
    assert cells["Cov (m²): ratio of means"] == f"{59 / 60:.3f}"
    assert cells["Largest changes"] == "c -3.0, a +2.0"  # b did not change: not listed


def test_point_goal_runs_are_paired_on_spl_and_success_apart_from_exploration(tmp_path):
    nav_ref = write_run(tmp_path, "nav-ref", {"a": 0.5, "b": 0.0}, task="pointnav", method="direct")
    nav_new = write_run(tmp_path, "nav-new", {"a": 0.7, "b": 0.6}, task="pointnav")
    explore = write_run(tmp_path, "explore", {"a": 10.0})
    (table,) = paired_tables([report.load_run(d) for d in (explore, nav_ref, nav_new)])  # one explore run
    cells = row(table, nav_new)
    assert table.key == "paired-pointnav" and cells["Δ SPL (%)"]["mean"] == pytest.approx(40.0)
    assert cells["Δ Success (%)"]["mean"] == pytest.approx(50.0)  # b: failed -> reached
    assert cells["SPL (%): higher / identical / lower"] == "2 / 0 / 0"


def test_runs_of_other_episode_sets_are_not_paired(tmp_path):
    ref = write_run(tmp_path, "ref", {"a": 10.0})
    other = write_run(tmp_path, "other", {"a": 11.0}, digest="set-b")
    old = write_run(tmp_path, "old", {"a": 12.0}, digest=None)
    (table,) = paired_tables([report.load_run(d) for d in (ref, other, old)])
    assert row(table, other)["Paired"] == "not paired: another episode set"
    assert row(table, old)["Paired"] == "not paired: no run.json"
    assert "Δ Cov (m²)" not in row(table, other)
    assert paired_tables([report.load_run(ref)]) == []  # one run: nothing to pair with


def test_report_cli_adds_the_paired_table(tmp_path, capsys):
    ref = write_run(tmp_path, "fbe", {"a": 10.0, "b": 20.0}, method="fbe")
    new = write_run(tmp_path, "upen", {"a": 15.0, "b": 25.0})
    assert report_cli.main([str(ref), str(new), "--out", str(tmp_path / "cmp")]) == 0
    assert f"Paired against {ref}" in capsys.readouterr().out
    tables = {t["key"]: t for t in json.loads((tmp_path / "cmp.json").read_text())["tables"]}
    cells = tables["paired-explore"]["rows"][0]["cells"]
    assert cells["Cov (m²): higher / identical / lower"] == "2 / 0 / 0"
    assert cells["Cov (m²): ratio of means"] == "1.333"
