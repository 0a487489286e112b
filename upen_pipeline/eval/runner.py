"""Resumable episode runner: one JSON line per finished episode, appended and flushed as it ends.

Rerunning the same command skips the episodes already in `episodes.jsonl` and retries those recorded
as failed; an episode that raises is recorded with its error and the run goes on; Ctrl-C loses nothing
already written and raises `Interrupted` with what finished. The backend
(serial, a local process pool, or Ray) changes only where episodes run, never their results: each
episode is seeded from its own id.

With the serial backend a second bar shows the running job's progress: each job gets a `progress`
entry, a `StepBar` it may call as `progress(step, total, status)` (status: a few short strings, e.g.
the coverage so far). Workers of the other backends cannot draw; their bar counts finished jobs.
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
ProgressFn = Callable[[int, int, dict], None]  # (step, total steps, status) of the running job


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during `run_jobs`: the results finished so far (all of them on disk), in job order."""

    def __init__(self, results: list[dict], total: int):
        super().__init__(f"interrupted: {len(results)} of {total} jobs finished")
        self.results, self.total = results, total


def read_results(path: Path) -> list[dict]:
    """Finished episodes of a run, the latest record of each key (a retried failure is recorded twice);
    a line cut short by a crash is ignored, not fatal."""
    if not path.exists():
        return []
    latest: dict = {}
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict) and "key" in record:
            latest[record["key"]] = record
    return list(latest.values())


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


class StepBar:
    """A bar under the episode bar: the running job's step t/T and its status (serial backend only)."""

    def __init__(self):
        self.bar = tqdm(total=None, desc="steps", unit="step", position=1, leave=False, dynamic_ncols=True)

    def start(self, key: str) -> None:
        """A new job begins: an empty bar named after it."""
        self.bar.reset(total=None)
        self.bar.set_description_str(key, refresh=False)
        self.bar.set_postfix_str("", refresh=True)

    def __call__(self, step: int, total: int, status: dict) -> None:
        if self.bar.total != total:
            self.bar.reset(total=total)
        self.bar.n = step
        self.bar.set_postfix(status, refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def _postfix(results: list[dict], keys: Iterable[str]) -> dict:
    ok = [r for r in results if r.get("status") == "ok"]
    out = {"ok": len(ok), "failed": len(results) - len(ok)}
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
    retry_failed: bool = True,
    step_progress: bool = True,
) -> list[dict]:
    """Run every job (a dict with a unique 'key') not yet in `out_path` (nor failed there, unless
    `retry_failed` is False); returns all results in job order. The episode bar's postfix shows the
    finished and failed counts and the mean of each `progress_keys` metric; with `step_progress` and
    the serial backend, each job also gets a `progress` callable drawing a step bar (see the module).

    Ctrl-C raises `Interrupted` carrying the results finished so far.
    """
    out_path.parent.mkdir(parents=True, exist_ok=True)
    _end_partial_line(out_path)
    done = {r["key"]: r for r in read_results(out_path) if not retry_failed or r.get("status") == "ok"}
    todo = [j for j in jobs if j["key"] not in done]
    results = list(done.values())
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="episodes", unit="ep", dynamic_ncols=True)

    def record(result: dict) -> None:
        _append(out_path, result)
        done[result["key"]] = result
        results.append(result)
        bar.update(1)
        bar.set_postfix(_postfix(results, progress_keys))

    steps = StepBar() if step_progress and backend == "serial" and todo else None
    try:
        _dispatch(fn, config, todo, backend, workers, ray_address, record, steps)
    except KeyboardInterrupt:
        raise Interrupted(_in_job_order(done, jobs), len(jobs)) from None
    finally:
        if steps is not None:
            steps.close()
        bar.close()
    return _in_job_order(done, jobs)


def _in_job_order(done: dict, jobs: list[dict]) -> list[dict]:
    return [done[j["key"]] for j in jobs if j["key"] in done]


def _dispatch(fn, config, todo, backend, workers, ray_address, record, steps: StepBar | None) -> None:
    if backend == "serial" or not todo:
        for job in todo:
            if steps is not None:
                steps.start(job["key"])
                job = {**job, "progress": steps}
            record(_safe_call(fn, config, job))
    elif backend == "process":
        _run_process_pool(fn, config, todo, workers or os.cpu_count() or 1, record)
    elif backend == "ray":
        _run_ray(fn, config, todo, workers, ray_address, record)
    else:
        raise ValueError(f"backend '{backend}' is not one of serial, process, ray")


def _run_process_pool(fn, config, todo, workers, record) -> None:
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        pending = {pool.submit(_safe_call, fn, config, job): job for job in todo}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                job = pending.pop(future)
                try:
                    record(future.result())
                except Exception as e:  # noqa: BLE001 (a worker died: record it, go on)
                    record({"key": job["key"], "status": "error", "error": f"worker failed: {e}"})
    except KeyboardInterrupt:
        # Queued episodes never start; a running one is lost (Ctrl-C reaches the workers too) and
        # reruns on resume. Waiting here, as `with` would, could take a whole episode.
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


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
