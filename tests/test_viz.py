"""Episode figures people can read: one extent for every panel, unknown cells grey, fixed colour
scales, and a legend naming every overlay."""

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import to_rgba

from upen_pipeline.agent import Agent
from upen_pipeline.eval.episode import run_episode
from upen_pipeline.viz import UNKNOWN_GREY, VARIANCE_MAX, render_panels


def test_panels_share_one_extent_grey_unknown_fixed_scales_and_a_legend(two_rooms):
    cfg = two_rooms.config("pointnav", "policy.method=upen", "eval.steps=12",
                           "policy.replan_every_pointnav=5")
    env = two_rooms.env(cfg, "pointnav")
    agent = Agent(cfg, "pointnav", ensemble=two_rooms.ensemble(cfg))
    run_episode(cfg, "pointnav", two_rooms.pointnav_episode(env), env=env, agent=agent)
    assert agent.plan is not None
    agent.plan.candidates.append(np.array([[0.0, 0.0], [60.0, -40.0]]))  # far outside the building
    fig = render_panels(agent, env.ground_truth())
    panels = fig.axes[:4]  # the colour bars' axes come after the four panels

    (extent,) = {tuple(ax.images[0].get_extent()) for ax in panels}
    x0, x1, y0, y1 = extent
    assert x1 - x0 < 20 and y1 - y0 < 20  # the two-rooms scene, not the far candidate
    for ax in panels:
        assert ax.get_xlim() == (x0, x1) and ax.get_ylim() == (y0, y1)

    belief, variance = panels[2].images[0], panels[3].images[0]
    assert belief.get_clim() == (0.0, 1.0) and variance.get_clim() == (0.0, VARIANCE_MAX)
    data = belief.get_array()
    spec, mapper = agent.spec, agent.mapper
    r0 = round((y0 - spec.origin_xy[1]) / spec.resolution)
    c0 = round((x0 - spec.origin_xy[0]) / spec.resolution)
    window = (slice(r0, r0 + data.shape[0]), slice(c0, c0 + data.shape[1]))
    unknown = ~(mapper.observed.observed[window] | mapper.maps.predicted[window])
    assert unknown.any() and (~unknown).any()
    np.testing.assert_array_equal(np.ma.getmaskarray(data), unknown)
    np.testing.assert_array_equal(np.ma.getmaskarray(variance.get_array()), unknown)
    assert belief.cmap.get_bad().tolist() == list(to_rgba(UNKNOWN_GREY))

    (legend,) = fig.legends
    labels = {t.get_text() for t in legend.get_texts()}
    assert {"trajectory (true)", "trajectory (estimated)", "candidate paths", "chosen path",
            "short-term goal", "goal", "unknown", "occupied", "free"} <= labels
    plt.close(fig)
