"""Checks for lesson 00, welcome to minitown: one small exercise that shows how checks work.

Reference: `interfuser_lite.world.geometry.world_to_ego`.

    from interfuser_lite.checks.lesson00 import check, hint, solution
    check.to_ego_frame(to_ego_frame)
"""
from __future__ import annotations

import math

import numpy as np

from interfuser_lite.checks._core import Diagnosis, Lesson, call, expect_array
from interfuser_lite.world.geometry import world_to_ego

lesson = Lesson(0)
check, hint, solution = lesson.check, lesson.hint, lesson.solution


@lesson.exercise(
    "to_ego_frame", task=1,
    hints=[
        "First the translation: d = points_world - ego_xy (the vector from the ego to each point, "
        "still in world axes).",
        "Then turn the axes by the ego's yaw: x_ego = cos(yaw) dx + sin(yaw) dy, y_ego = -sin(yaw) dx + cos(yaw) dy.",
    ],
    success="Everything the car perceives and plans - LiDAR cells, waypoints, the density map - lives in this "
            "frame, so a scene looks the same to the model wherever the car is in town.",
    reference=world_to_ego,
)
def _check_to_ego(fn):
    rng = np.random.default_rng(0)
    for ego_xy, yaw in (((0.0, 0.0), 0.0), ((120.0, -35.0), math.pi / 2), ((12.5, 80.0), -2.3),
                        ((-4.0, 7.0), math.radians(30.0))):
        pts = rng.uniform(-60, 60, (50, 2)) + np.asarray(ego_xy)
        ego = np.asarray(ego_xy)
        want = world_to_ego(pts, ego, yaw)
        what = f"to_ego_frame(points, ego_xy={tuple(ego_xy)}, ego_yaw_rad={yaw:.3f})"
        got = call(fn, pts, ego, yaw, what=what)
        d = pts - ego
        c, s = math.cos(yaw), math.sin(yaw)
        diagnoses = [
            Diagnosis("the rotation goes the wrong way: to express a world vector in the ego's axes, rotate by "
                      "MINUS the yaw (x_ego = cos dx + sin dy).", variant=np.stack([c * d[:, 0] - s * d[:, 1],
                                                                                  s * d[:, 0] + c * d[:, 1]], 1)),
            Diagnosis("did you forget to subtract the ego position first?",
                      variant=world_to_ego(pts, np.zeros(2), yaw)),
            Diagnosis("x and y are swapped: column 0 is x (forward), column 1 is y (left).", variant=want[:, ::-1]),
            Diagnosis("the yaw is in radians already; do not convert it with np.radians.",
                      variant=world_to_ego(pts, ego, math.radians(yaw))),
            Diagnosis("the ego position is subtracted, not added: d = points_world - ego_xy is the vector from "
                      "the ego to each point.", variant=world_to_ego(pts, -ego, yaw)),
            Diagnosis("you rotated the points before subtracting the ego position: ego_xy is in world axes, so "
                      "first d = points_world - ego_xy, then rotate d.",
                      variant=world_to_ego(pts, np.zeros(2), yaw) - ego),
            Diagnosis("y_ego has the wrong sign: y points to the LEFT of the car, y_ego = -sin(yaw) dx + cos(yaw) dy "
                      "(a point ahead and to the left has x > 0, y > 0).", variant=want * np.array([1.0, -1.0])),
        ]
        expect_array(got, want, what, atol=1e-6, dtype="f", axes=("point", "column"), diagnoses=diagnoses)
