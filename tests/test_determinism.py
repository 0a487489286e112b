"""The same noisy run twice gives the same episodes, byte for byte apart from timing: odometry noise,
actuation noise, ICP and the pose graph included. (Before registration ran on one thread, the ATE of
two identical runs differed by ~1e-10 m, the final heading by ~1e-8 deg.)"""

import json

import pytest

from upen_pipeline.cli.run import main as run_cli

TIMING_FIELDS = ("wall_time_s", "ms_per_step", "stage_ms")
NOISY_RUN = ["--config", "noisy", "--task", "explore", "--method", "fbe", "--scenes", "test",
             "--episodes", "3", "--steps", "40", "--set", "sensor.width=64", "--set", "sensor.height=64",
             "--backend", "serial"]


def episode_lines(out) -> list[str]:
    """Each episode's line as written, re-serialised in the same key order without its timing fields."""
    lines = (out / "episodes.jsonl").read_text().splitlines()
    stripped = []
    for line in lines:
        result = json.loads(line)
        for key in TIMING_FIELDS:
            result.pop(key)
        stripped.append(json.dumps(result))
    return stripped


@pytest.mark.slow
def test_two_noisy_slam_runs_write_identical_episodes(tmp_path, capsys):
    assert run_cli([*NOISY_RUN, "--out", str(tmp_path / "a")]) == 0
    assert run_cli([*NOISY_RUN, "--out", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    first, second = episode_lines(tmp_path / "a"), episode_lines(tmp_path / "b")
    assert len(first) == 3
    assert all(json.loads(line)["slam_mode"] == "slam" for line in first)
    assert first == second
