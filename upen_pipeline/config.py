"""Every setting of the pipeline as pydantic models, loaded from safe YAML with dotted overrides.

    cfg = load_config("explore", ["planner.name=BITstar", "eval.episodes=3"])   # a packaged config
    cfg = load_config("my_setup.yaml")                                          # a user's own file

Packaged configs (`upen_pipeline/configs/*.yaml`) ship with the package, so names work from any
working directory. Unknown keys and bad values are rejected with the offending dotted key named.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

# The package is installed as a directory (never zipped), so the resource is a real path.
PAPER_GLOBAL_SHAPE = (768, 768)  # the paper's global map: `mapping.global_shape=auto` before a scene is known
PACKAGED_CONFIG_DIR = Path(str(resources.files("upen_pipeline").joinpath("configs")))


class _Section(BaseModel):
    # allow_inf_nan=False: a NaN or infinite setting is never physically meaningful (`policy.a1=.nan`).
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class SceneConfig(_Section):
    """Procedural scenes and floor-plan import."""

    # Generator of the split scenes: "realistic" (angled walls, open plan, dense small furniture, matched
    # to real floors) or "classic" (axis-aligned guillotine rooms, few large pieces).
    style: Literal["realistic", "classic"] = "realistic"
    free_area_m2: tuple[float, float] = (40.0, 250.0)  # classic only; realistic is sized by its footprint
    wall_thickness: tuple[float, float] = (0.10, 0.20)
    ceiling_height: tuple[float, float] = (2.5, 3.0)
    door_width: tuple[float, float] = (0.8, 1.0)
    min_room_side: float = Field(2.2, gt=0.5)
    furniture_per_room: tuple[int, int] = (1, 4)
    floorplan_wall_height: float = Field(2.6, gt=0.3)
    gt_resolution: float = Field(0.05, gt=0.0)
    # realistic only: building footprint (m^2), log-normal about the median of real floors, clipped to range
    footprint_m2: tuple[float, float] = (40.0, 400.0)
    footprint_median_m2: float = Field(158.0, gt=0.0)
    outer_wall_thickness: tuple[float, float] = (0.15, 0.30)  # realistic only (m)
    inner_wall_thickness: tuple[float, float] = (0.08, 0.15)  # realistic only (m)
    slanted_wall_share: float = Field(0.45, ge=0.0, le=1.0)  # realistic only: partitions off the axes
    furniture_density: float = Field(0.6, ge=0.0)  # realistic only: pieces tried per m^2 of room floor
    # A floor plan whose GT grids or agent's map would need more (estimated before allocating) is refused.
    max_memory_gb: float = Field(8.0, gt=0.0)


class SensorConfig(_Section):
    width: int = Field(256, ge=16)  # smaller images leave too few pixels to map from (8x8 maps 0.2 m^2)
    height: int = Field(256, ge=16)
    hfov_deg: float = Field(90.0, gt=1.0, lt=179.0)
    camera_height: float = Field(1.25, gt=0.0)
    min_depth: float = Field(0.0, ge=0.0)
    max_depth: float = Field(10.0, gt=0.0)
    depth_noise: bool = False
    depth_noise_sigma_at_1m: float = Field(0.01, ge=0.0)  # Redwood-style: sigma grows with depth^2
    depth_dropout: float = Field(0.01, ge=0.0, le=1.0)
    pose_observation: bool = True  # habitat's noiseless GPS + compass observations (gps, compass)


class RobotConfig(_Section):
    forward_step: float = Field(0.25, gt=0.0, le=1.0)  # m; longer steps jump through walls and doors
    turn_deg: float = Field(10.0, gt=0.0, le=180.0)  # a turn beyond half a circle is the opposite turn
    radius: float = Field(0.18, gt=0.0)
    height: float = Field(1.5, gt=0.0)
    collision_substep: float = Field(0.01, gt=0.0)


class NoiseConfig(_Section):
    actuation: bool = False
    actuation_multiplier: float = Field(0.5, ge=0.0)
    odometry: bool = False
    noise_level: float = Field(1.0, ge=0.0)


class MappingConfig(_Section):
    resolution: float = Field(0.05, gt=0.0)
    # "auto": sized per episode to the building (`shape_for`); [H, W] cells: one fixed map for every scene.
    global_shape: tuple[int, int] | Literal["auto"] = "auto"
    crop_shape: tuple[int, int] = (160, 160)
    proj_min_depth: float = Field(0.5, ge=0.0)
    proj_max_depth: float = Field(3.0, gt=0.0)
    obstacle_height: float = Field(0.25, ge=0.0)  # above the floor: occupied
    ceiling_cut: float = Field(2.25, gt=0.0)  # above the floor: dropped (ceilings)
    # Returns nearer than proj_min_depth still mark obstacles when they lie between obstacle_height and
    # ceiling_cut (a wall right in front of the start); they never make free cells.
    proj_near_obstacles: bool = True
    observation_weight: float = Field(1.0, gt=0.0)  # log-odds weight of one observation
    logodds_clamp: float = Field(8.0, gt=0.0)

    @field_validator("global_shape", mode="before")
    @classmethod
    def _auto_or_cells(cls, value):
        if value == "auto" or (isinstance(value, (list, tuple)) and len(value) == 2):
            return value
        raise ValueError(f"must be 'auto' or [H, W] cells, got {value!r}")

    @model_validator(mode="after")
    def _ranges(self):
        if min(self.crop_shape) < 1:
            raise ValueError(f"crop_shape {list(self.crop_shape)} must have sides >= 1")
        if self.global_shape != "auto" and any(
                g < c for g, c in zip(self.global_shape, self.crop_shape, strict=True)):
            raise ValueError(f"global_shape {list(self.global_shape)} must be at least crop_shape "
                             f"{list(self.crop_shape)} on each side")
        if self.proj_min_depth >= self.proj_max_depth:
            raise ValueError("proj_min_depth must be < proj_max_depth")
        if self.obstacle_height >= self.ceiling_cut:
            raise ValueError("obstacle_height must be < ceiling_cut")
        return self

    def shape_for(self, diagonal_m: float | None) -> tuple[int, int]:
        """The global map (H, W) for a building whose bounding box has this diagonal (m).

        An explicit `global_shape` is returned as is. `auto`: the agent does not know where in the
        building it starts, so the map centred on its start must reach a diagonal in every direction:
        side = 2 * diagonal / resolution + the crop, rounded up to a multiple of 32 cells, at least the
        crop. Without a building (`diagonal_m` None) `auto` is the paper's 768 x 768.
        """
        if self.global_shape != "auto":
            return tuple(self.global_shape)
        if diagonal_m is None:
            return PAPER_GLOBAL_SHAPE
        crop = max(self.crop_shape)
        side = max(crop, math.ceil((2.0 * diagonal_m / self.resolution + crop) / 32) * 32)
        return (side, side)


class PredictorConfig(_Section):
    enabled: bool = True
    members: int = Field(4, ge=1)
    base_channels: int = Field(8, ge=4)
    downsample: int = Field(2, ge=1)  # predict at resolution * downsample, upsample back
    weights: str = "default"  # "default" = the shipped ensemble, else a .safetensors path
    predict_every: int = Field(1, ge=1)
    # How member maps fuse predictions: per-cell running averages ("average": the disagreement
    # survives over time) or tempered log-odds ("logodds": saturates into agreement; for comparison).
    fusion: Literal["average", "logodds"] = "average"
    # "average": at most this many predictions averaged per cell; 1 keeps each member's latest
    # prediction, which measured best (averaging more washes the members' disagreement out).
    memory: float = Field(1.0, ge=1.0)
    prediction_weight: float = Field(0.3, gt=0.0)  # log-odds weight of one prediction (< 1: correlated)
    prediction_clamp: float = Field(3.0, gt=0.0)
    # torch threads per agent: evaluation runs one worker per core, so more threads would oversubscribe
    threads: int = Field(1, ge=1)


class PlannerConfig(_Section):
    name: str = "RRT"
    step_cells: int = Field(5, ge=1)
    goal_bias: float = Field(0.2, ge=0.0, le=1.0)
    candidates: int = Field(10, ge=1)
    max_iterations: int = Field(2500, ge=10)
    # A safety cap (s, at most a minute per solve): the iteration bound stops solves (determinism).
    time_limit: float = Field(2.0, gt=0.0, le=60.0)
    # Seconds one replan may spend planning, all its candidates together: no solve starts after it and
    # none runs past it, so planners that always spend their whole time limit (PRM, PRMstar) stay bounded.
    # Measured: RRT replans take ~20 ms, BITstar's <= 0.6 s; a call cut by the budget is not reproducible.
    replan_budget: float = Field(1.0, gt=0.0, le=120.0)
    occupied_threshold: float = Field(0.5, gt=0.0, lt=1.0)
    window_margin: float = Field(1.5, ge=0.0)  # m planned beyond the known part of the map
    # What optimising planners (RRTstar, BITstar, FMT, ...) minimise: path length, or a cost built
    # from the ensemble's maps (exploration: information from the variance; point-goal: length plus
    # occupancy risk). "auto": the ensemble's cost for planners that optimise one, else length.
    # Planners that cannot take an objective plan without it and say so in the results.
    objective: Literal["auto", "length", "ensemble"] = "auto"
    # OMPL parameters of the planner by their declared names (range, goal_bias, rewire_factor, ...),
    # set after the pipeline's own range and goal bias: these win. Names and values (numbers, true / false)
    # are checked against the planner when the run is configured.
    params: dict[str, object] = Field(default_factory=dict)
    # Exploration candidates: branches of one tree from the agent ("tree"), or paths to goals spread
    # on a ring ("goals"); "auto": tree for the planners that grow one (RRT, RRTstar, KPIECE1, ...).
    candidates_from: Literal["auto", "tree", "goals"] = "auto"


class PolicyConfig(_Section):
    method: str = "upen"  # a registered method (upen_pipeline.policies.registry), checked where it is built
    replan_every_explore: int = Field(30, ge=1)
    replan_every_pointnav: int = Field(20, ge=1)
    a1: float = 0.1
    a2: float = 0.5
    branch_length: float = Field(4.0, gt=0.0)
    explore_far: bool = True  # nothing uncertain within a branch: paths to the most uncertain places
    # Exploration: a local branch must carry at least this mean member variance to be chosen for its
    # uncertainty; below it the far mode (paths to the most uncertain places), then frontiers decide.
    # Branches (`branch_length`) reach past the 3 m the depth sees: the authors' 2.5 m branches end
    # inside what the agent has observed, and with them and a 0.003 gate local branches decided 5 % of
    # replans on six test episodes at T = 300; 4 m and 0.001 gave 33 % and 16 % more coverage there.
    min_uncertainty: float = Field(0.001, ge=0.0)
    # The variance exploration maximises: of P(free) (can the robot drive there?) or, as the paper, of
    # P(occupied); with the void class the latter is high along the whole outside of the walls.
    explore_variance_of: Literal["free", "occupied"] = "free"
    # What a local branch's mean variance is taken over: the cells it passes (the paper's Eq. 1) or
    # the floor the camera sees while driving it ("view"; the camera never sees the cells it drives on).
    # "gain": the sum over that floor in m^2 (all the variance the view takes in), not its mean; the
    # gate is then `min_uncertainty` m^2. It covered as much embedded and less on floors cut from scans.
    branch_score: Literal["path", "view", "gain"] = "view"
    stg_distance: float = Field(2.5, gt=0.0)
    success_radius: float = Field(0.2, gt=0.0)
    # Point-goal: STOP this near the goal by the pose estimate. "auto": 0.75 x success_radius with exact
    # poses (slam.mode gt); with estimated ones a final approach first brings the estimate within 0.05 m,
    # since the estimate's error adds to where the robot stops (`policies/navigator.py`).
    stop_within: float | Literal["auto"] = "auto"

    @field_validator("stop_within")
    @classmethod
    def _positive_stop(cls, value):
        if value != "auto" and not value > 0:
            raise ValueError(f"policy.stop_within must be > 0 m or 'auto', got {value}")
        return value
    # Progress monitor (policies/progress.py): no net motion of `progress_min_motion_m` and no observed
    # area growth of `progress_min_area_m2` over `progress_window` steps (longer than a replanning period
    # and a full turn in place), or `progress_max_bumps` blocked forward moves within it, is a stall: the
    # short-term goal is given up and the agent replans at once. progress_window = 0 turns it off.
    progress_window: int = Field(40, ge=0)
    progress_min_motion_m: float = Field(0.5, ge=0.0)
    progress_min_area_m2: float = Field(0.5, ge=0.0)
    progress_max_bumps: int = Field(6, ge=1)
    # A goal replanned to `progress_goal_replans` times in a row (the scheduled replans choose it again)
    # while the robot got no `progress_min_motion_m` nearer it is given up too: the robot moves, so the
    # monitor sees progress, but it swings about without getting there. 0 turns it off.
    progress_goal_replans: int = Field(2, ge=0)
    # Coverage rescue (policies/rescue.py, exploration): when the observed area grew by less than
    # `rescue_min_area_m2` over `rescue_window` steps (half the 300 steps that count as a stall in the
    # evaluation), replans go to the observed map's frontiers until it has grown by `rescue_area_m2`.
    # Predicted void can hide reachable floor from every objective on the fused map; this finds it.
    # 2 m^2, not "nothing new": a robot that crawls round the furniture of the rooms it knows keeps
    # seeing specks (2 m^2 in 175 steps while half a floor lay behind a wall the members called the
    # building's outline). rescue_window = 0 turns it off.
    rescue_window: int = Field(150, ge=0)
    rescue_min_area_m2: float = Field(2.0, ge=0.0)
    rescue_area_m2: float = Field(2.0, gt=0.0)


class SlamConfig(_Section):
    mode: Literal["gt", "odometry", "slam"] = "gt"
    voxel: float = Field(0.1, gt=0.0)
    min_fitness: float = Field(0.45, ge=0.0, le=1.0)
    keyframe_distance: float = Field(0.5, gt=0.0)
    keyframe_angle_deg: float = Field(15.0, gt=0.0)
    loop_radius: float = Field(1.0, gt=0.0)
    # ICP reference of each new frame (keyframe: less drift)
    register_to: Literal["frame", "keyframe"] = "keyframe"
    reanchor: bool = True  # rebuild the maps at the corrected poses after a loop closure
    reanchor_distance: float = Field(0.05, gt=0.0)  # m a past pose must move to trigger it
    reanchor_angle_deg: float = Field(1.0, gt=0.0)


class EvalConfig(_Section):
    task: Literal["explore", "pointnav"] = "explore"
    scenes: str = "test"
    episode_set: Literal["explore", "pointnav", "pointnav-hard"] = "explore"
    episodes: int = Field(2, ge=1)
    steps: int = Field(500, ge=1)
    snapshots: list[int] = [500, 1000]
    curve_every: int = Field(25, ge=0)  # map metrics every k steps for the curves (0: off)
    backend: Literal["serial", "process", "ray"] = "serial"
    workers: int = Field(0, ge=0)  # 0 = number of cores
    out: str = "runs/latest"


class Config(_Section):
    seed: int = 0
    scene: SceneConfig = SceneConfig()
    sensor: SensorConfig = SensorConfig()
    robot: RobotConfig = RobotConfig()
    noise: NoiseConfig = NoiseConfig()
    mapping: MappingConfig = MappingConfig()
    predictor: PredictorConfig = PredictorConfig()
    planner: PlannerConfig = PlannerConfig()
    policy: PolicyConfig = PolicyConfig()
    slam: SlamConfig = SlamConfig()
    eval: EvalConfig = EvalConfig()


def set_dotted(tree: dict, key: str, value) -> None:
    node = tree
    parts = key.split(".")
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ValueError(f"config override '{key}': '{part}' is not a section")  # noqa: TRY004
        node = child
    node[parts[-1]] = value


def parse_override(text: str) -> tuple[str, object]:
    """'planner.name=BITstar' -> ('planner.name', 'BITstar'); values are parsed as safe YAML."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"config override '{text}' must look like section.key=value")
    return key.strip(), yaml.safe_load(raw) if raw.strip() else ""


