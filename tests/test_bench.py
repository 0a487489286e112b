"""The benchmark CLI runs on a tiny config and writes valid JSON (no timing assertions)."""

import json

from upen_pipeline.cli import bench
from upen_pipeline.eval import benchmark


def test_bench_sim_writes_json_with_targets(tmp_path, capsys):
    out = tmp_path / "bench.json"
    code = bench.main(["--only", "sim", "--out", str(out), "--set", "sensor.width=32",
                       "--set", "sensor.height=24",
                       "--repeats", "3", "--scenes", "1"])
    assert code == 0
    data = json.loads(out.read_text())  # strict JSON: no NaN
    assert data["sections"] == ["sim"]
    sim = data["results"]["sim"]
    assert sim["frame"] == "32x24" and sim["scenes"] == ["test:0"]
    assert sim["render_ms"]["n"] == 3 and sim["render_ms"]["median"] > 0
    assert sim["scene_generation_ms"]["n"] == 1
    assert sim["render_ms"]["median"] <= sim["render_ms"]["p95"]
    names = {t["name"]: t for t in data["targets"]}
    assert names["depth frame 32x24"]["target_ms"] == 5.0
    assert names["scene generation per scene"]["target_ms"] == 1000.0
    assert data["config"]["sensor"]["width"] == 32
    assert "| depth frame 32x24 (median) |" in capsys.readouterr().out


def test_bench_bad_arguments_are_one_clear_error(tmp_path, capsys):
    assert bench.main(["--only", "sim", "--repeats", "0", "--out", str(tmp_path / "b.json")]) == 2
    assert "--repeats" in capsys.readouterr().err
    assert bench.main(["--only", "sim", "--set", "sensor.width=2", "--out", str(tmp_path / "b.json")]) == 2
    assert "sensor.width" in capsys.readouterr().err
    assert not (tmp_path / "b.json").exists()


def test_stats_median_and_p95():
    s = benchmark.stats(range(1, 101))
    assert s["median"] == 50.5 and s["p95"] == 95.05 and s["n"] == 100


def test_large_floor_section_compares_with_the_episode(tmp_path):
    from upen_pipeline.config import load_config

    config = load_config("bench", ["eval.steps=3", "sensor.width=64", "sensor.height=64"])
    results, _ = benchmark.run_benchmark(config, ("episode", "large"))
    large, episode = results["large"], results["episode"]
    assert 300.0 <= large["footprint_m2"] <= benchmark.LARGE_FOOTPRINT_M2[1]
    assert large["steps"] == 3 and large["agent_step_ms"]["n"] == 3
    # The global map is sized to the building (`mapping.global_shape=auto`): larger floor, larger map.
    assert large["map_shape"][0] * large["map_shape"][1] > episode["map_shape"][0] * episode["map_shape"][1]
    assert large["map_mib_vs_episode"] > 1.0 and large["step_vs_episode"] > 0.0
