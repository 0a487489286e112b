"""Real floor plans as scenes: ROS map_server maps (YAML + PGM/PNG) and HouseExpo JSON polygons.

Both are first turned into a 3-class grid (row = y, 0 unknown, 1 occupied, 2 free), then extruded:
occupied cells become wall boxes of `SceneConfig.floorplan_wall_height` (horizontal runs merged, and
identical runs in consecutive rows merged into one box), free and occupied cells get a floor slab,
and a ceiling covers the plan. Unknown cells get no floor, so the camera sees nothing there.

The scene's `name` is the file's stem (HouseExpo: its `id`), its `source` the file's absolute path.
A plan whose grids would need more than `SceneConfig.max_memory_gb` is refused before they are made:
the map image by its pixel count, the simulator's GT grids by the extent of the plan's known cells.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from upen_pipeline.config import SceneConfig, load_yaml
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.geodesic import format_bytes, geometry_memory_bytes
from upen_pipeline.sim.scene import Scene

_SLAB = 0.1
IMAGE_BYTES_PER_PIXEL = 48  # reading and classifying a map image (float channel mean, masks); measured 19
_ROS_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_ROS_MODES = ("trinary", "scale", "raw")


def load_floorplan(path: str | Path, config: SceneConfig | None = None) -> Scene:
    """A Scene from a ROS map YAML (.yaml / .yml) or a HouseExpo JSON (.json)."""
    config = config or SceneConfig()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"floor-plan file '{path}' does not exist")
    suffix = path.suffix.lower()
    source = str(path.absolute())
    if suffix in (".yaml", ".yml"):
        grid, spec = read_ros_map(path, config)
        return scene_from_grid(path.stem, grid, spec, config.floorplan_wall_height, source=source)
    if suffix == ".json":
        grid, spec, rooms, name = read_houseexpo(
            path, config.gt_resolution, float(np.mean(config.wall_thickness)), config
        )
        return scene_from_grid(
            name, grid, spec, config.floorplan_wall_height, num_rooms=rooms, source=source
        )
    raise ValueError(f"floor-plan file '{path}': unsupported type '{suffix}' (expected .yaml, .yml or .json)")


# ----------------------------------------------------------------------------------------------
# ROS map_server
# ----------------------------------------------------------------------------------------------
def _number(path: Path, key: str, value, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"map file '{path}': '{key}' must be a number, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"map file '{path}': '{key}' = {value} is outside [{lo}, {hi}]")
    return float(value)


def check_memory(path: Path, what: str, needed: float, config: SceneConfig) -> None:
    """One ValueError line naming the file and the estimate when `needed` bytes exceed the limit."""
    limit = config.max_memory_gb
    if needed > limit * 2**30:
        raise ValueError(f"floor-plan file '{path}': {what} would need an estimated "
                         f"{format_bytes(needed)}, more than scene.max_memory_gb = {limit:g}")


def _check_extent(path: Path, lo, hi, config: SceneConfig) -> None:
    """Refuse a plan whose known cells span more than the simulator's GT grids can hold."""
    width, height = (float(v) for v in np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float))
    needed = geometry_memory_bytes(width, height, config)
    check_memory(path, f"the GT grids of its {width:.0f} x {height:.0f} m plan", needed, config)


def read_ros_map(path: str | Path, config: SceneConfig | None = None) -> tuple[np.ndarray, GridSpec]:
    """(grid, spec) of a ROS map, with map_server's semantics.

    The pixel value v is the mean of its colour channels; p = (255 - v) / 255, or v / 255 with
    `negate`; occupied if p > occupied_thresh, free if p < free_thresh, else unknown (in 'scale' mode
    the partial cells between the thresholds also count as unknown; in 'raw' mode v is the occupancy
    value itself, 0..100). Image row 0 is the top of the map (the largest y) and `origin` is the pose
    of the lower-left pixel; its yaw must be a multiple of 90 degrees (scenes are axis-aligned).
    `config` sets the memory limit (see the module's docstring).
    """
    path, config = Path(path), config or SceneConfig()
    meta = load_yaml(path, "map file")
    missing = [k for k in _ROS_REQUIRED if k not in meta]
    if missing:
        raise ValueError(f"map file '{path}': missing key '{missing[0]}'")
    resolution, (ox, oy, yaw) = _ros_frame(path, meta)
    negate = meta["negate"]
    if not isinstance(negate, (bool, int)) or negate not in (0, 1):
        raise ValueError(f"map file '{path}': 'negate' must be 0 or 1, got {negate!r}")
    occ_th, free_th, mode = _ros_thresholds(path, meta)
    quarter_turns = _quarter_turns(path, yaw)
    value = _read_map_image(path, _ros_image_path(path, meta), mode, config)
    grid = _classify(255.0 - value if negate else value, mode, occ_th, free_th)
    grid = np.flipud(grid)  # image row 0 is the top; grid row 0 is the bottom (smallest y)
    known = grid != UNKNOWN
    rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
    if len(rows):  # the scene spans the known cells only (unknown ones get no box)
        lo, hi = np.array([cols[0], rows[0]]), np.array([cols[-1], rows[-1]]) + 1
        _check_extent(path, lo * resolution, hi * resolution, config)
    return _rotate_grid(grid, resolution, (ox, oy), quarter_turns)


