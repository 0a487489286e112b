"""One step of the pipeline: localization -> projection -> fusion -> prediction -> policy -> controller.

The agent works in its own map frame (the episode's start pose is the origin, facing +x) and sees only
what a robot would: depth, odometry and, for point-goal, the goal relative to the start. It follows
habitat's agent interface: `reset()` then `act(observations) -> action`.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from upen_pipeline.config import Config
from upen_pipeline.geometry import GridSpec
from upen_pipeline.localization import get_localization
from upen_pipeline.mapping.anchoring import MapAnchors
from upen_pipeline.mapping.fusion import EnsembleMaps, ObservedMap
from upen_pipeline.mapping.grid import window_spec
from upen_pipeline.mapping.projection import DepthProjector
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.direct import DirectPolicy
from upen_pipeline.policies.frontier import FrontierPolicy
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.upen import UpenPolicy, params_for
from upen_pipeline.sim.robot import Action

PREDICTING_METHODS = ("upen", "upen-occ", "upen-greedy")


@dataclass
class StepTimer:
    """Per-stage wall time in ms, one list per stage (the benchmark reads it)."""

    stages: dict = field(default_factory=lambda: defaultdict(list))

    def add(self, stage: str, start: float) -> float:
        now = time.perf_counter()
        self.stages[stage].append((now - start) * 1e3)
        return now


class Agent:
    def __init__(self, config: Config, task: str, ensemble=None):
        self.config, self.task = config, task
        method = config.policy.method
        if task == "explore" and method in ("direct",):
            raise ValueError(f"policy.method '{method}' is a point-goal method, not an exploration one")
        if task == "pointnav" and method in ("fbe",):
            raise ValueError(f"policy.method '{method}' is an exploration method, not a point-goal one")
        m = config.mapping
        self.spec = GridSpec.centered(tuple(m.global_shape), m.resolution)
        self.projector = DepthProjector(config.sensor, m)
        self.uses_prediction = method in PREDICTING_METHODS and config.predictor.enabled
        if self.uses_prediction and ensemble is None:
            from upen_pipeline.mapping.predictor import load_ensemble

            ensemble = load_ensemble(config)
        self.ensemble = ensemble
        self.localization = get_localization(config)
        robot = config.robot
        self.controller = Controller(
            self.spec,
            ControllerConfig(turn_rad=np.deg2rad(robot.turn_deg), forward_step=robot.forward_step,
                             robot_radius=robot.radius),
        )
        p = config.planner
        params = params_for(method, config.policy.a1, config.policy.a2, candidates=p.candidates, planner=p.name,
                            branch_length=config.policy.branch_length,
                            min_uncertainty=config.policy.min_uncertainty, stg_distance=config.policy.stg_distance,
                            range_m=p.step_cells * m.resolution, goal_bias=p.goal_bias,
                            max_iterations=p.max_iterations, time_limit=p.time_limit)
        self.upen = UpenPolicy(self.spec, params, robot.radius, p.occupied_threshold)
        self.direct = DirectPolicy(self.spec, params, robot.radius, p.occupied_threshold)
        self.frontier = FrontierPolicy(self.spec)
        self.reset()

    # -- habitat-style interface ---------------------------------------------------------------
    def reset(self, goal_xy=None) -> None:
        self.observed = ObservedMap(self.spec, self.config.mapping)
        self.maps = (
            EnsembleMaps(self.spec, self.config.predictor, members=self.ensemble.members, observed=self.observed)
            if self.uses_prediction else None
        )
        self.occupied = np.zeros(self.spec.shape, dtype=bool)
        s = self.config.slam
        # Only a pose estimate that revises its past needs the record to rebuild the maps.
        self.anchors = (MapAnchors(s.reanchor_distance, np.deg2rad(s.reanchor_angle_deg))
                        if self.localization.name == "slam" and s.reanchor else None)
        self.pose = self.localization.reset()
        self.trajectory = [self.pose.copy()]
        self.controller.reset()
        self.frontier.reset()
        self.goal = None if goal_xy is None else np.asarray(goal_xy, dtype=float)
        self.plan: Plan | None = None
        self.steps, self.since_plan, self.last_action = 0, 0, None
        self.plans_made, self.plan_failures = 0, 0
        self.uncertainty_log: list[float] = []
        self.timer = StepTimer()

    def act(self, observations: dict, gt_pose=None) -> Action:
        t = time.perf_counter()
        if self.task == "pointnav" and self.goal is None:
            self.goal = np.asarray(observations["pointgoal"], dtype=float)[:2]
        depth = np.asarray(observations["depth"], dtype=np.float32)[..., 0]
        if self.steps > 0:
            self.pose = self.localization.update(observations["odometry"], depth, self.last_action, gt_pose)
            self.trajectory.append(self.pose.copy())
        else:
            self.localization.first_frame(depth)
            if gt_pose is not None and self.localization.name == "gt":
                self.pose = np.asarray(gt_pose, dtype=float)
        t = self.timer.add("localization", t)
        self.controller.notice_motion(self.pose)

        # Points are binned straight into map cells: no resampling of a rotated egocentric grid.
        if self.anchors is not None:
            depth = self.anchors.add_frame(self.steps, depth, self.pose)
        self._fuse_frame(depth, self.pose)
        t = self.timer.add("fusion", t)

        if self.uses_prediction and self.steps % self.config.predictor.predict_every == 0:
            crop = self.observed.egocentric(self.pose)
            prediction = self.ensemble.predict(crop)
            self.maps.update(prediction, self.pose)
            if self.anchors is not None:
                self.anchors.add_prediction(self.steps, prediction, keep=self.localization.at_keyframe())
            t = self.timer.add("prediction", t)

        if self.anchors is not None and self.localization.loop_closed():
            trajectory = self.localization.trajectory()
            if self.anchors.needs_replay(trajectory):
                self._reanchor(trajectory)
                t = self.timer.add("reanchor", t)

        if self._reached_frontier():
            self.frontier.mark_unreachable(self.plan.stg)
            self.plan = None
        if self._needs_plan():
            self.plan = self._make_plan()
            self.since_plan = 0
            t = self.timer.add("planning", t)

        action = self._control()
        self.timer.add("control", t)
        self.steps += 1
        self.since_plan += 1
        self.last_action = action
        return action

    # -- mapping -------------------------------------------------------------------------------
    def _fuse_frame(self, depth: np.ndarray, pose) -> None:
        # Points are binned straight into map cells: no resampling of a rotated egocentric grid.
        seen = self.projector.project_to_map(depth, pose, self.spec)
        if seen.observed.any():
            rows, cols = self.observed.fuse_window(seen.rows, seen.cols, seen.probs, seen.observed)
            self.occupied[rows, cols] = self.observed.classes((rows, cols)) == 1

    def _reanchor(self, trajectory: np.ndarray) -> None:
        """A loop closure moved past poses: rebuild the maps with everything at its corrected pose."""
        self.observed = ObservedMap(self.spec, self.config.mapping)
        self.occupied[:] = False
        fuse_prediction = None
        if self.maps is not None:
            self.maps = EnsembleMaps(self.spec, self.config.predictor, members=self.ensemble.members,
                                     observed=self.observed)
            weight = self.config.predictor.prediction_weight

            def fuse_prediction(probs, pose, stands_for):
                self.maps.update(probs, pose, weight=weight * stands_for)

        self.anchors.replay(trajectory, self._fuse_frame, fuse_prediction)
        self.pose = np.asarray(trajectory[-1], dtype=float)

    def corrected_trajectory(self) -> np.ndarray:
        """(N, 3) the agent's poses as its localization now estimates them (a pose graph revises the past)."""
        return self.localization.trajectory() if self.localization.name == "slam" else np.array(self.trajectory)

    def belief_classes(self) -> np.ndarray:
        """(H, W) labels of the agent's map: the ensemble mean where it predicts, else the observations."""
        observed = self.observed.classes()
        if self.maps is None:
            return observed
        # Observed cells keep their observed label: predictions only fill in what was not seen.
        predicted = self.maps.mean().argmax(axis=0).astype(np.uint8)
        return np.where(self.observed.observed, observed, predicted)

    # -- planning ------------------------------------------------------------------------------
    def _replan_every(self) -> int:
        p = self.config.policy
        return p.replan_every_explore if self.task == "explore" else p.replan_every_pointnav

    def _needs_plan(self) -> bool:
        if self.plan is None or self.since_plan >= self._replan_every():
            return True
        return bool(np.hypot(*(self.plan.stg - self.pose[:2])) < 0.25)

    def _reached_frontier(self) -> bool:
        return (self.plan is not None and self.plan.reason == "frontier"
                and bool(np.hypot(*(self.plan.stg - self.pose[:2])) < 0.3))

    def _seed(self) -> int:
        return int(self.config.seed * 100_003 + self.plans_made)

    def _make_plan(self) -> Plan | None:
        method = self.config.policy.method
        self.plans_made += 1
        plan = None
        rows, cols = window = self.planning_window()
        spec = window_spec(self.spec, rows, cols)
        if self.task == "explore":
            if method == "upen":
                mean, variance = self.maps.mean_and_variance(window)
                plan = self.upen.explore(self._blocked(mean[1], window), self._unknown(window), variance, self.pose,
                                         self._seed(), spec=spec)
                if plan is not None:
                    self.uncertainty_log.append(max(plan.scores))
            if plan is None and method in ("upen", "fbe"):
                plan = self._frontier_plan()
            if plan is None and method == "random":
                plan = self._random_plan()
        else:
            if method in PREDICTING_METHODS:
                members = self.maps.member_probabilities(window)
                occupancy = self._blocked(members[:, 1].mean(axis=0), window)
                plan = self.upen.pointnav(occupancy, self._unknown(window), members[:, 1], self.pose, self.goal,
                                          self._seed(), spec=spec)
            if plan is None:
                probs = self.observed.probabilities(window)
                plan = self.direct.pointnav(probs[1], ~self.observed.observed[window], self.pose, self.goal,
                                            self._seed(), spec=spec)
            if plan is None:
                plan = Plan(stg=self.goal.copy(), path=np.array([self.pose[:2], self.goal]), reason="straight to goal")
        if plan is None:
            self.plan_failures += 1
        return plan

    def _unknown(self, window) -> np.ndarray:
        """Cells neither observed nor predicted: what the planners treat as unknown."""
        return ~(self.maps.predicted[window] | self.observed.observed[window])

    def _blocked(self, occupancy: np.ndarray, window) -> np.ndarray:
        """P(occupied) for planning validity: 1 where the observations say occupied, as the controller
        sees it, so that a prediction never opens a way the robot will then find blocked."""
        return np.where(self.occupied[window], np.float32(1.0), occupancy)

    def planning_window(self) -> tuple[slice, slice]:
        """The box of every cell the agent knows (observed or predicted), its own cell and the goal's,
        plus `planner.window_margin`: outside it the map is uniform unknown, so planners gain nothing
        from sampling there, and every map query, inflation and search shrinks to the box."""
        boxes = [self.observed.touched.box, self.maps.touched.box if self.maps is not None else None]
        margin = round(self.config.planner.window_margin / self.spec.resolution)
        return self._box_around(boxes, [self.goal] if self.goal is not None else [], margin)

    def known_window(self, margin: int = 12) -> tuple[slice, slice]:
        """The bounding box of every observed cell and the agent (plus a margin), for the frontier policy."""
        return self._box_around([self.observed.touched.box], [], margin)

    def _box_around(self, boxes, points_xy, margin: int) -> tuple[slice, slice]:
        """The cell box holding the (r0, r1, c0, c1) `boxes` (None: empty), the agent and `points_xy`
        (clipped to the map), grown by `margin` cells and clipped to the map. The touched boxes are
        exactly the bounding boxes of the cells written, so no scan of the map is needed."""
        cells = [self.spec.world_to_cell(self.pose[:2])]
        cells += [np.clip(self.spec.world_to_cell(xy), 0, np.array(self.spec.shape) - 1) for xy in points_xy]
        lo, hi = np.min(cells, axis=0), np.max(cells, axis=0) + 1
        for box in boxes:
            if box is not None:
                lo, hi = np.minimum(lo, [box[0], box[2]]), np.maximum(hi, [box[1], box[3]])
        lo, hi = np.maximum(lo - margin, 0), np.minimum(hi + margin, self.spec.shape)
        return slice(int(lo[0]), int(hi[0])), slice(int(lo[1]), int(hi[1]))

    def _frontier_plan(self) -> Plan | None:
        rows, cols = self.known_window()
        return self.frontier.plan(self.observed.classes((rows, cols)), self.occupied[rows, cols], self.pose,
                                  window_spec(self.spec, rows, cols), self.config.robot.radius)

    def _random_plan(self) -> Plan:
        rng = np.random.default_rng(self._seed())
        angle = rng.uniform(-np.pi, np.pi)
        stg = self.pose[:2] + 2.0 * np.array([np.cos(angle), np.sin(angle)])
        return Plan(stg=stg, path=np.array([self.pose[:2], stg]), reason="random walk")

    # -- control -------------------------------------------------------------------------------
    def _control(self) -> Action:
        if self.task == "pointnav":
            stop_at = self.config.policy.success_radius * 0.75
            if np.hypot(*(self.goal - self.pose[:2])) <= stop_at:
                return Action.STOP
        if self.plan is None:
            return Action.TURN_LEFT  # look around until something can be planned
        target = self.plan.stg
        if self.task == "pointnav" and np.hypot(*(self.goal - self.pose[:2])) < self.config.policy.stg_distance:
            target = self.goal
        bounds = self.planning_window()
        out = self.controller.act(self.occupied, self.pose, target, bounds)
        if out.action == Action.STOP and self.since_plan < 3:
            # Just replanned and still stuck: look around (new views change the map) instead of
            # replanning at every step, which costs a full planning call each time.
            return Action.TURN_LEFT
        if out.action == Action.STOP:
            # Reached (or cannot reach) a short-term goal: never STOP an episode here; replan now.
            if self.task == "explore" and self.plan.reason == "frontier":
                # Unreachable, or reached yet still a frontier (cells under and beside the robot are
                # never in view): either way, going there again would not reveal anything.
                self.frontier.mark_unreachable(target)
            self.plan = self._make_plan()
            self.since_plan = 0
            if self.plan is None:
                return Action.TURN_LEFT
            out = self.controller.act(self.occupied, self.pose, self.plan.stg, bounds)
            if out.action == Action.STOP and self.task == "explore" and self.plan.reason != "frontier":
                # The controller cannot reach what the planner chose (the belief can call a cell free
                # that the observations the controller follows call occupied): go to a frontier.
                frontier = self._frontier_plan()
                if frontier is not None:
                    self.plan = frontier
                    out = self.controller.act(self.occupied, self.pose, self.plan.stg, bounds)
            if out.action == Action.STOP:
                return Action.TURN_LEFT
        return out.action
