"""Per-stage step timing of the pipeline against its speed targets (what `upen-bench` measures).

    results, weights = run_benchmark(load_config("bench"), ("sim", "mapping"))
    targets = checks(results)

Sections: `sim` (one depth frame; scene generation per scene), `mapping` (ensemble inference on one
crop; one mapping update = projection + observed fusion + member fusion), `planning` (one replanning
call on a map built by driving the fixed episode), `slam` (the noisy episode with slam poses: SLAM
per step and the whole step), `episode` (per-stage times over the fixed episode, noise-free), `large`
(the same on the episode's scene drawn at ~400 m^2: step time and map memory against `episode`). Times
are wall ms: median and p95 over repeats; ratios are against a baseline measured in the same process
(the machine may be shared: compare ratios, not absolute numbers). Without the trained weights file
the ensemble is an untrained one of the same architecture, which costs the same to run.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from upen_pipeline.agent import Agent
from upen_pipeline.config import Config
from upen_pipeline.geometry import between
from upen_pipeline.policies.registry import get_method, make_policy
from upen_pipeline.sim.catalog import load_scene, resolve_scenes
from upen_pipeline.sim.env import UpenEnv
from upen_pipeline.sim.episodes import generate_scene_episodes
from upen_pipeline.sim.geodesic import SceneGeometry

SECTIONS = ("sim", "mapping", "planning", "slam", "episode", "large")
LARGE_FOOTPRINT_M2 = (360.0, 400.0)  # the `large` section's floor: the largest the generator draws

# Targets (ms): (section, measurement key, statistic compared, target).
OBJECTIVE_PLANNER = "RRTstar"  # the optimising planner the objective's cost is measured with

TARGETS = (
    ("depth frame", "sim", "render_ms", "median", 5.0),
    ("scene generation per scene", "sim", "scene_generation_ms", "median", 1000.0),
    ("ensemble inference (one crop)", "mapping", "inference_ms", "median", 15.0),
    ("mapping update excl. inference", "mapping", "mapping_update_ms", "median", 25.0),
    ("replanning call", "planning", "upen_plan_ms", "median", 100.0),
    ("replanning call, RRTstar + ensemble objective", "planning", "RRTstar_ensemble_plan_ms", "median",
     150.0),
    ("SLAM per step", "slam", "slam_ms", "median", 15.0),
    ("UPEN explore step, noise-free", "episode", "agent_step_ms", "mean", 40.0),
    ("UPEN explore step, with slam", "slam", "agent_step_ms", "mean", 60.0),
    ("UPEN explore step, ~400 m^2 floor", "large", "agent_step_ms", "mean", 60.0),
)


def stats(values) -> dict:
    v = np.asarray(list(values), dtype=float)
    if len(v) == 0:
        return {"median": float("nan"), "p95": float("nan"), "mean": float("nan"), "n": 0}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "mean": float(v.mean()),
            "n": len(v)}


def _timed(fn, repeats: int, warmup: int = 1) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return out


def _ratio(a: dict, b: dict, stat: str = "median") -> float:
    return float(a[stat] / b[stat]) if b.get(stat) and b[stat] > 0 else float("nan")


# ----------------------------------------------------------------------------------------------
# The ensemble: trained weights when they exist, else an untrained one of the same size
# ----------------------------------------------------------------------------------------------
def bench_ensemble(config: Config):
    """(ensemble, description); timing does not depend on the weight values, behaviour does."""
    from upen_pipeline.mapping.predictor import (
        Ensemble,
        architecture_from_config,
        init_model,
        load_ensemble,
        pack_members,
        resolve_weights_path,
    )

    path = resolve_weights_path(config.predictor.weights)
    if path.is_file():
        return load_ensemble(config), f"trained: {path}"
    arch = architecture_from_config(config.predictor, config.mapping)
    model = pack_members([init_model(arch, config.seed + i) for i in range(config.predictor.members)])
    return Ensemble(model, threads=config.predictor.threads), f"UNTRAINED (no '{path}'): timing only"


def fixed_episode(config: Config):
    """The benchmark's episode: the first explore episode of the first scene of eval.scenes (seeded)."""
    scene = resolve_scenes(config.eval.scenes, count=1)[0]
    geometry = SceneGeometry.from_scene(load_scene(scene, config.scene), config)
    return generate_scene_episodes(geometry, "explore", 1, seed=config.seed, config=config)[0]


