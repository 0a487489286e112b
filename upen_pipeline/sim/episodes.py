"""Episodes: seeded generation per episode set, habitat-style json.gz I/O, validation, Table IV statistics.

File format (habitat's PointNav layout, in OUR world frame):

    {"format": "upen-episodes-v1", "episode_set": ..., "split": ..., "seed": ...,
     "episodes": [{"episode_id": "0", "scene_id": "test:3",   # or "maps/office.yaml" + "scene_name"
                   "start_position": [x, y, 0.0],            # metres, world frame, z = floor
                   "start_rotation": [0, 0, sin(yaw/2), cos(yaw/2)],   # quaternion [x, y, z, w] about +z
                   "goals": [{"position": [x, y, 0.0], "radius": 0.2}],  # [] for exploration
                   "info": {"geodesic_distance", "euclidean_distance", "geo_to_euclid_ratio", "difficulty"}}]}

`scene_id` is what `catalog.load_scene` loads (an episode's `source`): a split name, or a floor-plan
file written relative to the episode file's folder and resolved against it on reading (absolute in
memory), so the two move together; `scene_name`, the short display name (`scene`), when it differs.

Generation is rejection sampling as habitat's / the authors' generator: draw a goal on a large enough
island, draw starts, reject on distance, GEDR or a failed greedy-follower replay. Same seed, same
scene name -> same episodes, whatever other scenes are generated with them.
"""

from __future__ import annotations

import gzip
import json
import math
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from upen_pipeline.config import Config
from upen_pipeline.geometry import wrap_angle
from upen_pipeline.map_classes import OCCUPIED, UNKNOWN
from upen_pipeline.sim.catalog import load_scene, scene_source, source_from, source_relative_to
from upen_pipeline.sim.geodesic import SceneGeometry
from upen_pipeline.sim.greedy_follower import greedy_follower

FORMAT = "upen-episodes-v1"


class _SourceOrName:
    def __post_init__(self):  # an episode made without a source is loaded by its scene's name
        object.__setattr__(self, "source", self.source or self.scene)


@dataclass(frozen=True)
class ExploreEpisode(_SourceOrName):
    episode_id: str
    scene: str  # display name
    start_pose: tuple[float, float, float]
    source: str = ""  # what `load_scene` loads (split name or floor-plan path); "" = the scene's name


@dataclass(frozen=True)
class PointNavEpisode(_SourceOrName):
    episode_id: str
    scene: str  # display name
    start_pose: tuple[float, float, float]
    goal_xy: tuple[float, float]
    geodesic_distance: float
    euclidean_distance: float
    gedr: float
    difficulty: str
    source: str = ""  # what `load_scene` loads (split name or floor-plan path); "" = the scene's name


Episode = ExploreEpisode | PointNavEpisode


@dataclass(frozen=True)
class EpisodeSetSpec:
    """Acceptance rules of one episode set (distances in metres)."""

    name: str
    pointnav: bool
    min_geodesic: float = 0.0
    max_geodesic: float = math.inf
    min_gedr: float = 1.0
    min_island_radius: float = 0.0
    greedy_check: bool = True
    fixed_difficulty: str | None = None


EPISODE_SETS = {
    "explore": EpisodeSetSpec("explore", pointnav=False, greedy_check=False),
    "pointnav": EpisodeSetSpec("pointnav", pointnav=True, min_geodesic=1.0, max_geodesic=20.0, min_gedr=1.1),
    # The paper's MP3D Val-Hard rules (the authors' episode generator).
    "pointnav-hard": EpisodeSetSpec(
        "pointnav-hard", True, min_geodesic=4.0, max_geodesic=13.0, min_gedr=2.5, min_island_radius=1.5,
        fixed_difficulty="hard",
    ),
}


def difficulty_of(geodesic: float) -> str:
    """The test-split rule of the authors' metrics: > 13 m hard, > 7 m medium, else easy."""
    return "hard" if geodesic > 13.0 else "medium" if geodesic > 7.0 else "easy"


def episode_set(name: str) -> EpisodeSetSpec:
    if name not in EPISODE_SETS:
        raise ValueError(f"unknown episode set '{name}' (choose from {', '.join(EPISODE_SETS)})")
    return EPISODE_SETS[name]


# ----- generation -------------------------------------------------------------------------------
def _scene_rng(seed: int, scene_name: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(scene_name.encode())])


