"""Lesson 00's check (interfuser_lite.checks.lesson00) is tested like code.

Each test below feeds the check one mistake a learner is likely to make and asserts the outcome
and the "Likely mistake: ..." line that names it (the table of docs/CHECKS.md lists them). CASES
holds the reference and the wrong answers that need no diagnosis; the generic tests of
tests/test_checks.py run them (the reference passes, the stub is "not attempted").
"""
from __future__ import annotations

import numpy as np
from check_diagnosis import assert_diagnosed

from interfuser_lite.checks import lesson00
from interfuser_lite.world.geometry import world_to_ego


def _to_ego(kind: str):
    """to_ego_frame as a learner may write it, with the mistake `kind`."""
    def to_ego_frame(points_world, ego_xy, ego_yaw_rad):
        p, ego = np.asarray(points_world, dtype=np.float64), np.asarray(ego_xy, dtype=np.float64)
        yaw = np.radians(ego_yaw_rad) if kind == "degrees" else ego_yaw_rad
        c, s = np.cos(yaw), np.sin(yaw)
        d = {"no_translation": p, "added": p + ego}.get(kind, p - ego)
        if kind == "rotate_first":
            d = p
        if kind == "wrong_rotation":   # R(+yaw): the ego's axes expressed in the world's
            out = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], 1)
        else:
            out = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)
        if kind == "rotate_first":
            out = out - ego
        if kind == "y_flipped":
            out[:, 1] *= -1
        if kind == "list":
            return out.tolist()
        return out[:, ::-1] if kind == "swapped" else out
    return to_ego_frame


def test_to_ego_frame_rotation_the_wrong_way():
    assert_diagnosed(lesson00.check.to_ego_frame(_to_ego("wrong_rotation")), "wrong_values",
                     "rotation goes the wrong way")


def test_to_ego_frame_ego_position_not_subtracted():
    assert_diagnosed(lesson00.check.to_ego_frame(_to_ego("no_translation")), "wrong_values",
                     "subtract the ego position")


def test_to_ego_frame_ego_position_added():
    assert_diagnosed(lesson00.check.to_ego_frame(_to_ego("added")), "wrong_values", "subtracted, not added")


def test_to_ego_frame_rotated_before_translating():
    assert_diagnosed(lesson00.check.to_ego_frame(_to_ego("rotate_first")), "wrong_values",
                     "rotated the points before subtracting")


def test_to_ego_frame_x_and_y_swapped():
    assert_diagnosed(lesson00.check.to_ego_frame(_to_ego("swapped")), "wrong_values", "x and y are swapped")


def test_to_ego_frame_y_points_right():
    assert_diagnosed(lesson00.check.to_ego_frame(_to_ego("y_flipped")), "wrong_values", "y_ego has the wrong sign")


def test_to_ego_frame_yaw_converted_from_degrees():
    assert_diagnosed(lesson00.check.to_ego_frame(_to_ego("degrees")), "wrong_values", "radians already")


CASES = {
    "to_ego_frame": (world_to_ego, [
        (_to_ego("list"), "wrong_type", "np.asarray"),
    ]),
}
