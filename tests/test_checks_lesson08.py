"""Lesson 08's checks (interfuser_lite.checks.lesson08) are tested like code.

Each check passes the reference, reports not attempted on the stub, and fails each
plausible wrong answer below with its intended outcome and message.
The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
Below them, one test per diagnosed mistake (the rows of docs/CHECKS.md): it feeds the check that
wrong answer and asserts the outcome and the mistake its "Likely mistake" line names.
"""
from __future__ import annotations

import numpy as np
from check_diagnosis import assert_diagnosed as _likely  # the shared diagnosis assertion

from interfuser_lite.checks import lesson08
from interfuser_lite.driving import tracker
from interfuser_lite.driving.decode import Detections
from interfuser_lite.driving.tracker import Track, Tracker
from interfuser_lite.world.geometry import ego_to_world, wrap_angle


# ---------------------------------------------------------------- ego -> world
def _to_world_reference(xy_ego, heading_ego, ego_xy, ego_yaw):
    return ego_to_world(xy_ego, ego_xy, ego_yaw), wrap_angle(heading_ego + ego_yaw)


def _to_world(kind):
    def to_world(xy_ego, heading_ego, ego_xy, ego_yaw):
        c, s = np.cos(ego_yaw), np.sin(ego_yaw)
        if kind == "degrees":
            c, s = np.cos(np.deg2rad(ego_yaw)), np.sin(np.deg2rad(ego_yaw))
        x, y = xy_ego[:, 0], xy_ego[:, 1]
        xy = np.stack([c * x - s * y, s * x + c * y], 1)
        if kind == "inverse_rotation":
            xy = np.stack([c * x + s * y, -s * x + c * y], 1)
        if kind == "translate_first":
            xy = ego_to_world(xy_ego + ego_xy, np.zeros(2), ego_yaw)
        elif kind != "no_translation":
            xy = xy + ego_xy
        yaw = heading_ego + ego_yaw
        if kind == "yaw_minus":
            yaw = heading_ego - ego_yaw
        if kind == "heading_unchanged":
            yaw = heading_ego
        if kind != "not_wrapped":
            yaw = wrap_angle(yaw)
        if kind == "positions_only":
            return xy
        if kind == "xy_swapped":
            return xy[:, ::-1], yaw
        return xy, yaw
    return to_world


# ---------------------------------------------------------------- association
def _associate_reference(predicted_xy, detected_xy, gate_m):
    T, N = len(predicted_xy), len(detected_xy)
    if T == 0 or N == 0:
        return np.zeros((0, 2), dtype=np.int64)
    dist = np.linalg.norm(predicted_xy[:, None] - detected_xy[None], axis=-1)
    used_t, used_d, pairs = set(), set(), []
    for flat in np.argsort(dist, axis=None, kind="stable"):
        t, d = divmod(int(flat), N)
        if dist[t, d] > gate_m:
            break
        if t not in used_t and d not in used_d:
            used_t.add(t)
            used_d.add(d)
            pairs.append((t, d))
    return np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)


def _associate(kind):
    def associate(predicted_xy, detected_xy, gate_m):
        T, N = len(predicted_xy), len(detected_xy)
        if N == 0:
            return np.zeros((0, 2), dtype=np.int64)
        dist = np.linalg.norm(predicted_xy[:, None] - detected_xy[None], axis=-1)
        pairs = []
        if kind == "nearest_per_track":   # no exclusivity
            for t in range(T):
                d = int(np.argmin(dist[t]))
                if dist[t, d] <= gate_m:
                    pairs.append((t, d))
        elif kind == "track_order":        # greedy track by track
            used = set()
            for t in range(T):
                for d in np.argsort(dist[t]):
                    if dist[t, d] <= gate_m and int(d) not in used:
                        used.add(int(d))
                        pairs.append((t, int(d)))
                        break
        elif kind == "squared":
            return _associate_reference(predicted_xy, detected_xy, np.sqrt(gate_m))   # dist^2 <= gate_m
        elif kind in ("strict_gate", "no_gate", "swapped"):
            used_t, used_d = set(), set()
            for flat in np.argsort(dist, axis=None):
                t, d = divmod(int(flat), N)
                if (kind == "strict_gate" and dist[t, d] >= gate_m) or (kind != "no_gate" and dist[t, d] > gate_m):
                    break
                if t not in used_t and d not in used_d:
                    used_t.add(t)
                    used_d.add(d)
                    pairs.append((d, t) if kind == "swapped" else (t, d))
        else:
            raise AssertionError(kind)
        return np.array(pairs, dtype=np.int64).reshape(-1, 2)
    return associate


def _associate_as_list(predicted_xy, detected_xy, gate_m):
    return [tuple(p) for p in _associate_reference(predicted_xy, detected_xy, gate_m)[::-1]]


