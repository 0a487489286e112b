import gzip
import json

import numpy as np
import pytest

from upen_pipeline.actions import Action
from upen_pipeline.cli.episodes import main as episodes_cli
from upen_pipeline.config import Config
from upen_pipeline.sim.episodes import (
    ExploreEpisode,
    PointNavEpisode,
    generate_episodes,
    generate_scene_episodes,
    load_episodes,
    read_episode_file,
    save_episodes,
    table_iv_stats,
)
from upen_pipeline.sim.geodesic import SceneGeometry
from upen_pipeline.sim.greedy_follower import greedy_follower
from upen_pipeline.sim.robot import Robot
from upen_pipeline.sim.scene import Scene

CFG = Config()


def u_scene(name="u-room"):
    """8 m x 6 m room split by a wall from the bottom up to y = 4.5: U-turns with GEDR up to ~5."""
    w, d, t, h = 8.0, 6.0, 0.1, 2.5
    floor = [0.0, 0.0, -0.05, w, d, 0.0]
    rects = [(-t, -t, w + t, 0), (-t, d, w + t, d + t), (-t, 0, 0, d), (w, 0, w + t, d), (3.9, 0.0, 4.1, 4.5)]
    boxes = [floor] + [[x0, y0, 0.0, x1, y1, h] for x0, y0, x1, y1 in rects]
    return Scene(name, np.array(boxes), ["floor"] + ["wall"] * len(rects), np.array([floor]), h)


@pytest.fixture(scope="module")
def geometry():
    return SceneGeometry.from_scene(u_scene(), CFG)


@pytest.fixture(scope="module")
def hard(geometry):
    return generate_scene_episodes(geometry, "pointnav-hard", 6, seed=0, config=CFG)


def test_pointnav_hard_episodes_obey_the_val_hard_rules(geometry, hard):
    assert len(hard) == 6
    nav = geometry.navigable
    for ep in hard:
        assert 4.0 <= ep.geodesic_distance <= 13.0
        assert ep.gedr >= 2.5 and ep.difficulty == "hard"
        assert ep.gedr == pytest.approx(ep.geodesic_distance / ep.euclidean_distance)
        assert nav.island_radius(ep.goal_xy) >= 1.5
        assert nav.is_navigable(ep.start_pose[:2]) and nav.is_navigable(ep.goal_xy)
        assert nav.geodesic_distance(ep.start_pose[:2], ep.goal_xy) == pytest.approx(ep.geodesic_distance)
    assert len({ep.episode_id for ep in hard}) == len(hard)
    assert len({round(ep.start_pose[2], 6) for ep in hard}) == len(hard)  # yaw drawn per episode


def test_pointnav_and_explore_sets(geometry):
    eps = generate_scene_episodes(geometry, "pointnav", 6, seed=1, config=CFG)
    assert len(eps) == 6
    assert all(1.0 <= e.geodesic_distance <= 20.0 and e.gedr >= 1.1 for e in eps)
    explore = generate_scene_episodes(geometry, "explore", 4, seed=1, config=CFG)
    assert all(isinstance(e, ExploreEpisode) for e in explore)
    assert all(geometry.navigable.is_navigable(e.start_pose[:2]) for e in explore)
    with pytest.raises(ValueError, match="unknown episode set"):
        generate_scene_episodes(geometry, "pointnav-easy", 1)


def test_same_seed_same_episodes(geometry, hard):
    assert generate_scene_episodes(geometry, "pointnav-hard", 6, seed=0, config=CFG) == hard
    assert generate_scene_episodes(geometry, "pointnav-hard", 6, seed=1, config=CFG) != hard


def test_greedy_follower_replay_reaches_the_goal(geometry, hard):
    for ep in hard[:3]:
        actions = greedy_follower(geometry, ep.start_pose, ep.goal_xy, CFG)
        assert actions is not None and actions[-1] == Action.STOP
        robot = Robot(geometry.clearance, CFG.robot, pose=ep.start_pose)
        for a in actions:
            robot.step(a)
        assert geometry.navigable.geodesic_distance(robot.pose[:2], ep.goal_xy) <= 0.2


