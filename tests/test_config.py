import pytest

from upen_pipeline.config import Config, config_names, dump_config, load_config, resolve_config_path


def test_defaults_match_the_paper():
    cfg = load_config()
    assert (cfg.sensor.width, cfg.sensor.height, cfg.sensor.hfov_deg) == (256, 256, 90.0)
    assert cfg.mapping.global_shape == "auto" and cfg.mapping.crop_shape == (160, 160)  # sized per building
    assert load_config(None, ["mapping.global_shape=[768, 768]"]).mapping.global_shape == (768, 768)
    assert (cfg.policy.a1, cfg.policy.a2) == (0.1, 0.5)
    assert cfg.robot.radius == 0.18 and cfg.predictor.members == 4


# train.yaml adds a `train:` section read by upen_pipeline.train (tested in test_train.py).
@pytest.mark.parametrize("name", [n for n in config_names() if n != "train"])
def test_every_shipped_config_loads(name):
    assert isinstance(load_config(name), Config)


def test_dotted_overrides_are_typed():
    cfg = load_config("explore", ["planner.name=BITstar", "mapping.global_shape=[1024, 512]",
                                  "noise.odometry=true"])
    assert cfg.planner.name == "BITstar"
    assert cfg.mapping.global_shape == (1024, 512)
    assert cfg.noise.odometry is True
    assert cfg.eval.task == "explore"  # from the file, not lost by the overrides


def test_noisy_config_turns_both_noises_on():
    cfg = load_config("noisy")
    assert cfg.noise.actuation and cfg.noise.odometry and cfg.slam.mode == "slam"


@pytest.mark.parametrize(
    "override, message",
    [
        ("planner.nme=RRT", "unknown config key 'planner.nme'"),
        ("bogus.key=1", "unknown config key 'bogus'"),
        ("planner.goal_bias=3", "bad value for 'planner.goal_bias'"),
        ("slam.mode=lidar", "bad value for 'slam.mode'"),
        ("mapping.proj_min_depth=5", "proj_min_depth must be < proj_max_depth"),
        ("planner", "must look like section.key=value"),
    ],
)
def test_bad_overrides_name_the_key(override, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("[", r"\[")):
        load_config(overrides=[override])


def test_shipped_configs_are_package_files():
    assert {"default", "explore", "pointnav", "noisy", "bench", "train"} <= set(config_names())
    path = resolve_config_path("noisy")
    assert path.name == "noisy.yaml" and path.parent.name == "configs"
    assert path.parent.parent.name == "upen_pipeline"
    assert resolve_config_path("noisy.yaml") == path


def test_own_file_wins_and_includes_resolve_beside_then_packaged(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "noisy").write_text("seed: 5\n")  # a user's file named like a packaged config
    assert load_config("noisy").seed == 5
    (tmp_path / "base.yaml").write_text("seed: 3\nplanner: {name: BITstar}\n")
    mine = tmp_path / "sub" / "mine.yaml"
    mine.parent.mkdir()
    mine.write_text("include: [noisy.yaml, ../base.yaml]\neval: {steps: 7}\n")
    cfg = load_config(mine)
    assert cfg.slam.mode == "slam" and cfg.noise.odometry  # packaged noisy.yaml (and its default.yaml)
    assert (cfg.seed, cfg.planner.name, cfg.eval.steps) == (3, "BITstar", 7)  # ../base.yaml, then the file
    (mine.parent / "noisy.yaml").write_text("seed: 11\n")  # now beside the including file: it wins
    assert load_config(mine).slam.mode == "gt"
    broken = tmp_path / "broken.yaml"
    broken.write_text("include: nowhere.yaml\n")
    with pytest.raises(FileNotFoundError, match="include 'nowhere.yaml' is neither beside it nor a packaged"):
        load_config(broken)


def test_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("planner: {name: RRT\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_config(bad)
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("planner: {nam: RRT}\n")
    with pytest.raises(ValueError, match=f"{unknown}: unknown config key 'planner.nam'"):
        load_config(unknown)


def test_yaml_is_loaded_safely(tmp_path):
    evil = tmp_path / "evil.yaml"
    evil.write_text("seed: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_config(evil)


def test_dump_round_trips(tmp_path):
    cfg = load_config("noisy", ["seed=7"])
    path = tmp_path / "cfg.yaml"
    path.write_text(dump_config(cfg))
    assert load_config(path) == cfg
