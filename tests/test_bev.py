"""BEV histogram (docs/DESIGN.md section 2): grid layout, placement, split, clipping, variants."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from interfuser_lite.bev import BevGrid, bev_counts, bev_histogram, bev_histogram_reference


def pts(*xyz):
    return np.array(xyz, dtype=np.float32).reshape(-1, 3)


def test_default_shape_and_dtype():
    h = bev_histogram(pts((5.0, 0.0, 0.0)))
    assert h.shape == (3, 112, 112) and h.dtype == np.float32


def test_hand_placed_points_land_in_expected_row_col_channel():
    # 27.9 m ahead, 13.9 m left -> row 0, col 0; low point -> channel 0 ("below").
    h = bev_histogram(pts((27.9, 13.9, 0.0)))
    assert h[0, 0, 0] == pytest.approx(0.2) and h[1].sum() == 0 and h[2, 0, 0] == pytest.approx(0.2)
    # 0.1 m ahead, 13.9 m right, 1.5 m high -> last row, last column, channel 1 ("above").
    h = bev_histogram(pts((0.1, -13.9, 1.5)))
    assert h[1, 111, 111] == pytest.approx(0.2) and h[0].sum() == 0
    # 10.1 m ahead, 2.1 m left: row floor((28-10.1)/0.25) = 71, col floor((14-2.1)/0.25) = 47.
    h = bev_histogram(pts((10.1, 2.1, 1.0)))
    assert np.argwhere(h[1] > 0).tolist() == [[71, 47]]


def test_points_outside_grid_are_dropped():
    h = bev_histogram(pts((-0.1, 0, 0), (28.1, 0, 0), (5, 14.1, 0), (5, -14.1, 1)))
    assert h.sum() == 0


def test_split_height_is_inclusive_below():
    h = bev_histogram(pts((5, 0, 0.2), (5, 0, 0.21)), split_height_m=0.2)
    r, c = BevGrid().cell_of(5, 0)
    assert h[0, r, c] == pytest.approx(0.2) and h[1, r, c] == pytest.approx(0.2)
    h = bev_histogram(pts((5, 0, 0.2), (5, 0, 0.21)), split_height_m=0.5)
    assert h[0, r, c] == pytest.approx(0.4) and h[1, r, c] == 0


def test_clip_and_normalisation():
    many_low = np.tile([[5.0, 0.0, 0.0]], (12, 1))
    few_high = np.tile([[5.0, 0.0, 1.0]], (2, 1))
    h = bev_histogram(np.concatenate([many_low, few_high]))
    r, c = BevGrid().cell_of(5.0, 0.0)
    assert h[0, r, c] == 1.0            # 12 clipped at 5, / 5
    assert h[1, r, c] == pytest.approx(0.4)
    assert h[2, r, c] == pytest.approx(1.4)
    assert h.max() <= 2.0 and h[:2].max() <= 1.0
    h = bev_histogram(np.concatenate([many_low, few_high]), clip=10.0)
    assert h[0, r, c] == 1.0 and h[1, r, c] == pytest.approx(0.2)


def test_square_cells_and_parameters():
    h = bev_histogram(pts((3, 3, 0)), ahead_m=32.0, half_width_m=16.0, cell_m=0.125)
    assert h.shape == (3, 256, 256)
    h = bev_histogram(pts((3, 3, 0)), ahead_m=28.0, half_width_m=14.0, cell_m=0.5, behind_m=4.0)
    assert h.shape == (3, 64, 56)
    r, c = BevGrid(cell_m=0.5, behind_m=4.0).cell_of(-3.9, 0.1)
    h = bev_histogram(pts((-3.9, 0.1, 0)), cell_m=0.5, behind_m=4.0)
    assert (r, c) == (63, 27) and h[0, 63, 27] > 0
    h = bev_histogram(pts((5, 0, 1)), channels=("above",))
    assert h.shape == (1, 112, 112) and h.sum() == pytest.approx(0.2)


def test_grid_helpers_round_trip():
    g = BevGrid()
    rows, cols = np.meshgrid(np.arange(g.height), np.arange(g.width), indexing="ij")
    x, y = g.centre_of(rows, cols)
    r2, c2 = g.cell_of(x, y)
    assert (r2 == rows).all() and (c2 == cols).all()
    assert g.centre_of(0, 0) == pytest.approx((27.875, 13.875))


def test_empty_and_bad_input():
    assert bev_histogram(np.zeros((0, 4), np.float32)).sum() == 0
    with pytest.raises(ValueError, match=r"\(N, >=3\)"):
        bev_histogram(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="shape"):
        bev_histogram(np.zeros(12))
    with pytest.raises(ValueError, match="whole number"):
        bev_histogram(pts((1, 1, 1)), cell_m=0.3)
    with pytest.raises(ValueError, match="channels"):
        bev_histogram(pts((1, 1, 1)), channels=("middle",))


def test_matches_histogramdd_reference():
    rng = np.random.default_rng(0)
    p = np.stack([rng.uniform(-5, 35, 20000), rng.uniform(-20, 20, 20000),
                  rng.uniform(-0.5, 3, 20000), rng.uniform(0, 1, 20000)], 1).astype(np.float32)
    np.testing.assert_array_equal(bev_histogram(p), bev_histogram_reference(p))


@settings(max_examples=30, deadline=None)
@given(st.floats(0.01, 27.99), st.floats(-13.99, 13.99), st.floats(-1.0, 4.0))
def test_property_point_lands_in_cell_of(x, y, z):
    h = bev_counts(np.array([[x, y, z]]))
    r, c = BevGrid().cell_of(x, y)
    assert h.sum() == 1 and h[int(z > 0.2), r, c] == 1


def test_points_with_a_nan_coordinate_are_dropped_whichever_it_is():
    pts = np.array([[10.0, 0.0, 0.0], [10.0, 0.0, np.nan], [np.nan, 0.0, 1.0], [10.0, np.nan, 1.0]], np.float32)
    counts = bev_counts(pts)
    assert counts.sum() == 1 and counts[0].sum() == 1
