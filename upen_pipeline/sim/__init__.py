"""The embedded simulator: scenes (procedural or imported floor plans), depth rendering, and the rest.

    catalog.py      scene names and splits -> scenes (procedural or floor-plan files)
    realistic.py    the default seeded generator, matched to real floors (realistic_layout.py,
                    realistic_furniture.py, shapes.py)
    procedural.py   the classic generator, `scene.style=classic` (lattice.py, rooms.py, walls.py,
                    furniture.py)
    scene_stats.py  the statistics real floors are compared by (`upen-scenes stats`)
    floorplans.py   ROS map / HouseExpo import
    scene.py        the Scene type (boxes -> render mesh and GT grid)
    geodesic.py     clearance, navigable cells, geodesic distances

`DepthRenderer` is imported lazily so that code needing only scenes does not pay for importing Open3D.
"""

from upen_pipeline.sim.catalog import SPLITS, load_scene, resolve_scenes
from upen_pipeline.sim.floorplans import load_floorplan
from upen_pipeline.sim.geodesic import navigable_mask
from upen_pipeline.sim.procedural import generate_scene
from upen_pipeline.sim.realistic import generate_realistic_scene
from upen_pipeline.sim.scene import Scene

__all__ = [
    "SPLITS",
    "DepthRenderer",
    "Scene",
    "generate_realistic_scene",
    "generate_scene",
    "load_floorplan",
    "load_scene",
    "navigable_mask",
    "resolve_scenes",
]


def __getattr__(name: str):
    if name == "DepthRenderer":
        from upen_pipeline.sim.renderer import DepthRenderer

        return DepthRenderer
    raise AttributeError(f"module 'upen_pipeline.sim' has no attribute '{name}'")
