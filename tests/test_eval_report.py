"""Report tables from hand-made runs with known means and CIs; the report CLI; curves; the suite plan."""

import json
import math

import pytest

from upen_pipeline.cli import report as report_cli
from upen_pipeline.config import dump_config, load_config
from upen_pipeline.eval import report
from upen_pipeline.eval.plots import curve_band, plot_curves
from upen_pipeline.eval.suite import SIZES, make_plan
from upen_pipeline.policies.registry import get_method

T95_2 = 4.302652729911275  # Student t, 97.5%, 2 degrees of freedom
T95_1 = 12.706204736174707  # ... 1 degree of freedom


def explore_result(key, acc500, iou500, cov1000, pct1000, ate=0.0, status="ok"):
    if status != "ok":
        return {"key": key, "status": "error", "error": "RuntimeError: boom"}
    snap = {"map_accuracy_m2": acc500, "iou_mean": iou500, "coverage_m2": cov1000 / 2,
            "coverage_percent": pct1000 / 2}
    return {"key": key, "status": "ok", "ate": ate, "ms_per_step": 20.0,
            "snapshots": {"500": snap, "1000": {**snap, "coverage_m2": cov1000, "coverage_percent": pct1000}},
            "curve": {"step": [500, 1000], "coverage_m2": [cov1000 / 2, cov1000],
                      "map_accuracy_m2": [acc500, acc500],
                      "iou_mean": [iou500, iou500]}}


def make_run(root, name, config_name, overrides, results, truncated_tail=False, command=""):
    d = root / name
    d.mkdir(parents=True)
    (d / "config.yaml").write_text(dump_config(load_config(config_name, overrides)))
    text = "".join(json.dumps(r) + "\n" for r in results)
    if truncated_tail:
        text += '{"key": "cut", "status": "o'
    (d / "episodes.jsonl").write_text(text)
    if command:
        (d / "summary.json").write_text(json.dumps({"command": command}))
    return d


@pytest.fixture
def runs(tmp_path):
    fbe = make_run(tmp_path, "explore-fbe", "explore", ["policy.method=fbe"], [
        explore_result("a", 1.0, 10.0, 30.0, 60.0), explore_result("b", 2.0, 20.0, 40.0, 70.0),
        explore_result("c", 3.0, 30.0, 50.0, 80.0), explore_result("d", 0, 0, 0, 0, status="error"),
    ], truncated_tail=True, command="python -m upen_pipeline.cli.run --method fbe")
    upen = make_run(tmp_path, "explore-upen", "explore", ["policy.method=upen"], [
        explore_result("a", 4.0, 40.0, 60.0, 90.0), explore_result("b", 6.0, 50.0, 80.0, 100.0)])
    noisy = make_run(tmp_path, "explore-fbe-noisy-odometry", "noisy",
                     ["policy.method=fbe", "slam.mode=odometry", "eval.steps=1000"], [
                         explore_result("a", 1.0, 5.0, 10.0, 20.0, ate=0.1),
                         explore_result("b", 1.0, 5.0, 10.0, 20.0, ate=0.3)])
    nav_results = [{"key": k, "status": "ok", "success": s, "spl": p, "soft_spl": p, "ate": 0.0}
                   for k, s, p in (("a", True, 0.5), ("b", False, 0.0), ("c", True, 1.0), ("d", True, 0.5))]
    nav = make_run(tmp_path, "pointnav-hard-direct", "pointnav",
                   ["policy.method=direct", "eval.episode_set=pointnav-hard"], nav_results)
    return [report.load_run(d) for d in (fbe, upen, noisy, nav)]


def cell(table, row, column):
    return next(r for r in table.rows if r.label == row).cells.get(column)


