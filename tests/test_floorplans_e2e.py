"""Real floor plans through every command: a ROS map (YAML + PGM) and a HouseExpo JSON written here,
run by `upen-run` (both tasks, serial and process backends, resumed), turned into episode files by
`upen-episodes` and validated from another working directory; and the agent's map sized to each
building (`mapping.global_shape=auto`)."""

import gzip
import json

import numpy as np
import pytest
from PIL import Image

from upen_pipeline.agent import Agent
from upen_pipeline.cli.episodes import main as episodes_cli
from upen_pipeline.cli.run import main as run_cli
from upen_pipeline.config import load_config
from upen_pipeline.eval import episode as episode_module
from upen_pipeline.eval.episode import episode_job
from upen_pipeline.eval.runner import read_results
from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.episodes import episode_to_dict, generate_scene_episodes, read_episode_file
from upen_pipeline.sim.geodesic import SceneGeometry

RES = 0.05
FREE_PX, WALL_PX, UNKNOWN_PX = 254, 0, 205
# (x0, y0, x1, y1) in metres of a 10 x 8 m building: outer walls, a wall across at y = 4 open at its
# east end (the U-turns pointnav-hard needs), and one wall with a door in each half: four rooms.
WALLS = [(0, 0, 10, 0.15), (0, 7.85, 10, 8), (0, 0, 0.15, 8), (9.85, 0, 10, 8),
         (0, 3.9, 8, 4.05), (5, 0, 5.15, 1.0), (5, 2.0, 5.15, 3.9), (3, 4.05, 3.15, 5.5), (3, 6.5, 3.15, 8)]
# A U-shaped HouseExpo house, 8 x 6 m: two arms joined at the bottom.
HOUSE = {"id": "house_u", "room_num": 2,
         "verts": [[0, 0], [8, 0], [8, 6], [4.5, 6], [4.5, 1.5], [3.5, 1.5], [3.5, 6], [0, 6]]}
TIMING_FIELDS = {"wall_time_s", "ms_per_step", "stage_ms"}
SMALL = ["--set", "sensor.width=64", "--set", "sensor.height=64", "--set", "mapping.global_shape=auto",
         "--steps", "20", "--episodes", "1"]


