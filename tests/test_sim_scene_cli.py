"""The scenes command-line tool (show / stats) on procedural scenes."""

import numpy as np

from upen_pipeline.sim.catalog import load_scene
from upen_pipeline.sim.geodesic import navigable_mask

RES = 0.05


def test_cli_show_and_stats(tmp_path, capsys):
    from upen_pipeline.cli.scenes import main
    from upen_pipeline.viz import start_pose

    out = tmp_path / "scene.png"
    assert main(["show", "test:3", "--out", str(out)]) == 0
    assert out.stat().st_size > 10000
    assert main(["stats", "test", "--count", "2", "--per-scene"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[2].startswith("test:0") and lines[3].startswith("test:1") and "median" in lines[-1]
    assert any(line.startswith("Manhattan share of wall edges") for line in lines)
    assert main(["show", "test:1000"]) == 2
    assert "index 1000 out of range" in capsys.readouterr().err

    scene = load_scene("test:3")
    x, y, yaw = start_pose(scene)
    gt, spec = scene.ground_truth(scene.grid_spec(RES))
    assert navigable_mask(gt, RES)[tuple(spec.world_to_cell([x, y]))]
    largest = max(
        (r for r in scene.metadata["rooms"] if r["kind"] == "room"),
        key=lambda r: (r["interior"][2] - r["interior"][0]) * (r["interior"][3] - r["interior"][1]),
    )
    x0, y0, x1, y1 = largest["interior"]
    assert x0 < x < x1 and y0 < y < y1
    to_centre = np.array([(x0 + x1) / 2 - x, (y0 + y1) / 2 - y])
    assert np.dot(to_centre, [np.cos(yaw), np.sin(yaw)]) > 0.9 * np.linalg.norm(
        to_centre
    )  # faces into the room

