"""Intervals clipped to each metric's range, the runner's step progress, `upen-report --plot` curves and
TensorBoard scalars, on hand-built results with known answers (and two tiny real episodes)."""

import importlib.util
import json
import math

import numpy as np
import pytest

from upen_pipeline.cli import report as report_cli
from upen_pipeline.cli import run as run_cli
from upen_pipeline.config import Config, dump_config, load_config
from upen_pipeline.eval import plots, report
from upen_pipeline.eval.episode import episode_job
from upen_pipeline.eval.runner import StepBar, run_jobs
from upen_pipeline.eval.summary import fmt, mean_ci, metric_range, summarize, write_scalars
from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.episodes import episode_to_dict, generate_scene_episodes
from upen_pipeline.sim.geodesic import SceneGeometry

T95_2 = 4.302652729911275  # Student t, 97.5%, 2 degrees of freedom
T95_1 = 12.706204736174707  # ... 1 degree of freedom
HAS_TENSORBOARD = importlib.util.find_spec("tensorboard") is not None


# -- ranges and intervals ------------------------------------------------------------------------
def test_metric_ranges_follow_the_name_rules():
    assert metric_range("success") == (0.0, 1.0) and metric_range("spl", 100.0) == (0.0, 100.0)
    assert metric_range("T500_coverage_percent") == (0.0, 100.0)
    assert metric_range("final_iou_mean") == (0.0, 100.0)
    assert metric_range("T1000_iou_occupied") == (0.0, 100.0)
    assert metric_range("final_map_accuracy_m2") == (0.0, math.inf)
    assert metric_range("ate") == (0.0, math.inf) and metric_range("wall_time_s") == (0.0, math.inf)
    assert metric_range("variance_error_spearman") == (-1.0, 1.0)
    assert metric_range("something_new") == (-math.inf, math.inf)


def test_interval_is_clipped_to_the_range_and_ci95_kept():
    stat = mean_ci([0.0, 1.0, 1.0], metric_range("success"))
    half = T95_2 * math.sqrt(1 / 3) / math.sqrt(3)
    assert stat["mean"] == pytest.approx(2 / 3) and stat["ci95"] == pytest.approx(half) and stat["n"] == 3
    assert (stat["ci_low"], stat["ci_high"]) == (0.0, 1.0)
    assert fmt(stat) == "0.67 [0.00, 1.00]"
    inside = mean_ci([100.0, 110.0, 120.0], metric_range("coverage_m2"))
    assert inside["ci_low"] == pytest.approx(110.0 - T95_2 * 10 / math.sqrt(3))
    assert fmt(mean_ci([40.0, 50.0, 60.0], (0.0, 100.0))) == "50.00 ± 24.84"  # not clipped: symmetric
    low_only = mean_ci([1.0, 2.0, 3.0], (0.0, math.inf))
    assert fmt(low_only) == "2.00 [0.00, 4.48]"


def test_fewer_than_three_values_show_the_mean_and_n():
    stat = mean_ci([0.0, 125.8], metric_range("coverage_m2"))  # the 62.9 ± 799 m²
    assert stat["ci95"] == pytest.approx(T95_1 * np.std([0.0, 125.8], ddof=1) / math.sqrt(2))
    assert (stat["ci_low"], stat["ci_high"]) == (0.0, pytest.approx(62.9 + stat["ci95"]))
    assert fmt(stat) == "62.90 (n = 2)"
    one = mean_ci([0.5], (0.0, 1.0))
    assert fmt(one) == "0.50 (n = 1)" and math.isnan(one["ci_low"])
    assert fmt(mean_ci([], (0.0, 1.0))) == "-"
    assert fmt({"mean": 1.0, "ci95": 0.5, "n": 3}) == "1.00 ± 0.50"  # an older summary.json's stats


def test_summary_stores_clipped_bounds_and_stays_numeric_json():
    results = [{"key": k, "status": "ok", "success": s, "steps": n}
               for k, s, n in (("a", True, 100), ("b", True, 110), ("c", False, 120))]
    summary = summarize(results, Config())
    success = summary["metrics"]["success"]
    assert success["mean"] == pytest.approx(2 / 3) and success["ci95"] == pytest.approx(T95_2 / 3)
    assert (success["ci_low"], success["ci_high"]) == (0.0, 1.0)
    steps = summary["metrics"]["steps"]
    assert steps["ci_low"] == pytest.approx(110.0 - T95_2 * 10 / math.sqrt(3))  # inside [0, inf): as is
    assert json.loads(json.dumps(summary))["metrics"]["success"]["ci_high"] == 1.0


