"""The embedded simulator as a Gymnasium environment: depth + odometry (+ point goal) in, actions out.

    env = UpenEnv(config, task="pointnav")
    obs, info = env.reset(seed=0, options={"episode": episode})
    obs, reward, terminated, truncated, info = env.step(Action.MOVE_FORWARD)
    truth = env.ground_truth()          # for evaluation only: true pose, GT map, geodesic to goal, ...

Observations: the depth image, the REPORTED agent-frame motion of the last action (true motion + ANS
odometry noise when `noise.odometry` is on), for point-goal the goal in the start pose's frame, and
with `sensor.pose_observation` habitat's noiseless GPS + compass (`gps`: x, y in the start frame;
`compass`: heading relative to the start), which the `gt` localization reads; turn it off for a
robot without one. Every bound is finite: depth in [0, max_depth], odometry within what one action
can do (see `odometry_bound`), positions within the agent's map side. The step budget is `eval.steps`
unless given. `render_mode="rgb_array"` draws the GT map with the true trajectory (and the goal);
`"depth_array"` returns the latest depth image.

The agent's map: after `reset`, `env.map_shape` is the global map (H, W) for this episode's building
(`mapping.global_shape=auto`: sized to it, see `MappingConfig.shape_for`; an explicit shape is
checked to hold it), and the position bounds of `observation_space` follow it. Episodes are loaded
from their `source`; a scene whose grids and map would need more than `scene.max_memory_gb` is
refused before they are allocated.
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
from upen_pipeline.sim.catalog import load_scene, resolve_scenes, scene_source
from upen_pipeline.sim.episodes import (
    Episode,
    ExploreEpisode,
    PointNavEpisode,
    generate_scene_episodes,
    validate_episode,
)
from upen_pipeline.sim.geodesic import NavigableGrid, SceneGeometry, format_bytes, geometry_memory_bytes
from upen_pipeline.sim.noise import LOCOBOT_PROPORTIONAL, ActuationNoise, OdometryNoise
from upen_pipeline.sim.renderer import DepthRenderer
from upen_pipeline.sim.robot import Robot
from upen_pipeline.sim.scene import Scene

TASKS = ("explore", "pointnav")
SUCCESS_REWARD, SLACK_REWARD = 2.5, -0.01  # habitat's PointNav reward shaping
RENDER_MODES = ("rgb_array", "depth_array")
# Per unit of noise.noise_level: the ANS odometry errors have millimetre / tenth-of-a-degree spreads,
# so these margins are tens of standard deviations.
ODOMETRY_ERROR_MARGIN = np.array([0.1, 0.1, np.deg2rad(10.0)])


def odometry_bound(config: Config) -> np.ndarray:
    """Largest |dx|, |dy|, |dyaw| one action can report, doubled for margin: the commanded step or turn,
    the actuation noise at its 3-sigma truncation (the robot never slides), and the odometry error."""
    translation, rotation = config.robot.forward_step, np.deg2rad(config.robot.turn_deg)
    noise = config.noise
    if noise.actuation:
        extra_translation, extra_rotation = _actuation_reach()
        translation += noise.actuation_multiplier * extra_translation
        rotation += noise.actuation_multiplier * extra_rotation
    bound = np.array([translation, translation, rotation])
    if noise.odometry:
        bound += noise.noise_level * ODOMETRY_ERROR_MARGIN
    return 2.0 * bound


def _actuation_reach() -> tuple[float, float]:
    """Largest translation (m) and rotation (rad) noise of the LoCoBot tables, at their 3-sigma cut."""
    def reach(gaussian) -> float:
        return float(np.linalg.norm(np.abs(gaussian.mean) + 3.0 * gaussian.std))

    models = LOCOBOT_PROPORTIONAL.values()
    return max(reach(m.translation) for m in models), max(reach(m.rotation) for m in models)


def map_reach(config: Config, map_shape: tuple[int, int] | None = None) -> float:
    """The side of the agent's map (m), `map_shape` or else the configured one (`auto` without a scene:
    768 cells): a position further than that from the start in x or y cannot be on the map centred on
    the start, so it bounds the goal and GPS observations."""
    shape = map_shape if map_shape is not None else config.mapping.shape_for(None)
    return float(max(shape) * config.mapping.resolution)


def map_memory_bytes(map_shape: tuple[int, int], config: Config) -> float:
    """Estimated peak bytes of the agent's maps: the observed log-odds (3 float32) and masks, and per
    ensemble member its running averages plus the member beliefs a snapshot reads (measured 87 B per
    cell with 4 members)."""
    return float(map_shape[0]) * map_shape[1] * (32 + 16 * config.predictor.members)


def building_extent(scene: Scene) -> tuple[float, float]:
    """Width and depth (m) of the scene's boxes: the building."""
    x0, y0, x1, y1 = scene.bounds_xy()
    return float(x1 - x0), float(y1 - y0)