def test_map_quality_table_known_means_and_cis(runs):
    table = report.map_quality_table(runs, snapshot=500)
    assert [r.label for r in table.rows] == ["FBE", "UPEN"]  # the paper's order: baselines, then UPEN
    noisy, free = "[noisy, odometry poses]", "[noise-free]"
    assert table.columns == [f"Map Acc (m²) {noisy}", f"IoU (%) {noisy}", f"ATE (m) {noisy}",
                             f"Map Acc (m²) {free}", f"IoU (%) {free}"]
    acc = cell(table, "FBE", f"Map Acc (m²) {free}")
    assert acc["mean"] == pytest.approx(2.0) and acc["n"] == 3  # the failed and the cut episode are left out
    assert acc["ci95"] == pytest.approx(T95_2 * 1.0 / math.sqrt(3))
    upen_iou = cell(table, "UPEN", f"IoU (%) {free}")
    assert upen_iou == {"mean": 45.0, "ci95": pytest.approx(T95_1 * 5.0), "n": 2,  # ci95 unclipped
                        "ci_low": 0.0, "ci_high": 100.0}  # the interval clipped to IoU's 0-100 %
    ate = cell(table, "FBE", f"ATE (m) {noisy}")
    assert ate["mean"] == pytest.approx(0.2) and ate["ci95"] == pytest.approx(T95_1 * 0.1)
    assert cell(table, "UPEN", f"Map Acc (m²) {noisy}") is None
    md = table.markdown()
    # Two episodes: the mean and n; three: the t-interval, clipped at 0 m² / 0 % where it reaches below.
    assert ("| FBE | 1.00 (n = 2) | 5.00 (n = 2) | 0.20 (n = 2) | 2.00 [0.00, 4.48] | 20.00 [0.00, 44.84] |"
            in md)
    assert "| UPEN | - | - | - | 5.00 (n = 2) | 45.00 (n = 2) |" in md
    assert any("explore-fbe: 3/4 episodes ok; 1 failed: RuntimeError: boom" in n for n in table.notes)


def test_coverage_table_reads_the_later_snapshot_of_the_same_runs(runs):
    table = report.coverage_table([r for r in runs if r.setting == "noise-free"], snapshot=1000)
    assert table.columns == ["Cov (m²) [noise-free]", "Cov (%) [noise-free]"]
    assert cell(table, "FBE", "Cov (m²) [noise-free]")["mean"] == pytest.approx(40.0)
    assert cell(table, "UPEN", "Cov (%) [noise-free]")["mean"] == pytest.approx(95.0)
    earlier = report.coverage_table(runs[:1], snapshot=500)
    assert cell(earlier, "FBE", "Cov (m²) [noise-free]")["mean"] == pytest.approx(20.0)


def test_pointnav_table_success_and_spl_in_percent(runs):
    table = report.pointnav_table(runs)
    direct = get_method("direct").label  # rows carry the method registry's labels
    assert [r.label for r in table.rows] == [direct]
    success = cell(table, direct, "Success (%) [pointnav-hard]")
    assert success["mean"] == pytest.approx(75.0) and success["n"] == 4
    assert success["ci95"] == pytest.approx(3.182446305284263 * 50.0 / 2.0)  # t(3 dof) * sd / sqrt(4)
    assert (success["ci_low"], success["ci_high"]) == (0.0, 100.0)  # 75 ± 79.6 % clipped to 0-100 %
    assert "| 75.00 [0.00, 100.00] |" in table.markdown()
    assert cell(table, direct, "SPL (%) [pointnav-hard]")["mean"] == pytest.approx(50.0)
    assert table.columns == ["Success (%) [pointnav-hard]", "SPL (%) [pointnav-hard]"]  # true poses: no ATE


def test_episode_stats_table():
    table = report.episode_stats_table({"pointnav-hard (test split)": {
        "count": 3, "scenes": 2, "avg_geodesic": 8.25, "avg_gedr": 3.19, "min_gedr": 2.5,
        "difficulty": {"hard": 3}}})
    assert "| pointnav-hard (test split) | 3 | 2 | 8.25 | 3.19 | 2.50 |" in table.markdown()


