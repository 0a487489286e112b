"""Re-anchoring: rebuilding the maps from the stored frames at corrected poses."""

import numpy as np
import pytest

from upen_pipeline.actions import Action
from upen_pipeline.agent import Agent
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.geometry import compose
from upen_pipeline.mapping.anchoring import MapAnchors
from upen_pipeline.mapping.mapper import Mapper


@pytest.fixture(scope="module")
def frames(two_rooms):
    """Depth frames and true poses (map frame = start pose) of a short walk in the two-room scene."""
    cfg = two_rooms.config("explore")
    env = two_rooms.env(cfg)
    obs, _ = env.reset(options={"episode": two_rooms.explore_episode()})
    pose, out = np.zeros(3), []
    for action in [Action.TURN_LEFT] * 3 + [Action.MOVE_FORWARD] * 4 + [Action.TURN_RIGHT] * 6:
        out.append((obs["depth"][..., 0].copy(), pose.copy()))
        obs, *_ = env.step(action)
        pose = compose(pose, obs["odometry"])  # noise-free: odometry is the true motion
    return cfg, out


def fuse_all(cfg, frames, poses) -> Mapper:
    """A mapper that recorded and fused each (depth, _) of `frames` at the matching pose of `poses`."""
    mapper = Mapper(cfg, record=True)
    for step, ((depth, _), pose) in enumerate(zip(frames, poses, strict=True)):
        mapper.integrate(step, depth, pose)
    return mapper


def test_depth_is_stored_to_the_millimetre_and_invalid_pixels_stay_invalid():
    anchors = MapAnchors()
    depth = np.array([[0.5004, 2.9996, np.nan], [np.inf, 0.0, -1.0]], dtype=np.float32)
    anchors.add_frame(0, depth, np.zeros(3))
    back = anchors.depth(anchors.frames[0])
    assert np.allclose(back[0, :2], depth[0, :2], atol=5e-4)
    assert (back[0, 2] == 0) and (back[1] == 0).all()


def test_replay_at_the_fused_poses_rebuilds_the_same_map(frames):
    cfg, walk = frames
    trajectory = np.array([p for _, p in walk])
    mapper = fuse_all(cfg, walk, trajectory)
    live = (mapper.observed.logodds.copy(), mapper.observed.observed.copy(), mapper.occupied.copy())
    assert not mapper.anchors.needs_replay(trajectory) and not mapper.reanchor(trajectory)
    mapper.rebuild(trajectory)
    assert live[1].sum() > 500
    assert (mapper.observed.logodds == live[0]).all() and (mapper.observed.observed == live[1]).all()
    assert (mapper.occupied == live[2]).all()


def test_replay_at_corrected_poses_equals_mapping_there_from_the_start(frames):
    cfg, walk = frames
    # A correction that grows along the trajectory, as a loop closure's does: up to 0.3 m and 3 deg.
    ramp = np.linspace(0.0, 1.0, len(walk))[:, None]
    corrected = np.array([p for _, p in walk]) + ramp * np.array([0.3, -0.2, np.deg2rad(3.0)])
    mapper = fuse_all(cfg, walk, [p for _, p in walk])
    before = mapper.observed.classes()
    assert mapper.anchors.needs_replay(corrected) and mapper.reanchor(corrected)
    direct = fuse_all(cfg, walk, corrected)  # mapped at the corrected poses from the start
    assert (mapper.observed.logodds == direct.observed.logodds).all()
    assert (mapper.observed.observed == direct.observed.observed).all()
    assert (mapper.observed.classes() != before).sum() > 50
    assert not mapper.anchors.needs_replay(corrected)  # the stored poses are the corrected ones now
    assert mapper.anchors.deviation(corrected) == (0.0, 0.0)


def test_tolerances_must_be_positive():
    with pytest.raises(ValueError, match="tolerances"):
        MapAnchors(tolerance_m=0.0)


def test_slam_agent_records_every_frame_and_rebuilds_its_maps_on_demand(two_rooms):
    cfg = two_rooms.config("explore", "policy.method=upen", "eval.steps=40", "slam.mode=slam",
                           "noise.actuation=true", "noise.odometry=true")
    agent = Agent(cfg, "explore", ensemble=two_rooms.ensemble(cfg))
    r = run_episode(cfg, "explore", two_rooms.explore_episode(), env=two_rooms.env(cfg), agent=agent)
    # Every frame is recorded, and some keyframes' predictions.
    assert len(agent.mapper.anchors) == r["steps"] and agent.mapper.anchors.predictions
    assert r["reanchors"] == agent.mapper.anchors.replays and np.isfinite(r["ate_final"])
    trajectory = agent.corrected_trajectory()
    assert trajectory.shape == (r["steps"], 3) == np.array(agent.trajectory).shape
    before = agent.mapper.observed.classes()
    agent.mapper.rebuild(trajectory)
    assert agent.mapper.observed.observed.sum() > 0 and agent.mapper.maps.predicted.any()
    # Replaying at the graph's current estimate changes the map at most where poses moved.
    assert (agent.mapper.observed.classes() == before).mean() > 0.99
    assert (agent.mapper.occupied == (agent.mapper.observed.classes() == 1)).all()


def test_reanchoring_is_off_without_slam(two_rooms):
    cfg = two_rooms.config("explore", "slam.mode=odometry")
    assert Agent(cfg, "explore").mapper.anchors is None