def check_scene_memory(scene: Scene, config: Config) -> None:
    """One ValueError line naming the scene's source and the estimate when its GT grids and the agent's
    map would need more than `scene.max_memory_gb`; checked before either is allocated."""
    width, depth = building_extent(scene)
    shape = config.mapping.shape_for(float(np.hypot(width, depth)))
    needed = geometry_memory_bytes(width, depth, config.scene) + map_memory_bytes(shape, config)
    limit = config.scene.max_memory_gb
    if needed > limit * 2**30:
        raise ValueError(f"scene '{scene_source(scene)}': GT grids for {width:.0f} x {depth:.0f} m and a "
                         f"{shape[0]} x {shape[1]} agent's map (mapping.global_shape) would need an "
                         f"estimated {format_bytes(needed)}, more than scene.max_memory_gb = {limit:g}")


def scene_map_shape(config: Config, scene: Scene) -> tuple[int, int]:
    """The agent's global map (H, W) in `scene`: `auto` sized to the building, else the explicit shape."""
    return config.mapping.shape_for(float(np.hypot(*building_extent(scene))))


def check_map_holds(config: Config, scene: Scene, start_xy, shape: tuple[int, int]) -> None:
    """An explicit `mapping.global_shape` must reach the building's farthest corner from the start within
    the map's side (the bound of `map_reach`); else one ValueError line naming it. `auto` always does."""
    m = config.mapping
    if m.global_shape == "auto":
        return
    x0, y0, x1, y1 = scene.bounds_xy()
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    farthest = float(np.linalg.norm(corners - np.asarray(start_xy, dtype=float)[:2], axis=1).max())
    side = min(shape) * m.resolution
    if farthest > side:
        raise ValueError(f"mapping.global_shape {list(shape)} ({side:.1f} m) cannot hold scene "
                         f"'{scene.name}': its farthest corner lies {farthest:.1f} m from the start; "
                         f"use mapping.global_shape=auto or a larger map")


def observation_space(config: Config, task: str, map_shape: tuple[int, int] | None = None) -> spaces.Dict:
    s = config.sensor
    odometry = odometry_bound(config).astype(np.float32)
    reach = np.float32(map_reach(config, map_shape))
    obs = {
        "depth": spaces.Box(0.0, s.max_depth, (s.height, s.width, 1), np.float32),
        "odometry": spaces.Box(-odometry, odometry, dtype=np.float32),
    }
    if task == "pointnav":
        obs["pointgoal"] = spaces.Box(-reach, reach, (2,), np.float32)
    if s.pose_observation:
        obs["gps"] = spaces.Box(-reach, reach, (2,), np.float32)
        obs["compass"] = spaces.Box(-np.pi, np.pi, (1,), np.float32)
    return spaces.Dict(obs)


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

    metadata: ClassVar[dict] = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(
        self,
        config: Config | None = None,
        task: str = "explore",
        max_steps: int | None = None,
        scenes: Mapping[str, Scene] | None = None,
        render_mode: str | None = None,
    ):
        if task not in TASKS:
            raise ValueError(f"unknown task '{task}' (choose from {', '.join(TASKS)})")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode '{render_mode}' (choose from {', '.join(RENDER_MODES)})")
        self.config = config or Config()
        self.task = task
        self.render_mode = render_mode
        self.max_steps = int(max_steps or self.config.eval.steps)
        self._scenes = dict(scenes or {})  # reset() without an episode or scene uses the first of them
        self.observation_space = observation_space(self.config, task)
        self.action_space = spaces.Discrete(len(Action))
        self._scene_name: str | None = None
        self._geometry: SceneGeometry | None = None
        self._renderer: DepthRenderer | None = None
        self._robot: Robot | None = None
        self.map_shape: tuple[int, int] | None = None  # the agent's map for the episode (after reset)

    # ----- scene cache ------------------------------------------------------------------------
    def _use_scene(self, reference: str, scene: Scene | None, name: str | None = None) -> None:
        """Make `scene`, else the one `self._scenes` holds under `reference` or `name`, else the one
        `load_scene(reference)` loads, the current scene (cached by reference)."""
        if (self._geometry is not None and reference == self._scene_name
                and scene in (None, self._geometry.scene)):
            return
        if scene is None:
            scene = self._scenes.get(reference) or self._scenes.get(name)
        if scene is None:
            scene = load_scene(reference, self.config.scene)
        check_scene_memory(scene, self.config)
        self._geometry = SceneGeometry.from_scene(scene, self.config)
        self._renderer = DepthRenderer(scene, self.config.sensor)
        self._scene_name = reference

    def _default_episode(self, scene_option, seed: int) -> Episode:
        if isinstance(scene_option, Scene):
            name = scene_source(scene_option)
        elif scene_option is not None:
            name = str(scene_option)
        elif self._scenes:
            name = next(iter(self._scenes))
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
            scene = scene_option if isinstance(scene_option, Scene) else None
            self._use_scene(episode.source, scene, episode.scene)
            validate_episode(episode, self._geometry, "reset")
        self._size_map()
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
            reach, offset = map_reach(self.config, self.map_shape), float(np.abs(self._pointgoal).max())
            if offset > reach:
                raise ValueError(f"episode {episode.episode_id}: the goal lies {offset:.1f} m from the start "
                                 f"along x or y, beyond the agent's map side {reach:.1f} m "
                                 "(mapping.global_shape x mapping.resolution)")
            self._geodesic = self._geodesic_now()
        check_map_holds(self.config, self._geometry.scene, self._start_pose[:2], self.map_shape)
        return self._observation(np.zeros(3)), {"collided": False}

    def _size_map(self) -> None:
        """`map_shape` for this scene, and the position bounds of the observations that follow it."""
        shape = scene_map_shape(self.config, self._geometry.scene)
        if shape != self.map_shape:
            self.map_shape = shape
            self.observation_space = observation_space(self.config, self.task, shape)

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
        self._depth = self._renderer.render(self._robot.pose)
        obs = {
            "depth": self._depth[..., None].astype(np.float32),
            "odometry": np.asarray(odometry, dtype=np.float32),
        }
        if self.task == "pointnav":
            obs["pointgoal"] = self._pointgoal.copy()
        if self.config.sensor.pose_observation:  # habitat's GPS + compass: the true pose in the start frame
            x, y, yaw = between(self._start_pose, self._robot.pose)
            obs["gps"] = np.array([x, y], dtype=np.float32)
            obs["compass"] = np.array([yaw], dtype=np.float32)
        return obs

    def render(self):
        """`rgb_array`: (H, W, 3) uint8 top-down GT map with the true trajectory, pose and goal;
        `depth_array`: the latest depth image (H, W) float32; None without a render mode."""
        if self.render_mode is None:
            return None
        if self._robot is None:
            raise RuntimeError("UpenEnv.render() called before reset()")
        if self.render_mode == "depth_array":
            return self._depth.copy()
        g = self._geometry
        return top_down_panel(g.gt, g.spec, np.array(self._trajectory), self._goal, self.config.robot.radius)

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


