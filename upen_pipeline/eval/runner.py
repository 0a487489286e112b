"""Resumable episode runner: one JSON line per finished episode, appended and flushed as it ends.

Rerunning the same command skips the episodes already in `episodes.jsonl`; an episode that raises
is recorded with its error and the run goes on; Ctrl-C loses nothing already written. The backend
(serial, a local process pool, or Ray) changes only where episodes run, never their results: each
episode is seeded from its own id.
"""

from __future__ import annotations

import json
import os
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np
from tqdm import tqdm

EpisodeFn = Callable[[dict, dict], dict]


def read_results(path: Path) -> list[dict]:
    """Finished episodes of a run; a line cut short by a crash is ignored, not fatal."""
    if not path.exists():
        return []
    results = []
    for line in path.read_text().splitlines():
        try:
            results.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return results


def _safe_call(fn: EpisodeFn, config: dict, job: dict) -> dict:
    try:
        return {"key": job["key"], "status": "ok", **fn(config, job)}
    except Exception as e:  # noqa: BLE001 (one broken episode must not end the evaluation)
        return {"key": job["key"], "status": "error", "error": f"{type(e).__name__}: {e}",
                "traceback": traceback.format_exc(limit=5)}


def _end_partial_line(path: Path) -> None:
    """A crash mid-write leaves a line without its newline: end it, so the next record stands alone."""
    if path.exists() and path.stat().st_size:
        with path.open("rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")


def _append(path: Path, result: dict) -> None:
    with path.open("a") as f:
        f.write(json.dumps(result, default=_json_default) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _postfix(results: list[dict], keys: Iterable[str]) -> dict:
    ok = [r for r in results if r.get("status") == "ok"]
    out = {"failed": len(results) - len(ok)}
    for k in keys:
        values = [r[k] for r in ok if isinstance(r.get(k), (int, float))]
        if values:
            out[k] = f"{np.mean(values):.3g}"
    return out


def run_jobs(
    fn: EpisodeFn,
    config: dict,
    jobs: list[dict],
    out_path: Path,
    backend: str = "serial",
    workers: int = 0,
    ray_address: str | None = None,
    progress_keys: Iterable[str] = (),
    retry_failed: bool = False,
) -> list[dict]:
    """Run every job (a dict with a unique 'key') not yet in `out_path`; returns all results in job order."""
    out_path.parent.mkdir(parents=True, exist_ok=True)
    _end_partial_line(out_path)
    done = {r["key"]: r for r in read_results(out_path) if retry_failed is False or r.get("status") == "ok"}
    todo = [j for j in jobs if j["key"] not in done]
    results = list(done.values())
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="episodes", unit="ep", dynamic_ncols=True)

    def record(result: dict) -> None:
        _append(out_path, result)
        done[result["key"]] = result
        results.append(result)
        bar.update(1)
        bar.set_postfix(_postfix(results, progress_keys))

    try:
        if backend == "serial" or not todo:
            for job in todo:
                record(_safe_call(fn, config, job))
        elif backend == "process":
            _run_process_pool(fn, config, todo, workers or os.cpu_count() or 1, record)
        elif backend == "ray":
            _run_ray(fn, config, todo, workers, ray_address, record)
        else:
            raise ValueError(f"backend '{backend}' is not one of serial, process, ray")
    finally:
        bar.close()
    order = {j["key"]: i for i, j in enumerate(jobs)}
    return sorted((done[k] for k in order if k in done), key=lambda r: order[r["key"]])


def _run_process_pool(fn, config, todo, workers, record) -> None:
    with ProcessPoolExecutor(max_workers=workers) as pool:
        pending = {pool.submit(_safe_call, fn, config, job): job for job in todo}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                job = pending.pop(future)
                try:
                    record(future.result())
                except Exception as e:  # noqa: BLE001 (a worker died: record it, go on)
                    record({"key": job["key"], "status": "error", "error": f"worker failed: {e}"})


def _run_ray(fn, config, todo, workers, address, record) -> None:
    try:
        import ray
    except ImportError:
        raise RuntimeError("backend 'ray' needs the distributed extra: "
                           "pip install -e '.[distributed]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        kwargs = {"address": address} if address else {"num_cpus": workers or os.cpu_count()}
        ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
    try:
        remote = ray.remote(num_cpus=1)(_safe_call)
        pending = {remote.remote(fn, config, job): job for job in todo}
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                job = pending.pop(ref)
                try:
                    record(ray.get(ref))
                except Exception as e:  # noqa: BLE001 (a lost task is recorded, the run goes on)
                    record({"key": job["key"], "status": "error", "error": f"ray task failed: {e}"})
    finally:
        if started_here:
            ray.shutdown()
