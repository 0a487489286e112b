"""Training of the occupancy-predictor ensemble, one stage per module.

config (TrainConfig) -> walk (the robot's walks, driven by the agent's controller on the GT map) ->
data (each walk fused by the agent's Mapper; samples per scene in shards) -> dataset (crops in
memory, augmentation) -> fit (members; checkpoint: pickle-free resumable state) -> evaluate
(validation metrics) -> model_card (metrics.json, MODEL_CARD.md) -> run_dir (outputs, install).
The command line is `python -m upen_pipeline.cli.train` (`upen-train`).
"""
