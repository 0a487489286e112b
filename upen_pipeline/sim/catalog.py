"""Where a scene comes from: split names ('test:17') for procedural scenes, or floor-plan files.

    scene = load_scene("test:17")            # test split, index 17 = rng seed 20017
    names = resolve_scenes("test", count=20)  # ["test:0", ..., "test:19"]
    scene = load_scene("maps/office.yaml")   # a floor plan; scene.name "office", scene.source its path

The splits are disjoint seed ranges, so a train scene is never a test scene. A scene's `name` is short,
for display; its `source` is what `load_scene` takes back to it: the split name, or the floor plan's
absolute path (`scene_source`).
"""

from __future__ import annotations

import glob
import os
from dataclasses import replace
from pathlib import Path

from upen_pipeline.config import SceneConfig
from upen_pipeline.sim.floorplans import load_floorplan
from upen_pipeline.sim.procedural import generate_scene
from upen_pipeline.sim.realistic import generate_realistic_scene
from upen_pipeline.sim.scene import Scene

# split: (first seed, number of scenes)
SPLITS: dict[str, tuple[int, int]] = {"train": (0, 10000), "val": (10000, 1000), "test": (20000, 1000)}
FLOORPLAN_SUFFIXES = (".yaml", ".yml", ".json")


def _unknown_scene(name: str) -> ValueError:
    return ValueError(
        f"unknown scene '{name}': expected split:index with split one of {sorted(SPLITS)}, "
        f"or a floor-plan file ({', '.join(FLOORPLAN_SUFFIXES)})"
    )


def _is_split_name(text: str) -> bool:
    return ":" in text and text.split(":", 1)[0] in SPLITS


def _looks_like_path(text: str) -> bool:
    return Path(text).suffix.lower() in FLOORPLAN_SUFFIXES or "/" in text or Path(text).exists()


def parse_scene_name(name: str) -> tuple[str, int]:
    """'test:17' -> ('test', 17); bad split or index -> ValueError naming the input."""
    split, sep, index_text = name.partition(":")
    if not sep or split not in SPLITS:
        raise _unknown_scene(name)
    try:
        index = int(index_text)
    except ValueError:
        raise ValueError(f"scene '{name}': index '{index_text}' is not an integer") from None
    size = SPLITS[split][1]
    if not 0 <= index < size:
        raise ValueError(f"scene '{name}': index {index} out of range for split '{split}' (0..{size - 1})")
    return split, index


def scene_seed(name: str) -> int:
    """The generator seed of a split name: the split's first seed plus the index."""
    split, index = parse_scene_name(name)
    return SPLITS[split][0] + index


def load_scene(name_or_path: str, config: SceneConfig | None = None) -> Scene:
    """A procedural scene by name ('test:3', generated in `config.style`) or an imported floor plan by
    path (.yaml ROS map, .json HouseExpo)."""
    config = config or SceneConfig()
    text = str(name_or_path)
    if _is_split_name(text):
        generate = generate_realistic_scene if config.style == "realistic" else generate_scene
        return replace(generate(scene_seed(text), config, name=text), source=text)
    if _looks_like_path(text):
        return load_floorplan(text, config)
    raise _unknown_scene(text)


def is_floorplan_source(source: str) -> bool:
    """Whether a scene reference names a floor-plan file (rather than a split scene or a name)."""
    return not _is_split_name(source) and Path(source).suffix.lower() in FLOORPLAN_SUFFIXES


def scene_source(scene: Scene) -> str:
    """The reference `load_scene` takes back to `scene`: its split name or floor-plan file; a scene made
    in memory (no loadable source) is referred to by its name."""
    source = str(scene.source)
    return source if _is_split_name(source) or is_floorplan_source(source) else scene.name


def source_relative_to(source: str, folder: str | Path) -> str:
    """A floor-plan path as written into a file in `folder`: relative to it (the file and its maps move
    together); split names and absolute paths on another root unchanged."""
    if not is_floorplan_source(source):
        return source
    try:
        return Path(os.path.relpath(os.path.abspath(source), os.path.abspath(folder))).as_posix()
    except ValueError:  # another drive (Windows): no relative path exists
        return source


def source_from(source: str, folder: str | Path) -> str:
    """Inverse of `source_relative_to`: a relative floor-plan path read from a file in `folder`, as an
    absolute path; everything else unchanged."""
    if not is_floorplan_source(source):
        return source
    return os.path.normpath(os.path.join(os.path.abspath(folder), source))


def _split_names(split: str, count: int | None) -> list[str]:
    size = SPLITS[split][1]
    n = size if count is None else count
    if n > size:
        raise ValueError(f"scene spec '{split}': count {n} exceeds the split size {size}")
    return [f"{split}:{i}" for i in range(n)]


def _glob_floorplans(pattern: str, count: int | None) -> list[str]:
    matches = sorted(p for p in glob.glob(pattern) if Path(p).suffix.lower() in FLOORPLAN_SUFFIXES)
    if not matches:
        suffixes = ", ".join(FLOORPLAN_SUFFIXES)
        raise ValueError(f"scene glob '{pattern}' matches no floor-plan file ({suffixes})")
    return matches[:count] if count is not None else matches


def resolve_scenes(spec: str, count: int | None = None) -> list[str]:
    """Expand 'test' (first `count` scenes), 'test:3', a floor-plan path, or a glob of floor-plan files."""
    if count is not None and count < 1:
        raise ValueError(f"scene count must be >= 1, got {count}")
    text = str(spec).strip()
    if text in SPLITS:
        return _split_names(text, count)
    if _is_split_name(text):
        parse_scene_name(text)
        return [text]
    if any(ch in text for ch in "*?["):
        return _glob_floorplans(text, count)
    if _looks_like_path(text):
        if not Path(text).is_file():
            raise FileNotFoundError(f"floor-plan file '{text}' does not exist")
        return [text]
    raise _unknown_scene(text)