def _ros_frame(path: Path, meta: dict) -> tuple[float, tuple[float, float, float]]:
    """The map's cell size and the pose (x, y, yaw) of its lower-left pixel."""
    resolution = _number(path, "resolution", meta["resolution"])
    if resolution <= 0:
        raise ValueError(f"map file '{path}': 'resolution' must be > 0, got {resolution}")
    origin = meta["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise ValueError(f"map file '{path}': 'origin' must be [x, y, yaw], got {origin!r}")
    ox, oy, yaw = (_number(path, "origin", v) for v in origin)
    return resolution, (ox, oy, yaw)


def _ros_thresholds(path: Path, meta: dict) -> tuple[float, float, str]:
    """(occupied_thresh, free_thresh, mode), checked."""
    occ_th = _number(path, "occupied_thresh", meta["occupied_thresh"], 0.0, 1.0)
    free_th = _number(path, "free_thresh", meta["free_thresh"], 0.0, 1.0)
    if free_th > occ_th:
        raise ValueError(f"map file '{path}': free_thresh {free_th} is above occupied_thresh {occ_th}")
    mode = meta.get("mode", "trinary")
    if mode not in _ROS_MODES:
        raise ValueError(f"map file '{path}': 'mode' must be one of {list(_ROS_MODES)}, got {mode!r}")
    return occ_th, free_th, mode


def _ros_image_path(path: Path, meta: dict) -> Path:
    """The image file, relative to the YAML's folder unless absolute; it must exist."""
    image_name = meta["image"]
    if not isinstance(image_name, str) or not image_name:
        raise ValueError(f"map file '{path}': 'image' must be a file name, got {image_name!r}")
    image_path = Path(image_name) if Path(image_name).is_absolute() else path.parent / image_name
    if not image_path.is_file():
        raise FileNotFoundError(f"map file '{path}': image '{image_path}' does not exist")
    return image_path


def _classify(value: np.ndarray, mode: str, occ_th: float, free_th: float) -> np.ndarray:
    """Pixel values (already negated if asked) -> the 3-class grid, image row order."""
    if mode == "raw":  # the pixel is the occupancy value itself (0..100, anything else unknown)
        p = np.where(value <= 100, value / 100.0, np.nan)
    else:
        p = (255.0 - value) / 255.0
    grid = np.full(value.shape, UNKNOWN, dtype=np.uint8)
    grid[p > occ_th] = OCCUPIED
    grid[p < free_th] = FREE
    return grid


def _quarter_turns(path: Path, yaw: float) -> int:
    turns = yaw / (np.pi / 2)
    k = round(turns)
    if abs(turns - k) > 1e-6:
        raise ValueError(
            f"map file '{path}': origin yaw {yaw} is not a multiple of 90 degrees "
            "(scenes are axis-aligned boxes)"
        )
    return k % 4


def _read_map_image(yaml_path: Path, image_path: Path, mode: str, config: SceneConfig) -> np.ndarray:
    """Mean of the colour channels (H, W) as float, as map_server takes it: the alpha channel joins the
    mean in trinary mode and is left out in scale / raw mode. Refused by its size before it is read."""
    try:
        with Image.open(image_path) as im:  # opening reads the header only
            width, height = im.size
            check_memory(yaml_path, f"reading its {width} x {height} image '{image_path.name}'",
                         float(width) * height * IMAGE_BYTES_PER_PIXEL, config)
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I", "F"):
                raise ValueError(
                    f"map file '{yaml_path}': image '{image_path}' has {im.mode} pixels, expected 8-bit"
                )
            if im.mode == "1":
                im = im.convert("L")
            elif im.mode not in ("L", "LA", "RGB", "RGBA"):
                im = im.convert("RGBA" if im.has_transparency_data else "RGB")
            pixels = np.asarray(im)
    except (UnidentifiedImageError, OSError) as e:
        raise ValueError(f"map file '{yaml_path}': cannot read image '{image_path}': {e}") from None
    if pixels.ndim == 2:
        return pixels.astype(float)
    has_alpha = pixels.shape[2] in (2, 4)
    channels = pixels.shape[2] if (mode == "trinary" or not has_alpha) else pixels.shape[2] - 1
    return pixels[..., :channels].astype(float).mean(axis=-1)


def _rotate_grid(
    grid: np.ndarray, resolution: float, origin: tuple[float, float], k: int
) -> tuple[np.ndarray, GridSpec]:
    """The map rotated by k quarter turns about its origin, as a world-aligned grid."""
    h, w = grid.shape
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], dtype=float) * resolution
    c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
    rot = np.round(np.array([[c, -s], [s, c]]))
    world = corners @ rot.T + np.asarray(origin)
    # With row 0 at the bottom, a counter-clockwise turn of the map is a clockwise turn of the array.
    out = np.rot90(grid, k=-k)
    return np.ascontiguousarray(out), GridSpec((world[:, 0].min(), world[:, 1].min()), resolution, out.shape)