def drive(config: Config, ensemble, steps: int, method: str = "upen"):
    """Run the fixed episode for `steps` steps; returns (agent, per-step timing lists, last observation)."""
    config = config.model_copy(deep=True)
    config.policy.method = method
    env = UpenEnv(config, "explore", max_steps=steps + 1)
    agent = Agent(config, "explore", ensemble=ensemble if get_method(method).predictor else None)
    obs, _ = env.reset(seed=config.seed, options={"episode": fixed_episode(config)})
    agent.reset(map_shape=env.map_shape)
    start = env.ground_truth().start_pose
    timing = defaultdict(list)
    for _ in range(steps):
        gt = between(start, env.ground_truth().pose)  # evaluation-side lookup: outside the timed parts
        calls, planned = len(agent.navigator.plan_ms), len(agent.timer.stages["planning"])
        t0 = time.perf_counter()
        action = agent.act(obs, gt_pose=gt)
        t1 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        t2 = time.perf_counter()
        plan_ms = sum(agent.navigator.plan_ms[calls:])
        planning = agent.timer.stages["planning"]
        stage_plan = planning[-1] if len(planning) > planned else 0.0
        timing["agent_step_ms"].append((t1 - t0) * 1e3)
        timing["sim_step_ms"].append((t2 - t1) * 1e3)
        timing["planning_per_step_ms"].append(plan_ms)
        timing["control_excl_planning_ms"].append(agent.timer.stages["control"][-1] - (plan_ms - stage_plan))
        if terminated or truncated:
            break
    return agent, timing, obs


def map_mib(mapper) -> float:
    """MiB of the arrays the mapper holds: the observed map, the member maps and the masks."""
    parts = [vars(part) for part in (mapper, mapper.observed, mapper.maps) if part is not None]
    arrays = [v for attrs in parts for v in attrs.values() if isinstance(v, np.ndarray)]
    return float(sum(a.nbytes for a in arrays) / 2**20)


def episode_report(agent: Agent, timing: dict) -> dict:
    stages = {f"{k}_ms": stats(v) for k, v in agent.timer.stages.items() if k not in ("planning", "control")}
    n = len(timing["agent_step_ms"])
    total_s = (sum(timing["agent_step_ms"]) + sum(timing["sim_step_ms"])) / 1e3
    return {
        "steps": n,
        "sim_step_ms": stats(timing["sim_step_ms"]),  # render + kinematics (+ odometry noise)
        **stages,
        "planning_call_ms": stats(agent.navigator.plan_ms),
        "planning_amortised_ms_per_step": float(np.sum(agent.navigator.plan_ms) / max(n, 1)),
        "control_ms": stats(timing["control_excl_planning_ms"]),
        "agent_step_ms": stats(timing["agent_step_ms"]),
        "steps_per_second": float(n / total_s) if total_s > 0 else float("nan"),
        "plans": agent.plans_made,
        "map_shape": list(agent.spec.shape),  # `mapping.global_shape=auto`: sized to the building
        "map_mib": map_mib(agent.mapper),
    }


# ----------------------------------------------------------------------------------------------
# Sections
# ----------------------------------------------------------------------------------------------
def bench_sim(config: Config, repeats: int, scenes: int) -> dict:
    from upen_pipeline.sim.renderer import DepthRenderer

    names = resolve_scenes("test", count=scenes)
    generation, geometry_ms = [], []
    for name in names:
        t = time.perf_counter()
        scene = load_scene(name, config.scene)  # the configured style's generator
        generation.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        SceneGeometry.from_scene(scene, config)
        geometry_ms.append((time.perf_counter() - t) * 1e3)
    scene = load_scene(names[0], config.scene)
    geometry = SceneGeometry.from_scene(scene, config)
    renderer = DepthRenderer(scene, config.sensor)
    rng = np.random.default_rng(config.seed)
    poses = [(*geometry.navigable.sample_navigable(rng), rng.uniform(-np.pi, np.pi)) for _ in range(repeats)]
    renderer.render(poses[0])  # the BVH is built on the first cast
    it = iter(poses * 2)
    render = stats(_timed(lambda: renderer.render(next(it)), repeats, warmup=0))
    it = iter(poses * 2)
    pinhole = stats(_timed(lambda: renderer.render_pinhole(next(it)), repeats, warmup=0))
    s = config.sensor
    return {
        "frame": f"{s.width}x{s.height}",
        "triangles": renderer.num_triangles,
        "render_ms": render,
        "render_pinhole_ms": pinhole,
        "render_vs_pinhole": _ratio(render, pinhole),
        "scene_generation_ms": stats(generation),
        "scene_geometry_ms": stats(geometry_ms),  # navigable grid + clearance (not part of the target)
        "scenes": names,
    }


