"""The paper's Tables I-IV on the embedded `test` split: the plan of runs, running it, its report.

    plan = make_plan(SIZES["full"], Path("runs/eval"))     # what `upen-eval --out runs/eval` runs
    execute(plan)
    build_report("runs/eval")

Every (task, method, setting) is one run directory under the suite's folder, on episodes stored once
in OUT/episodes/*.json.gz, so every method sees the same episodes and a killed suite resumes where it
stopped when run again. Each run is built as a `Config` and run through `eval.run_dir.run_config`;
OUT/suite.json records, per run, the `upen-run` command line that reproduces it by hand. Tables I
and II come from the same exploration runs (map snapshots at two steps of one episode). Methods that
need the predictor weights are skipped, with the reason in the report, until the weights file exists.

Writes OUT/report.md, OUT/report.json, OUT/figures/*.png and OUT/suite.json (the plan, which
`upen-report OUT` reads to rebuild the same report).
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from upen_pipeline.config import Config, load_config
from upen_pipeline.eval import report, report_files
from upen_pipeline.eval.plots import plot_curves
from upen_pipeline.eval.run_dir import load_run_episodes, run_config, run_overrides, run_settings
from upen_pipeline.eval.summary import format_summary, summarize
from upen_pipeline.mapping.predictor import resolve_weights_path
from upen_pipeline.policies.registry import get_method
from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.episodes import (
    generate_scene_episodes,
    read_episode_file,
    save_episodes,
    table_iv_stats,
)
from upen_pipeline.sim.geodesic import SceneGeometry

RUN_COMMAND = "python -m upen_pipeline.cli.run"
SPLIT = "test"


@dataclass(frozen=True)
class SuiteSize:
    """How much of the test split one suite runs (one episode per scene), and which methods."""

    name: str
    explore_episodes: int
    explore_steps: int
    snapshots: tuple[int, int]  # Table I (map quality) and Table II (coverage) steps, of one run
    pointnav_episodes: int  # per episode set
    pointnav_steps: int
    noisy_explore_episodes: int
    noisy_pointnav_episodes: int
    # The suite's choice of methods, in the paper's row order (baselines first, UPEN last).
    explore_methods: tuple[str, ...] = ("random", "fbe-observed", "fbe", "upen-random", "upen")
    pointnav_methods: tuple[str, ...] = ("direct", "upen-occ", "upen-greedy", "upen")
    noisy_explore_methods: tuple[str, ...] = ("fbe", "upen")
    noisy_pointnav_methods: tuple[str, ...] = ("direct", "upen")
    backend: str = "process"
    # torch threads per worker: the process backend already runs one worker per core, and more threads
    # per worker oversubscribe the cores, which slows ensemble inference down many times over.
    predictor_threads: int = 1


# `full` is sized to finish in one sitting on a small CPU machine. Episode costs differ a lot: UPEN
# exploration runs the ensemble every step and costs several FBE / random-walk episodes, and a failing
# point-goal episode is the dearest of all (it replans until its step budget ends), so the episode
# counts stay small and a killed suite resumes. The noisy suite runs six exploration runs (noise-free,
# odometry, slam x FBE, UPEN) to Table I's step only and four point-goal runs (direct, UPEN x
# noise-free, slam), 10 episodes each: the sizes the noisy-setting targets are set on.
SIZES = {
    "full": SuiteSize("full", explore_episodes=6, explore_steps=1000, snapshots=(500, 1000),
                      pointnav_episodes=8, pointnav_steps=500, noisy_explore_episodes=10,
                      noisy_pointnav_episodes=10),
    "quick": SuiteSize("quick", explore_episodes=1, explore_steps=40, snapshots=(20, 40), pointnav_episodes=1,
                       pointnav_steps=40, noisy_explore_episodes=1, noisy_pointnav_episodes=1,
                       explore_methods=("fbe", "upen"), backend="serial"),
}


@dataclass
class RunSpec:
    """One run directory of the suite: the config it starts from, what it changes, where it writes."""

    name: str
    table: str  # "explore" (Tables I, II) or "pointnav" (Table III)
    task: str
    method: str
    config: str  # a packaged config name
    episode_file: str
    steps: int
    seed: int
    out: str
    backend: str
    workers: int
    sets: list[str] = field(default_factory=list)  # further dotted overrides, applied before the flags
    skip: str = ""  # why it is not run (e.g. no weights); empty = run it
    status: str = ""  # after running: "ok", "failed episodes", "error: ..."

    def settings(self) -> Config:
        """The run's Config, built exactly as `upen-run` builds it from `argv`."""
        overrides = run_overrides(self.sets, method=self.method, steps=self.steps, seed=self.seed,
                                  out=self.out, backend=self.backend, workers=self.workers)
        return run_settings(self.config, self.task, overrides)

    @property
    def argv(self) -> list[str]:
        """The `upen-run` arguments that give the same settings: what reproduces this run by hand."""
        argv = ["--config", self.config, "--task", self.task, "--method", self.method, "--episode-file",
                self.episode_file, "--steps", str(self.steps), "--seed", str(self.seed), "--out", self.out,
                "--backend", self.backend, "--workers", str(self.workers)]
        for override in self.sets:
            argv += ["--set", override]
        return argv

    @property
    def command(self) -> str:
        return f"{RUN_COMMAND} {shlex.join(self.argv)}"


