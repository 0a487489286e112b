"""The robot's walks through a scene that training samples are taken from.

Each walk starts at a random collision-free pose of the scene's largest navigable component and
drives to random goals (at least `min_goal_distance` geodesic away) with the agent's own
controller on the GT obstacle map, so the training trajectories move the way the agent does. A goal
is replaced when the controller stops (reached or unreachable) or the robot keeps bumping.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from upen_pipeline.actions import Action
from upen_pipeline.config import Config, RobotConfig
from upen_pipeline.map_classes import OCCUPIED
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.training.config import TrainConfig

STUCK_BUMPS = 2  # blocked forward moves in a row that make the walker give up its goal
GOAL_TRIES = 20  # goal draws before a walk ends for want of a far-enough goal
START_TRIES = 50


@dataclass(frozen=True)
class Frame:
    """One step of a walk: the true world pose and the depth image rendered there."""

    episode: int
    step: int
    pose: np.ndarray
    depth: np.ndarray


def scene_rng(seed: int, scene_name: str) -> np.random.Generator:
    """The scene's own generator: shards do not depend on which scenes are generated together."""
    return np.random.default_rng([seed, zlib.crc32(scene_name.encode())])


def start_robot(geometry, robot_cfg: RobotConfig, rng: np.random.Generator):
    """A Robot at a random collision-free pose of the scene's largest navigable component."""
    from upen_pipeline.sim.robot import Robot

    component = geometry.navigable.largest_component()
    for _ in range(START_TRIES):
        xy = geometry.navigable.sample_navigable(rng, component)
        pose = np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)])
        try:
            return Robot(geometry.clearance, robot_cfg, pose=pose)
        except ValueError:  # navigable on the GT grid but touching geometry on the finer collision grid
            continue
    raise ValueError(f"scene '{geometry.scene.name}': found no collision-free start pose")


def draw_goal(navigable, xy, component: np.ndarray, rng: np.random.Generator, min_distance: float):
    """A navigable goal in `component` at least `min_distance` (geodesic) from `xy`, or None."""
    for _ in range(GOAL_TRIES):
        goal = navigable.sample_navigable(rng, component)
        if np.isfinite(distance := navigable.geodesic_distance(xy, goal)) and distance >= min_distance:
            return goal
    return None


class GoalWalker:
    """Picks goals and asks the agent's controller, driving on the GT obstacles, for each action."""

    def __init__(self, geometry, config: Config, min_goal_distance: float, component: np.ndarray,
                 rng: np.random.Generator):
        self.controller = Controller(geometry.spec, ControllerConfig.for_robot(config.robot))  # the agent's
        self.obstacles = geometry.gt == OCCUPIED
        self.navigable, self.component, self.rng = geometry.navigable, component, rng
        self.min_goal_distance = min_goal_distance
        self.goal: np.ndarray | None = None
        self.bumps_in_a_row = 0

    def notice(self, pose: np.ndarray) -> None:
        """Tell the controller where the robot now is (as the agent does every step)."""
        blocked = self.controller.notice_motion(pose)
        self.bumps_in_a_row = self.bumps_in_a_row + 1 if blocked else 0

    def action(self, pose: np.ndarray) -> Action | None:
        """The next action, or None when no goal can be driven to any more (the walk ends)."""
        if self.bumps_in_a_row >= STUCK_BUMPS:
            self.goal = None
        for attempt in range(3):  # the current goal, a fresh one, a fresh one with the bumps forgotten
            if attempt == 2:
                # The bumps the GT grid does not show (it is coarser than the collision check) can
                # wall the robot in; the GT obstacles alone are the truth here.
                self.controller.reset()
            if self.goal is None:
                self.goal = draw_goal(self.navigable, pose[:2], self.component, self.rng,
                                      self.min_goal_distance)
                self.bumps_in_a_row = 0
                if self.goal is None:
                    return None
            action = self.controller.act(self.obstacles, pose, self.goal).action
            if action != Action.STOP:
                return action
            self.goal = None  # reached, or unreachable from here
        return None


class SceneWalks:
    """The training walks of one scene, deterministic given the seed and the scene name.

    `frames()` yields every frame of every walk; it draws from the scene's generator, so call it
    once per instance.
    """

    def __init__(self, scene_name: str, config: Config, tcfg: TrainConfig):
        from upen_pipeline.sim.catalog import load_scene
        from upen_pipeline.sim.geodesic import SceneGeometry
        from upen_pipeline.sim.renderer import DepthRenderer

        self.config, self.tcfg = config, tcfg
        self.rng = scene_rng(config.seed, scene_name)
        scene = load_scene(scene_name, config.scene)
        self.geometry = SceneGeometry.from_scene(scene, config)
        self.renderer = DepthRenderer(scene, config.sensor, seed=int(self.rng.integers(2**31)))

    def frames(self) -> Iterator[Frame]:
        for episode in range(self.tcfg.episodes_per_scene):
            yield from self._walk(episode)

    def _walk(self, episode: int) -> Iterator[Frame]:
        robot = start_robot(self.geometry, self.config.robot, self.rng)
        pose = robot.pose
        component = self.geometry.navigable.component_mask(pose[:2])
        walker = GoalWalker(self.geometry, self.config, self.tcfg.min_goal_distance, component, self.rng)
        for step in range(self.tcfg.steps_per_episode + 1):
            walker.notice(pose)
            yield Frame(episode, step, pose, self.renderer.render(pose))
            if step == self.tcfg.steps_per_episode:
                return
            action = walker.action(pose)
            if action is None:
                return
            pose = robot.step(action).pose
