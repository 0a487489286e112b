"""One run directory: a Config and its episodes -> config.yaml, run.json, episodes.jsonl, summary.json.

    cfg = run_settings("explore", "explore", run_overrides(method="fbe", steps=200, out="runs/fbe"))
    results = run_config(cfg, generate_run_episodes(cfg), cfg.eval.out)

The `run` command line and the evaluation suite both build their settings with `run_settings` and
run with `run_config`, so a suite run and the command line the suite records for it give the same
directory. `episodes.jsonl` gets one line per finished episode: running again resumes, and retries
the episodes recorded as failed.

A directory holds one run, never a mix: `config.yaml` stores every setting and `run.json` the run's
identity, `{"format": 2, "task": ..., "episodes": N, "episodes_sha256": ...}` (the digest of the
episodes sorted by key). A rerun whose settings (but `RESULT_NEUTRAL_KEYS`), task or episodes
differ is refused, as is a directory without run.json (written before the format existed);
`overwrite=True` moves the old contents aside to DIR.old-N/ and starts afresh.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

from upen_pipeline.config import Config, dump_config, load_config, load_yaml
from upen_pipeline.eval.episode import episode_job
from upen_pipeline.eval.runner import Interrupted, run_jobs
from upen_pipeline.eval.summary import summarize
from upen_pipeline.policies.registry import get_method
from upen_pipeline.sim.catalog import load_scene, resolve_scenes
from upen_pipeline.sim.env import check_map_holds, check_scene_memory, scene_map_shape
from upen_pipeline.sim.episodes import Episode, episode_to_dict, generate_scene_episodes, load_episodes
from upen_pipeline.sim.geodesic import SceneGeometry

# Flag name -> dotted key, in the order the overrides apply (after the user's own `--set`s).
_FLAG_KEYS = (("method", "policy.method"), ("planner", "planner.name"), ("scenes", "eval.scenes"),
              ("episodes", "eval.episodes"), ("steps", "eval.steps"), ("seed", "seed"), ("out", "eval.out"),
              ("backend", "eval.backend"), ("workers", "eval.workers"))


def run_overrides(sets: Sequence[str] = (), **flags) -> list[str]:
    """`sets` ('key=value') then one override per given flag (method, planner, scenes, episodes, steps,
    seed, out, backend, workers); flags that are None are left out."""
    unknown = set(flags) - {name for name, _ in _FLAG_KEYS}
    if unknown:
        valid = ", ".join(name for name, _ in _FLAG_KEYS)
        raise ValueError(f"unknown run setting(s) {sorted(unknown)}; valid: {valid}")
    return [*sets, *(f"{key}={flags[name]}" for name, key in _FLAG_KEYS if flags.get(name) is not None)]


def run_settings(config: str | Path | None = None, task: str | None = None,
                 overrides: Sequence[str] = ()) -> Config:
    """The Config of one run: `config` (a packaged name or a file; by default the task's) <- `overrides`.

    The task is `task`, else the file's `eval.task` when a file is given, else exploration; the episode
    set follows the task. A method that does not solve the task, or an unknown planner, is a ValueError.
    """
    base = config or ("pointnav" if task == "pointnav" else "explore")
    cfg = load_config(base, [*overrides, *([f"eval.task={task}"] if task else [])])
    task = task or (cfg.eval.task if config is not None else "explore")
    cfg.eval.task = task
    if task == "pointnav" and cfg.eval.episode_set == "explore":
        cfg.eval.episode_set = "pointnav-hard"
    if task == "explore":
        cfg.eval.episode_set = "explore"
    get_method(cfg.policy.method, task)
    from planners import check_planner

    check_planner(cfg.planner.name, cfg.planner.params, cfg.planner.candidates_from)
    return cfg


def load_run_episodes(cfg: Config, path: str | Path, count: int | None = None) -> list[Episode]:
    """The episodes of a stored episode file (the first `count` when given), checked against `cfg`."""
    episodes = load_episodes(path, cfg)
    return episodes[:count] if count else episodes


def generate_run_episodes(cfg: Config, per_scene: int = 1) -> list[Episode]:
    """`cfg.eval.episodes` episodes of `cfg.eval.episode_set`, `per_scene` in each scene of `cfg.eval.scenes`.

    A single scene or floor plan holds all of them; a scene with no valid episode is skipped with a warning.
    """
    per_scene = max(1, per_scene)
    wanted = cfg.eval.episodes
    n_scenes = -(-wanted // per_scene)
    names = resolve_scenes(cfg.eval.scenes, count=n_scenes if ":" not in cfg.eval.scenes else None)
    if len(names) < n_scenes and names:
        per_scene = -(-wanted // len(names))
    episodes = []
    for name in names:
        geometry = SceneGeometry.from_scene(load_scene(name, cfg.scene), cfg)
        found = generate_scene_episodes(geometry, cfg.eval.episode_set, per_scene, seed=cfg.seed, config=cfg)
        if not found:
            print(f"warning: scene '{name}' yields no '{cfg.eval.episode_set}' episode; skipped",
                  file=sys.stderr)
        episodes.extend(found)
    return episodes[:wanted]


def check_first_scene(cfg: Config, episodes: Sequence[Episode]) -> None:
    """Fail fast, before any episode runs: the first episode's scene must load from its source, fit
    `scene.max_memory_gb` and the agent's map (`mapping.global_shape`); a ValueError line if not. The
    other episodes are checked as they start (a failure is that episode's error)."""
    first = episodes[0]
    scene = load_scene(first.source, cfg.scene)
    check_scene_memory(scene, cfg)
    check_map_holds(cfg, scene, first.start_pose[:2], scene_map_shape(cfg, scene))


def episode_jobs(episodes: Sequence[Episode], out: Path, viz: bool = False,
                 video: bool = False) -> list[dict]:
    """Runner jobs keyed 'scene/episode_id', with the figure / GIF paths under `out` when asked for."""
    jobs = []
    for ep in episodes:
        key = f"{ep.scene}/{ep.episode_id}"
        job = {"key": key, "episode": episode_to_dict(ep)}
        stem = Path(key.replace("/", "_").replace(":", "-").replace("*", "")).name
        if viz:
            job["viz"] = str(out / "viz" / f"{stem}.png")
        if video:
            job["video"] = str(out / "video" / f"{stem}.gif")
        jobs.append(job)
    return jobs


def run_config(cfg: Config, episodes: Sequence[Episode], out: str | Path, viz: bool = False,
               video: bool = False, ray_address: str | None = None, command: str = "",
               overwrite: bool = False) -> list[dict]:
    """Run (or resume) `episodes` under `cfg` into `out`; returns every episode's result in episode order.

    Writes out/config.yaml and out/run.json first, out/episodes.jsonl as episodes end and
    out/summary.json (with `command`, the command line that reproduces the run) at the end, or with
    what finished when Ctrl-C raises `runner.Interrupted`. A directory of another run is a ValueError
    unless `overwrite` (see the module's docstring).
    """
    if not episodes:
        raise ValueError("no episodes to run")
    check_first_scene(cfg, episodes)
    out = ensure_directory(Path(out), "run directory")
    identity = run_identity(cfg, episodes)
    if overwrite:
        move_aside(out)
        ensure_directory(out, "run directory")
    else:
        check_run_dir(out, cfg, identity)
    (out / "config.yaml").write_text(dump_config(cfg))
    (out / RUN_FILE).write_text(json.dumps(identity, indent=2) + "\n")
    pointnav = cfg.eval.task == "pointnav"
    keys = ("success", "spl") if pointnav else ("final_coverage_m2", "final_map_accuracy_m2")
    try:
        results = run_jobs(episode_job, cfg.model_dump(mode="json"), episode_jobs(episodes, out, viz, video),
                           out / "episodes.jsonl", backend=cfg.eval.backend, workers=cfg.eval.workers,
                           ray_address=ray_address, progress_keys=keys)
    except Interrupted as stop:
        _write_summary(out, summarize(stop.results, cfg, command=command), stop.total)
        raise
    _write_summary(out, summarize(results, cfg, command=command))
    return results


def _write_summary(out: Path, summary: dict, interrupted_of: int | None = None) -> None:
    if interrupted_of is not None:  # a partial summary says so: what finished, of how many
        summary["interrupted"] = {"finished": summary["episodes"], "of": interrupted_of}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))