@dataclass
class SuitePlan:
    """Every run of one suite, and the episode files (and their Table IV statistics) they share."""

    size: SuiteSize
    noisy: bool
    seed: int
    out: Path
    runs: list[RunSpec] = field(default_factory=list)
    episode_files: dict = field(default_factory=dict)  # "<set>-<count>" -> path
    episode_stats: dict = field(default_factory=dict)  # set name -> table_iv_stats


# ----------------------------------------------------------------------------------------------
# Episodes: generated once per set, stored, shared by every method
# ----------------------------------------------------------------------------------------------
def episode_file_path(out: Path, set_name: str, count: int, seed: int) -> Path:
    return out / "episodes" / f"{set_name}-{SPLIT}-{count}-seed{seed}.json.gz"


def make_episode_file(out: Path, set_name: str, count: int, seed: int, config: Config) -> Path:
    """OUT/episodes/<set>-test-<count>-seed<seed>.json.gz: `count` episodes, one per test scene.

    Scenes are taken in order (test:0, test:1, ...); a scene with no valid episode of the set (e.g. no
    U-turn for pointnav-hard) is passed over, up to 4x `count` + 8 scenes. An existing file is reused.
    """
    path = episode_file_path(out, set_name, count, seed)
    if path.is_file():
        return path
    episodes, scanned = [], 0
    while len(episodes) < count and scanned < 4 * count + 8:
        name = f"{SPLIT}:{scanned}"
        scanned += 1
        geometry = SceneGeometry.from_scene(load_scene(name, config.scene), config)
        episodes += generate_scene_episodes(geometry, set_name, 1, seed=seed, config=config,
                                            id_offset=len(episodes))
    if len(episodes) < count:
        print(f"warning: only {len(episodes)} of {count} '{set_name}' episodes in {scanned} scenes",
              file=sys.stderr)
    if not episodes:
        raise ValueError(f"no '{set_name}' episode found in {scanned} '{SPLIT}' scenes")
    save_episodes(episodes, path, config.policy.success_radius, episode_set=set_name, split=SPLIT, seed=seed,
                  scenes_scanned=scanned)
    return path


# ----------------------------------------------------------------------------------------------
# The plan: which runs, with which settings
# ----------------------------------------------------------------------------------------------
def weights_available(config: Config) -> tuple[bool, str]:
    path = resolve_weights_path(config.predictor.weights)
    if path.is_file():
        return True, ""
    return False, f"predictor weights '{path}' do not exist yet (make train)"


class _PlanBuilder:
    """Adds the suite's runs to a plan, creating (or, with `generate=False`, only naming) episode files."""

    def __init__(self, plan: SuitePlan, backend: str, workers: int, generate: bool):
        self.plan, self.backend, self.workers, self.generate = plan, backend, workers, generate
        self.have_weights, self.why_not = weights_available(load_config("default"))

    def episodes(self, set_name: str, count: int, config_name: str) -> Path:
        plan, key = self.plan, f"{set_name}-{count}"
        if key not in plan.episode_files:
            plan.episode_files[key] = (
                make_episode_file(plan.out, set_name, count, plan.seed, load_config(config_name))
                if self.generate else episode_file_path(plan.out, set_name, count, plan.seed))
        return plan.episode_files[key]

    def add(self, name: str, task: str, method: str, config: str, episodes: tuple[str, int], steps: int,
            extra: list[str]) -> None:
        plan = self.plan
        sets = [f"predictor.threads={plan.size.predictor_threads}", *extra]
        episode_file = str(self.episodes(*episodes, config))
        spec = RunSpec(name, task, task, method, config, episode_file, steps, plan.seed, str(plan.out / name),
                       self.backend, self.workers, sets)
        if get_method(method).predictor and not self.have_weights:
            spec.skip = self.why_not
        plan.runs.append(spec)

    def explore_runs(self) -> None:
        size, noisy = self.plan.size, self.plan.noisy
        methods = size.noisy_explore_methods if noisy else size.explore_methods
        episodes = ("explore", size.noisy_explore_episodes if noisy else size.explore_episodes)
        steps = size.snapshots[0] if noisy else size.explore_steps  # noisy: Table I's step only
        snaps = f"eval.snapshots=[{', '.join(str(t) for t in size.snapshots if t <= steps)}]"
        for method in methods:  # noise-free Tables I / II (beside the noisy numbers with --noisy)
            self.add(f"explore-{method}", "explore", method, "explore", episodes, steps, [snaps])
        if noisy:
            for method in size.noisy_explore_methods:
                for mode in ("odometry", "slam"):
                    self.add(f"explore-{method}-noisy-{mode}", "explore", method, "noisy", episodes, steps,
                             [snaps, f"slam.mode={mode}"])

    def pointnav_runs(self) -> None:
        size = self.plan.size
        steps = size.pointnav_steps
        if self.plan.noisy:  # noise-free beside noisy, on the same episodes
            episodes = ("pointnav-hard", size.noisy_pointnav_episodes)
            extra = ["eval.episode_set=pointnav-hard", f"eval.snapshots=[{steps}]"]
            for method in size.noisy_pointnav_methods:
                self.add(f"pointnav-hard-{method}", "pointnav", method, "pointnav", episodes, steps, extra)
                self.add(f"pointnav-hard-{method}-noisy-slam", "pointnav", method, "noisy", episodes, steps,
                         extra)
            return
        for set_name in ("pointnav", "pointnav-hard"):
            extra = [f"eval.episode_set={set_name}", f"eval.snapshots=[{steps}]"]
            for method in size.pointnav_methods:
                self.add(f"{set_name}-{method}", "pointnav", method, "pointnav",
                         (set_name, size.pointnav_episodes), steps, extra)

    def episode_stats(self) -> None:
        for key, path in self.plan.episode_files.items():
            set_name = key.rsplit("-", 1)[0]
            if set_name != "explore" and path.is_file():
                stats = table_iv_stats(read_episode_file(path)[0])
                self.plan.episode_stats[f"{set_name} ({SPLIT} split)"] = stats


