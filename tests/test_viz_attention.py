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
