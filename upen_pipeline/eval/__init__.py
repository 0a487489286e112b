"""Evaluation: metrics (DESIGN.md section 4), the episode runner, backends and reports.

Import the submodules directly (`from upen_pipeline.eval.metrics import map_iou`).
"""