def write_ros_map(folder, name="rooms", walls=WALLS, size=(10.0, 8.0), pad=10):
    """The YAML + PGM of a building of `size` m with `walls`, unknown around it, origin (-0.5, -0.5)."""
    w, h = (int(round(s / RES)) for s in size)
    top_down = np.full((h + 2 * pad, w + 2 * pad), UNKNOWN_PX, np.uint8)  # row 0 = smallest y here
    top_down[pad:pad + h, pad:pad + w] = FREE_PX
    for x0, y0, x1, y1 in walls:
        r0, r1, c0, c1 = (pad + round(v / RES) for v in (y0, y1, x0, x1))
        top_down[r0:r1, c0:c1] = WALL_PX
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.flipud(top_down)).save(folder / f"{name}.pgm")  # image row 0 is the top
    path = folder / f"{name}.yaml"
    path.write_text(f"image: {name}.pgm\nresolution: {RES}\norigin: [{-pad * RES}, {-pad * RES}, 0.0]\n"
                    "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return path


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """A folder with maps/rooms.yaml (+ .pgm) and maps/house.json."""
    root = tmp_path_factory.mktemp("plans")
    write_ros_map(root / "maps")
    (root / "maps" / "house.json").write_text(json.dumps(HOUSE))
    return root


def episode_records(out) -> list[dict]:
    return read_results(out / "episodes.jsonl")


@pytest.mark.parametrize("task", ["explore", "pointnav"])
@pytest.mark.parametrize("scenes", ["maps/*.yaml", "maps/house.json"])
def test_every_floor_plan_runs_both_tasks(plans, monkeypatch, task, scenes):
    monkeypatch.chdir(plans)  # relative paths and a quoted glob, as a user types them
    out = plans / "runs" / f"{task}-{scenes.replace('/', '_').replace('*', 'all')}"
    args = ["--task", task, "--scenes", scenes, "--out", str(out), "--backend", "serial", *SMALL]
    assert run_cli(args) == 0
    records = episode_records(out)
    assert len(records) == 1 and all(r["status"] == "ok" for r in records), records
    expected = "rooms" if scenes.endswith(".yaml") else "house_u"
    assert records[0]["scene"] == expected and records[0]["steps"] >= 1
    # Resuming the finished run runs nothing again and changes nothing.
    before = (out / "episodes.jsonl").read_text()
    assert run_cli(args) == 0
    assert (out / "episodes.jsonl").read_text() == before


def test_process_backend_gives_the_serial_results_on_plans_of_two_sizes(plans, monkeypatch):
    """Serial runs both plans with one cached agent whose map is resized in between; the process
    backend loads each plan from its file in a worker of its own."""
    monkeypatch.chdir(plans)
    results = {}
    for backend in ("serial", "process"):
        out = plans / "runs" / f"two-sizes-{backend}"
        args = ["--task", "explore", "--scenes", "maps/*", "--out", str(out), "--backend", backend,
                "--workers", "2", *SMALL[:-2], "--episodes", "2"]
        assert run_cli(args) == 0
        records = episode_records(out)
        assert len(records) == 2 and all(r["status"] == "ok" for r in records), records
        results[backend] = {r["key"]: {k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records}
    assert sorted(results["serial"]) == ["house_u/0", "rooms/0"]
    assert results["serial"] == results["process"]


@pytest.mark.slow  # starting Ray takes ~10 s
def test_ray_backend_loads_the_plans_from_their_files(plans, monkeypatch):
    pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[distributed]')")
    monkeypatch.chdir(plans)
    out = plans / "runs" / "ray"
    args = ["--task", "pointnav", "--scenes", "maps/house.json", "--per-scene", "2", "--out", str(out),
            "--backend", "ray", "--workers", "2", *SMALL[:-2], "--episodes", "2"]
    assert run_cli(args) == 0
    records = episode_records(out)
    assert len(records) == 2 and all(r["status"] == "ok" for r in records), records


def test_episode_files_of_floor_plans_validate_from_anywhere(plans, monkeypatch, capsys):
    monkeypatch.chdir(plans)
    out = plans / "episodes" / "hard.json.gz"
    assert episodes_cli(["generate", "--split", "maps/rooms.yaml", "--set", "pointnav-hard",
                         "--per-scene", "2", "--out", str(out)]) == 0
    assert episodes_cli(["stats", str(out), "--validate"]) == 0
    assert "all 2 episodes valid" in capsys.readouterr().out
    with gzip.open(out, "rt") as f:
        stored = json.load(f)["episodes"][0]
    # The scene is stored relative to the episode file's folder, with its short name beside it.
    assert (stored["scene_id"], stored["scene_name"]) == ("../maps/rooms.yaml", "rooms")
    elsewhere = plans / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert episodes_cli(["stats", str(out), "--validate"]) == 0
    episodes, _ = read_episode_file(out)
    assert episodes[0].source == str(plans / "maps" / "rooms.yaml") and episodes[0].scene == "rooms"
    # ... and runs from there too.
    run = elsewhere / "run"
    assert run_cli(["--task", "pointnav", "--episode-file", str(out), "--out", str(run), *SMALL]) == 0
    assert [r["status"] for r in episode_records(run)] == ["ok"]


def test_the_map_is_sized_to_each_building_and_the_cached_agent_follows(plans):
    config = load_config("explore", ["sensor.width=64", "sensor.height=64", "mapping.global_shape=auto",
                                     "policy.method=fbe", "eval.steps=3", "eval.snapshots=[3]"])
    small = write_ros_map(plans / "small", "hall", walls=[], size=(3.0, 2.0))
    shapes = []
    for path in (plans / "maps" / "rooms.yaml", small, plans / "maps" / "rooms.yaml"):
        geometry = SceneGeometry.from_scene(load_scene(str(path), config.scene), config)
        episode = generate_scene_episodes(geometry, "explore", 1, seed=0, config=config)[0]
        job = {"key": "k", "episode": episode_to_dict(episode)}
        result = episode_job(config.model_dump(mode="json"), job)
        assert result["steps"] == 3
        shapes.append(episode_module._CACHE["agent"].spec.shape)
    # 10 x 8 m: diagonal 12.81 m -> 2 * 12.81 / 0.05 + 160 = 672.4 -> 704 cells (a multiple of 32);
    # 3 x 2 m: 3.61 m -> 304.2 -> 320.
    assert shapes == [(704, 704), (320, 320), (704, 704)]


def test_agent_reset_rebuilds_the_map_and_the_controller_grid_for_a_new_shape():
    config = load_config("explore", ["policy.method=fbe", "mapping.global_shape=auto"])
    agent = Agent(config, "explore")
    assert agent.spec.shape == (768, 768)  # no building known yet: the paper's map
    mapper = agent.mapper
    agent.reset(map_shape=(320, 320))
    assert agent.spec.shape == (320, 320) and agent.mapper.observed.logodds.shape == (3, 320, 320)
    assert agent.navigator.controller.spec == agent.spec
    rebuilt = agent.mapper
    agent.reset(map_shape=(320, 320))  # same shape: the map is cleared, not rebuilt
    assert agent.mapper is rebuilt and agent.mapper is not mapper


def test_a_map_too_small_for_the_building_fails_fast(plans, monkeypatch, capsys):
    monkeypatch.chdir(plans)
    out = plans / "runs" / "too-small"
    args = ["--task", "explore", "--scenes", "maps/rooms.yaml", "--out", str(out), *SMALL,
            "--set", "mapping.global_shape=[160,160]"]
    assert run_cli(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "mapping.global_shape [160, 160] (8.0 m) cannot hold scene 'rooms'" in err[0]
    assert not (out / "episodes.jsonl").exists()