# ----------------------------------------------------------------------------------------------
# HouseExpo
# ----------------------------------------------------------------------------------------------
def read_houseexpo(
    path: str | Path, resolution: float, wall_thickness: float, config: SceneConfig | None = None
) -> tuple[np.ndarray, GridSpec, int, str]:
    """(grid, spec, room count, name) from a HouseExpo JSON: polygon interior free, a wall of
    `wall_thickness` just outside its boundary (so the free area is the polygon's area). `config` sets
    the memory limit, checked before the grid is made."""
    path, config = Path(path), config or SceneConfig()
    if not path.is_file():
        raise FileNotFoundError(f"HouseExpo file '{path}' does not exist")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"HouseExpo file '{path}' is not valid JSON: {e}") from None
    if not isinstance(data, dict) or "verts" not in data:
        raise ValueError(f"HouseExpo file '{path}': missing key 'verts'")
    rings = _polygon_rings(path, data["verts"])
    rooms = data.get("room_num", 1)
    if isinstance(rooms, bool) or not isinstance(rooms, int) or rooms < 1:
        raise ValueError(f"HouseExpo file '{path}': 'room_num' must be a positive integer, got {rooms!r}")
    points = np.concatenate(rings)
    lo, hi = points.min(axis=0), points.max(axis=0)
    if "bbox" in data:
        try:
            lo = np.minimum(lo, np.asarray(data["bbox"]["min"], dtype=float)[:2])
            hi = np.maximum(hi, np.asarray(data["bbox"]["max"], dtype=float)[:2])
        except (KeyError, TypeError, ValueError, IndexError):
            raise ValueError(
                f"HouseExpo file '{path}': 'bbox' must be {{'min': [x, y], 'max': [x, y]}}"
            ) from None
    pad = wall_thickness + 2 * resolution
    _check_extent(path, lo - pad, hi + pad, config)
    x0, y0 = np.floor((lo - pad) / resolution) * resolution
    x1, y1 = np.ceil((hi + pad) / resolution) * resolution
    spec = GridSpec(
        (x0, y0), resolution, (int(np.round((y1 - y0) / resolution)), int(np.round((x1 - x0) / resolution)))
    )
    inside = polygon_mask(spec, rings)
    near = boundary_distance(spec, rings, wall_thickness) < wall_thickness - 1e-9
    grid = np.full(spec.shape, UNKNOWN, dtype=np.uint8)
    grid[inside] = FREE
    grid[near & ~inside] = OCCUPIED
    name = str(data.get("id", path.stem))
    return grid, spec, rooms, name


def _polygon_rings(path: Path, verts) -> list[np.ndarray]:
    """One ring [[x, y], ...] or several [[[x, y], ...], ...] (holes by even-odd)."""
    try:
        arr = np.asarray(verts, dtype=float)
        rings = [arr] if arr.ndim == 2 else list(arr)
    except (ValueError, TypeError):
        try:
            rings = [np.asarray(r, dtype=float) for r in verts]
        except (ValueError, TypeError):
            raise ValueError(f"HouseExpo file '{path}': 'verts' must be a list of [x, y] points") from None
    for ring in rings:
        if ring.ndim != 2 or ring.shape[1] != 2 or len(ring) < 3 or not np.all(np.isfinite(ring)):
            raise ValueError(
                f"HouseExpo file '{path}': 'verts' must hold at least 3 finite [x, y] points per polygon"
            )
    return rings


