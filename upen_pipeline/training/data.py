"""Training samples: walk each scene, build the observed map as the agent does, store crop pairs.

Every frame of a walk is fused by the agent's own `Mapper` (on the scene's GT grid, at the true
world pose); every `store_every` steps one (egocentric observed-map crop, GT crop at the same pose,
observed mask) sample is kept. Shards (one per scene, under data_dir/<fingerprint>) are written
deterministically, so the same seed gives byte-identical files however many workers write them.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from upen_pipeline.config import Config
from upen_pipeline.map_classes import UNKNOWN
from upen_pipeline.mapping.grid import crop
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.training.config import TrainConfig
from upen_pipeline.training.dataset import quantise
from upen_pipeline.training.shards import SHARD_DTYPES, SHARD_KEYS, empty_shard, shard_path, write_shard
from upen_pipeline.training.walk import Frame, SceneWalks

DATA_VERSION = 2  # 2: walks by the agent's controller, maps by the agent's Mapper
WALK_KEYS = ("episodes_per_scene", "steps_per_episode", "store_every", "min_goal_distance")


def data_fingerprint(cfg: Config, tcfg: TrainConfig) -> str:
    """Hash of every setting the samples depend on (the scene count only adds shards)."""
    payload = {
        "seed": cfg.seed,
        "scene": cfg.scene.model_dump(mode="json"),
        "sensor": cfg.sensor.model_dump(mode="json"),
        "robot": cfg.robot.model_dump(mode="json"),
        "mapping": cfg.mapping.model_dump(mode="json"),
        "walk": {key: getattr(tcfg, key) for key in WALK_KEYS},
        "version": DATA_VERSION,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


def shard_dir(cfg: Config, tcfg: TrainConfig) -> Path:
    return Path(tcfg.data_dir) / data_fingerprint(cfg, tcfg)


def observed_sample(mapper: Mapper, gt: np.ndarray, pose: np.ndarray, crop_shape: tuple[int, int]) -> dict:
    """The (input, gt, observed) crops at `pose`: the predictor's input as the agent builds it."""
    spec = mapper.spec
    seen = crop(mapper.observed.observed[None].astype(np.uint8), spec, pose, crop_shape, order=0, fill=0)[0]
    return {
        "inputs": quantise(mapper.observed.egocentric(pose, crop_shape)),
        "gt": crop(gt[None], spec, pose, crop_shape, order=0, fill=UNKNOWN)[0],
        "observed": seen,
    }


def samples_from_frames(
    frames: Iterable[Frame], geometry, cfg: Config, store_every: int
) -> dict[str, np.ndarray]:
    """Fuse each walk's frames into a fresh Mapper and keep a sample every `store_every` steps."""
    crop_shape = tuple(cfg.mapping.crop_shape)
    out: dict[str, list] = {key: [] for key in SHARD_KEYS}
    mapper, episode = None, None
    for frame in frames:
        if frame.episode != episode:  # a new walk starts with an empty map
            mapper = Mapper(cfg, ensemble=None, record=False, spec=geometry.spec)
            episode = frame.episode
        mapper.integrate(frame.step, frame.depth, frame.pose)
        if frame.step > 0 and frame.step % store_every == 0:
            for key, value in observed_sample(mapper, geometry.gt, frame.pose, crop_shape).items():
                out[key].append(value)
            out["poses"].append(np.asarray(frame.pose, dtype=float).copy())
            out["episode"].append(frame.episode)
            out["step"].append(frame.step)
    if not out["step"]:
        return empty_shard(crop_shape)
    return {key: np.stack(values).astype(SHARD_DTYPES[key]) for key, values in out.items()}


def generate_scene_samples(scene_name: str, cfg: Config, tcfg: TrainConfig) -> dict[str, np.ndarray]:
    """All stored samples of one scene; deterministic given cfg.seed and the scene name."""
    walks = SceneWalks(scene_name, cfg, tcfg)
    return samples_from_frames(walks.frames(), walks.geometry, cfg, tcfg.store_every)


def _generate_task(task: tuple[str, str, dict, dict]) -> tuple[str, int]:
    import torch

    scene_name, path, cfg_dict, tcfg_dict = task
    torch.set_num_threads(1)
    cfg, tcfg = Config.model_validate(cfg_dict), TrainConfig.model_validate(tcfg_dict)
    arrays = generate_scene_samples(scene_name, cfg, tcfg)
    write_shard(Path(path), arrays)
    return scene_name, len(arrays["gt"])


def generate_split(
    split: str, count: int, cfg: Config, tcfg: TrainConfig, workers: int | None = None, progress: bool = True
) -> list[Path]:
    """Write the shards of `count` scenes of `split` (complete shards are kept); returns their paths."""
    from upen_pipeline.sim.catalog import resolve_scenes

    directory = shard_dir(cfg, tcfg)
    directory.mkdir(parents=True, exist_ok=True)
    names = resolve_scenes(split, count)
    paths = [shard_path(directory, n) for n in names]
    todo = [
        (n, str(p), cfg.model_dump(mode="json"), tcfg.model_dump(mode="json"))
        for n, p in zip(names, paths, strict=True)
        if not p.is_file()
    ]
    workers = workers or tcfg.workers
    started = time.perf_counter()
    with tqdm(total=len(todo), desc=f"data {split}", unit="scene", disable=not progress or not todo) as bar:
        if workers <= 1 or len(todo) <= 1:
            for task in todo:
                _generate_task(task)
                bar.update()
        else:  # spawn: Open3D and torch are not fork-safe
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                for _ in pool.map(_generate_task, todo):
                    bar.update()
    if todo:
        _add_generation_seconds(directory, split, time.perf_counter() - started)
    return paths


def _add_generation_seconds(directory: Path, split: str, seconds: float) -> None:
    """Keep the cost of making the data next to it (the model card reports it)."""
    path = directory / "generation_seconds.json"
    timing = json.loads(path.read_text()) if path.is_file() else {}
    timing[split] = timing.get(split, 0.0) + seconds
    path.write_text(json.dumps(timing, indent=1, sort_keys=True))


def generation_seconds(cfg: Config, tcfg: TrainConfig) -> float:
    path = shard_dir(cfg, tcfg) / "generation_seconds.json"
    return float(sum(json.loads(path.read_text()).values())) if path.is_file() else 0.0
