"""Mapping: map-frame code (grid), ground projection, log-odds fusion, the occupancy predictor.

Import the submodules directly (`from upen_pipeline.mapping.fusion import ObservedMap`): this package
file stays empty so that importing one part does not pull in Open3D or torch for the others.
"""