def _edges(rings: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    a = np.concatenate(rings)
    b = np.concatenate([np.roll(r, -1, axis=0) for r in rings])
    return a, b


def polygon_mask(spec: GridSpec, rings: list[np.ndarray]) -> np.ndarray:
    """Cells whose centre is inside the polygon (even-odd rule), by scanlines through the cell centres."""
    a, b = _edges(rings)
    xs, ys = spec.cell_centers()
    mask = np.zeros(spec.shape, dtype=bool)
    y_lo, y_hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    for row, y in enumerate(ys):
        crossing = (y_lo <= y) & (y < y_hi)
        if not crossing.any():
            continue
        pa, pb = a[crossing], b[crossing]
        x_cross = np.sort(pa[:, 0] + (y - pa[:, 1]) * (pb[:, 0] - pa[:, 0]) / (pb[:, 1] - pa[:, 1]))
        counts = np.searchsorted(x_cross, xs)  # crossings left of each centre
        mask[row] = counts % 2 == 1
    return mask


def boundary_distance(spec: GridSpec, rings: list[np.ndarray], reach: float) -> np.ndarray:
    """(H, W) distance from cell centres to the nearest polygon edge, computed up to `reach` (inf beyond)."""
    a, b = _edges(rings)
    xs, ys = spec.cell_centers()
    best = np.full(spec.shape, np.inf)
    for (ax, ay), (bx, by) in zip(a, b, strict=True):
        # Only the cells within `reach` of the segment's bounding box can be within `reach` of it.
        c0, c1 = np.searchsorted(xs, min(ax, bx) - reach), np.searchsorted(xs, max(ax, bx) + reach)
        r0, r1 = np.searchsorted(ys, min(ay, by) - reach), np.searchsorted(ys, max(ay, by) + reach)
        if c0 >= c1 or r0 >= r1:
            continue
        px, py = np.meshgrid(xs[c0:c1], ys[r0:r1])
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        t = np.clip(((px - ax) * dx + (py - ay) * dy) / length2, 0.0, 1.0) if length2 > 0 else 0.0
        window = best[r0:r1, c0:c1]
        np.minimum(window, np.hypot(px - ax - t * dx, py - ay - t * dy), out=window)
    return best


# ----------------------------------------------------------------------------------------------
# Grid -> boxes -> Scene
# ----------------------------------------------------------------------------------------------
def mask_to_rects(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover a boolean (H, W) mask with rectangles (r0, r1, c0, c1): horizontal runs per row, and a run
    repeated exactly in the following rows is merged into one rectangle."""
    rects = []
    open_runs: dict[tuple[int, int], int] = {}  # (c0, c1) -> first row
    padded = np.zeros((mask.shape[0] + 1, mask.shape[1] + 2), dtype=np.int8)
    padded[:-1, 1:-1] = mask
    for r in range(padded.shape[0]):
        edges = np.flatnonzero(np.diff(padded[r]))
        runs = set(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))
        for run in list(open_runs):
            if run not in runs:
                rects.append((open_runs.pop(run), r, run[0], run[1]))
        for run in runs:
            open_runs.setdefault(run, r)
    return rects


def mask_to_boxes(mask: np.ndarray, spec: GridSpec, z0: float, z1: float) -> np.ndarray:
    """(N, 6) boxes covering exactly the cells of `mask`."""
    rects = np.array(mask_to_rects(mask), dtype=float).reshape(-1, 4)
    x0, y0 = spec.origin_xy
    res = spec.resolution
    out = np.empty((len(rects), 6))
    out[:, 0] = x0 + rects[:, 2] * res
    out[:, 1] = y0 + rects[:, 0] * res
    out[:, 3] = x0 + rects[:, 3] * res
    out[:, 4] = y0 + rects[:, 1] * res
    out[:, 2], out[:, 5] = z0, z1
    return out


def scene_from_grid(
    name: str,
    grid: np.ndarray,
    spec: GridSpec,
    wall_height: float,
    num_rooms: int = 1,
    source: str = "floorplan",
) -> Scene:
    """Extrude a 3-class grid: occupied -> walls, free and occupied -> floor, one ceiling slab on top."""
    if grid.shape != spec.shape:
        raise ValueError(f"floor plan '{name}': grid shape {grid.shape} does not match spec {spec.shape}")
    if not (grid == FREE).any():
        raise ValueError(f"floor plan '{name}' has no free cell")
    walls = mask_to_boxes(grid == OCCUPIED, spec, 0.0, wall_height)
    floors = mask_to_boxes(grid != UNKNOWN, spec, -_SLAB, 0.0)
    lo, hi = floors[:, :2].min(axis=0), floors[:, 3:5].max(axis=0)
    ceiling = np.array([[lo[0], lo[1], wall_height, hi[0], hi[1], wall_height + _SLAB]])
    boxes = np.concatenate([floors, ceiling, walls])
    kinds = ["floor"] * len(floors) + ["ceiling"] + ["wall"] * len(walls)
    metadata = {
        "free_area_m2": float((grid == FREE).sum() * spec.cell_area),
        "map_resolution": spec.resolution,
        "map_origin": list(spec.origin_xy),
        "map_shape": list(spec.shape),
    }
    return Scene(
        name=name,
        boxes=boxes,
        kinds=kinds,
        floor_boxes=floors,
        ceiling_height=float(wall_height),
        num_rooms=int(num_rooms),
        source=source,
        metadata=metadata,
    )
