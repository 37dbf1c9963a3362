"""Decoding the object density map (decode.py): the two-threshold rule on crafted maps."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite.driving.decode import (
    KIND_BICYCLE,
    KIND_PEDESTRIAN,
    KIND_VEHICLE,
    SMALL_ENLARGE,
    decode_density,
    local_maxima,
)
from interfuser_lite.labels import cell_centres


def empty_map() -> np.ndarray:
    return np.zeros((20, 20, 7), dtype=np.float32)


def put(m, i, j, prob, off=(0.0, 0.0), heading=0.0, hl=2.25, hw=0.95, speed=0.0):
    m[i, j] = [prob, off[0], off[1], heading, hl, hw, speed]


def test_sharp_peak_position_heading_extents_speed():
    m = empty_map()
    put(m, 5, 12, 1.0, off=(0.3, -0.2), heading=0.4, speed=3.0)
    put(m, 4, 12, 0.6)  # a weaker neighbour: not a second object
    put(m, 5, 13, 0.7)
    det = decode_density(m)
    assert len(det) == 1
    # row 5 centre 17.5 - 5 = 12.5 ahead; column 12 centre 12 - 9.5 = 2.5 m right -> y = -2.5
    assert det.x[0] == pytest.approx(12.5 + 0.3)
    assert det.y[0] == pytest.approx(-2.5 - 0.2)
    assert det.heading[0] == pytest.approx(0.4)
    assert det.speed[0] == pytest.approx(3.0)
    assert det.half_length[0] == pytest.approx(2.25) and det.kind[0] == KIND_VEHICLE


def test_blurred_peak_under_threshold1_found_as_local_maximum():
    m = empty_map()
    for i, j, p in [(9, 9, 0.7), (8, 9, 0.6), (10, 9, 0.6), (9, 8, 0.55), (9, 10, 0.65), (8, 8, 0.52)]:
        put(m, i, j, p)
    det = decode_density(m)
    assert len(det) == 1 and (det.row[0], det.col[0]) == (9, 9)
    # Below threshold2 the same shape is not an object.
    m[..., 0] *= 0.6
    assert len(decode_density(m)) == 0


def test_all_eight_neighbours_are_compared():
    """The reference compares 7 neighbours; a larger diagonal neighbour must veto the cell."""
    prob = np.zeros((20, 20))
    prob[5, 5] = 0.6
    for di, dj in [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]:
        p = prob.copy()
        p[5 + di, 5 + dj] = 0.8
        assert not local_maxima(p)[5, 5], f"neighbour {(di, dj)} ignored"


def test_two_equal_neighbours_counted_once():
    m = empty_map()
    put(m, 7, 3, 0.8)
    put(m, 7, 4, 0.8)   # equal, to the right
    put(m, 12, 15, 0.75)
    put(m, 13, 16, 0.75)  # equal, diagonal below-right
    det = decode_density(m)
    assert sorted(zip(det.row.tolist(), det.col.tolist())) == [(7, 3), (12, 15)]  # first in raster order


def test_object_at_the_map_edge_and_corner():
    m = empty_map()
    put(m, 0, 7, 0.7)    # far edge
    put(m, 19, 0, 0.6)   # corner behind-left
    put(m, 10, 19, 0.95)  # right edge, criterion 1
    det = decode_density(m)
    assert sorted(zip(det.row.tolist(), det.col.tolist())) == [(0, 7), (10, 19), (19, 0)]
    assert tuple(cell_centres()[19, 0]) == (-1.5, 9.5)


def test_criterion1_keeps_both_confident_cells_unless_merged():
    m = empty_map()
    put(m, 9, 9, 1.0, off=(-0.5, 0.0))
    put(m, 10, 9, 1.0, off=(0.5, 0.0))  # same actor centre, seen from two cells
    assert len(decode_density(m)) == 2            # the paper's rule
    assert len(decode_density(m, merge_m=1.0)) == 1


def test_small_objects_enlarged_and_classified():
    m = empty_map()
    put(m, 3, 3, 1.0, hl=0.25, hw=0.25)    # pedestrian 0.5 x 0.5 m
    put(m, 3, 15, 1.0, hl=0.9, hw=0.3)     # bicycle 1.8 x 0.6 m
    put(m, 15, 9, 1.0, hl=2.25, hw=0.95)   # car
    det = decode_density(m)
    by_col = {int(c): k for c, k in zip(det.col, range(len(det)))}
    ped, bike, car = by_col[3], by_col[15], by_col[9]
    assert det.kind[ped] == KIND_PEDESTRIAN and det.kind[bike] == KIND_BICYCLE and det.kind[car] == KIND_VEHICLE
    assert det.half_length[ped] == pytest.approx(0.25 * SMALL_ENLARGE)
    assert det.half_width[bike] == pytest.approx(0.3 * SMALL_ENLARGE)
    assert det.half_length[car] == pytest.approx(2.25)


def test_bad_input_raises_clear_errors():
    with pytest.raises(ValueError, match="shape"):
        decode_density(np.zeros((1, 20, 20, 7)))
    with pytest.raises(ValueError, match="threshold2"):
        decode_density(empty_map(), threshold1=0.4, threshold2=0.5)


def test_ground_truth_labels_decode_to_the_actors():
    """One car and one pedestrian in a scene-like density map from labels.py decode near their centres."""
    labels = pytest.importorskip("interfuser_lite.labels")
    from types import SimpleNamespace

    from interfuser_lite.world.scene import ActorState

    ego = ActorState(0, "car", 0.0, 0.0, 0.0, 0.0, 4.5, 1.9, 1.5)
    car = ActorState(1, "car", 10.3, -3.2, 0.3, 2.0, 4.5, 1.9, 1.5)
    ped = ActorState(2, "pedestrian", 6.1, 4.4, 1.5, 1.2, 0.5, 0.5, 1.7)
    scene = SimpleNamespace(ego=ego, actors=[car, ped])
    det = decode_density(labels.density_map(scene), merge_m=1.0)
    assert len(det) == 2
    for actor in (car, ped):
        d = np.hypot(det.x - actor.x, det.y - actor.y)
        assert d.min() < 1e-4