# ----------------------------------------------------------------------------------------------
# Identity: one directory, one run
# ----------------------------------------------------------------------------------------------
RUN_FORMAT = 2  # 1: config.yaml + episodes.jsonl without run.json (no identity check possible)
RUN_FILE = "run.json"
_AFRESH = " (use --overwrite to start afresh)"
# Settings that decide where and how fast episodes run, never what they give: the run directory's own
# path (it may be moved); the backend and worker count (each episode is seeded from its own id,
# whatever process runs it); torch's thread count (threads share out the ensemble's work: its outputs
# stay bit-identical, 1 vs 2 threads); the memory limit (it refuses scenes, never changes an episode).
# A run directory resumes across them, a report row may mix them.
RESULT_NEUTRAL_KEYS = ("eval.out", "eval.backend", "eval.workers", "predictor.threads", "scene.max_memory_gb")
_ABSENT = object()


def first_difference(old: dict, new: dict, allowed: Sequence[str] = ()) -> str | None:
    """The first dotted key of two flat configs (`new`'s order, then `old`'s) whose values differ, leaving
    out `RESULT_NEUTRAL_KEYS` and keys that start with one of the `allowed` prefixes; None if none."""
    for key in [*new, *(k for k in old if k not in new)]:
        if key in RESULT_NEUTRAL_KEYS or key.startswith(tuple(allowed)):
            continue
        if old.get(key, _ABSENT) != new.get(key, _ABSENT):
            return key
    return None