def _format_error(error: ValidationError, source: str, prefix: str = "") -> str:
    first = error.errors()[0]
    key = prefix + (".".join(str(p) for p in first["loc"]) or "<root>")
    if first["type"] == "extra_forbidden":
        return f"{source}: unknown config key '{key}'"
    return f"{source}: bad value for '{key}': {first['msg']}"


def load_yaml(path: str | Path, what: str = "config file") -> dict:
    """A YAML mapping read with safe_load; `what` names the file in errors ("map file", ...)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} '{path}' does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{what} '{path}' is not valid YAML: {str(e).splitlines()[0]}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):  # a bad file is a ValueError, like every other malformed input
        raise ValueError(f"{what} '{path}' must hold a mapping at the top level")  # noqa: TRY004
    return data


def config_names() -> list[str]:
    """Names of the packaged configs ('default', 'explore', 'noisy', ...)."""
    return sorted(p.stem for p in PACKAGED_CONFIG_DIR.glob("*.yaml"))


def packaged_config(name: str | Path) -> Path | None:
    """The packaged file of a bare name ('noisy' or 'noisy.yaml'); None when there is none."""
    text = str(name)
    if not text or Path(text).name != text:  # a path with folders is the user's file, never packaged
        return None
    path = PACKAGED_CONFIG_DIR / (text if text.endswith(".yaml") else f"{text}.yaml")
    return path if path.is_file() else None


def resolve_config_path(name: str | Path) -> Path:
    """A config given as a path, or by packaged name ('noisy' -> upen_pipeline/configs/noisy.yaml).

    An existing file wins over a packaged name; neither is one FileNotFoundError naming both.
    """
    path = Path(name)
    if path.is_file():
        return path
    packaged = packaged_config(name)
    if packaged is not None:
        return packaged
    raise FileNotFoundError(f"config file '{path}' does not exist and is not a packaged config "
                            f"({', '.join(config_names())})")


def config_tree(path: str | Path | None = None, overrides: list[str] | None = None) -> tuple[dict, str]:
    """The raw settings tree: YAML file (optional, may `include:` others) <- dotted overrides; and its
    source."""
    tree: dict = {}
    source = "defaults"
    if path is not None:
        path = resolve_config_path(path)
        source = str(path)
        tree = _load_with_includes(path)
    for text in overrides or []:
        key, value = parse_override(text)
        set_dotted(tree, key, value)
        source = f"{source} + --set"
    return tree, source


def validate(model: type[BaseModel], tree: dict, source: str, prefix: str = ""):
    """`model` from `tree`, or a one-line ValueError naming the offending (prefixed) key."""
    try:
        return model.model_validate(tree)
    except ValidationError as e:
        raise ValueError(_format_error(e, source, prefix)) from None


def load_config(path: str | Path | None = None, overrides: list[str] | None = None, **sections) -> Config:
    """Defaults <- YAML file <- overrides <- keyword sections, validated."""
    tree, source = config_tree(path, overrides)
    for key, value in sections.items():
        set_dotted(tree, key, value)
    return validate(Config, tree, source)


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        both_sections = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _merge(out[key], value) if both_sections else value
    return out


def _load_with_includes(path: Path, depth: int = 0) -> dict:
    if depth > 8:
        raise ValueError(f"config file '{path}': include chain too deep")
    data = load_yaml(path)
    includes = data.pop("include", [])
    includes = [includes] if isinstance(includes, str) else includes
    if not isinstance(includes, list):
        raise ValueError(f"config file '{path}': include must be a file name or a list of file names, "  # noqa: TRY004
                         f"got {includes!r}")
    tree: dict = {}
    for name in includes:
        tree = _merge(tree, _load_with_includes(_include_path(path, name), depth + 1))
    return _merge(tree, data)


def _include_path(including: Path, name: str) -> Path:
    """An include resolves beside the including file first, then among the packaged configs."""
    if not isinstance(name, str):
        raise ValueError(f"config file '{including}': include entries must be file names, got {name!r}")
    beside = including.parent / name
    if beside.is_file():
        return beside
    packaged = packaged_config(name)
    if packaged is None:
        raise FileNotFoundError(f"config file '{including}': include '{name}' is neither beside it nor a "
                                f"packaged config ({', '.join(config_names())})")
    return packaged


def dump_config(cfg: Config) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