# ----- the top-down panel (rgb_array); colours by map class: unknown, occupied, free ----------------
PANEL_COLOURS = np.array([[217, 217, 217], [48, 48, 48], [255, 255, 255]], np.uint8)
TRAJECTORY_COLOUR, ROBOT_COLOUR, GOAL_COLOUR = (31, 119, 180), (214, 39, 40), (44, 160, 44)
PANEL_MIN_SIDE = 480  # px: small maps are scaled up by a whole factor so the robot stays visible


def top_down_panel(gt_map: np.ndarray, spec: GridSpec, trajectory: np.ndarray, goal_xy,
                   radius: float) -> np.ndarray:
    """(H, W, 3) uint8 image of the GT map (+y up), the true trajectory, the robot disc with a heading
    tick at the last pose of `trajectory` (N, 3), and the goal when given."""
    scale = max(1, -(-PANEL_MIN_SIDE // max(gt_map.shape)))
    image = np.repeat(np.repeat(PANEL_COLOURS[gt_map], scale, axis=0), scale, axis=1)

    def pixels(xy) -> np.ndarray:  # continuous (row, col) in the scaled image
        return spec.world_to_continuous(xy) * scale

    radius_px = max(radius / spec.resolution * scale, 2.0)
    width = max(1, scale)
    _polyline(image, pixels(trajectory[:, :2]), TRAJECTORY_COLOUR, width)
    if goal_xy is not None:
        _disc(image, pixels(goal_xy), radius_px, GOAL_COLOUR)
    x, y, yaw = trajectory[-1]
    _disc(image, pixels([x, y]), radius_px, ROBOT_COLOUR)
    tip = [x + 2.0 * radius * np.cos(yaw), y + 2.0 * radius * np.sin(yaw)]
    _polyline(image, pixels(np.array([[x, y], tip])), ROBOT_COLOUR, width + 1)
    return np.ascontiguousarray(image[::-1])  # row 0 at the top: +y up, as plots with origin='lower'


def _polyline(image: np.ndarray, points: np.ndarray, colour, width: int = 1) -> None:
    """Paint a line `width` px wide through consecutive (row, col) points, two samples per px of length."""
    samples = [points[:1]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        n = int(np.ceil(2.0 * np.linalg.norm(b - a))) + 1
        samples.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    rc = np.floor(np.concatenate(samples)).astype(int)
    offsets = np.arange(width) - (width - 1) // 2
    for dr in offsets:
        for dc in offsets:
            _paint(image, rc + [dr, dc], colour)


def _disc(image: np.ndarray, centre: np.ndarray, radius: float, colour) -> None:
    r0, c0 = np.floor(centre - radius).astype(int)
    rows, cols = np.mgrid[r0 : r0 + int(2 * radius) + 2, c0 : c0 + int(2 * radius) + 2]
    inside = (rows + 0.5 - centre[0]) ** 2 + (cols + 0.5 - centre[1]) ** 2 <= radius**2
    _paint(image, np.stack([rows[inside], cols[inside]], axis=-1), colour)


def _paint(image: np.ndarray, rc: np.ndarray, colour) -> None:
    """Set the pixels (N, 2) that fall inside the image."""
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < image.shape[0]) & (rc[:, 1] >= 0) & (rc[:, 1] < image.shape[1])
    image[rc[ok, 0], rc[ok, 1]] = colour
