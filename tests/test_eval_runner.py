"""The resumable episode runner: resume, truncated lines, failing jobs, backends give the same results."""

import json

import pytest

from upen_pipeline.config import load_config
from upen_pipeline.eval.episode import episode_job
from upen_pipeline.eval.runner import Interrupted, read_results, run_jobs
from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.episodes import episode_to_dict, generate_scene_episodes
from upen_pipeline.sim.geodesic import SceneGeometry

CALLS: list[str] = []


def square(config: dict, job: dict) -> dict:
    CALLS.append(job["key"])
    if job["x"] < 0:
        raise ValueError(f"negative input {job['x']}")
    return {"value": job["x"] ** 2 + config.get("offset", 0)}


def jobs(*xs):
    return [{"key": f"job{i}", "x": x} for i, x in enumerate(xs)]


def test_resume_runs_only_the_missing_job(tmp_path):
    out = tmp_path / "episodes.jsonl"
    CALLS.clear()
    run_jobs(square, {"offset": 1}, jobs(2, 3), out)
    assert CALLS == ["job0", "job1"]
    CALLS.clear()
    results = run_jobs(square, {"offset": 1}, jobs(2, 3, 4), out)
    assert CALLS == ["job2"]
    assert [r["value"] for r in results] == [5, 10, 17]
    assert [r["key"] for r in read_results(out)] == ["job0", "job1", "job2"]


def test_truncated_last_line_is_ignored_and_that_job_reruns(tmp_path):
    out = tmp_path / "episodes.jsonl"
    run_jobs(square, {}, jobs(2, 3), out)
    text = out.read_text()
    out.write_text(text[: len(text) - 8])  # a crash in the middle of writing job1's line
    assert [r["key"] for r in read_results(out)] == ["job0"]
    CALLS.clear()
    results = run_jobs(square, {}, jobs(2, 3, 4), out)
    assert CALLS == ["job1", "job2"]
    assert [r["value"] for r in results] == [4, 9, 16]


def test_rerun_after_truncation_is_kept_on_disk(tmp_path):
    out = tmp_path / "episodes.jsonl"
    run_jobs(square, {}, jobs(2, 3), out)
    text = out.read_text()
    out.write_text(text[: len(text) - 8])
    run_jobs(square, {}, jobs(2, 3, 4), out)
    assert [r["key"] for r in read_results(out)] == ["job0", "job1", "job2"]


def test_a_failing_job_is_recorded_and_the_run_goes_on(tmp_path):
    out = tmp_path / "episodes.jsonl"
    CALLS.clear()
    results = run_jobs(square, {}, jobs(2, -1, 3), out)
    assert CALLS == ["job0", "job1", "job2"]
    assert [r["status"] for r in results] == ["ok", "error", "ok"]
    assert results[1]["error"] == "ValueError: negative input -1"
    assert "traceback" in results[1] and results[2]["value"] == 9
    on_disk = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["status"] for r in on_disk] == ["ok", "error", "ok"]
    # A rerun retries a recorded failure (its cause may be fixed by now), unless told to keep it.
    CALLS.clear()
    run_jobs(square, {}, jobs(2, -1, 3), out, retry_failed=False)
    assert CALLS == []
    run_jobs(square, {}, jobs(2, -1, 3), out)
    assert CALLS == ["job1"]


def test_a_retried_job_reads_back_as_its_latest_record(tmp_path):
    out = tmp_path / "episodes.jsonl"
    run_jobs(square, {}, jobs(2, -1), out)
    later = [{"key": "job0", "x": 2}, {"key": "job1", "x": 5}]  # job1's input was fixed
    results = run_jobs(square, {}, later, out)
    assert [r["status"] for r in results] == ["ok", "ok"] and results[1]["value"] == 25
    assert len(out.read_text().splitlines()) == 3  # append-only: the failure stays on disk
    assert [(r["key"], r["status"]) for r in read_results(out)] == [("job0", "ok"), ("job1", "ok")]


def test_ctrl_c_raises_interrupted_with_what_finished_and_resume_runs_the_rest(tmp_path):
    out = tmp_path / "episodes.jsonl"

    def stop_at_job1(config, job):
        if job["key"] == "job1":
            raise KeyboardInterrupt
        return square(config, job)

    with pytest.raises(Interrupted) as stop:
        run_jobs(stop_at_job1, {}, jobs(2, 3, 4), out)
    assert stop.value.total == 3 and [r["key"] for r in stop.value.results] == ["job0"]
    assert [r["key"] for r in read_results(out)] == ["job0"]
    CALLS.clear()
    results = run_jobs(square, {}, jobs(2, 3, 4), out)
    assert CALLS == ["job1", "job2"] and [r["value"] for r in results] == [4, 9, 16]


def test_unknown_backend_is_one_clear_error(tmp_path):
    with pytest.raises(ValueError, match="backend 'threads' is not one of serial, process, ray"):
        run_jobs(square, {}, jobs(1), tmp_path / "e.jsonl", backend="threads")


# -- real episodes: the backend changes where episodes run, never their results -------------------
TIMING_FIELDS = {"wall_time_s", "ms_per_step", "stage_ms"}


@pytest.fixture(scope="module")
def tiny_episodes():
    """Two short FBE exploration episodes in one scene, with a small sensor and map (fast)."""
    config = load_config("explore", ["policy.method=fbe", "eval.steps=12", "eval.snapshots=[6, 12]",
                                     "eval.curve_every=4", "sensor.width=64", "sensor.height=64",
                                     "mapping.global_shape=[320, 320]"])
    geometry = SceneGeometry.from_scene(load_scene("test:0", config.scene), config)
    episodes = generate_scene_episodes(geometry, "explore", 2, seed=3, config=config)
    job_list = [{"key": f"{e.scene}/{e.episode_id}", "episode": episode_to_dict(e)} for e in episodes]
    return config.model_dump(mode="json"), job_list


def metric_fields(results):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in results]


def test_process_backend_gives_the_serial_results(tmp_path, tiny_episodes):
    config, job_list = tiny_episodes
    serial = run_jobs(episode_job, config, job_list, tmp_path / "serial.jsonl")
    process = run_jobs(episode_job, config, job_list, tmp_path / "process.jsonl", backend="process",
                       workers=2)
    assert [r["status"] for r in serial] == ["ok", "ok"], [r.get("error") for r in serial]
    assert serial[0]["snapshots"]["12"]["coverage_m2"] > 0
    assert metric_fields(process) == metric_fields(serial)


def test_ray_backend_gives_the_serial_results(tmp_path, tiny_episodes):
    pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[distributed]')")
    config, job_list = tiny_episodes
    serial = run_jobs(episode_job, config, job_list, tmp_path / "serial.jsonl")
    distributed = run_jobs(episode_job, config, job_list, tmp_path / "ray.jsonl", backend="ray", workers=2)
    assert metric_fields(distributed) == metric_fields(serial)