# ---------------------------------------------------------------- velocity and forecast
def _forecast_reference(times_s, positions, horizons_s, window=5):
    t, p = np.asarray(times_s)[-window:], np.asarray(positions)[-window:]
    v = (np.diff(p, axis=0) / np.diff(t)[:, None]).mean(axis=0)
    return v, p[-1] + v * np.asarray(horizons_s)[:, None]


def _forecast(kind):
    def forecast(times_s, positions, horizons_s, window=5):
        t, p = np.asarray(times_s), np.asarray(positions)
        h = np.asarray(horizons_s)
        if kind == "last_frame":
            v = (p[-1] - p[-2]) / (t[-1] - t[-2])
        elif kind == "whole_history":
            v = (np.diff(p, axis=0) / np.diff(t)[:, None]).mean(axis=0)
        elif kind == "span":
            v = (p[-1] - p[-window:][0]) / (t[-1] - t[-window:][0])
        elif kind == "window_plus_one":
            tw, pw = t[-window - 1:], p[-window - 1:]
            v = (np.diff(pw, axis=0) / np.diff(tw)[:, None]).mean(axis=0)
        elif kind == "window_minus_one":
            tw, pw = t[-(window - 1):], p[-(window - 1):]
            v = (np.diff(pw, axis=0) / np.diff(tw)[:, None]).mean(axis=0)
        elif kind == "fixed_dt":
            v = (np.diff(p[-window:], axis=0) / 0.5).mean(axis=0)
        else:
            v, _ = _forecast_reference(t, p, h, window)
        if kind == "from_first":
            return v, p[0] + v * h[:, None]
        if kind == "absolute_times":
            return v, p[-1] + v * (h - t[-1])[:, None]
        if kind == "transposed":
            return v, (p[-1] + v * h[:, None]).T
        return v, p[-1] + v * h[:, None]
    return forecast


CASES = {
    "to_world": (_to_world_reference, [
        (_to_world("inverse_rotation"), "wrong_values", "rotation goes the wrong way"),
        (_to_world("no_translation"), "wrong_values", "forget to add the ego's position"),
        (_to_world("translate_first"), "wrong_values", "before rotating"),
        (_to_world("yaw_minus"), "wrong_values", "ADD the ego's yaw"),
        (_to_world("heading_unchanged"), "wrong_values", "heading unchanged"),
        (_to_world("not_wrapped"), "wrong_values", "not wrapped"),
        (_to_world("positions_only"), "wrong_type", "two arrays"),
    ]),
    "associate": (_associate_reference, [
        (_associate("nearest_per_track"), "wrong_values", "given to two tracks"),
        (_associate("track_order"), "wrong_values", "not track by track"),
        (_associate("strict_gate"), "wrong_values", "exactly at the gate"),
        (_associate("no_gate"), "wrong_values", "farther apart than the gate"),
        (_associate("swapped"), "wrong_values", "swapped"),
    ]),
    "forecast": (_forecast_reference, [
        (_forecast("last_frame"), "wrong_values", "last two observations only"),
        (_forecast("whole_history"), "wrong_values", "whole history"),
        (_forecast("span"), "wrong_values", "plain MEAN"),
        (_forecast("window_plus_one"), "wrong_values", "off by one"),
        (_forecast("from_first"), "wrong_values", "start from the first observation"),
        (_forecast("absolute_times"), "wrong_values", "seconds AFTER the last observation"),
        (_forecast("transposed"), "wrong_shape", "transposed"),
    ]),
}


def test_associate_accepts_a_list_of_pairs_in_any_order():
    assert lesson08.check.associate(_associate_as_list).outcome == "correct"


def _pairs_of_tracker_update(predicted_xy, detected_xy, gate_m):
    """The pairs Tracker.update makes: tracks standing still at predicted_xy, then one frame of detections."""
    def dets(xy):
        n, z = len(xy), np.zeros(len(xy))
        zi = np.zeros(n, dtype=np.int64)
        return Detections(x=xy[:, 0], y=xy[:, 1], heading=z, half_length=z + 1, half_width=z + 1, speed=z,
                          prob=z + 1, kind=zi, row=zi, col=zi)

    trk = Tracker(gate_m=gate_m)
    trk.update(dets(np.asarray(predicted_xy, float)), np.zeros(2), 0.0, 0.0)   # track k at predicted_xy[k]
    trk.update(dets(np.asarray(detected_xy, float)), np.zeros(2), 0.0, 0.5)
    pairs = []
    for t in trk.tracks:
        if t.track_id < len(predicted_xy) and len(t.times) == 2:
            pairs.append((t.track_id, int(np.argmin(np.linalg.norm(detected_xy - t.positions[-1], axis=1)))))
    return np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)


