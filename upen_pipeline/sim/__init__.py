"""The embedded simulator: scenes (procedural or imported floor plans), depth rendering, and the rest.

`DepthRenderer` is imported lazily so that code needing only scenes does not pay for importing Open3D.
"""

from upen_pipeline.sim.floorplans import load_floorplan
from upen_pipeline.sim.scene import FREE, OCCUPIED, UNKNOWN, Scene
from upen_pipeline.sim.scenes import SPLITS, generate_scene, load_scene, navigable_mask, resolve_scenes

__all__ = [
    "FREE",
    "OCCUPIED",
    "SPLITS",
    "UNKNOWN",
    "DepthRenderer",
    "Scene",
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
