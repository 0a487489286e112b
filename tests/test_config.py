import pytest

from upen_pipeline.config import CONFIG_DIR, Config, dump_config, load_config


def test_defaults_match_the_paper():
    cfg = load_config()
    assert (cfg.sensor.width, cfg.sensor.height, cfg.sensor.hfov_deg) == (256, 256, 90.0)
    assert cfg.mapping.global_shape == (768, 768) and cfg.mapping.crop_shape == (160, 160)
    assert (cfg.policy.a1, cfg.policy.a2) == (0.1, 0.5)
    assert cfg.robot.radius == 0.18 and cfg.predictor.members == 4


# train.yaml adds a `train:` section read by upen_pipeline.train (tested in test_train.py).
@pytest.mark.parametrize("name", sorted(p.stem for p in CONFIG_DIR.glob("*.yaml") if p.stem != "train"))
def test_every_shipped_config_loads(name):
    assert isinstance(load_config(name), Config)


def test_dotted_overrides_are_typed():
    cfg = load_config("explore", ["planner.name=BITstar", "mapping.global_shape=[1024, 512]", "noise.odometry=true"])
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
