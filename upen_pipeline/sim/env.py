"""The embedded simulator as a Gymnasium environment: depth + odometry (+ point goal) in, actions out.

    env = UpenEnv(config, task="pointnav")
    obs, info = env.reset(seed=0, options={"episode": episode})
    obs, reward, terminated, truncated, info = env.step(Action.MOVE_FORWARD)
    truth = env.ground_truth()          # for evaluation only: true pose, GT map, geodesic to goal, ...

Observations carry nothing the real robot would not have: the depth image, the REPORTED agent-frame
motion of the last action (true motion + ANS odometry noise when `noise.odometry` is on), and for
point-goal the goal in the start pose's frame. The step budget is `eval.steps` unless given.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from upen_pipeline.actions import Action
from upen_pipeline.config import Config
from upen_pipeline.geometry import GridSpec, between
from upen_pipeline.sim.catalog import load_scene, resolve_scenes
from upen_pipeline.sim.episodes import (
    Episode,
    ExploreEpisode,
    PointNavEpisode,
    generate_scene_episodes,
    validate_episode,
)
from upen_pipeline.sim.geodesic import NavigableGrid, SceneGeometry
from upen_pipeline.sim.noise import ActuationNoise, OdometryNoise
from upen_pipeline.sim.renderer import DepthRenderer
from upen_pipeline.sim.robot import Robot
from upen_pipeline.sim.scene import Scene

TASKS = ("explore", "pointnav")
SUCCESS_REWARD, SLACK_REWARD = 2.5, -0.01  # habitat's PointNav reward shaping


@dataclass(frozen=True)
class GroundTruth:
    """What evaluation may know and the agent may not."""

    pose: np.ndarray  # true (x, y, yaw)
    start_pose: np.ndarray
    trajectory: np.ndarray  # (steps + 1, 3) true poses since reset
    gt_map: np.ndarray  # (H, W) uint8, 0 unknown / 1 occupied / 2 free
    spec: GridSpec
    navigable: NavigableGrid
    episode: Episode
    goal_xy: np.ndarray | None
    geodesic_to_goal: float  # nan for exploration
    path_length: float  # metres actually travelled
    steps: int
    collisions: int


class UpenEnv(gym.Env):
    """Discrete-action indoor robot with a depth camera over the procedural / imported scenes."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self,
        config: Config | None = None,
        task: str = "explore",
        max_steps: int | None = None,
        scenes: Mapping[str, Scene] | None = None,
    ):
        if task not in TASKS:
            raise ValueError(f"unknown task '{task}' (choose from {', '.join(TASKS)})")
        self.config = config or Config()
        self.task = task
        self.max_steps = int(max_steps or self.config.eval.steps)
        self._scenes = dict(scenes or {})
        s = self.config.sensor
        obs = {
            "depth": spaces.Box(0.0, s.max_depth, (s.height, s.width, 1), np.float32),
            "odometry": spaces.Box(-np.inf, np.inf, (3,), np.float32),
        }
        if task == "pointnav":
            obs["pointgoal"] = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Discrete(len(Action))
        self._scene_name: str | None = None
        self._geometry: SceneGeometry | None = None
        self._renderer: DepthRenderer | None = None
        self._robot: Robot | None = None

    # ----- scene cache ------------------------------------------------------------------------
    def _use_scene(self, name: str, scene: Scene | None) -> None:
        if self._geometry is not None and name == self._scene_name and scene in (None, self._geometry.scene):
            return
        if scene is None:
            scene = self._scenes.get(name)
        if scene is None:
            scene = load_scene(name, self.config.scene)
        self._geometry = SceneGeometry.from_scene(scene, self.config)
        self._renderer = DepthRenderer(scene, self.config.sensor)
        self._scene_name = name

    def _default_episode(self, scene_option, seed: int) -> Episode:
        if isinstance(scene_option, Scene):
            name = scene_option.name
        elif scene_option is not None:
            name = str(scene_option)
        else:
            name = resolve_scenes(self.config.eval.scenes, count=1)[0]
        self._use_scene(name, scene_option if isinstance(scene_option, Scene) else None)
        set_name = "explore" if self.task == "explore" else self.config.eval.episode_set
        if self.task == "pointnav" and set_name == "explore":
            set_name = "pointnav"
        found = generate_scene_episodes(self._geometry, set_name, 1, seed=seed, config=self.config)
        if not found:
            raise ValueError(f"scene '{name}': no '{set_name}' episode could be generated (seed {seed})")
        return found[0]

    # ----- gym API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        seeds = self.np_random.integers(0, 2**63 - 1, size=4)
        episode = options.get("episode")
        scene_option = options.get("scene")
        if episode is None:
            episode = self._default_episode(scene_option, int(seeds[3]))
        else:
            if self.task == "pointnav" and not isinstance(episode, PointNavEpisode):
                raise ValueError(f"episode {episode.episode_id}: task 'pointnav' needs a PointNavEpisode")
            if not isinstance(episode, (ExploreEpisode, PointNavEpisode)):
                raise ValueError(f"options['episode'] must be an episode, got {type(episode).__name__}")
            self._use_scene(episode.scene, scene_option if isinstance(scene_option, Scene) else None)
            validate_episode(episode, self._geometry, "reset")
        noise = self.config.noise
        actuation = None
        if noise.actuation:
            actuation = ActuationNoise(noise.actuation_multiplier, seed=int(seeds[0]))
        self._odometry = OdometryNoise(noise.noise_level, seed=int(seeds[1])) if noise.odometry else None
        self._renderer.rng = np.random.default_rng(int(seeds[2]))  # depth noise restarts with the episode
        self._robot = Robot(self._geometry.clearance, self.config.robot, actuation, pose=episode.start_pose)
        self._episode = episode
        self._start_pose = self._robot.pose
        self._trajectory = [self._start_pose]
        self._path_length, self._steps, self._collisions, self._done = 0.0, 0, 0, False
        self._goal = None
        if isinstance(episode, PointNavEpisode) and self.task == "pointnav":
            self._goal = np.asarray(episode.goal_xy, dtype=float)
            goal_in_start = between(self._start_pose, [self._goal[0], self._goal[1], self._start_pose[2]])
            self._pointgoal = goal_in_start[:2].astype(np.float32)
            self._geodesic = self._geodesic_now()
        return self._observation(np.zeros(3)), {"collided": False}

    def step(self, action):
        if self._robot is None:
            raise RuntimeError("UpenEnv.step() called before reset()")
        if self._done:
            raise RuntimeError("UpenEnv.step() called after the episode ended; call reset()")
        try:
            action = Action(int(action))
        except ValueError:
            raise ValueError(f"action must be one of {[a.value for a in Action]}, got {action!r}") from None
        result = self._robot.step(action)
        reported = result.true_delta
        if self._odometry is not None:
            reported = self._odometry.corrupt(action, result.true_delta)
        self._steps += 1
        self._collisions += int(result.collided)
        self._path_length += float(np.linalg.norm(result.true_delta[:2]))
        self._trajectory.append(result.pose)
        terminated = action == Action.STOP
        truncated = not terminated and self._steps >= self.max_steps
        self._done = terminated or truncated
        info = {"collided": result.collided}
        return self._observation(reported), self._reward(terminated), terminated, truncated, info

    def _reward(self, stopped: bool) -> float:
        """habitat's PointNav shaping (geodesic progress + slack + success on STOP); 0 for exploration."""
        if self._goal is None:
            return 0.0
        before, self._geodesic = self._geodesic, self._geodesic_now()
        reward = SLACK_REWARD + (before - self._geodesic if np.isfinite(before - self._geodesic) else 0.0)
        if stopped and self._geodesic <= self.config.policy.success_radius:
            reward += SUCCESS_REWARD
        return float(reward)

    def _geodesic_now(self) -> float:
        return self._geometry.navigable.geodesic_distance(self._robot.pose[:2], self._goal)

    def _observation(self, odometry: np.ndarray) -> dict:
        depth = self._renderer.render(self._robot.pose)
        obs = {
            "depth": depth[..., None].astype(np.float32),
            "odometry": np.asarray(odometry, dtype=np.float32),
        }
        if self.task == "pointnav":
            obs["pointgoal"] = self._pointgoal.copy()
        return obs

    # ----- evaluation-only access ---------------------------------------------------------------
    def true_pose(self) -> np.ndarray:
        """The robot's true pose, for evaluation only (cheap enough to ask every step)."""
        if self._robot is None:
            raise RuntimeError("UpenEnv.true_pose() called before reset()")
        return self._robot.pose

    def ground_truth(self) -> GroundTruth:
        if self._robot is None:
            raise RuntimeError("UpenEnv.ground_truth() called before reset()")
        g = self._geometry
        return GroundTruth(
            pose=self._robot.pose,
            start_pose=self._start_pose.copy(),
            trajectory=np.array(self._trajectory),
            gt_map=g.gt,
            spec=g.spec,
            navigable=g.navigable,
            episode=self._episode,
            goal_xy=None if self._goal is None else self._goal.copy(),
            geodesic_to_goal=self._geodesic_now() if self._goal is not None else float("nan"),
            path_length=self._path_length,
            steps=self._steps,
            collisions=self._collisions,
        )


def register_envs() -> None:
    """Register UPEN/Explore-v0 and UPEN/PointNav-v0 once (re-imports do nothing)."""
    for env_id, task in (("UPEN/Explore-v0", "explore"), ("UPEN/PointNav-v0", "pointnav")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="upen_pipeline.sim.env:UpenEnv", kwargs={"task": task})


register_envs()
