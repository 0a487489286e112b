"""Bad inputs through the real entry points: one error line (exit 2, no traceback) or the documented
behaviour. Run directories never mix results: another config is refused, --overwrite keeps the old
results aside, Ctrl-C keeps what finished and a resumed run gives the uninterrupted run's results."""

import gzip
import json
import math

import pytest

from upen_pipeline.cli.episodes import main as episodes_cli
from upen_pipeline.cli.report import main as report_cli
from upen_pipeline.cli.run import main as run_cli
from upen_pipeline.config import Config, load_config
from upen_pipeline.eval import run_dir
from upen_pipeline.eval.episode import episode_job
from upen_pipeline.eval.runner import read_results
from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.episodes import generate_scene_episodes, load_episodes, save_episodes
from upen_pipeline.sim.geodesic import SceneGeometry

SMALL = ["--set", "sensor.width=64", "--set", "sensor.height=64", "--set", "mapping.global_shape=[320,320]",
         "--set", "eval.snapshots=[5,10]"]
TINY_RUN = ["--task", "explore", "--method", "fbe", "--scenes", "test:0", "--steps", "10", *SMALL]
TIMING_FIELDS = {"wall_time_s", "ms_per_step", "stage_ms"}


def one_error_line(capsys, code: int) -> str:
    """The single stderr line of a refused command (exit status 2, no traceback)."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def run(out, *extra, episodes=2):
    return run_cli([*TINY_RUN, "--episodes", str(episodes), "--out", str(out), *extra])


def metrics(results):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in results]


# -- config values that are physically meaningless ---------------------------------------------------
@pytest.mark.parametrize("override, message", [
    ("policy.a1=.nan", "bad value for 'policy.a1': Input should be a finite number"),
    ("policy.a2=.inf", "bad value for 'policy.a2': Input should be a finite number"),
    ("scene.door_width=[0.8, .nan]", "bad value for 'scene.door_width.1': Input should be a finite number"),
    ("robot.turn_deg=0", "bad value for 'robot.turn_deg': Input should be greater than 0"),
    ("robot.turn_deg=190", "bad value for 'robot.turn_deg': Input should be less than or equal to 180"),
    ("robot.forward_step=1.5", "bad value for 'robot.forward_step': Input should be less than or equal to 1"),
    ("sensor.width=8", "bad value for 'sensor.width': Input should be greater than or equal to 16"),
    ("sensor.height=15", "bad value for 'sensor.height': Input should be greater than or equal to 16"),
    ("mapping.global_shape=[0, 0]", "global_shape [0, 0] must be at least crop_shape [160, 160] on each"),
    ("mapping.global_shape=[768, 100]", "global_shape [768, 100] must be at least crop_shape [160, 160]"),
    ("mapping.crop_shape=[0, 160]", "crop_shape [0, 160] must have sides >= 1"),
    ("planner.time_limit=.inf", "bad value for 'planner.time_limit': Input should be a finite number"),
    ("planner.time_limit=61", "bad value for 'planner.time_limit': Input should be less than or equal to 60"),
])
def test_meaningless_config_values_are_one_error_line(override, message, tmp_path, capsys):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")) as err:
        load_config("explore", [override])
    assert "\n" not in str(err.value)
    line = one_error_line(capsys, run(tmp_path / "r", "--set", override))
    assert message in line
    assert not (tmp_path / "r").exists()  # refused before anything is written


def test_every_default_and_the_paper_limits_stay_valid():
    Config()
    limits = ["robot.turn_deg=180", "robot.forward_step=1.0", "sensor.width=16", "sensor.height=16",
              "mapping.global_shape=[160, 160]", "planner.time_limit=60"]
    cfg = load_config("explore", limits)
    assert (cfg.robot.turn_deg, cfg.sensor.width, cfg.mapping.global_shape) == (180.0, 16, (160, 160))


def test_include_that_is_not_a_name_is_one_error_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("include: 5\nseed: 1\n")
    with pytest.raises(ValueError, match="include must be a file name or a list of file names, got 5"):
        load_config(bad)
    line = one_error_line(capsys, run(tmp_path / "r", "--config", str(bad)))
    assert f"config file '{bad}': include must be" in line


# -- episode files -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def episode_file(tmp_path_factory):
    """Two valid exploration episodes of test:0 in a .json.gz, as the episodes CLI writes them."""
    cfg = load_config("explore", [a for a in SMALL if a != "--set"])
    geometry = SceneGeometry.from_scene(load_scene("test:0", cfg.scene), cfg)
    episodes = generate_scene_episodes(geometry, "explore", 2, seed=0, config=cfg)
    return save_episodes(episodes, tmp_path_factory.mktemp("episodes") / "two.json.gz")


def damaged_variants(good: bytes) -> dict[str, bytes]:
    middle = len(good) // 2
    flipped = good[:middle] + bytes([good[middle] ^ 0xFF]) + good[middle + 1:]
    return {
        "truncated": good[: len(good) - 10],
        "corrupted": flipped,
        "not gzip": b"not gzip at all",
        "not JSON": gzip.compress(b'{"episodes": [ {"episode_id": "0",'),
        "not UTF-8": gzip.compress(b'{"episodes": "\xff\xfe"}'),
    }


@pytest.mark.parametrize("kind", ["truncated", "corrupted", "not gzip", "not JSON", "not UTF-8"])
def test_a_damaged_episode_file_is_one_error_line(kind, episode_file, tmp_path, capsys):
    path = tmp_path / "damaged.json.gz"
    path.write_bytes(damaged_variants(episode_file.read_bytes())[kind])
    with pytest.raises(ValueError, match=f"episode file '{path}' is damaged: ") as err:
        load_episodes(path, validate=False)
    assert "\n" not in str(err.value)
    assert f"episode file '{path}' is damaged: " in one_error_line(capsys, episodes_cli(["stats", str(path)]))
    line = one_error_line(capsys, run(tmp_path / "r", "--episode-file", str(path)))
    assert "is damaged: " in line


def rewrite(path, out, edit):
    with gzip.open(path, "rt") as f:
        data = json.load(f)
    edit(data["episodes"])
    with gzip.open(out, "wt") as f:
        json.dump(data, f)  # writes NaN / Infinity tokens, as a careless writer would
    return out


def test_duplicate_episode_ids_name_the_id(episode_file, tmp_path, capsys):
    def same_id(episodes):
        episodes[1]["episode_id"] = episodes[0]["episode_id"]

    path = rewrite(episode_file, tmp_path / "dup.json.gz", same_id)
    with pytest.raises(ValueError, match="episode id '0' occurs more than once"):
        load_episodes(path, validate=False)
    line = one_error_line(capsys, episodes_cli(["stats", str(path)]))
    assert f"{path}: episode id '0' occurs more than once" in line


@pytest.mark.parametrize("where, value, message", [
    ("start_position", [math.nan, 2.0, 0.0], "start_position must be"),
    ("start_position", [1.0, math.inf, 0.0], "start_position must be"),
    ("goals", [{"position": [math.nan, 2.0, 0.0], "radius": 0.2}], "goal (nan, 2.0) and its distances must"),
    ("goals", [{"position": [1.0, -math.inf, 0.0], "radius": 0.2}], "goal (1.0, -inf)"),
])
def test_non_finite_start_or_goal_is_rejected_on_load(where, value, message, episode_file, tmp_path, capsys):
    def edit(episodes):
        episodes[1][where] = value
        if where == "goals":
            episodes[1]["info"] = {"geodesic_distance": 3.0, "euclidean_distance": 2.0,
                                   "geo_to_euclid_ratio": 1.5, "difficulty": "easy"}

    path = rewrite(episode_file, tmp_path / "nan.json.gz", edit)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_episodes(path, validate=False)  # on load, not only with --validate
    assert message in one_error_line(capsys, episodes_cli(["stats", str(path)]))


# -- output paths ------------------------------------------------------------------------------------
def test_out_paths_that_cannot_be_directories_or_files(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("not a directory")
    line = one_error_line(capsys, run(a_file))
    assert line == f"error: --out '{a_file}' is an existing file, not a directory"
    line = one_error_line(capsys, run(a_file / "sub"))
    assert line == f"error: --out '{a_file / 'sub'}' cannot be created: '{a_file}' is a file"
    gen = ["generate", "--split", "test:0", "--set", "explore", "--per-scene", "1"]
    line = one_error_line(capsys, episodes_cli([*gen, "--out", str(tmp_path)]))
    assert line.startswith(f"error: --out '{tmp_path}' is a directory; name the episode file")
    line = one_error_line(capsys, episodes_cli([*gen, "--out", str(a_file / "e.json.gz")]))
    assert line == f"error: --out folder '{a_file}' is an existing file, not a directory"
    assert a_file.read_text() == "not a directory"


def test_report_out_that_cannot_be_written(tmp_path, capsys):
    assert run(tmp_path / "r") == 0
    capsys.readouterr()
    a_file = tmp_path / "file.txt"
    a_file.write_text("")
    line = one_error_line(capsys, report_cli([str(tmp_path / "r"), "--out", str(a_file / "cmp")]))
    assert line.startswith(f"error: --out '{a_file / 'cmp'}' cannot be written: ")


# -- run directories hold one run --------------------------------------------------------------------
def test_a_rerun_with_another_config_is_refused_and_overwrite_keeps_the_old_results(tmp_path, capsys):
    out = tmp_path / "r"
    assert run(out) == 0
    first = (out / "episodes.jsonl").read_text()
    identity = json.loads((out / "run.json").read_text())
    assert identity["format"] == 2 and identity["task"] == "explore" and identity["episodes"] == 2
    capsys.readouterr()
    line = one_error_line(capsys, run(out, "--planner", "RRTstar"))
    assert line == (f"error: run directory '{out}' holds planner.name=RRT, this run has planner.name=RRTstar "
                    "(use --overwrite to start afresh)")
    line = one_error_line(capsys, run(out, episodes=3))
    assert "holds eval.episodes=2, this run has eval.episodes=3" in line
    # Settings that never change results may change: the run resumes (nothing left to run).
    assert run(out, "--workers", "3", "--set", "predictor.threads=2") == 0
    assert (out / "episodes.jsonl").read_text() == first
    assert run(out, "--planner", "RRTstar", "--overwrite") == 0
    assert "moved the old contents of" in capsys.readouterr().err
    assert (tmp_path / "r.old-1" / "episodes.jsonl").read_text() == first  # kept aside, never deleted
    assert load_config(out / "config.yaml").planner.name == "RRTstar"
    assert "--overwrite" not in json.loads((out / "summary.json").read_text())["command"]  # it resumes
    assert run(out, "--overwrite") == 0
    assert (tmp_path / "r.old-2" / "config.yaml").is_file() and (tmp_path / "r.old-1").is_dir()


def test_overwrite_never_moves_the_working_directory_away(tmp_path, capsys, monkeypatch):
    out = tmp_path / "here"
    assert run(out) == 0
    capsys.readouterr()
    monkeypatch.chdir(out)
    line = one_error_line(capsys, run(".", "--overwrite"))
    assert line == "error: --overwrite cannot move aside '.': it holds the working directory"
    assert (out / "run.json").is_file()


def test_another_episode_set_under_the_same_settings_is_refused(episode_file, tmp_path, capsys):
    out = tmp_path / "r"
    assert run(out, "--episode-file", str(episode_file)) == 0

    def moved(episodes):
        episodes[0]["episode_id"] = "7"

    other = rewrite(episode_file, tmp_path / "other.json.gz", moved)
    capsys.readouterr()
    line = one_error_line(capsys, run(out, "--episode-file", str(other)))
    assert f"run directory '{out}' holds another episode set (2 episodes, sha256 " in line
    assert line.endswith("(use --overwrite to start afresh)")


def test_a_directory_without_run_json_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "old"
    out.mkdir()
    (out / "config.yaml").write_text("seed: 0\n")
    (out / "episodes.jsonl").write_text('{"key": "test:0/0", "status": "ok"}\n')
    line = one_error_line(capsys, run(out))
    assert line == (f"error: run directory '{out}' was written before run directories recorded their "
                    "identity (no run.json) (use --overwrite to start afresh)")
    assert run(out, "--overwrite") == 0
    assert (tmp_path / "old.old-1" / "episodes.jsonl").read_text() == '{"key": "test:0/0", "status": "ok"}\n'
    assert [r["status"] for r in read_results(out / "episodes.jsonl")] == ["ok", "ok"]


def test_a_rerun_retries_the_episodes_recorded_as_failed(tmp_path):
    out = tmp_path / "r"
    assert run(out) == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    good = json.loads(lines[1])
    failed = {"key": good["key"], "status": "error", "error": "FileNotFoundError: weights"}
    (out / "episodes.jsonl").write_text("\n".join([lines[0], json.dumps(failed)]) + "\n")
    assert run(out) == 0  # the failure is retried, no flag needed
    results = read_results(out / "episodes.jsonl")
    assert [r["status"] for r in results] == ["ok", "ok"]
    assert metrics(results)[1] == metrics([good])[0]
    assert run(out, "--retry-failed") == 0  # the old flag still parses


# -- Ctrl-C --------------------------------------------------------------------------------------------
def test_ctrl_c_keeps_what_finished_and_the_resumed_run_gives_the_same_results(tmp_path, capsys, monkeypatch):
    calls = []

    def interrupted_on_the_second(config, job):
        calls.append(job["key"])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return episode_job(config, job)

    out = tmp_path / "killed"
    monkeypatch.setattr(run_dir, "episode_job", interrupted_on_the_second)
    code = run(out, episodes=3)
    err = capsys.readouterr().err
    assert code == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == ("interrupted: 1 of 3 episodes finished; rerun the same command "
                                            "to resume")
    assert len(read_results(out / "episodes.jsonl")) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 1 and summary["interrupted"] == {"finished": 1, "of": 3}
    monkeypatch.undo()
    assert run(out, episodes=3) == 0
    assert run(tmp_path / "whole", episodes=3) == 0
    resumed = read_results(out / "episodes.jsonl")
    assert metrics(resumed) == metrics(read_results(tmp_path / "whole" / "episodes.jsonl"))
    assert "interrupted" not in json.loads((out / "summary.json").read_text())


# -- observations checked where they enter the agent ---------------------------------------------------
def observation_agent(task: str):
    """An agent without a predictor (fast) on 256 x 256 depth: its first `act` has been taken."""
    import numpy as np

    from upen_pipeline.agent import Agent

    method = "fbe-observed" if task == "explore" else "direct"
    cfg = load_config(task, [f"policy.method={method}", "mapping.global_shape=[320,320]"])
    agent = Agent(cfg, task)
    agent.reset()
    agent.act(good_observations(task), gt_pose=np.zeros(3))
    return agent


def good_observations(task: str) -> dict:
    import numpy as np

    obs = {"depth": np.full((256, 256, 1), 2.0, np.float32), "odometry": np.zeros(3, np.float32)}
    if task == "pointnav":
        obs["pointgoal"] = np.array([3.0, 1.0], np.float32)
    return obs


@pytest.mark.parametrize("task, name", [("explore", "depth"), ("explore", "odometry"),
                                        ("pointnav", "pointgoal"), ("pointnav", "odometry")])
def test_a_missing_observation_is_named(task, name):
    import numpy as np

    agent = observation_agent(task)
    obs = good_observations(task)
    del obs[name]
    with pytest.raises(ValueError, match=f"^observation '{name}' is missing$"):
        agent.act(obs, gt_pose=np.zeros(3))


def test_the_first_step_needs_no_odometry_and_a_bare_depth_image_is_accepted():
    import numpy as np

    from upen_pipeline.actions import Action
    from upen_pipeline.agent import Agent

    agent = Agent(load_config("explore", ["policy.method=fbe-observed", "mapping.global_shape=[320,320]"]),
                  "explore")
    agent.reset()
    depth = np.full((256, 256), 2.0, np.float32)
    depth[:20] = np.nan  # invalid pixels are allowed
    assert isinstance(agent.act({"depth": depth}, gt_pose=np.zeros(3)), Action)
    assert agent.mapper.observed.observed.any()  # the (H, W) image was read as (H, W, 1)


def depth_of(shape, fill=0.0):
    import numpy as np

    return np.full(shape, fill)


@pytest.mark.parametrize("task, name, value, message", [
    ("explore", "depth", depth_of((256, 256, 3)), r"'depth' must be \(H, W\) or \(H, W, 1\) with \(H, W\) = "
                                                  r"\(256, 256\).*got shape \(256, 256, 3\)"),
    ("explore", "depth", depth_of((128, 128)), r"'depth'.*got shape \(128, 128\)"),
    ("explore", "depth", depth_of((256, 256), "x"), r"'depth' must hold real numbers"),
    ("explore", "odometry", [1e6, 0.0, 0.0], r"'odometry' \(1e\+06 m, 0 m, 0 rad\) is not one action's "
                                             r"motion \(\|dx\|, \|dy\| <= 2.5 m"),
    ("explore", "odometry", [0.0, 0.0, 4.0], r"'odometry' .* is not one action's motion"),
    ("explore", "odometry", [math.nan, 0.0, 0.0], r"'odometry' must be finite"),
    ("explore", "odometry", [0.1, 0.0], r"'odometry' must be three numbers"),
    ("pointnav", "pointgoal", 3.0, r"'pointgoal' must be the goal \(x, y\)"),
    ("pointnav", "pointgoal", [math.inf, 1.0], r"'pointgoal' must be finite"),
])
def test_a_bad_observation_is_one_line_naming_it(task, name, value, message):
    agent = observation_agent(task)
    obs = {**good_observations(task), name: value}
    with pytest.raises(ValueError, match=f"^observation {message}") as err:
        agent.act(obs, gt_pose=[0.0, 0.0, 0.0])
    assert "\n" not in str(err.value)