def make_plan(size: SuiteSize, out: Path, noisy: bool = False, seed: int = 0, backend: str | None = None,
              workers: int | None = None, generate: bool = True) -> SuitePlan:
    """Every run of the suite; `generate=False` names the episode files without creating them."""
    plan = SuitePlan(size, noisy, seed, Path(out))
    backend = backend or size.backend
    workers = workers if workers is not None else (min(2, os.cpu_count() or 1) if backend != "serial" else 0)
    builder = _PlanBuilder(plan, backend, workers, generate)
    builder.explore_runs()
    builder.pointnav_runs()
    builder.episode_stats()
    return plan


# ----------------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------------
# Settings that never change an episode's result: a directory resumes across them.
_RESULT_NEUTRAL = {"eval.episodes", "eval.out", "eval.backend", "eval.workers"}


def _conflict(spec: RunSpec, wanted: Config) -> str:
    """Why the run directory cannot be resumed with these settings ('' when it can)."""
    run_dir = Path(spec.out)
    if not (run_dir / "config.yaml").is_file():
        return ""
    old = report.load_run(run_dir).config
    flat_old, flat_new = report.flatten_config(old), report.flatten_config(wanted.model_dump(mode="json"))
    diff = sorted(k for k in flat_old.keys() | flat_new.keys()
                  if k not in _RESULT_NEUTRAL and flat_old.get(k) != flat_new.get(k))
    if not diff:
        return ""
    shown = ", ".join(f"{k}: {flat_old.get(k)} -> {flat_new.get(k)}" for k in diff[:4])
    return (f"'{run_dir}' holds results of another config ({shown}); use another --out or delete that "
            "directory")


def _weights_check(spec: RunSpec) -> str:
    """Predicting methods: the weights must be those the run directory started with."""
    if not get_method(spec.method).predictor:
        return ""
    run_dir = Path(spec.out)
    digest = hashlib.sha256(resolve_weights_path("default").read_bytes()).hexdigest()
    stamp = run_dir / "weights.sha256"
    if stamp.is_file() and stamp.read_text().strip() != digest and (run_dir / "episodes.jsonl").is_file():
        return (f"'{run_dir}' was run with other predictor weights (sha256 "
                f"{stamp.read_text().strip()[:12]}...); use another --out or delete that directory")
    run_dir.mkdir(parents=True, exist_ok=True)
    stamp.write_text(digest + "\n")
    return ""


def run_spec(spec: RunSpec) -> str:
    """Run (or resume) one run directory; its status ("ok" or "failed episodes")."""
    cfg = spec.settings()
    problem = _conflict(spec, cfg) or _weights_check(spec)
    if problem:
        raise ValueError(problem)
    run_dir = Path(spec.out)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "command.txt").write_text(spec.command + "\n")
    results = run_config(cfg, load_run_episodes(cfg, spec.episode_file), run_dir, command=spec.command)
    print(format_summary(summarize(results, cfg, spec.command)))
    return "ok" if all(r.get("status") == "ok" for r in results) else "failed episodes"


