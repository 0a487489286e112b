"""Scene names and splits -> scenes: seeds per split, expansion of specs, clear errors on bad names."""

import numpy as np
import pytest

from upen_pipeline.sim.catalog import SPLITS, load_scene, parse_scene_name, resolve_scenes, scene_seed


def test_split_seeds_are_disjoint_ranges():
    assert scene_seed("train:0") == 0 and scene_seed("train:9999") == 9999
    assert scene_seed("val:0") == 10000 and scene_seed("val:999") == 10999
    assert scene_seed("test:17") == 20017
    ranges = sorted((first, first + size) for first, size in SPLITS.values())
    assert all(a[1] <= b[0] for a, b in zip(ranges, ranges[1:], strict=False))
    assert parse_scene_name("val:12") == ("val", 12)


def test_resolve_scenes_expands_splits_indices_paths_and_globs(tmp_path):
    assert resolve_scenes("test", 3) == ["test:0", "test:1", "test:2"]
    assert len(resolve_scenes("val")) == 1000
    assert resolve_scenes("test:3") == ["test:3"]
    for name in ("b.yaml", "a.json", "c.txt"):
        (tmp_path / name).write_text("{}")
    assert resolve_scenes(str(tmp_path / "*")) == [str(tmp_path / "a.json"), str(tmp_path / "b.yaml")]
    assert resolve_scenes(str(tmp_path / "*"), count=1) == [str(tmp_path / "a.json")]
    assert resolve_scenes(str(tmp_path / "b.yaml")) == [str(tmp_path / "b.yaml")]


@pytest.mark.parametrize(
    "spec, pattern",
    [
        ("bogus:1", "unknown scene 'bogus:1'"),
        ("kitchen", "unknown scene 'kitchen'"),
        ("test:1000", "index 1000 out of range"),
        ("val:-1", "index -1 out of range"),
        ("test:x", "index 'x' is not an integer"),
    ],
)
def test_bad_names_raise_a_clear_error(spec, pattern):
    with pytest.raises(ValueError, match=pattern):
        load_scene(spec)
    with pytest.raises(ValueError, match=pattern):
        resolve_scenes(spec)


def test_glob_matching_nothing_missing_path_and_bad_counts(tmp_path):
    with pytest.raises(ValueError, match="matches no floor-plan file"):
        resolve_scenes(str(tmp_path / "*.yaml"))
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        load_scene(str(tmp_path / "missing.yaml"))
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        resolve_scenes(str(tmp_path / "missing.yaml"))
    with pytest.raises(ValueError, match="count"):
        resolve_scenes("test", 0)
    with pytest.raises(ValueError, match="exceeds the split size 1000"):
        resolve_scenes("val", 1001)


def test_same_name_gives_identical_scenes_and_splits_differ():
    a, b = load_scene("test:5"), load_scene("test:5")
    assert np.array_equal(a.boxes, b.boxes) and a.kinds == b.kinds
    assert a.name == "test:5" and a.metadata["seed"] == 20005
    for other in (load_scene("test:6"), load_scene("val:5")):
        assert other.boxes.shape != a.boxes.shape or not np.allclose(other.boxes, a.boxes)