def test_report_cli_compares_runs_one_row_per_directory(runs, tmp_path, capsys):
    dirs = [str(r.path) for r in runs]
    assert report_cli.main([*dirs, "--out", str(tmp_path / "cmp")]) == 0
    data = json.loads((tmp_path / "cmp.json").read_text())
    tables = {t["key"]: t for t in data["tables"]}
    explore, nav = tables["compare-explore"], tables["compare-pointnav"]
    assert [r["label"] for r in explore["rows"]] == dirs[:3]
    assert [r["label"] for r in nav["rows"]] == dirs[3:]
    fbe = explore["rows"][0]["cells"]
    assert fbe["Episodes"] == "3/4" and fbe["Map Acc (m²) T=500"]["mean"] == pytest.approx(2.0)
    assert fbe["Cov (m²) T=1000"]["mean"] == pytest.approx(40.0)
    assert data["runs"][0]["command"] == "python -m upen_pipeline.cli.run --method fbe"
    assert data["runs"][0]["changed"]["policy.method"] == "fbe"
    assert data["runs"][1]["config"]["policy"]["method"] == "upen"
    md = (tmp_path / "cmp.md").read_text()
    assert "command: `python -m upen_pipeline.cli.run --method fbe`" in md
    assert "explore-fbe" in capsys.readouterr().out


def test_report_cli_bad_directory_is_one_clear_error(tmp_path, capsys):
    assert report_cli.main([str(tmp_path / "nope")]) == 2
    assert f"run directory '{tmp_path / 'nope'}' does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert report_cli.main([str(tmp_path / "empty")]) == 2
    assert "has no config.yaml" in capsys.readouterr().err


