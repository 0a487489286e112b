"""Evaluation: metrics (docs/architecture.md), the episode runner, backends and reports.

Import the submodules directly (`from upen_pipeline.eval.metrics import map_iou`).
"""