def bench_mapping(config: Config, ensemble, repeats: int, warm_steps: int) -> dict:
    agent, _, obs = drive(config, ensemble, warm_steps)
    depth = np.asarray(obs["depth"], dtype=np.float32)[..., 0]  # the frame the agent would see next
    pose = agent.pose.copy()
    mapper = agent.mapper
    crop = mapper.observed.egocentric(pose)
    predicted = ensemble.predict(crop)
    seen = mapper.projector.project_to_map(depth, pose, mapper.spec)

    def update():  # what the agent does with each frame: the mapper's one fusion path
        mapper.integrate(agent.steps, depth, pose)
        mapper.maps.update(predicted, pose)

    parts = {
        "projection_ms": stats(_timed(lambda: mapper.projector.project_to_map(depth, pose, mapper.spec),
                                      repeats)),
        "crop_ms": stats(_timed(lambda: mapper.observed.egocentric(pose), repeats)),
        "member_fusion_ms": stats(_timed(lambda: mapper.maps.update(predicted, pose), repeats)),
        "observed_fusion_ms": stats(_timed(
            lambda: mapper.observed.fuse_window(seen.rows, seen.cols, seen.probs, seen.observed), repeats)),
    }
    import torch

    threads = torch.get_num_threads()
    inference = stats(_timed(lambda: ensemble.predict(crop), repeats, warmup=2))
    single = _single_member(ensemble)
    one = stats(_timed(lambda: single.predict(crop), repeats, warmup=2)) if single is not None else None
    torch.set_num_threads(1)  # on shared cores one thread can beat several: measure both
    one_thread = stats(_timed(lambda: ensemble.predict(crop), repeats, warmup=2))
    torch.set_num_threads(threads)
    out = {
        "warm_steps": warm_steps,
        "members": ensemble.members,
        "torch_threads": threads,
        "inference_ms": inference,
        "inference_one_thread_ms": one_thread,
        "inference_vs_one_thread": _ratio(inference, one_thread),
        "mapping_update_ms": stats(_timed(update, repeats)),
        **parts,
    }
    if one is not None:
        out["inference_one_member_ms"] = one
        out["inference_vs_one_member"] = _ratio(inference, one)  # grouped ensemble: < members is the point
    return out


def _single_member(ensemble):
    """A 1-member net of the same architecture (its cost does not depend on the weight values)."""
    import torch

    from upen_pipeline.mapping.predictor import Ensemble, init_model

    if ensemble.members < 2:
        return None
    return Ensemble(init_model(ensemble.arch, 0), threads=torch.get_num_threads())


def bench_planning(config: Config, ensemble, repeats: int, warm_steps: int) -> dict:
    agent, _, _ = drive(config, ensemble, warm_steps)
    nav, pose = agent.navigator, agent.pose
    upen = stats(_timed(lambda: nav.plan_with(nav.policy, agent.mapper, pose), repeats))
    fbe = stats(_timed(lambda: nav.plan_with(nav.policy.escape, agent.mapper, pose), repeats))
    out = {
        "warm_steps": warm_steps,
        "candidates": config.planner.candidates,
        "planner": config.planner.name,
        "observed_cells": int(agent.mapper.observed.observed.sum()),
        "upen_plan_ms": upen,
        "fbe_plan_ms": fbe,
        "upen_vs_fbe": _ratio(upen, fbe),
    }
    # An optimising planner on the same map, driven by the ensemble's objective and by length alone.
    for objective in ("ensemble", "length"):
        variant = config.model_copy(deep=True)
        variant.planner.name, variant.planner.objective = OBJECTIVE_PLANNER, objective
        policy = make_policy(variant, "explore")
        out[f"{OBJECTIVE_PLANNER}_{objective}_plan_ms"] = stats(
            _timed(lambda policy=policy: nav.plan_with(policy, agent.mapper, pose), repeats))
    out["objective_vs_length"] = _ratio(out[f"{OBJECTIVE_PLANNER}_ensemble_plan_ms"],
                                        out[f"{OBJECTIVE_PLANNER}_length_plan_ms"])
    return out