def _start_pose(xy, rng) -> tuple[float, float, float]:
    return (float(xy[0]), float(xy[1]), float(wrap_angle(rng.uniform(-np.pi, np.pi))))


def generate_scene_episodes(
    geometry: SceneGeometry,
    set_name: str,
    count: int,
    seed: int = 0,
    config: Config | None = None,
    max_goals: int = 400,
    starts_per_goal: int = 50,
    id_offset: int = 0,
) -> list[Episode]:
    """Up to `count` episodes of one scene (fewer when the rejection budget runs out)."""
    spec, config = episode_set(set_name), config or Config()
    nav, name, source = geometry.navigable, geometry.scene.name, scene_source(geometry.scene)
    rng = _scene_rng(seed, name)
    episodes: list[Episode] = []
    if not spec.pointnav:
        for i in range(count):
            start = _start_pose(nav.sample_navigable(rng, nav.largest_component()), rng)
            episodes.append(ExploreEpisode(str(id_offset + i), name, start, source=source))
        return episodes
    for _ in range(max_goals):
        if len(episodes) == count:
            break
        goal = nav.sample_navigable(rng)
        if nav.island_radius(goal) < spec.min_island_radius:
            continue
        field = nav.distance_field(goal)
        for _ in range(starts_per_goal):
            start_xy = nav.sample_navigable(rng)
            geo = nav.distance_from_field(field, start_xy)
            euclid = float(np.linalg.norm(start_xy - goal))
            if not (spec.min_geodesic < geo < spec.max_geodesic) or euclid <= 0:
                continue
            if geo / euclid < spec.min_gedr:
                continue
            start = _start_pose(start_xy, rng)
            if spec.greedy_check and greedy_follower(geometry, start, goal, config) is None:
                continue
            episodes.append(
                PointNavEpisode(
                    episode_id=str(id_offset + len(episodes)),
                    scene=name,
                    start_pose=start,
                    goal_xy=(float(goal[0]), float(goal[1])),
                    geodesic_distance=float(geo),
                    euclidean_distance=euclid,
                    gedr=float(geo / euclid),
                    difficulty=spec.fixed_difficulty or difficulty_of(geo),
                    source=source,
                )
            )
            break  # one episode per goal, as habitat draws a fresh pair each time
    return episodes


def generate_episodes(
    scenes: Sequence,
    set_name: str,
    per_scene: int,
    seed: int = 0,
    config: Config | None = None,
) -> tuple[list[Episode], dict[str, int]]:
    """Episodes for each scene (a `Scene` or a name for `catalog.load_scene`), ids unique over the set.

    Returns the episodes and, per scene source, how many were found (less than `per_scene` when the
    scene has too few valid pairs, e.g. no U-turns for pointnav-hard).
    """
    config = config or Config()
    episode_set(set_name)
    if per_scene < 1:
        raise ValueError(f"episodes per scene must be >= 1, got {per_scene}")
    episodes: list[Episode] = []
    found: dict[str, int] = {}
    for scene in scenes:
        geometry = SceneGeometry.from_scene(_as_scene(scene, config), config)
        new = generate_scene_episodes(geometry, set_name, per_scene, seed, config, id_offset=len(episodes))
        found[scene_source(geometry.scene)] = len(new)
        episodes.extend(new)
    return episodes, found


def _as_scene(scene, config: Config):
    if isinstance(scene, str):
        return load_scene(scene, config.scene)
    return scene


# ----- I/O --------------------------------------------------------------------------------------
def _quaternion_z(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)]


def episode_to_dict(ep: Episode, goal_radius: float = 0.2, folder: str | Path | None = None) -> dict:
    """The habitat-style record; a floor-plan `scene_id` relative to `folder` when given (the episode
    file's folder), else as the episode holds it."""
    x, y, yaw = ep.start_pose
    out = {
        "episode_id": ep.episode_id,
        "scene_id": ep.source if folder is None else source_relative_to(ep.source, folder),
        "start_position": [x, y, 0.0],
        "start_rotation": _quaternion_z(yaw),
        "goals": [],
        "info": {},
    }
    if ep.scene != ep.source:
        out["scene_name"] = ep.scene
    if isinstance(ep, PointNavEpisode):
        out["goals"] = [{"position": [ep.goal_xy[0], ep.goal_xy[1], 0.0], "radius": goal_radius}]
        out["info"] = {
            "geodesic_distance": ep.geodesic_distance,
            "euclidean_distance": ep.euclidean_distance,
            "geo_to_euclid_ratio": ep.gedr,
            "difficulty": ep.difficulty,
        }
    return out


