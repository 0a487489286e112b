"""`python -m upen_pipeline.eval.suite`: the paper's Tables I-IV on the embedded `test` split.

    python -m upen_pipeline.eval.suite --out runs/eval            # make eval
    python -m upen_pipeline.eval.suite --out runs/eval-noisy --noisy
    python -m upen_pipeline.eval.suite --out /tmp/eval --quick    # smoke size (tests, CI)

Every (task, method, setting) is one `python -m upen_pipeline.run` invocation into its own directory
under --out, on episodes stored once in OUT/episodes/*.json.gz, so every method sees the same
episodes and a killed suite resumes where it stopped when run again. Tables I and II come from the
same exploration runs (map snapshots at two steps of one episode). Methods that need the predictor
weights are skipped, with the reason in the report, until the weights file exists.

Writes OUT/report.md, OUT/report.json, OUT/figures/*.png and OUT/suite.json (the plan, which
`python -m upen_pipeline.report OUT` reads to rebuild the same report).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from upen_pipeline import run as run_cli
from upen_pipeline.policies.registry import get_method
from upen_pipeline.config import Config, load_config
from upen_pipeline.eval import report
from upen_pipeline.eval.plots import plot_curves
from upen_pipeline.mapping.predictor import resolve_weights_path
from upen_pipeline.sim.episodes import (
    generate_scene_episodes,
    read_episode_file,
    save_episodes,
    table_iv_stats,
)
from upen_pipeline.sim.geodesic import SceneGeometry
from upen_pipeline.sim.scenes import load_scene

SPLIT = "test"


@dataclass(frozen=True)
class SuiteSize:
    """How much of the test split one suite runs (one episode per scene)."""

    name: str
    explore_episodes: int
    explore_steps: int
    snapshots: tuple[int, int]  # Table I (map quality) and Table II (coverage) steps, of one run
    pointnav_episodes: int  # per episode set
    pointnav_steps: int
    noisy_explore_episodes: int
    noisy_pointnav_episodes: int
    explore_methods: tuple[str, ...] = ("random", "fbe", "upen")
    pointnav_methods: tuple[str, ...] = ("direct", "upen-occ", "upen-greedy", "upen")
    noisy_explore_methods: tuple[str, ...] = ("fbe", "upen")
    noisy_pointnav_methods: tuple[str, ...] = ("direct", "upen")
    backend: str = "process"
    # torch threads per worker: 2 threads on 2 shared cores made one ensemble inference 50 -> 760 ms.
    predictor_threads: int = 1


# Sized from measured episode times (2 workers on the 2-core machine, load average ~6 from other
# jobs): T=1000 exploration ~65 s per episode for FBE / random walk, ~170 s for UPEN; point-goal 5-50 s
# per episode, but ~220 s for one that fails (it replans every step until T=500). `full` took ~44 min
# at 8 / 10 episodes: 6 / 8 is ~30 min there, less on a quiet machine. The noisy suite runs six
# exploration runs (noise-free, odometry, slam x FBE, UPEN) to T = 500 only and four point-goal runs
# (direct, UPEN x noise-free, slam), 10 episodes each: the sizes the noisy-setting targets are set on.
SIZES = {
    "full": SuiteSize("full", explore_episodes=6, explore_steps=1000, snapshots=(500, 1000), pointnav_episodes=8,
                      pointnav_steps=500, noisy_explore_episodes=10, noisy_pointnav_episodes=10),
    "quick": SuiteSize("quick", explore_episodes=1, explore_steps=40, snapshots=(20, 40), pointnav_episodes=1,
                       pointnav_steps=40, noisy_explore_episodes=1, noisy_pointnav_episodes=1,
                       explore_methods=("fbe", "upen"), backend="serial"),
}


@dataclass
class RunSpec:
    """One run directory of the suite and the run-CLI arguments that produce it."""

    name: str
    table: str  # "explore" (Tables I, II) or "pointnav" (Table III)
    method: str
    argv: list[str]
    skip: str = ""  # why it is not run (e.g. no weights); empty = run it
    status: str = ""  # after running: "ok", "failed episodes", "error: ..."

    @property
    def command(self) -> str:
        return "python -m upen_pipeline.run " + shlex.join(self.argv)


@dataclass
class Plan:
    size: SuiteSize
    noisy: bool
    seed: int
    out: Path
    runs: list[RunSpec] = field(default_factory=list)
    episode_files: dict = field(default_factory=dict)  # set name -> path
    episode_stats: dict = field(default_factory=dict)  # set name -> table_iv_stats


# ----------------------------------------------------------------------------------------------
# Episodes: generated once per set, stored, shared by every method
# ----------------------------------------------------------------------------------------------
def make_episode_file(out: Path, set_name: str, count: int, seed: int, config: Config) -> Path:
    """OUT/episodes/<set>-test-<count>-seed<seed>.json.gz: `count` episodes, one per test scene.

    Scenes are taken in order (test:0, test:1, ...); a scene with no valid episode of the set (e.g. no
    U-turn for pointnav-hard) is passed over, up to 4x `count` + 8 scenes. An existing file is reused.
    """
    path = out / "episodes" / f"{set_name}-{SPLIT}-{count}-seed{seed}.json.gz"
    if path.is_file():
        return path
    episodes, scanned = [], 0
    while len(episodes) < count and scanned < 4 * count + 8:
        name = f"{SPLIT}:{scanned}"
        scanned += 1
        geometry = SceneGeometry.from_scene(load_scene(name, config.scene), config)
        episodes += generate_scene_episodes(geometry, set_name, 1, seed=seed, config=config, id_offset=len(episodes))
    if len(episodes) < count:
        print(f"warning: only {len(episodes)} of {count} '{set_name}' episodes in {scanned} scenes", file=sys.stderr)
    if not episodes:
        raise ValueError(f"no '{set_name}' episode found in {scanned} '{SPLIT}' scenes")
    save_episodes(episodes, path, config.policy.success_radius, episode_set=set_name, split=SPLIT, seed=seed,
                  scenes_scanned=scanned)
    return path


# ----------------------------------------------------------------------------------------------
# The plan: which runs, with which arguments
# ----------------------------------------------------------------------------------------------
def weights_available(config: Config) -> tuple[bool, str]:
    path = resolve_weights_path(config.predictor.weights)
    if path.is_file():
        return True, ""
    return False, f"predictor weights '{path}' do not exist yet (make train)"


def _run_argv(plan: Plan, name: str, task: str, method: str, config: str, episode_file: Path, steps: int,
              extra: list[str], backend: str, workers: int) -> list[str]:
    argv = ["--config", config, "--task", task, "--method", method, "--episode-file", str(episode_file),
            "--steps", str(steps), "--seed", str(plan.seed), "--out", str(plan.out / name),
            "--backend", backend, "--workers", str(workers)]
    for override in [f"predictor.threads={plan.size.predictor_threads}", *extra]:
        argv += ["--set", override]
    return argv


def make_plan(size: SuiteSize, out: Path, noisy: bool = False, seed: int = 0, backend: str | None = None,
              workers: int | None = None, generate: bool = True) -> Plan:
    """Every run of the suite; `generate=False` names the episode files without creating them."""
    plan = Plan(size, noisy, seed, Path(out))
    backend = backend or size.backend
    workers = workers if workers is not None else (min(2, os.cpu_count() or 1) if backend != "serial" else 0)
    have_weights, why_not = weights_available(load_config("default"))

    def episodes(set_name: str, count: int, config_name: str) -> Path:
        key = f"{set_name}-{count}"
        if key not in plan.episode_files:
            cfg = load_config(config_name)
            path = (make_episode_file(plan.out, set_name, count, seed, cfg) if generate else
                    plan.out / "episodes" / f"{set_name}-{SPLIT}-{count}-seed{seed}.json.gz")
            plan.episode_files[key] = path
        return plan.episode_files[key]

    def add(name, table, task, method, config, set_name, count, steps, extra):
        spec = RunSpec(name, table, method, _run_argv(plan, name, task, method, config,
                                                      episodes(set_name, count, config), steps, extra, backend,
                                                      workers))
        if get_method(method).predictor and not have_weights:
            spec.skip = why_not
        plan.runs.append(spec)

    explore_methods = size.noisy_explore_methods if noisy else size.explore_methods
    n_explore = size.noisy_explore_episodes if noisy else size.explore_episodes
    # The noisy suite runs exploration to Table I's step only (its half of Table I).
    explore_steps = size.snapshots[0] if noisy else size.explore_steps
    snaps = f"eval.snapshots=[{', '.join(str(t) for t in size.snapshots if t <= explore_steps)}]"
    for method in explore_methods:  # noise-free Tables I / II (beside the noisy numbers with --noisy)
        add(f"explore-{method}", "explore", "explore", method, "explore", "explore", n_explore,
            explore_steps, [snaps])
    if noisy:
        for method in size.noisy_explore_methods:
            for mode in ("odometry", "slam"):
                add(f"explore-{method}-noisy-{mode}", "explore", "explore", method, "noisy", "explore", n_explore,
                    explore_steps, [snaps, f"slam.mode={mode}"])
        for method in size.noisy_pointnav_methods:  # noise-free beside noisy, on the same episodes
            for name, config in ((f"pointnav-hard-{method}", "pointnav"),
                                 (f"pointnav-hard-{method}-noisy-slam", "noisy")):
                add(name, "pointnav", "pointnav", method, config, "pointnav-hard", size.noisy_pointnav_episodes,
                    size.pointnav_steps, ["eval.episode_set=pointnav-hard", f"eval.snapshots=[{size.pointnav_steps}]"])
    else:
        for set_name in ("pointnav", "pointnav-hard"):
            for method in size.pointnav_methods:
                add(f"{set_name}-{method}", "pointnav", "pointnav", method, "pointnav", set_name,
                    size.pointnav_episodes, size.pointnav_steps,
                    [f"eval.episode_set={set_name}", f"eval.snapshots=[{size.pointnav_steps}]"])
    for key, path in plan.episode_files.items():
        set_name = key.rsplit("-", 1)[0]
        if set_name != "explore" and path.is_file():
            plan.episode_stats[f"{set_name} ({SPLIT} split)"] = table_iv_stats(read_episode_file(path)[0])
    return plan


# ----------------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------------
_RESULT_NEUTRAL = {"eval.episodes", "eval.out", "eval.backend", "eval.workers"}  # never change an episode's result


def _conflict(spec: RunSpec) -> str:
    """Why the run directory cannot be resumed with this spec ('' when it can)."""
    run_dir = Path(spec.argv[spec.argv.index("--out") + 1])
    stored = run_dir / "config.yaml"
    if not stored.is_file():
        return ""
    wanted = run_cli.configure(run_cli.build_parser().parse_args(spec.argv)).model_dump(mode="json")
    old = report.load_run(run_dir).config
    flat_old, flat_new = report._flatten(old), report._flatten(wanted)
    diff = sorted(k for k in flat_old.keys() | flat_new.keys()
                  if k not in _RESULT_NEUTRAL and flat_old.get(k) != flat_new.get(k))
    if not diff:
        return ""
    shown = ", ".join(f"{k}: {flat_old.get(k)} -> {flat_new.get(k)}" for k in diff[:4])
    return f"'{run_dir}' holds results of another config ({shown}); use another --out or delete that directory"


def _weights_check(spec: RunSpec) -> str:
    """Predicting methods: the weights must be those the run directory started with."""
    if not get_method(spec.method).predictor:
        return ""
    run_dir = Path(spec.argv[spec.argv.index("--out") + 1])
    digest = hashlib.sha256(resolve_weights_path("default").read_bytes()).hexdigest()
    stamp = run_dir / "weights.sha256"
    if stamp.is_file() and stamp.read_text().strip() != digest and (run_dir / "episodes.jsonl").is_file():
        return (f"'{run_dir}' was run with other predictor weights (sha256 {stamp.read_text().strip()[:12]}...); "
                "use another --out or delete that directory")
    run_dir.mkdir(parents=True, exist_ok=True)
    stamp.write_text(digest + "\n")
    return ""


def execute(plan: Plan) -> None:
    """Run (or resume) every runnable spec in order; each records its own status, none stops the rest."""
    for i, spec in enumerate(plan.runs, 1):
        head = f"[{i}/{len(plan.runs)}] {spec.name}"
        if spec.skip:
            spec.status = f"skipped: {spec.skip}"
            print(f"{head}: {spec.status}", file=sys.stderr)
            continue
        print(f"{head}: {spec.command}", file=sys.stderr)
        try:
            problem = _conflict(spec) or _weights_check(spec)
            if problem:
                raise ValueError(problem)
            run_dir = Path(spec.argv[spec.argv.index("--out") + 1])
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "command.txt").write_text(spec.command + "\n")
            code = run_cli.main(spec.argv)
            spec.status = {0: "ok", 1: "failed episodes"}.get(code, f"error: run exited with status {code}")
        except (ValueError, FileNotFoundError, RuntimeError, ImportError) as e:
            spec.status = f"error: {type(e).__name__}: {e}"
            print(f"{head}: {spec.status}", file=sys.stderr)


def save_plan(plan: Plan, command: str) -> Path:
    data = {"command": command, "size": asdict(plan.size), "noisy": plan.noisy, "seed": plan.seed,
            "episode_files": {k: str(v) for k, v in plan.episode_files.items()}, "episode_stats": plan.episode_stats,
            "runs": [asdict(s) | {"command": s.command} for s in plan.runs]}
    path = plan.out / "suite.json"
    path.write_text(json.dumps(report.json_safe(data), indent=2))
    return path


# ----------------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------------
def build_report(suite_dir: str | Path) -> tuple[Path, Path]:
    """OUT/report.md + .json and OUT/figures/ from OUT/suite.json and whatever the runs have finished."""
    suite_dir = Path(suite_dir)
    meta_path = suite_dir / "suite.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"'{suite_dir}' has no suite.json (not an output of upen_pipeline.eval.suite)")
    meta = json.loads(meta_path.read_text())
    size = meta["size"]
    runs, notes = [], []
    for spec in meta["runs"]:
        run_dir = Path(spec["argv"][spec["argv"].index("--out") + 1])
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
    explore = [r for r in runs if r.task == "explore"]
    pointnav = [r for r in runs if r.task == "pointnav"]
    t_map, t_cov = size["snapshots"]
    if meta.get("noisy"):
        t_cov = t_map  # the noisy suite runs exploration to Table I's step only
    tables = []
    if explore:
        tables += [report.map_quality_table(explore, t_map), report.coverage_table(explore, t_cov)]
    if pointnav:
        tables.append(report.pointnav_table(pointnav))
    if meta.get("episode_stats"):
        tables.append(report.episode_stats_table(meta["episode_stats"]))
    tables += report.comparison_tables(runs)
    figures = []
    for setting in sorted({r.setting for r in explore}):
        groups = {r.row_label: r.ok for r in explore if r.setting == setting}
        slug = setting.replace(", ", "-").replace(" ", "-")
        for key, name in (("coverage_m2", "coverage"), ("map_accuracy_m2", "map_accuracy")):
            f = plot_curves(groups, key, suite_dir / "figures" / f"{name}_{slug}.png",
                            f"{name.replace('_', ' ')} vs step, {setting}")
            if f is not None:
                figures.append(f)
    title = f"UPEN evaluation ({'noisy' if meta.get('noisy') else 'noise-free'}, size '{size['name']}')"
    extra = {"size": size, "episode_files": meta.get("episode_files", {})}
    md, js = report.write_report(suite_dir / "report", title, tables, runs, meta.get("command", ""), extra, figures,
                                 notes)
    return md, js


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m upen_pipeline.eval.suite", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="runs/eval", help="suite directory (one run directory per method inside)")
    p.add_argument("--noisy", action="store_true", help="the noisy setting: Table I with odometry / slam poses")
    p.add_argument("--quick", action="store_true", help="smoke size: one short episode per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", choices=("serial", "process", "ray"), default=None)
    p.add_argument("--workers", type=int, default=None)
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    size = SIZES["quick" if args.quick else "full"]
    out = Path(args.out)
    command = "python -m upen_pipeline.eval.suite " + shlex.join(argv)
    try:
        out.mkdir(parents=True, exist_ok=True)
        plan = make_plan(size, out, args.noisy, args.seed, args.backend, args.workers)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    save_plan(plan, command)
    try:
        execute(plan)
    except KeyboardInterrupt:
        save_plan(plan, command)
        print("interrupted: finished episodes are kept; run the same command again to resume", file=sys.stderr)
        return 130
    save_plan(plan, command)
    md, _ = build_report(out)
    print(md.read_text())
    print(f"report: {md} (+ .json, figures/)", file=sys.stderr)
    return 0 if all(s.status in ("ok",) or s.skip for s in plan.runs) else 1


if __name__ == "__main__":
    sys.exit(main())