def test_tracker_associate_is_the_greedy_rule_and_what_update_does():
    """tracker.associate (added for this lesson) agrees with the rule written out and with Tracker.update."""
    for _, pred, det, gate in lesson08._association_cases():
        got = tracker.associate(pred, det, gate)
        got = got[np.lexsort((got[:, 1], got[:, 0]))]
        np.testing.assert_array_equal(got, _associate_reference(pred, det, gate))
        np.testing.assert_array_equal(got, _pairs_of_tracker_update(pred, det, gate))
    assert tracker.associate(np.zeros((0, 2)), np.ones((3, 2))).shape == (0, 2)
    # Taken in order of increasing distance: the closer pair first.
    np.testing.assert_array_equal(tracker.associate(np.array([[0.0, 0], [1.6, 0]]), np.array([[1.0, 0], [-1.5, 0]])),
                                  [[1, 0], [0, 1]])


def test_track_velocity_is_the_moving_average_written_out():
    t, p = lesson08._history(9, 9, (4,))
    v, future = _forecast_reference(t, p, [0.5, 1.0, 2.0], window=4)
    trk = Track(0, list(t), list(p), 0.0, 4.0, 2.0, 0, 0.0, window=4)
    np.testing.assert_allclose(trk.velocity(), v, atol=1e-12)
    np.testing.assert_allclose(trk.predict(t[-1] + 2.0), future[-1], atol=1e-12)


# ---------------------------------------------------------------- to_world: each diagnosed mistake
def test_to_world_inverse_rotation():
    _likely(lesson08.check.to_world(_to_world("inverse_rotation")), "wrong_values", "rotation goes the wrong way")


def test_to_world_no_translation():
    _likely(lesson08.check.to_world(_to_world("no_translation")), "wrong_values", "forget to add the ego's position")


def test_to_world_translate_before_rotating():
    _likely(lesson08.check.to_world(_to_world("translate_first")), "wrong_values", "before rotating")


def test_to_world_x_and_y_swapped():
    _likely(lesson08.check.to_world(_to_world("xy_swapped")), "wrong_values", "x and y are swapped")


def test_to_world_yaw_as_degrees():
    _likely(lesson08.check.to_world(_to_world("degrees")), "wrong_values", "already in radians")


def test_to_world_yaw_subtracted():
    _likely(lesson08.check.to_world(_to_world("yaw_minus")), "wrong_values", "ADD the ego's yaw")


def test_to_world_heading_unchanged():
    _likely(lesson08.check.to_world(_to_world("heading_unchanged")), "wrong_values", "heading unchanged")


def test_to_world_yaw_not_wrapped():
    _likely(lesson08.check.to_world(_to_world("not_wrapped")), "wrong_values", "not wrapped")


# ---------------------------------------------------------------- associate: each diagnosed mistake
def test_associate_detection_used_twice():
    _likely(lesson08.check.associate(_associate("nearest_per_track")), "wrong_values", "still free")


def test_associate_track_by_track():
    _likely(lesson08.check.associate(_associate("track_order")), "wrong_values", "you go track by track")


def test_associate_pair_at_the_gate_excluded():
    _likely(lesson08.check.associate(_associate("strict_gate")), "wrong_values", "exactly at the gate")


def test_associate_no_gate():
    _likely(lesson08.check.associate(_associate("no_gate")), "wrong_values", "gate is not applied")


def test_associate_columns_swapped():
    _likely(lesson08.check.associate(_associate("swapped")), "wrong_values", "columns are swapped")


def test_associate_squared_distances():
    _likely(lesson08.check.associate(_associate("squared")), "wrong_values", "distances are squared")


# ---------------------------------------------------------------- forecast: each diagnosed mistake
def test_forecast_last_two_observations():
    _likely(lesson08.check.forecast(_forecast("last_frame")), "wrong_values", "last two observations only")


def test_forecast_whole_history():
    _likely(lesson08.check.forecast(_forecast("whole_history")), "wrong_values", "whole history")


def test_forecast_displacement_over_the_span():
    _likely(lesson08.check.forecast(_forecast("span")), "wrong_values", "plain MEAN")


def test_forecast_window_plus_one():
    _likely(lesson08.check.forecast(_forecast("window_plus_one")), "wrong_values", "used window + 1 observations")


def test_forecast_window_minus_one():
    _likely(lesson08.check.forecast(_forecast("window_minus_one")), "wrong_values", "used window - 1 observations")


def test_forecast_fixed_time_step():
    _likely(lesson08.check.forecast(_forecast("fixed_dt")), "wrong_values", "divide every step by 0.5 s")


def test_forecast_from_the_first_observation():
    _likely(lesson08.check.forecast(_forecast("from_first")), "wrong_values", "start from the first observation")


def test_forecast_horizons_as_absolute_times():
    _likely(lesson08.check.forecast(_forecast("absolute_times")), "wrong_values", "seconds AFTER the last")


def test_forecast_transposed():
    _likely(lesson08.check.forecast(_forecast("transposed")), "wrong_shape", "transposed")