# -- progress -----------------------------------------------------------------------------------
def report_progress(config: dict, job: dict) -> dict:
    """A job that reports two steps when it is given a progress callable."""
    progress = job.get("progress")
    if progress is not None:
        progress(5, 10, {"coverage": "1.0 m²"})
        progress(10, 10, {"coverage": "2.0 m²"})
        return {"progress_total": progress.bar.total, "progress_n": progress.bar.n}
    return {"progress_total": None}


def test_serial_jobs_get_a_step_bar_the_other_backends_not(tmp_path):
    jobs = [{"key": "a"}, {"key": "b"}]
    serial = run_jobs(report_progress, {}, jobs, tmp_path / "serial.jsonl")
    assert [(r["progress_total"], r["progress_n"]) for r in serial] == [(10, 10), (10, 10)]
    quiet = run_jobs(report_progress, {}, jobs, tmp_path / "quiet.jsonl", step_progress=False)
    assert [r["progress_total"] for r in quiet] == [None, None]
    pooled = run_jobs(report_progress, {}, jobs, tmp_path / "pool.jsonl", backend="process", workers=1)
    assert [r["progress_total"] for r in pooled] == [None, None]
    on_disk = [json.loads(line) for line in (tmp_path / "serial.jsonl").read_text().splitlines()]
    assert all("progress" not in r for r in on_disk)  # the callable never reaches the results


def test_step_bar_restarts_for_each_job():
    bar = StepBar()
    bar.start("scene/0")
    bar(10, 60, {"coverage": "3.0 m²"})
    assert (bar.bar.n, bar.bar.total, bar.bar.desc) == (10, 60, "scene/0")
    bar.start("scene/1")
    assert bar.bar.n == 0 and bar.bar.desc == "scene/1"
    bar.close()


class Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, step, total, status):
        self.calls.append((step, total, status))


def tiny_job(task: str, steps: int):
    episode_set = "pointnav" if task == "pointnav" else "explore"
    config = load_config(task, ["policy.method=fbe" if task == "explore" else "policy.method=direct",
                                f"eval.steps={steps}", f"eval.snapshots=[{steps}]", "eval.curve_every=0",
                                "sensor.width=64", "sensor.height=64", f"eval.episode_set={episode_set}"])
    geometry = SceneGeometry.from_scene(load_scene("test:0", config.scene), config)
    episode = generate_scene_episodes(geometry, episode_set, 1, seed=3, config=config)[0]
    return config.model_dump(mode="json"), {"key": "k", "episode": episode_to_dict(episode)}


def test_episode_progress_reports_coverage_every_ten_steps_and_changes_no_result():
    config, job = tiny_job("explore", 20)
    plain = episode_job(config, job)
    recorder = Recorder()
    watched = episode_job(config, {**job, "progress": recorder})
    assert [(t, total) for t, total, _ in recorder.calls] == [(10, 20), (20, 20)]
    coverage = watched["snapshots"]["20"]["coverage_m2"]
    assert recorder.calls[-1][2] == {"coverage": f"{coverage:.1f} m²"} and coverage > 0
    timing = {"wall_time_s", "ms_per_step", "stage_ms"}
    assert {k: v for k, v in watched.items() if k not in timing} == {
        k: v for k, v in plain.items() if k not in timing}


def test_point_goal_progress_reports_the_geodesic_distance():
    config, job = tiny_job("pointnav", 10)
    recorder = Recorder()
    result = episode_job(config, {**job, "progress": recorder})
    if result["steps"] < 10:
        pytest.skip("the episode ended before its first report")
    assert recorder.calls == [(10, 10, {"to goal": f"{result['distance_to_goal']:.1f} m"})]


# -- curves -------------------------------------------------------------------------------------
def explore_episode(values):
    steps = [10 * (i + 1) for i in range(len(values))]
    return {"status": "ok", "steps": steps[-1],
            "curve": {"step": steps, "coverage_m2": values, "map_accuracy_m2": [2 * v for v in values]}}


def pointnav_episode(steps, success, spl):
    return {"status": "ok", "steps": steps, "success": success, "spl": spl}


def test_point_goal_curves_count_an_episode_from_the_step_it_ended():
    episodes = [pointnav_episode(10, True, 0.8), pointnav_episode(30, False, 0.0)]
    band = plots.curve_band(episodes, "success", horizon=100)
    assert band["step"].tolist() == list(range(0, 101))
    assert band["mean"][9] == 0.0 and band["mean"][10] == 50.0 and band["mean"][100] == 50.0  # in %
    spl = plots.curve_band(episodes, "spl", horizon=100)
    assert spl["mean"][50] == pytest.approx(40.0)
    assert band["ci_low"][50] == 0.0 and band["ci_high"][50] == 100.0  # 50 ± 635 % clipped