def test_json_gz_round_trip(tmp_path, hard):
    path = save_episodes(hard, tmp_path / "hard.json.gz", episode_set="pointnav-hard", seed=0)
    with gzip.open(path, "rt") as f:
        raw = json.load(f)
    first = raw["episodes"][0]
    assert set(first) == {"episode_id", "scene_id", "start_position", "start_rotation", "goals", "info"}
    assert first["start_position"][2] == 0.0 and first["goals"][0]["radius"] == 0.2
    info_keys = {"geodesic_distance", "euclidean_distance", "geo_to_euclid_ratio", "difficulty"}
    assert set(first["info"]) == info_keys
    loaded = load_episodes(path, CFG, scenes={"u-room": u_scene()})
    assert loaded == hard
    _, meta = read_episode_file(path)
    assert meta["episode_set"] == "pointnav-hard"


def _corrupt(tmp_path, hard, index, **changes):
    path = save_episodes(hard, tmp_path / "bad.json.gz")
    with gzip.open(path, "rt") as f:
        raw = json.load(f)
    for key, value in changes.items():
        if key == "goal":
            raw["episodes"][index]["goals"][0]["position"] = value
        elif key == "geodesic":
            raw["episodes"][index]["info"]["geodesic_distance"] = value
        else:
            raw["episodes"][index][key] = value
    with gzip.open(path, "wt") as f:
        json.dump(raw, f)
    return path


@pytest.mark.parametrize(
    "change, message",
    [
        ({"goal": [4.0, 2.0, 0.0]}, "inside a wall"),
        ({"goal": [3.8, 2.0, 0.0]}, "closer to an obstacle than the robot radius"),
        ({"goal": [20.0, 2.0, 0.0]}, "off the floor"),
        ({"start_position": [0.05, 3.0, 0.0]}, "start .* is not navigable"),
        ({"geodesic": 99.0}, "differs from the scene"),
        ({"start_rotation": [0.5, 0.0, 0.0, 0.8660254]}, "not a unit quaternion about \\+z"),
    ],
)
def test_loading_a_bad_episode_names_the_file_the_episode_and_the_problem(tmp_path, hard, change, message):
    path = _corrupt(tmp_path, hard, 2, **change)
    with pytest.raises(ValueError, match=f"bad.json.gz: episode 2 .*{message}") as err:
        load_episodes(path, CFG, scenes={"u-room": u_scene()})
    assert "\n" not in str(err.value)


def test_unreachable_goal_is_reported(tmp_path):
    closed = u_scene()
    closed.boxes = np.vstack([closed.boxes, [[3.9, 4.5, 0.0, 4.1, 6.0, 2.5]]])  # the U is now two rooms
    closed.kinds = closed.kinds + ["wall"]
    ep = PointNavEpisode("7", "u-room", (2.0, 2.0, 0.0), (6.0, 2.0), 8.0, 4.0, 2.0, "hard")
    path = save_episodes([ep], tmp_path / "e.json.gz")
    with pytest.raises(ValueError, match="episode 7 .*unreachable"):
        load_episodes(path, CFG, scenes={"u-room": closed})


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_episodes(tmp_path / "nope.json.gz")
    (tmp_path / "bad.json.gz").write_bytes(gzip.compress(b'{"episodes": [{"episode_id": 1}]}'))
    with pytest.raises(ValueError, match="malformed episode"):
        load_episodes(tmp_path / "bad.json.gz")
    (tmp_path / "junk.json.gz").write_bytes(b"not gzip")
    with pytest.raises(ValueError, match="episode file '.*junk.json.gz' is damaged: not gzip data"):
        load_episodes(tmp_path / "junk.json.gz")
    good = save_episodes([ExploreEpisode("0", "s", (1.0, 2.0, 0.0))], tmp_path / "good.json.gz").read_bytes()
    (tmp_path / "cut.json.gz").write_bytes(good[:-12])
    with pytest.raises(ValueError, match="cut.json.gz' is damaged: truncated"):
        load_episodes(tmp_path / "cut.json.gz", validate=False)


