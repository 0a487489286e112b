"""Data shards: one compressed .npz per scene, written so that the same arrays give the same bytes."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

SHARD_KEYS = ("inputs", "gt", "observed", "poses", "episode", "step")
SHARD_DTYPES = {
    "inputs": np.uint8,
    "gt": np.uint8,
    "observed": np.uint8,
    "poses": np.float64,
    "episode": np.int32,
    "step": np.int32,
}


def empty_shard(crop_shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """The arrays of a scene without samples (every key, zero rows)."""
    h, w = crop_shape
    shapes = {
        "inputs": (0, 3, h, w),
        "gt": (0, h, w),
        "observed": (0, h, w),
        "poses": (0, 3),
        "episode": (0,),
        "step": (0,),
    }
    return {key: np.zeros(shapes[key], SHARD_DTYPES[key]) for key in SHARD_KEYS}


def shard_path(directory: Path, scene_name: str) -> Path:
    return directory / f"{scene_name.replace(':', '_')}.npz"


def write_shard(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """A compressed .npz with fixed zip timestamps and member order; written whole or not at all."""
    tmp = path.with_suffix(".npz.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key in sorted(arrays):
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, buffer.getvalue())
    tmp.replace(path)


def _damaged(path: Path, error: Exception) -> ValueError:
    return ValueError(f"data shard '{path}' is damaged or incomplete ({str(error).splitlines()[0]})")


def read_shard(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in SHARD_KEYS}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
        raise _damaged(path, e) from None


def count_samples(paths: list[Path]) -> int:
    """Samples in the shards (reads only the small `step` arrays)."""
    total = 0
    for path in paths:
        try:
            with np.load(path, allow_pickle=False) as data:
                total += len(data["step"])
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            raise _damaged(path, e) from None
    return total