def test_explore_curves_fall_back_to_snapshots():
    episodes = [{"curve": {"step": [], "coverage_m2": []},
                 "snapshots": {"500": {"coverage_m2": 4.0}, "1000": {"coverage_m2": 6.0}}}]
    band = plots.curve_band(episodes, "coverage_m2")
    assert band["step"].tolist() == [500, 1000] and band["mean"].tolist() == [4.0, 6.0]


def test_curves_figure_has_one_line_per_run_in_each_panel():
    by_task = {"explore": {"fbe": [explore_episode([1.0, 2.0]), explore_episode([3.0, 4.0]),
                                   explore_episode([5.0, 6.0])],
                           "upen": [explore_episode([2.0, 5.0])]},
               "pointnav": {"direct": [pointnav_episode(10, True, 0.5), pointnav_episode(40, True, 1.0)]}}
    fig = plots.curves_figure(by_task, {"direct": 50})
    axes = fig.axes
    labels = [ax.get_ylabel() for ax in axes]
    assert labels == ["coverage (m²)", "map accuracy (m²)", "success (%)", "SPL (%)"]
    for ax in axes[:2]:
        assert [line.get_label() for line in ax.get_lines()] == ["fbe (n = 3)", "upen (n = 1)"]
    assert [line.get_label() for line in axes[2].get_lines()] == ["direct (n = 2)"]
    assert axes[0].get_lines()[0].get_ydata().tolist() == [3.0, 4.0]
    assert axes[1].get_lines()[1].get_ydata().tolist() == [4.0, 10.0]
    assert len(axes[0].collections) == 1  # a band for fbe's 3 episodes, none for upen's 1
    assert axes[2].get_ylim()[0] == 0.0 and axes[2].get_ylim()[1] == pytest.approx(102.0)
    plots.plt.close(fig)
    assert plots.curves_figure({"explore": {"none": [{"curve": {}}]}}) is None


def make_run(root, name, task, results):
    d = root / name
    d.mkdir()
    (d / "config.yaml").write_text(dump_config(load_config(task, ["eval.steps=60"])))
    lines = [json.dumps({"key": str(i), **r}) for i, r in enumerate(results)]
    (d / "episodes.jsonl").write_text("".join(line + "\n" for line in lines))
    return d


def test_report_plot_writes_the_png_with_a_line_per_run(tmp_path, capsys):
    a = make_run(tmp_path, "a", "explore", [explore_episode([1.0, 2.0]), explore_episode([2.0, 3.0])])
    b = make_run(tmp_path, "b", "explore", [explore_episode([4.0, 5.0])])
    nav = make_run(tmp_path, "nav", "pointnav", [pointnav_episode(30, True, 0.9)])
    prefix = tmp_path / "out" / "cmp"
    assert report_cli.main([str(a), str(b), str(nav), "--out", str(prefix), "--plot"]) == 0
    png = tmp_path / "out" / "cmp-curves.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    by_task, horizons = report_cli.curves_of([report.load_run(d) for d in (a, b, nav)])
    assert list(by_task["explore"]) == ["a", "b"] and list(by_task["pointnav"]) == ["nav"]
    assert horizons == {"a": 60, "b": 60, "nav": 60}
    assert report_cli.main([str(a), "--plot"]) == 2
    assert "--plot needs --out PREFIX" in capsys.readouterr().err


# -- TensorBoard --------------------------------------------------------------------------------
@pytest.mark.skipif(not HAS_TENSORBOARD, reason="tensorboard is not installed")
def test_tensorboard_scalars_per_episode_index(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    results = [{"status": "ok", "success": True, "spl": 0.5}, {"status": "error"},
               {"status": "ok", "success": False, "spl": 0.0}]
    write_scalars(results, tmp_path / "tb")
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("spl")] == [(0, 0.5), (2, 0.0)]
    assert [e.value for e in events.Scalars("success")] == [1.0, 0.0]


@pytest.mark.skipif(HAS_TENSORBOARD, reason="tensorboard is installed: the error path cannot happen")
def test_tensorboard_without_the_package_is_one_clear_error_before_any_episode(tmp_path, capsys):
    out = tmp_path / "run"
    assert run_cli.main(["--tensorboard", str(tmp_path / "tb"), "--out", str(out), "--steps", "5"]) == 2
    assert "pip install 'upen-pipeline[tensorboard]'" in capsys.readouterr().err
    assert not out.exists()