def noisy_config(config: Config) -> Config:
    config = config.model_copy(deep=True)
    config.noise.actuation, config.noise.odometry, config.slam.mode = True, True, "slam"
    return config


def bench_slam(config: Config, ensemble, steps: int) -> dict:
    agent, timing, _ = drive(noisy_config(config), ensemble, steps)
    out = episode_report(agent, timing)
    out["slam_ms"] = out.pop("localization_ms")
    return out


def bench_episode(config: Config, ensemble, steps: int) -> dict:
    agent, timing, _ = drive(config, ensemble, steps)
    out = episode_report(agent, timing)
    fbe_agent, fbe_timing, _ = drive(config, ensemble, steps, method="fbe")
    out["fbe"] = episode_report(fbe_agent, fbe_timing)
    out["upen_vs_fbe_step"] = _ratio(out["agent_step_ms"], out["fbe"]["agent_step_ms"], "mean")
    return out


def large_floor_config(config: Config) -> Config:
    """The benchmark episode's scene drawn as large as the realistic generator goes (~400 m^2)."""
    config = config.model_copy(deep=True)
    config.scene.style = "realistic"
    config.scene.footprint_m2 = LARGE_FOOTPRINT_M2
    config.scene.footprint_median_m2 = LARGE_FOOTPRINT_M2[1]
    return config


def bench_large(config: Config, ensemble, steps: int, baseline: dict | None) -> dict:
    """UPEN on a ~400 m^2 floor: step time and map memory, against the `episode` section's floor."""
    config = large_floor_config(config)
    scene = load_scene(resolve_scenes(config.eval.scenes, count=1)[0], config.scene)
    agent, timing, _ = drive(config, ensemble, steps)
    out = {"footprint_m2": scene.metadata.get("footprint_m2"), **episode_report(agent, timing)}
    if baseline is not None:
        out["step_vs_episode"] = _ratio(out["agent_step_ms"], baseline["agent_step_ms"], "mean")
        out["map_mib_vs_episode"] = out["map_mib"] / max(baseline["map_mib"], 1e-9)
    return out


# ----------------------------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------------------------
def checks(results: dict) -> list[dict]:
    out = []
    for label, section, key, stat, target in TARGETS:
        value = results.get(section, {}).get(key)
        if not isinstance(value, dict):
            continue
        measured = value[stat]
        if key == "render_ms":
            label = f"{label} {results['sim']['frame']}"
        out.append({"name": label, "section": section, "key": key, "statistic": stat, "measured_ms": measured,
                    "p95_ms": value["p95"], "target_ms": target, "meets": bool(measured <= target)})
    return out


def run_benchmark(config: Config, sections: Sequence[str] = SECTIONS, repeats: int = 50, scenes: int = 5,
                  warm_steps: int = 100) -> tuple[dict, str]:
    """(results per section, which weights the ensemble has) for the chosen `sections`, in order."""
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown benchmark section(s) {unknown}; valid: {', '.join(SECTIONS)}")
    if repeats < 1 or scenes < 1 or warm_steps < 1:
        raise ValueError("--repeats, --scenes and --warm-steps must be >= 1")
    ensemble, weights = (None, "not used")
    if set(sections) - {"sim"}:
        ensemble, weights = bench_ensemble(config)
    steps = config.eval.steps
    measure = {
        "sim": lambda: bench_sim(config, repeats, scenes),
        "mapping": lambda: bench_mapping(config, ensemble, repeats, warm_steps),
        "planning": lambda: bench_planning(config, ensemble, max(5, repeats // 5), warm_steps),
        "slam": lambda: bench_slam(config, ensemble, steps),
        "episode": lambda: bench_episode(config, ensemble, steps),
        "large": lambda: bench_large(config, ensemble, steps, results.get("episode")),
    }
    results: dict = {}  # filled in order: `large` compares itself with `episode` when both run
    for section in sections:
        print(f"bench: {section} ...", file=sys.stderr)
        results[section] = measure[section]()
    return results, weights
