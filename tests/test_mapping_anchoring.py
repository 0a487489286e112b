"""Re-anchoring: rebuilding the maps from the stored frames at corrected poses."""

import numpy as np
import pytest
from test_agent import SCENES, SMALL, untrained_ensemble

from upen_pipeline.agent import Agent
from upen_pipeline.config import load_config
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.geometry import GridSpec, compose
from upen_pipeline.mapping.anchoring import MapAnchors
from upen_pipeline.mapping.fusion import ObservedMap
from upen_pipeline.mapping.projection import DepthProjector
from upen_pipeline.sim.env import UpenEnv
from upen_pipeline.sim.episodes import ExploreEpisode
from upen_pipeline.actions import Action


@pytest.fixture(scope="module")
def frames():
    """Depth frames and true poses (map frame = start pose) of a short walk in the two-room scene."""
    cfg = load_config("explore", SMALL)
    env = UpenEnv(cfg, "explore", scenes=SCENES)
    obs, _ = env.reset(options={"episode": ExploreEpisode("0", "two-rooms", (1.5, 2.5, 0.0))})
    pose, out = np.zeros(3), []
    for action in [Action.TURN_LEFT] * 3 + [Action.MOVE_FORWARD] * 4 + [Action.TURN_RIGHT] * 6:
        out.append((obs["depth"][..., 0].copy(), pose.copy()))
        obs, *_ = env.step(action)
        pose = compose(pose, obs["odometry"])  # noise-free: odometry is the true motion
    return cfg, out


def fuse_all(cfg, frames, poses):
    spec = GridSpec.centered(tuple(cfg.mapping.global_shape), cfg.mapping.resolution)
    projector, observed = DepthProjector(cfg.sensor, cfg.mapping), ObservedMap(spec, cfg.mapping)

    def fuse(depth, pose):
        seen = projector.project_to_map(depth, pose, spec)
        if seen.observed.any():
            observed.fuse_window(seen.rows, seen.cols, seen.probs, seen.observed)

    for (depth, _), pose in zip(frames, poses):
        fuse(depth, pose)
    return observed, fuse


def test_depth_is_stored_to_the_millimetre_and_invalid_pixels_stay_invalid():
    anchors = MapAnchors()
    depth = np.array([[0.5004, 2.9996, np.nan], [np.inf, 0.0, -1.0]], dtype=np.float32)
    anchors.add_frame(0, depth, np.zeros(3))
    back = anchors.depth(anchors.frames[0])
    assert np.allclose(back[0, :2], depth[0, :2], atol=5e-4)
    assert (back[0, 2] == 0) and (back[1] == 0).all()


def test_replay_at_the_fused_poses_rebuilds_the_same_map(frames):
    cfg, walk = frames
    anchors = MapAnchors()
    stored = [(anchors.add_frame(step, depth, pose), pose) for step, (depth, pose) in enumerate(walk)]
    live, _ = fuse_all(cfg, stored, [p for _, p in walk])
    trajectory = np.array([p for _, p in walk])
    assert not anchors.needs_replay(trajectory)
    rebuilt, fuse = fuse_all(cfg, [], [])
    anchors.replay(trajectory, fuse, None)
    assert live.observed.sum() > 500
    assert (rebuilt.logodds == live.logodds).all() and (rebuilt.observed == live.observed).all()


def test_replay_at_corrected_poses_equals_mapping_there_from_the_start(frames):
    cfg, walk = frames
    anchors = MapAnchors(tolerance_m=0.05)
    stored = [(anchors.add_frame(step, depth, pose), pose) for step, (depth, pose) in enumerate(walk)]
    # A correction that grows along the trajectory, as a loop closure's does: up to 0.3 m and 3 deg.
    ramp = np.linspace(0.0, 1.0, len(walk))[:, None]
    corrected = np.array([p for _, p in walk]) + ramp * np.array([0.3, -0.2, np.deg2rad(3.0)])
    assert anchors.needs_replay(corrected)
    direct, _ = fuse_all(cfg, stored, corrected)
    rebuilt, fuse = fuse_all(cfg, [], [])
    anchors.replay(corrected, fuse, None)
    assert (rebuilt.logodds == direct.logodds).all() and (rebuilt.observed == direct.observed).all()
    assert (rebuilt.classes() != fuse_all(cfg, stored, [p for _, p in walk])[0].classes()).sum() > 50
    assert not anchors.needs_replay(corrected)  # the stored poses are the corrected ones now
    assert anchors.deviation(corrected) == (0.0, 0.0)


def test_tolerances_must_be_positive():
    with pytest.raises(ValueError, match="tolerances"):
        MapAnchors(tolerance_m=0.0)


def test_slam_agent_records_every_frame_and_rebuilds_its_maps_on_demand():
    cfg = load_config("explore", SMALL + ["policy.method=upen", "eval.steps=40", "slam.mode=slam",
                                          "noise.actuation=true", "noise.odometry=true"])
    env = UpenEnv(cfg, "explore", scenes=SCENES)
    agent = Agent(cfg, "explore", ensemble=untrained_ensemble(cfg))
    r = run_episode(cfg, "explore", ExploreEpisode("0", "two-rooms", (1.5, 2.5, 0.0)), env=env, agent=agent)
    assert len(agent.mapper.anchors) == r["steps"] and agent.mapper.anchors.predictions  # every frame, some keyframes
    assert r["reanchors"] == agent.mapper.anchors.replays and np.isfinite(r["ate_final"])
    trajectory = agent.corrected_trajectory()
    assert trajectory.shape == (r["steps"], 3) == np.array(agent.trajectory).shape
    before = agent.mapper.observed.classes()
    agent.mapper.rebuild(trajectory)
    assert agent.mapper.observed.observed.sum() > 0 and agent.mapper.maps.predicted.any()
    # Replaying at the graph's current estimate changes the map at most where poses moved.
    assert (agent.mapper.observed.classes() == before).mean() > 0.99
    assert (agent.mapper.occupied == (agent.mapper.observed.classes() == 1)).all()


def test_reanchoring_is_off_without_slam():
    cfg = load_config("explore", SMALL + ["slam.mode=odometry"])
    assert Agent(cfg, "explore").mapper.anchors is None