def save_episodes(episodes: Sequence[Episode], path: str | Path, goal_radius: float = 0.2, **meta) -> Path:
    """Write a habitat-style `.json.gz` (extra keyword metadata goes to the top level)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    records = [episode_to_dict(e, goal_radius, path.parent) for e in episodes]
    data = {"format": FORMAT, **meta, "episodes": records}
    tmp = path.with_name(path.name + ".tmp")
    with gzip.open(tmp, "wt", encoding="utf-8") as f:
        json.dump(data, f)
    tmp.replace(path)  # never leave a half-written file under the real name
    return path


def episode_from_dict(d: dict, where: str = "episode", folder: str | Path | None = None) -> Episode:
    """Inverse of `episode_to_dict` (no validation against the scene); a relative floor-plan
    `scene_id` is resolved against `folder` when given, else left relative to the working directory."""
    return _episode_from_dict(d, where, folder)


def _episode_from_dict(d: dict, where: str, folder: str | Path | None = None) -> Episode:
    try:
        eid, source = str(d["episode_id"]), str(d["scene_id"])
        scene = str(d.get("scene_name") or source)
        source = source if folder is None else source_from(source, folder)
        pos, rot = [float(v) for v in d["start_position"]], [float(v) for v in d["start_rotation"]]
        goals = d.get("goals") or []
        info = d.get("info") or {}
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{where}: malformed episode ({type(e).__name__}: {e})") from None
    where = f"{where}: episode {eid} ({scene})"
    if len(pos) < 2 or len(rot) != 4 or not all(map(math.isfinite, pos + rot)):
        raise ValueError(f"{where}: start_position must be [x, y, z] and start_rotation [x, y, z, w], finite")
    if abs(rot[0]) > 1e-6 or abs(rot[1]) > 1e-6 or abs(math.hypot(rot[2], rot[3]) - 1.0) > 1e-4:
        raise ValueError(f"{where}: start_rotation {rot} is not a unit quaternion about +z")
    start = (pos[0], pos[1], float(wrap_angle(2.0 * math.atan2(rot[2], rot[3]))))
    if not goals:
        return ExploreEpisode(eid, scene, start, source=source)
    try:
        gx, gy = (float(v) for v in goals[0]["position"][:2])
        distances = [float(info[k]) for k in ("geodesic_distance", "euclidean_distance",
                                              "geo_to_euclid_ratio")]
        difficulty = str(info.get("difficulty", ""))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{where}: malformed goal or info ({type(e).__name__}: {e})") from None
    if not all(map(math.isfinite, [gx, gy, *distances])):
        raise ValueError(f"{where}: goal ({gx}, {gy}) and its distances must be finite")
    return PointNavEpisode(eid, scene, start, (gx, gy), *distances, difficulty=difficulty, source=source)


def read_episode_file(path: str | Path) -> tuple[list[Episode], dict]:
    """Parse a `.json.gz` (or plain `.json`) episode file without validation -> (episodes, metadata)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"episode file '{path}' does not exist")
    try:
        opener = gzip.open if path.suffix == ".gz" else open
        with opener(path, "rt", encoding="utf-8") as f:
            data = json.load(f)
    except PermissionError as e:
        raise ValueError(f"episode file '{path}' cannot be read: {e.strerror}") from None
    except (OSError, EOFError, zlib.error, ValueError) as e:  # JSON and UTF-8 errors are ValueErrors
        raise ValueError(f"episode file '{path}' is damaged: {_damage(e)}") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise ValueError(f"{path}: expected a JSON object with an 'episodes' list")  # noqa: TRY004 (bad file content)
    episodes = [_episode_from_dict(d, str(path), path.parent) for d in data["episodes"]]
    seen: set[str] = set()
    for ep in episodes:
        if ep.episode_id in seen:  # results are keyed by id: a second one would be taken as done
            raise ValueError(f"{path}: episode id '{ep.episode_id}' occurs more than once")
        seen.add(ep.episode_id)
    return episodes, {k: v for k, v in data.items() if k != "episodes"}


