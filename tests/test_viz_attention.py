"""viz.view_attention: decoder attention of chosen queries on one view's feature cells."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite import viz

LAYOUT = {"front": {"start": 0, "stop": 7, "grid": (2, 3), "global": 6},
          "left": {"start": 7, "stop": 12, "grid": (2, 2), "global": 11}}


def test_view_attention_picks_the_views_cells_row_major_and_averages_queries():
    att = np.zeros((3, 12))
    att[0, 7:11] = [0.1, 0.2, 0.3, 0.4]        # query 0 on the left view's four cells
    att[1, 7:11] = [0.3, 0.2, 0.1, 0.0]
    att[0, 11] = 0.9                            # the global token is not a cell
    got = viz.view_attention(att, LAYOUT, "left", [0, 1])
    np.testing.assert_allclose(got, [[0.2, 0.2], [0.2, 0.2]])
    one = viz.view_attention(att, LAYOUT, "left", 0)
    np.testing.assert_allclose(one, [[0.1, 0.2], [0.3, 0.4]])
    assert viz.view_attention(att, LAYOUT, "front", [2]).shape == (2, 3)


def test_view_attention_sums_to_the_views_share():
    rng = np.random.default_rng(0)
    att = rng.random((5, 12))
    att /= att.sum(axis=1, keepdims=True)
    shares = [viz.view_attention(att, LAYOUT, v, range(5)).sum() for v in ("front", "left")]
    globals_ = att[:, [6, 11]].sum(axis=1).mean()
    assert sum(shares) + globals_ == pytest.approx(1.0)


def test_view_attention_rejects_a_batch():
    with pytest.raises(ValueError, match="one sample"):
        viz.view_attention(np.zeros((1, 3, 12)), LAYOUT, "left", [0])


def test_attention_viewer_draws_each_view_on_its_own_scale():
    """One view takes nearly all the weight (as the LiDAR does in lesson 04), yet every view's overlay
    reaches full brightness at its own highest cell, and the titles give each view's share."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from interfuser_lite import viz_lessons
    from interfuser_lite.data import ACTOR_DTYPE

    layout = {"left": {"start": 0, "stop": 5, "grid": (2, 2), "global": 4},
              "front": {"start": 5, "stop": 10, "grid": (2, 2), "global": 9},
              "right": {"start": 10, "stop": 15, "grid": (2, 2), "global": 14},
              "focus": {"start": 15, "stop": 20, "grid": (2, 2), "global": 19},
              "lidar": {"start": 20, "stop": 25, "grid": (2, 2), "global": 24}}
    w = np.full(25, 0.001)
    w[20:24] = [0.9, 0.02, 0.01, 0.01]                  # the LiDAR's cells take ~94 % of the weight
    w[1] = 0.004                                         # the left view's highest cell
    w /= w.sum()
    batch = {v: np.zeros((1, 3, 8, 8), np.float32) for v in ("left", "front", "right", "focus")}
    batch["lidar"] = np.zeros((1, 2, 8, 8), np.float32)
    fig = viz_lessons.attention_viewer_figure(w, layout, batch, np.zeros((20, 20)), np.zeros((10, 2)),
                                              np.zeros(0, dtype=ACTOR_DTYPE), "query", cell=(3, 4))
    for ax, view in zip(fig.axes, ("left", "front", "right", "focus", "lidar")):
        overlay = ax.images[1].get_array()                # (h, w, 4) RGBA over the picture
        assert float(overlay[..., 3].max()) == pytest.approx(0.85), f"{view}'s overlay is not on its own scale"
        share = w[layout[view]["start"]:layout[view]["stop"]].sum()
        assert ax.get_title().startswith(f"{view}: {share:.0%} of the weight"), ax.get_title()
    left = fig.axes[0].images[1].get_array()[..., 3]
    assert left[0, 1] == pytest.approx(0.85) and left[0, 0] < 0.3     # its brightest cell, and a faint one
    plt.close(fig)