def flatten_config(tree: dict, prefix: str = "") -> dict:
    """A nested settings tree as {dotted key: value}."""
    out = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        out.update(flatten_config(v, name + ".") if isinstance(v, dict) else {name: v})
    return out


def run_identity(cfg: Config, episodes: Sequence[Episode]) -> dict:
    """What run.json stores: the format, the task and the episode set (its size and digest)."""
    entries = sorted((f"{ep.scene}/{ep.episode_id}", episode_to_dict(ep)) for ep in episodes)
    text = json.dumps([{"key": key, "episode": d} for key, d in entries], sort_keys=True)
    return {"format": RUN_FORMAT, "task": cfg.eval.task, "episodes": len(entries),
            "episodes_sha256": hashlib.sha256(text.encode()).hexdigest()}


def check_run_dir(out: Path, cfg: Config, identity: dict | None = None) -> None:
    """A ValueError naming the first difference when `out` holds another run than `cfg` (and the
    episode set of `identity`, when given) would write; None when it is fresh or the same run."""
    if not ((out / "config.yaml").exists() or (out / "episodes.jsonl").exists() or (out / RUN_FILE).exists()):
        return
    stored = stored_identity(out)
    old, new = _stored_settings(out), flatten_config(yaml.safe_load(dump_config(cfg)))
    key = first_difference(old, new)  # a rerun may change only RESULT_NEUTRAL_KEYS
    if key is not None:
        raise ValueError(f"run directory '{out}' holds {key}={_show(old.get(key, _ABSENT))}, this run has "
                         f"{key}={_show(new.get(key, _ABSENT))}{_AFRESH}")
    if stored.get("task") != cfg.eval.task:
        raise ValueError(f"run directory '{out}' holds task {stored.get('task')}, this run has task "
                         f"{cfg.eval.task}{_AFRESH}")
    if identity is not None and stored.get("episodes_sha256") != identity["episodes_sha256"]:
        held = f"{stored.get('episodes')} episodes, sha256 {str(stored.get('episodes_sha256'))[:12]}"
        wanted = f"{identity['episodes']} episodes, sha256 {identity['episodes_sha256'][:12]}"
        raise ValueError(f"run directory '{out}' holds another episode set ({held}), this run has {wanted}"
                         f"{_AFRESH}")


def _show(value) -> str:
    if value is _ABSENT:
        return "(not set)"
    return value if isinstance(value, str) else json.dumps(value)


def stored_identity(out: Path) -> dict:
    """The identity `out`'s run.json records (a ValueError naming what is wrong when it has none)."""
    path = out / RUN_FILE
    if not path.is_file():
        raise ValueError(f"run directory '{out}' was written before run directories recorded their identity "
                         f"(no {RUN_FILE}){_AFRESH}")
    try:
        stored = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"run directory '{out}' has a damaged {RUN_FILE} ({e}){_AFRESH}") from None
    if not isinstance(stored, dict) or stored.get("format") != RUN_FORMAT:
        found = stored.get("format") if isinstance(stored, dict) else None
        raise ValueError(f"run directory '{out}' has run format {found}, this version writes {RUN_FORMAT}"
                         f"{_AFRESH}")
    return stored


def _stored_settings(out: Path) -> dict:
    path = out / "config.yaml"
    if not path.is_file():
        raise ValueError(f"run directory '{out}' has {RUN_FILE} but no config.yaml{_AFRESH}")
    return flatten_config(load_yaml(path, "run config"))


def move_aside(out: Path) -> Path | None:
    """Move a non-empty `out` to OUT.old-N (the first free N) and say so; never deletes anything."""
    if not out.is_dir() or not any(out.iterdir()):
        return None
    if out.resolve() in (Path.cwd(), *Path.cwd().parents):  # the new run would land in the moved folder
        raise ValueError(f"--overwrite cannot move aside '{out}': it holds the working directory")
    n = 1
    while (aside := out.with_name(f"{out.name}.old-{n}")).exists():
        n += 1
    try:
        out.rename(aside)
    except OSError as e:
        raise ValueError(f"--overwrite cannot move '{out}' aside to '{aside}': {e.strerror or e}") from None
    print(f"moved the old contents of '{out}' to '{aside}'", file=sys.stderr)
    return aside


def ensure_directory(path: Path, what: str) -> Path:
    """`path` as an existing directory (created with its parents here), or one ValueError line."""
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} '{path}' is an existing file, not a directory")
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ValueError(f"{what} '{path}' cannot be created: '{blocking}' is a file")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{what} '{path}' cannot be created: {e.strerror or e}") from None
    return path