def test_duplicate_ids_and_non_finite_goals_are_rejected_on_read(tmp_path):
    twice = [ExploreEpisode("3", "a", (1.0, 2.0, 0.0)), ExploreEpisode("3", "b", (1.0, 2.0, 0.0))]
    with pytest.raises(ValueError, match="episode id '3' occurs more than once"):
        read_episode_file(save_episodes(twice, tmp_path / "twice.json.gz"))
    nan_goal = PointNavEpisode("0", "s", (0.0, 0.0, 0.0), (float("nan"), 1.0), 4.0, 1.0, 4.0, "hard")
    with pytest.raises(ValueError, match=r"episode 0 \(s\): goal \(nan, 1.0\) and its distances must be"):
        read_episode_file(save_episodes([nan_goal], tmp_path / "nan.json.gz"))


def test_table_iv_stats():
    eps = [
        PointNavEpisode("0", "s", (0, 0, 0), (1, 0), 4.0, 1.0, 4.0, "hard"),
        PointNavEpisode("1", "s", (0, 0, 0), (1, 0), 8.0, 3.2, 2.5, "hard"),
    ]
    s = table_iv_stats(eps)
    assert (s["count"], s["avg_geodesic"], s["avg_gedr"], s["min_gedr"]) == (2, 6.0, 3.25, 2.5)
    assert s["difficulty"] == {"hard": 2}


def test_generation_over_named_scenes_and_the_cli(tmp_path, capsys):
    eps, found = generate_episodes(["test:0"], "pointnav-hard", 2, seed=0, config=CFG)
    assert found == {"test:0": 2} and all(e.gedr >= 2.5 and 4 <= e.geodesic_distance <= 13 for e in eps)
    out = tmp_path / "set.json.gz"
    args = ["generate", "--split", "test:0", "--set", "pointnav-hard", "--per-scene", "2", "--seed", "0"]
    assert episodes_cli(args + ["--out", str(out)]) == 0
    assert load_episodes(out, CFG) == eps
    assert episodes_cli(["stats", str(out), "--validate"]) == 0
    text = capsys.readouterr().out
    assert "| pointnav-hard | 2 | 1 |" in text and "Min GEDR" in text and "all 2 episodes valid" in text
    assert episodes_cli(["stats", str(tmp_path / "missing.json.gz")]) == 2


def test_floor_plan_episodes_keep_their_file_relative_to_the_episode_file(tmp_path):
    maps, sets = tmp_path / "data" / "maps", tmp_path / "data" / "sets"
    maps.mkdir(parents=True)
    plan = maps / "u.json"  # the u-room as a HouseExpo polygon
    plan.write_text(json.dumps({"id": "u", "verts": [[0, 0], [8, 0], [8, 6], [4.1, 6], [4.1, 4.5], [3.9, 4.5],
                                                     [3.9, 6], [0, 6]][::-1]}))
    eps, found = generate_episodes([str(plan)], "explore", 2, seed=0, config=CFG)
    assert found == {str(plan): 2}
    assert [(e.scene, e.source) for e in eps] == [("u", str(plan))] * 2
    path = save_episodes(eps, sets / "explore.json.gz")
    with gzip.open(path, "rt") as f:
        first = json.load(f)["episodes"][0]
    assert (first["scene_id"], first["scene_name"]) == ("../maps/u.json", "u")
    # The folder moves as a whole: the episodes still find (and validate against) their plan.
    (tmp_path / "data").rename(tmp_path / "moved")
    loaded = load_episodes(tmp_path / "moved" / "sets" / "explore.json.gz", CFG)
    assert [e.source for e in loaded] == [str(tmp_path / "moved" / "maps" / "u.json")] * 2
    assert [(e.scene, e.start_pose) for e in loaded] == [(e.scene, e.start_pose) for e in eps]


def test_an_episode_without_a_source_is_loaded_by_its_scene_name():
    ep = ExploreEpisode("0", "test:4", (1.0, 2.0, 0.0))
    assert ep.source == "test:4" and ep == ExploreEpisode("0", "test:4", (1.0, 2.0, 0.0), source="test:4")