def execute(plan: SuitePlan) -> None:
    """Run (or resume) every runnable spec in order; each records its own status, none stops the rest."""
    for i, spec in enumerate(plan.runs, 1):
        head = f"[{i}/{len(plan.runs)}] {spec.name}"
        if spec.skip:
            spec.status = f"skipped: {spec.skip}"
            print(f"{head}: {spec.status}", file=sys.stderr)
            continue
        print(f"{head}: {spec.command}", file=sys.stderr)
        try:
            spec.status = run_spec(spec)
        except (ValueError, FileNotFoundError, RuntimeError, ImportError) as e:
            spec.status = f"error: {type(e).__name__}: {e}"
            print(f"{head}: {spec.status}", file=sys.stderr)


def save_plan(plan: SuitePlan, command: str) -> Path:
    data = {"command": command, "size": asdict(plan.size), "noisy": plan.noisy, "seed": plan.seed,
            "episode_files": {k: str(v) for k, v in plan.episode_files.items()},
            "episode_stats": plan.episode_stats,
            "runs": [asdict(s) | {"argv": s.argv, "command": s.command} for s in plan.runs]}
    path = plan.out / "suite.json"
    path.write_text(json.dumps(report_files.json_safe(data), indent=2))
    return path


# ----------------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------------
def _stored_run_dir(spec: dict) -> Path:
    """A stored run's directory (suite.json files written before `out` was stored name it in argv)."""
    if spec.get("out"):
        return Path(spec["out"])
    return Path(spec["argv"][spec["argv"].index("--out") + 1])


def _method_order(size: dict, *keys: str) -> list[str]:
    """The suite's methods of the given size fields, first appearance first (the paper's row order)."""
    return list(dict.fromkeys(m for key in keys for m in size.get(key, ())))


def _stored_runs(meta: dict) -> tuple[list[report.Run], list[str]]:
    """The suite's runs that have results, and a note for each one that has none or failed."""
    runs, notes = [], []
    for spec in meta["runs"]:
        run_dir = _stored_run_dir(spec)
        if spec.get("skip"):
            notes.append(f"{spec['name']} not run: {spec['skip']}")
            continue
        if not (run_dir / "config.yaml").is_file():
            notes.append(f"{spec['name']} not run yet ({spec.get('status') or 'no results'})")
            continue
        run = report.load_run(run_dir)
        run.command = run.command or spec["command"]
        runs.append(run)
        if spec.get("status", "").startswith("error"):
            notes.append(f"{spec['name']}: {spec['status']}")
    return runs, notes


def _curve_figures(suite_dir: Path, explore: list[report.Run]) -> list[Path]:
    figures = []
    for setting in sorted({r.setting for r in explore}):
        groups = {r.row_label: r.ok for r in explore if r.setting == setting}
        slug = setting.replace(", ", "-").replace(" ", "-")
        for key, name in (("coverage_m2", "coverage"), ("map_accuracy_m2", "map_accuracy")):
            f = plot_curves(groups, key, suite_dir / "figures" / f"{name}_{slug}.png",
                            f"{name.replace('_', ' ')} vs step, {setting}")
            if f is not None:
                figures.append(f)
    return figures


def build_report(suite_dir: str | Path) -> tuple[Path, Path]:
    """OUT/report.md + .json and OUT/figures/ from OUT/suite.json and whatever the runs have finished."""
    suite_dir = Path(suite_dir)
    meta_path = suite_dir / "suite.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"'{suite_dir}' has no suite.json (not a suite directory of upen-eval)")
    meta = json.loads(meta_path.read_text())
    size = meta["size"]
    runs, notes = _stored_runs(meta)
    explore = [r for r in runs if r.task == "explore"]
    pointnav = [r for r in runs if r.task == "pointnav"]
    explore_order = _method_order(size, "explore_methods", "noisy_explore_methods")
    pointnav_order = _method_order(size, "pointnav_methods", "noisy_pointnav_methods")
    t_map, t_cov = size["snapshots"]
    if meta.get("noisy"):
        t_cov = t_map  # the noisy suite runs exploration to Table I's step only
    tables = []
    if explore:
        tables += [report.map_quality_table(explore, t_map, explore_order),
                   report.coverage_table(explore, t_cov, explore_order)]
    if pointnav:
        tables.append(report.pointnav_table(pointnav, order=pointnav_order))
    if meta.get("episode_stats"):
        tables.append(report.episode_stats_table(meta["episode_stats"]))
    tables += report.comparison_tables(runs)
    title = f"UPEN evaluation ({'noisy' if meta.get('noisy') else 'noise-free'}, size '{size['name']}')"
    extra = {"size": size, "episode_files": meta.get("episode_files", {})}
    return report_files.write_report(suite_dir / "report", title, tables, runs, meta.get("command", ""),
                                     extra, _curve_figures(suite_dir, explore), notes)
