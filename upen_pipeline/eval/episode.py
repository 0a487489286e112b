"""One episode end to end: environment + agent, map snapshots, and the paper's metrics.

Map metrics are taken at every step in `eval.snapshots` (e.g. 500 and 1000) of ONE run. The agent's
map lives in its own start frame; it is resampled onto the scene's GT grid (nearest) through the true
start pose before comparison, so no metric ever reads GT into the agent.
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import skfmm
from scipy import ndimage

from upen_pipeline.actions import Action
from upen_pipeline.agent import Agent
from upen_pipeline.config import Config
from upen_pipeline.eval import metrics
from upen_pipeline.eval.metrics import STALL_GROWTH_M2, STALL_LEFT_M2, STALL_STEPS
from upen_pipeline.eval.runner import ProgressFn
from upen_pipeline.eval.uncertainty import uncertainty_quality
from upen_pipeline.geometry import between
from upen_pipeline.map_classes import FREE
from upen_pipeline.mapping.grid import resample_to
from upen_pipeline.sim.env import GroundTruth, UpenEnv
from upen_pipeline.sim.episodes import Episode


def reachable_free(truth: GroundTruth) -> np.ndarray:
    """GT free cells 8-connected to the start: the area coverage % refers to. More than the robot can
    map where gaps narrower than it lead on (see `floor_in_reach`)."""
    free = truth.gt_map == FREE
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))
    rc = truth.spec.world_to_cell(truth.start_pose[:2])
    r, c = np.clip(rc, 0, np.array(free.shape) - 1)
    if labels[r, c] == 0:  # the start cell itself may be a wall-adjacent cell: use the nearest free one
        nearest = ndimage.distance_transform_edt(labels == 0, return_indices=True)[1]
        r, c = nearest[0][r, c], nearest[1][r, c]
    return labels == labels[r, c]


def floor_in_reach(free: np.ndarray, start_area: np.ndarray, resolution: float, sight_m: float) -> np.ndarray:
    """Free cells within `sight_m` through free space of `start_area` (the navigable cells the robot
    can drive to from its start): the floor it can map. A line of sight is a free path, so nothing
    farther along free space can come into view; floor behind a gap narrower than the robot, deeper
    than the sensor reaches, cannot."""
    free = np.asarray(free, dtype=bool)
    start_area = np.asarray(start_area, dtype=bool) & free
    if not start_area.any():
        return start_area
    if not (free & ~start_area).any():
        return start_area  # no edge to measure from: all free floor is drivable
    distance = skfmm.distance(np.ma.MaskedArray(np.where(start_area, -1.0, 1.0), ~free), dx=resolution)
    return free & ~np.ma.getmaskarray(distance) & (np.asarray(distance) <= sight_m)


def floor_in_reach_of(truth: GroundTruth, sight_m: float) -> np.ndarray:
    """`floor_in_reach` of the navigable area the episode starts in (8-connected free floor where the
    start is not navigable)."""
    start_area = truth.navigable.component_mask(truth.start_pose[:2])
    if not start_area.any():
        return reachable_free(truth)
    return floor_in_reach(truth.gt_map == FREE, start_area, truth.spec.resolution, sight_m)


def map_snapshot(agent: Agent, truth: GroundTruth, reference: np.ndarray) -> dict:
    cell = truth.spec.cell_area
    classes = agent.belief_classes()  # the agent's frame; computed once per snapshot
    belief = resample_to(classes, agent.spec, truth.spec, truth.start_pose)
    observed = agent.mapper.observed.observed
    iou = metrics.map_iou(belief, truth.gt_map)
    out = {
        "map_accuracy_m2": metrics.map_accuracy(belief, truth.gt_map, cell),
        "iou_occupied": 100 * iou.occupied,
        "iou_free": 100 * iou.free,
        "iou_mean": 100 * iou.mean,
        "coverage_m2": metrics.coverage(observed, agent.spec.cell_area),
        "coverage_percent": metrics.coverage_percent(observed, reference, agent.spec.cell_area, cell),
    }
    if agent.mapper.maps is not None and agent.mapper.maps.members > 1:
        out.update(uncertainty_quality(agent.mapper, truth, classes))  # on the maps the planner reads
    if agent.mapper.maps is not None:  # what prediction adds: the same map without its predicted cells
        seen = resample_to(agent.mapper.observed.classes(), agent.spec, truth.spec, truth.start_pose)
        out["map_accuracy_observed_m2"] = metrics.map_accuracy(seen, truth.gt_map, cell)
        out["iou_mean_observed"] = 100 * metrics.map_iou(seen, truth.gt_map).mean
    return out


def longest_stall_span(covered_m2, min_growth_m2: float = STALL_GROWTH_M2) -> tuple[int, int]:
    """(length, last step) of the longest run of consecutive steps over which the covered area grew by
    less than `min_growth_m2`; (0, 0) for fewer than two values.

    `covered_m2`: the area covered before the first step (0) and after each step. A map rebuilt at
    corrected poses can cover a little less than before; the running maximum keeps the series monotone.
    """
    area = np.maximum.accumulate(np.asarray(covered_m2, dtype=float))
    if len(area) < 2:
        return 0, 0
    # For each step t, the earliest s whose area is within the growth of area[t]: steps s+1..t stall.
    first = np.searchsorted(area, area - min_growth_m2, side="right")
    runs = np.arange(len(area)) - first
    end = int(np.argmax(runs))
    return int(runs[end]), end


def longest_stall(covered_m2, min_growth_m2: float = STALL_GROWTH_M2) -> int:
    """The most consecutive steps over which the covered area grew by less than `min_growth_m2`."""
    return longest_stall_span(covered_m2, min_growth_m2)[0]


class MapRecord:
    """Map metrics of one episode: at every snapshot step (and the last step) and, for the curves,
    every `eval.curve_every` steps."""

    CURVE_KEYS = ("coverage_m2", "map_accuracy_m2", "iou_mean")

    def __init__(self, config: Config, steps: int, reference: np.ndarray):
        self.wanted = {s for s in config.eval.snapshots if s <= steps} | {steps}
        self.every, self.reference = config.eval.curve_every, reference
        self.snapshots: dict[int, dict] = {}
        self.curve: dict[str, list] = {"step": [], **{k: [] for k in self.CURVE_KEYS}}

    def after_step(self, t: int, agent: Agent, env: UpenEnv) -> None:
        if t in self.wanted:
            self.snapshots[t] = map_snapshot(agent, env.ground_truth(), self.reference)
        if self.every and t % self.every == 0:
            snap = self.snapshots.get(t) or map_snapshot(agent, env.ground_truth(), self.reference)
            self.curve["step"].append(t)
            for k in self.CURVE_KEYS:
                self.curve[k].append(snap[k])

    def close(self, agent: Agent, truth: GroundTruth) -> dict:
        """The snapshot of the last step too; returns it (the final map metrics)."""
        if truth.steps not in self.snapshots:
            self.snapshots[truth.steps] = map_snapshot(agent, truth, self.reference)
        return self.snapshots[max(self.snapshots)]


class ReplansWhileFloorLeft:
    """The replans (by mode, as `plan_modes`) made while at least `min_left_m2` of the floor in reach
    was unobserved. A floor covered by step 400 leaves 600 steps in which no objective has anything
    to choose and the far mode cleans up specks of variance; over the whole episode the share local
    branches decide mixes the two phases, so exploration records this one apart."""

    def __init__(self, in_reach: np.ndarray, truth_spec, start_pose, min_left_m2: float = STALL_LEFT_M2):
        self.in_reach, self.truth_spec, self.start_pose = in_reach, truth_spec, start_pose
        self.min_left_m2 = min_left_m2
        self.modes: Counter = Counter()
        self._before: Counter = Counter()

    def after_step(self, t: int, agent: Agent, env: UpenEnv) -> None:
        modes = agent.navigator.plan_modes
        if modes == self._before:
            return
        made = Counter(modes) - self._before  # the replans of this step, by mode
        self._before = Counter(modes)
        if unobserved_m2(self.in_reach, agent, self.truth_spec, self.start_pose) >= self.min_left_m2:
            self.modes.update(made)


def run_episode(config: Config, task: str, episode: Episode, env: UpenEnv | None = None,
                agent: Agent | None = None, on_step=None) -> dict:
    """Run one episode; returns a flat dict of metrics (and a `snapshots` dict per snapshot step)."""
    env = env or UpenEnv(config, task)
    agent = agent or Agent(config, task)
    steps = config.eval.steps
    env.max_steps = steps
    started = time.perf_counter()
    obs, _ = env.reset(seed=config.seed, options={"episode": episode})
    agent.reset(map_shape=env.map_shape)  # `mapping.global_shape=auto`: a map sized to this building
    start = env.ground_truth().start_pose
    record = MapRecord(config, steps, reachable_free(env.ground_truth()))
    in_reach = floor_in_reach_of(env.ground_truth(), config.mapping.proj_max_depth)
    replans = ReplansWhileFloorLeft(in_reach, env.ground_truth().spec, start) if task == "explore" else None
    true_rel, stopped, covered = [np.zeros(3)], False, [0.0]
    for t in range(1, steps + 1):
        action = agent.act(obs, gt_pose=true_rel[-1])
        obs, _, terminated, truncated, _ = env.step(action)
        true_rel.append(between(start, env.true_pose()))
        covered.append(agent.mapper.observed.observed_m2)
        if on_step is not None:
            on_step(t, agent, env)
        record.after_step(t, agent, env)
        if replans is not None:
            replans.after_step(t, agent, env)
        if terminated or truncated:
            stopped = bool(terminated and action == Action.STOP)
            break
    truth = env.ground_truth()
    final = record.close(agent, truth)
    result = _episode_result(config, task, episode, agent, truth, np.array(true_rel), record)
    result["longest_stall_steps"], stall_end = longest_stall_span(covered)
    # Was there anything left to find during that stall? The reachable free area not yet covered when
    # it ended (coverage counts every observed cell, so this is a lower bound on what was left).
    reachable_m2 = float(record.reference.sum() * truth.spec.cell_area)
    result["uncovered_reachable_after_stall_m2"] = max(reachable_m2 - covered[stall_end], 0.0)
    left_m2 = uncovered_in_reach(agent, truth, in_reach, covered, stall_end)
    result["uncovered_in_reach_after_stall_m2"] = left_m2
    if task == "explore":  # a point goal needs no coverage: its stalls show as `longest_stall_steps`
        result["stalled_with_floor_left"] = float(result["longest_stall_steps"] > STALL_STEPS
                                                  and left_m2 > STALL_LEFT_M2)
        result["plan_modes_floor_left"] = dict(sorted(replans.modes.items()))
    result["wall_time_s"] = time.perf_counter() - started
    result["ms_per_step"] = 1e3 * result["wall_time_s"] / max(truth.steps, 1)
    result.update({f"final_{k}": v for k, v in final.items()})
    if task == "pointnav":
        result.update(_pointnav_result(config, episode, truth, stopped))
    return result


def uncovered_in_reach(agent: Agent, truth: GroundTruth, in_reach: np.ndarray, covered: list[float],
                       stall_end: int) -> float:
    """The floor in reach of the robot (`in_reach`: `floor_in_reach_of` the sensor's range) still
    unobserved when the longest stall ended, in m^2: what it leaves unobserved at the end, plus all it
    observed after the stall (an upper bound: the map at the stall's end is gone, and what came after
    may lie elsewhere)."""
    left = unobserved_m2(in_reach, agent, truth.spec, truth.start_pose)
    return left + max(covered[-1] - covered[stall_end], 0.0)


def unobserved_m2(cells: np.ndarray, agent: Agent, truth_spec, start_pose) -> float:
    """The area of `cells` (on the GT grid `truth_spec`) the agent has not observed, in m^2."""
    seen = resample_to(agent.mapper.observed.observed, agent.spec, truth_spec, start_pose, fill=0) > 0
    return float((cells & ~seen).sum() * truth_spec.cell_area)


def _episode_result(config: Config, task: str, episode: Episode, agent: Agent, truth: GroundTruth,
                    true_rel: np.ndarray, record: MapRecord) -> dict:
    # The agent's last estimate corresponds to the pose before its last action: compare like with like.
    estimated = np.array(agent.trajectory)
    true = true_rel[: len(estimated)]
    return {
        "episode_id": episode.episode_id,
        "scene": episode.scene,
        "task": task,
        "method": config.policy.method,
        "planner": config.planner.name,
        "slam_mode": config.slam.mode,
        "steps": truth.steps,
        "collisions": truth.collisions,  # forward moves the scene cut short
        "collisions_per_100_steps": 100.0 * truth.collisions / max(truth.steps, 1),
        "path_length": truth.path_length,
        "ate": metrics.ate(estimated, true),  # the poses the agent acted and mapped with, online
        # As a SLAM evaluation reports it: the final estimate of the whole trajectory.
        "ate_final": metrics.ate(agent.corrected_trajectory()[: len(true)], true),
        "reanchors": agent.mapper.anchors.replays if agent.mapper.anchors is not None else 0,
        "final_heading_error_deg": metrics.heading_error_deg(estimated[-1, 2], true[-1, 2]),
        "plans": agent.plans_made,
        "plan_failures": agent.plan_failures,
        "floorless_m2": agent.mapper.floorless_m2,  # where rays found no floor: gaps onto the outside
        **agent.navigator.stats(),  # which mode decided each replan; the policies' own counters
        "snapshots": {str(k): v for k, v in sorted(record.snapshots.items())},
        "curve": record.curve,
        "stage_ms": {k: float(np.median(v)) for k, v in agent.timer.stages.items() if v},
    }


def _pointnav_result(config: Config, episode: Episode, truth: GroundTruth, stopped: bool) -> dict:
    d0 = float(episode.geodesic_distance)
    d_final = truth.geodesic_to_goal if np.isfinite(truth.geodesic_to_goal) else d0
    s = metrics.success(stopped, d_final, config.policy.success_radius)
    return {
        "success": s,
        "spl": metrics.spl(s, d0, truth.path_length),
        "soft_spl": metrics.soft_spl(d_final, d0, truth.path_length),
        "distance_to_goal": d_final,
        "geodesic_distance": d0,
        "called_stop": stopped,
    }


# -- jobs for the runner: plain dicts in, plain dicts out, so any backend can carry them ----------
_CACHE: dict = {}
PROGRESS_EVERY = 10  # steps between progress reports (the geodesic distance costs a grid search)


def progress_hook(progress: ProgressFn, task: str, total: int):
    """An `on_step` that calls `progress(t, total, status)` every `PROGRESS_EVERY` steps with the
    coverage so far (exploration) or the geodesic distance to the goal (point-goal); reads only."""
    def on_step(t: int, agent: Agent, env: UpenEnv) -> None:
        if t % PROGRESS_EVERY and t != total:
            return
        if task == "pointnav":
            status = {"to goal": f"{env.ground_truth().geodesic_to_goal:.1f} m"}
        else:
            status = {"coverage": f"{agent.mapper.observed.observed_m2:.1f} m²"}
        progress(t, total, status)

    return on_step


def _chain(*hooks):
    hooks = [h for h in hooks if h is not None]
    if not hooks:
        return None

    def on_step(t: int, agent: Agent, env: UpenEnv) -> None:
        for hook in hooks:
            hook(t, agent, env)

    return on_step


def episode_job(config_dict: dict, job: dict) -> dict:
    """Run the episode described by `job` (a runner job) under `config_dict` in this process."""
    from upen_pipeline.sim.episodes import episode_from_dict

    config = Config.model_validate(config_dict)
    task = config.eval.task
    key = (config.model_dump_json(), task)
    if _CACHE.get("key") != key:  # one env (scene cache) and one agent (weights) per worker and config
        _CACHE.clear()
        _CACHE.update(key=key, env=UpenEnv(config, task), agent=Agent(config, task))
    env, agent = _CACHE["env"], _CACHE["agent"]
    episode = episode_from_dict(job["episode"])
    on_step, frames = None, None
    if job.get("video"):
        from upen_pipeline.viz import VideoRecorder

        frames = VideoRecorder(job["video"], every=int(job.get("video_every", 5)))
        on_step = frames.on_step
    if job.get("progress") is not None:  # the runner's step bar (serial backend)
        on_step = _chain(on_step, progress_hook(job["progress"], task, config.eval.steps))
    result = run_episode(config, task, episode, env=env, agent=agent, on_step=on_step)
    if frames is not None:
        result["video"] = frames.close(agent, env)
    if job.get("viz"):
        from upen_pipeline.viz import episode_figure

        result["figure"] = episode_figure(agent, env.ground_truth(), job["viz"])
    return result
