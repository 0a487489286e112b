"""One step of the pipeline, as the paper's Figure 1: localize, map, predict, plan when due, control.

The agent works in its own map frame (the episode's start pose is the origin, facing +x) and sees only
what a robot would: depth, odometry and, for point-goal, the goal relative to the start. It follows
habitat's agent interface: `reset()` then `act(observations) -> action`.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from upen_pipeline.actions import Action
from upen_pipeline.config import Config
from upen_pipeline.geometry import GridSpec
from upen_pipeline.localization import get_localization
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.observations import checked_observations
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.navigator import Navigator
from upen_pipeline.policies.registry import get_method, make_policy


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
        self.method = get_method(config.policy.method, task)
        self.predicts = self.method.predictor and config.predictor.enabled
        if self.predicts and ensemble is None:
            from upen_pipeline.mapping.predictor import load_ensemble

            ensemble = load_ensemble(config)
        self.localization = get_localization(config)
        # Only a pose estimate that revises its past needs the record to rebuild the maps.
        record = self.localization.name == "slam" and config.slam.reanchor
        self.mapper = Mapper(config, ensemble if self.predicts else None, record=record)
        self.navigator = Navigator(config, task, make_policy(config, task), self.mapper.spec)
        self.reset()

    @property
    def spec(self):
        return self.mapper.spec

    def reset(self, goal_xy=None, map_shape: tuple[int, int] | None = None) -> None:
        """Start an episode. `map_shape` (H, W): the global map for this episode's building
        (`mapping.global_shape=auto`); a new shape rebuilds the map and the controller's grid."""
        if map_shape is not None and tuple(map_shape) != self.mapper.spec.shape:
            spec = GridSpec.centered(tuple(map_shape), self.config.mapping.resolution)
            self.mapper = Mapper(self.config, self.mapper.ensemble, record=self.mapper.record, spec=spec)
            self.navigator.controller = Controller(spec, ControllerConfig.for_robot(self.config.robot))
        else:
            self.mapper.reset()
        self.navigator.reset(goal_xy)
        self.pose = self.localization.reset()
        self.trajectory = [self.pose.copy()]
        self.steps, self.last_action = 0, None
        self.timer = StepTimer()

    def act(self, observations: dict, gt_pose=None) -> Action:
        """The action for this step's observations (`depth` (H, W, 1), `odometry`, `pointgoal` for
        point-goal; `gps` + `compass` stand in for `gt_pose` with `slam.mode=gt`).

        gt_pose : the true (x, y, yaw) in the start frame, for the `gt` localization; the evaluation
            passes it. Without it, `gt` reads the gps / compass observations.
        """
        t = time.perf_counter()
        observations = checked_observations(observations, self.config, self.task, first_step=self.steps == 0)
        if self.task == "pointnav" and self.navigator.goal is None:
            self.navigator.goal = np.asarray(observations["pointgoal"], dtype=float)[:2]
        depth = np.asarray(observations["depth"], dtype=np.float32)[..., 0]
        self._localize(observations, depth, gt_pose)
        t = self.timer.add("localization", t)
        self.navigator.controller.notice_motion(self.pose, self.mapper.occupied)

        self.mapper.integrate(self.steps, depth, self.pose)
        t = self.timer.add("fusion", t)
        if self.predicts and self.steps % self.config.predictor.predict_every == 0:
            keyframe = self.mapper.record and self.localization.at_keyframe()  # only slam has keyframes
            self.mapper.predict(self.steps, self.pose, keyframe=keyframe)
            t = self.timer.add("prediction", t)
        if self.mapper.anchors is not None and self.localization.loop_closed():
            trajectory = self.localization.trajectory()
            if self.mapper.reanchor(trajectory):
                self.pose = np.asarray(trajectory[-1], dtype=float)
                t = self.timer.add("reanchor", t)

        action = self.navigator.act(self.mapper, self.pose, self.timer)
        self.steps += 1
        self.last_action = action
        return action

    def _localize(self, observations: dict, depth: np.ndarray, gt_pose) -> None:
        if self.steps == 0:
            self.localization.first_frame(depth)
            if self.localization.name == "gt" and (gt_pose is not None or "gps" in observations):
                self.pose = self.localization.update(observations, depth, None, gt_pose)
            return
        self.pose = self.localization.update(observations, depth, self.last_action, gt_pose)
        self.trajectory.append(self.pose.copy())

    # -- what the evaluation reads ---------------------------------------------------------------
    @property
    def goal(self):
        return self.navigator.goal

    @property
    def plan(self):
        return self.navigator.plan

    @property
    def plans_made(self) -> int:
        return self.navigator.plans_made

    @property
    def plan_failures(self) -> int:
        return self.navigator.plan_failures

    def corrected_trajectory(self) -> np.ndarray:
        """(N, 3) the agent's poses as its localization now estimates them (a pose graph revises the past)."""
        if self.localization.name == "slam":
            return self.localization.trajectory()
        return np.array(self.trajectory)

    def belief_classes(self) -> np.ndarray:
        return self.mapper.belief_classes()