def _damage(error: Exception) -> str:
    """What a failed read of an episode file says about the file, in words."""
    if isinstance(error, EOFError):
        return f"truncated ({error})"
    if isinstance(error, gzip.BadGzipFile):
        return f"not gzip data ({error})"
    if isinstance(error, zlib.error):
        return f"corrupted compressed data ({error})"
    if isinstance(error, UnicodeDecodeError):
        return f"not UTF-8 text ({error.reason} at byte {error.start})"
    if isinstance(error, json.JSONDecodeError):
        return f"not valid JSON ({error.msg} at line {error.lineno} column {error.colno})"
    return f"{type(error).__name__}: {error}"


def validate_episode(ep: Episode, geometry: SceneGeometry, where: str = "", tolerance: float = 0.03) -> None:
    """Raise one ValueError line naming `where`, the episode and the problem, or return None."""
    prefix = f"{where}: episode {ep.episode_id} ({ep.scene})"
    nav = geometry.navigable
    if not geometry.clearance(np.asarray(ep.start_pose[:2])) >= geometry.navigable.robot_radius:
        raise ValueError(f"{prefix}: start ({ep.start_pose[0]:.2f}, {ep.start_pose[1]:.2f}) is not navigable")
    if not isinstance(ep, PointNavEpisode):
        return
    gx, gy = ep.goal_xy
    cell = nav.cell_of((gx, gy))
    if cell is None or geometry.gt[cell] == UNKNOWN:
        raise ValueError(f"{prefix}: goal ({gx:.2f}, {gy:.2f}) is off the floor of the scene")
    if geometry.gt[cell] == OCCUPIED:
        raise ValueError(f"{prefix}: goal ({gx:.2f}, {gy:.2f}) is inside a wall or obstacle")
    if not nav.navigable[cell]:
        raise ValueError(
            f"{prefix}: goal ({gx:.2f}, {gy:.2f}) is closer to an obstacle than the robot radius"
        )
    geo = nav.geodesic_distance(ep.start_pose[:2], ep.goal_xy)
    if not math.isfinite(geo):
        raise ValueError(f"{prefix}: goal ({gx:.2f}, {gy:.2f}) is unreachable from the start")
    if abs(geo - ep.geodesic_distance) > max(0.05, tolerance * geo):
        raise ValueError(
            f"{prefix}: stored geodesic_distance {ep.geodesic_distance:.3f} m differs from the scene's "
            f"{geo:.3f} m"
        )


SceneSource = Mapping[str, object] | Callable[[str], object] | None


def load_episodes(
    path: str | Path, config: Config | None = None, scenes: SceneSource = None, validate: bool = True
) -> list[Episode]:
    """Read and (by default) validate every episode against its scene.

    `scenes` maps scene names (or sources) to `Scene` objects (or is a callable source -> Scene);
    scenes it lacks are loaded from the episode's source with `catalog.load_scene`.
    """
    config = config or Config()
    episodes, _ = read_episode_file(path)
    if not validate:
        return episodes
    cache: dict[str, SceneGeometry] = {}
    for ep in episodes:
        if ep.source not in cache:
            cache[ep.source] = SceneGeometry.from_scene(_lookup_scene(ep, scenes, config, path), config)
        validate_episode(ep, cache[ep.source], str(path))
    return episodes


def _lookup_scene(ep: Episode, scenes: SceneSource, config: Config, path):
    if callable(scenes):
        return scenes(ep.source)
    for key in (ep.source, ep.scene):
        if scenes is not None and key in scenes:
            return scenes[key]
    try:
        return _as_scene(ep.source, config)
    except (ValueError, FileNotFoundError) as e:
        raise ValueError(f"{path}: scene '{ep.source}' cannot be loaded: {e}") from None


# ----- statistics -------------------------------------------------------------------------------
def table_iv_stats(episodes: Sequence[Episode]) -> dict:
    """The paper's Table IV columns: count, average geodesic distance, average and minimum GEDR."""
    nav = [e for e in episodes if isinstance(e, PointNavEpisode)]
    geo = np.array([e.geodesic_distance for e in nav])
    gedr = np.array([e.gedr for e in nav])
    return {
        "count": len(episodes),
        "avg_geodesic": float(geo.mean()) if len(nav) else float("nan"),
        "avg_gedr": float(gedr.mean()) if len(nav) else float("nan"),
        "min_gedr": float(gedr.min()) if len(nav) else float("nan"),
        "difficulty": {d: sum(e.difficulty == d for e in nav) for d in sorted({e.difficulty for e in nav})},
        "scenes": len({e.scene for e in episodes}),
    }