def test_curve_band_and_png(tmp_path):
    results = [{"curve": {"step": [25, 50], "coverage_m2": [1.0, 2.0]}},
               {"curve": {"step": [25, 50, 75], "coverage_m2": [3.0, 4.0, 5.0]}}]
    band = curve_band(results, "coverage_m2")
    assert band["step"].tolist() == [25, 50, 75] and band["n"].tolist() == [2, 2, 1]
    assert band["mean"].tolist() == [2.0, 3.0, 5.0]
    assert band["ci95"][0] == pytest.approx(T95_1 * 1.0) and math.isnan(band["ci95"][2])
    path = plot_curves({"FBE": results, "UPEN": results[:1]}, "coverage_m2", tmp_path / "c.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_curves({"FBE": [{"curve": {}}]}, "coverage_m2", tmp_path / "none.png") is None
    with pytest.raises(ValueError, match="curve metric 'speed'"):
        plot_curves({"FBE": results}, "speed", tmp_path / "x.png")


def test_suite_plan_runs_one_directory_per_task_method_setting(tmp_path):
    from upen_pipeline.cli import run as run_cli

    plan = make_plan(SIZES["full"], tmp_path, noisy=False, generate=False)
    names = [r.name for r in plan.runs]
    assert len(set(names)) == len(names)
    assert {"explore-fbe", "explore-upen", "pointnav-direct", "pointnav-hard-upen-greedy"} <= set(names)
    noisy = make_plan(SIZES["full"], tmp_path, noisy=True, generate=False)
    by_name = {r.name: r for r in noisy.runs}
    assert {"explore-fbe", "explore-upen-noisy-odometry", "explore-fbe-noisy-slam"} <= set(by_name)
    cfg = run_cli.configure(run_cli.build_parser().parse_args(by_name["explore-upen-noisy-slam"].argv))
    assert (cfg.slam.mode, cfg.noise.odometry, cfg.noise.actuation) == ("slam", True, True)
    assert cfg.eval.steps == 500
    assert cfg.eval.snapshots == [500] and cfg.eval.out == str(tmp_path / "explore-upen-noisy-slam")
    noisy_direct = by_name["pointnav-hard-direct-noisy-slam"].argv
    cfg = run_cli.configure(run_cli.build_parser().parse_args(noisy_direct))
    assert (cfg.eval.task, cfg.eval.episode_set, cfg.policy.method) == ("pointnav", "pointnav-hard", "direct")
    free = run_cli.configure(run_cli.build_parser().parse_args(by_name["pointnav-hard-direct"].argv))
    assert (free.slam.mode, free.noise.odometry) == ("gt", False)  # noise-free, on the same episode file
    hard, hard_noisy = by_name["pointnav-hard-direct"].argv, by_name["pointnav-hard-direct-noisy-slam"].argv
    assert hard[hard.index("--episode-file") + 1] == hard_noisy[hard_noisy.index("--episode-file") + 1]
    for spec in plan.runs + noisy.runs:  # the recorded command line rebuilds exactly the suite's settings
        assert run_cli.configure(run_cli.build_parser().parse_args(spec.argv)) == spec.settings(), spec.name
        assert spec.command.startswith("python -m upen_pipeline.cli.run --config ")


def test_rows_follow_the_given_order_else_baselines_first(runs, tmp_path):
    free = [r for r in runs if r.setting == "noise-free"]
    assert [r.label for r in report.map_quality_table(free).rows] == ["FBE", "UPEN"]
    assert [r.label for r in report.map_quality_table(free, order=["upen", "fbe"]).rows] == ["UPEN", "FBE"]
    gone = report.load_run(make_run(tmp_path, "old-method", "explore", ["policy.method=no-longer-registered"],
                                    [explore_result("a", 1.0, 10.0, 30.0, 60.0)]))
    table = report.coverage_table([gone, *free], snapshot=1000)
    assert [r.label for r in table.rows] == ["FBE", "UPEN", "no-longer-registered"]  # unknown: raw name, last


def test_a_row_never_mixes_runs_of_different_settings(runs, tmp_path):
    fbe_free, noisy = runs[0], runs[2]  # one row, two columns: they differ in noise and slam keys only
    assert report.map_quality_table([fbe_free, noisy]).rows[0].label == "FBE"
    other_seed = report.load_run(make_run(tmp_path, "fbe-noisy-seed1", "noisy", [
        "policy.method=fbe", "slam.mode=odometry", "eval.steps=1000", "seed=1", "eval.workers=3"],
        [explore_result("a", 1.0, 5.0, 10.0, 20.0)]))
    with pytest.raises(ValueError) as err:
        report.map_quality_table([fbe_free, other_seed])
    assert str(err.value) == (f"row 'FBE' would mix runs of different settings: '{fbe_free.path}' has "
                              f"seed=0, '{other_seed.path}' has seed=1")
    nav, easy = runs[3], report.load_run(make_run(tmp_path, "pointnav-direct", "pointnav", [
        "policy.method=direct", "eval.episode_set=pointnav"], []))
    assert len(report.pointnav_table([nav, easy]).rows) == 1  # the episode set picks the column


@pytest.mark.slow
def test_quick_suite_resumes_to_the_same_tables(tmp_path):
    from upen_pipeline.cli import eval as suite

    out = tmp_path / "eval"
    assert suite.main(["--out", str(out), "--quick"]) == 0
    first = json.loads((out / "report.json").read_text())["tables"]
    assert [t["key"] for t in first][:4] == ["I", "II", "III", "IV"]
    fbe_lines = (out / "explore-fbe" / "episodes.jsonl").read_text()
    # A suite killed during explore-fbe's only episode: its line never got written.
    (out / "explore-fbe" / "episodes.jsonl").write_text("")
    mtime = (out / "pointnav-direct" / "episodes.jsonl").stat().st_mtime_ns
    assert suite.main(["--out", str(out), "--quick"]) == 0
    assert (out / "pointnav-direct" / "episodes.jsonl").stat().st_mtime_ns == mtime  # finished: not rerun
    assert (out / "explore-fbe" / "episodes.jsonl").read_text().count("\n") == fbe_lines.count("\n")
    def paper_tables():  # the comparison tables also hold wall times, which differ between runs
        tables = json.loads((out / "report.json").read_text())["tables"]
        return [t for t in tables if t["key"] in ("I", "II", "III", "IV")]

    assert paper_tables() == [t for t in first if t["key"] in ("I", "II", "III", "IV")]
    before = paper_tables()
    assert report_cli.main([str(out)]) == 0  # rebuilds the same report from the stored runs
    assert paper_tables() == before
    # Another config into the same directories is refused, run by run, without touching the results.
    assert suite.main(["--out", str(out), "--quick", "--seed", "1"]) == 1
    meta = json.loads((out / "suite.json").read_text())
    statuses = [r["status"] for r in meta["runs"] if not r["skip"]]
    assert all("holds results of another config" in s for s in statuses), statuses
    # --overwrite moves the whole suite aside and runs the new settings afresh.
    assert suite.main(["--out", str(out), "--quick", "--seed", "1", "--overwrite"]) == 0
    assert (tmp_path / "eval.old-1" / "report.json").is_file()
    assert json.loads((out / "suite.json").read_text())["command"].endswith("--seed 1")
