"""Oriented-box collision on crafted boxes (world/geometry.convex_overlap + box_corners)."""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.geometry import box_corners, convex_overlap


def box(x, y, yaw, length=4.0, width=2.0):
    return box_corners(x, y, yaw, length, width)


def test_overlapping_and_separated_axis_aligned():
    assert convex_overlap(box(0, 0, 0), box(3.5, 0, 0))
    assert not convex_overlap(box(0, 0, 0), box(4.5, 0, 0))
    assert not convex_overlap(box(0, 0, 0), box(0, 2.2, 0))


def test_touching_counts_as_contact():
    assert convex_overlap(box(0, 0, 0), box(4.0, 0, 0))


def test_rotated_boxes_whose_bounding_boxes_overlap_but_shapes_do_not():
    a = box(0, 0, np.pi / 4)
    b = box(-1.63, 1.63, np.pi / 4)   # side by side: centres 2.3 m apart across 2 m wide boxes
    lo_a, hi_a, lo_b, hi_b = a.min(0), a.max(0), b.min(0), b.max(0)
    assert np.all(lo_a <= hi_b) and np.all(lo_b <= hi_a)        # AABBs overlap
    assert not convex_overlap(a, b)
    assert convex_overlap(a, box(-1.2, 1.2, np.pi / 4))


def test_corner_poking_in():
    a = box(0, 0, 0)
    # a 1 m square turned 45 deg reaches 0.707 m along x: its corner pokes 0.1 m into a's front
    b = box(2.0 + 0.5 * np.sqrt(2) - 0.1, 0.0, np.pi / 4, 1.0, 1.0)
    assert convex_overlap(a, b)
    c = box(2.0 + 0.5 * np.sqrt(2) + 0.05, 0.0, np.pi / 4, 1.0, 1.0)
    assert not convex_overlap(a, c)


def test_t_bone():
    car = box(0, 0, 0, 4.5, 1.9)
    crosser = box(0, 2.0, np.pi / 2, 4.5, 1.9)   # nose 0.25 m into the car's side
    assert convex_overlap(car, crosser)
    assert not convex_overlap(car, box(0, 3.3, np.pi / 2, 4.5, 1.9))
