"""The scan-like floor plans of `tools/scan_like_maps.py` load as ROS maps, keep the clean floor's
frame, and open the outer walls onto the outside."""

import importlib.util
from pathlib import Path

import numpy as np
from scipy import ndimage

from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.floorplans import read_ros_map

TOOL = Path(__file__).parents[1] / "tools" / "scan_like_maps.py"


def load_tool():
    spec = importlib.util.spec_from_file_location("scan_like_maps", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_scan_like_maps_round_trip_and_open_the_outer_walls(tmp_path):
    load_tool().main([str(tmp_path), "--scenes", "test", "--count", "1"])
    clean, clean_spec = read_ros_map(tmp_path / "clean" / "test00.yaml")
    scan, scan_spec = read_ros_map(tmp_path / "scan" / "test00.yaml")
    assert clean_spec == scan_spec and clean.shape == scan.shape
    from upen_pipeline.sim.catalog import load_scene

    scene = load_scene("test:0")
    gt, _ = scene.ground_truth(scene.grid_spec(0.05))
    assert np.array_equal(clean, gt)  # the clean map is the scene's GT grid, cell for cell
    cross = ndimage.generate_binary_structure(2, 1)
    opens = (scan == FREE) & ndimage.binary_dilation(scan == UNKNOWN, cross)
    assert opens.sum() > 20 and not ((clean == FREE) & ndimage.binary_dilation(clean == UNKNOWN, cross)).any()
    changed = np.mean((scan == OCCUPIED) != (clean == OCCUPIED))
    assert 0.005 < changed < 0.1  # ragged, not another floor
