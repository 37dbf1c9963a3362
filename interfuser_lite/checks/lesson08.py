"""Checks for lesson 08, tracking and forecasting (references: `interfuser_lite.world.geometry.ego_to_world`,
`interfuser_lite.driving.tracker.associate`, `interfuser_lite.driving.tracker.Track`).

    from interfuser_lite.checks.lesson08 import check, hint, solution
    check.to_world(to_world)
"""
from __future__ import annotations

import math

import numpy as np

from interfuser_lite.checks._core import CheckFailure, Diagnosis, Lesson, call, expect, expect_array, expect_type
from interfuser_lite.driving import tracker
from interfuser_lite.driving.tracker import Track
from interfuser_lite.world.geometry import ego_to_world, wrap_angle

lesson = Lesson(8)
check, hint, solution = lesson.check, lesson.hint, lesson.solution


def _pair(got, what: str) -> tuple:
    """The learner's (a, b) return value, as a tuple of two."""
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        raise CheckFailure("wrong_type", f"{what} should return two arrays, (positions, yaws) - e.g. "
                                         f"`return xy_world, yaw_world`; got a {type(got).__name__}"
                                         + (f" of length {len(got)}" if isinstance(got, (tuple, list)) else "")
                                         + (" (did you forget a `return`?)" if got is None else "") + ".")
    return tuple(got)


# ---------------------------------------------------------------- task 1
@lesson.exercise(
    "to_world", task=1,
    hints=[
        "Rotate each ego-frame point by the ego's yaw, then add the ego's position: x_w = ego_x + cos(yaw) x - "
        "sin(yaw) y, y_w = ego_y + sin(yaw) x + cos(yaw) y. (Lesson 00 did the inverse.)",
        "A heading relative to the ego becomes a world yaw by adding the ego's yaw.",
        "Wrap the world yaw to [-pi, pi) with (angle + pi) % (2 pi) - pi (geometry.wrap_angle), so that an object "
        "heading west reads about pi, not 4.",
    ],
    success="Detections from frames taken at different places now share one fixed frame, so the same parked car "
            "stays at the same coordinates while the ego drives past it - the precondition for tracking.",
    reference=ego_to_world,
)
def _check_to_world(fn):
    rng = np.random.default_rng(0)
    for ego_xy, yaw in (((0.0, 0.0), 0.0), ((120.0, -35.0), math.pi / 2), ((12.5, 80.0), -2.3),
                        ((-40.0, 7.0), 2.9)):
        xy = np.concatenate([rng.uniform([-2, -10], [18, 10], (30, 2)), [[1.0, 0.0], [0.0, 1.0]]])
        heading = rng.uniform(-math.pi, math.pi, len(xy))
        ego = np.asarray(ego_xy)
        want_xy = ego_to_world(xy, ego, yaw)
        want_yaw = wrap_angle(heading + yaw)
        what = f"to_world(xy_ego, heading_ego, ego_xy={tuple(ego_xy)}, ego_yaw={yaw:.3f})"
        got_xy, got_yaw = _pair(call(fn, xy, heading, ego, yaw, what=what), what)
        c, s = math.cos(yaw), math.sin(yaw)
        diagnoses = [
            Diagnosis("the rotation goes the wrong way: from the ego frame to the world frame rotate by PLUS the "
                      "ego's yaw (x_w = cos x - sin y, y_w = sin x + cos y), the inverse of lesson 00's.",
                      variant=np.stack([c * xy[:, 0] + s * xy[:, 1], -s * xy[:, 0] + c * xy[:, 1]], 1) + ego),
            Diagnosis("did you forget to add the ego's position after rotating?",
                      variant=ego_to_world(xy, np.zeros(2), yaw)),
            Diagnosis("you added the ego's position before rotating; rotate the ego-frame vector first, then add "
                      "the position (which is already in the world frame).",
                      variant=ego_to_world(xy + ego, np.zeros(2), yaw)),
            Diagnosis("x and y are swapped: column 0 is x (east), column 1 is y (north).", variant=want_xy[:, ::-1]),
            Diagnosis("the ego's yaw is already in radians: you converted it as if it were degrees (np.deg2rad).",
                      variant=ego_to_world(xy, ego, np.deg2rad(yaw))),
        ]
        expect_array(got_xy, want_xy, what + "[0], the world positions", atol=1e-6, dtype="f",
                     axes=("object", "column"), diagnoses=diagnoses)
        yaw_diagnoses = [
            Diagnosis("the heading is relative to the ego: ADD the ego's yaw to get the world yaw.",
                      variant=wrap_angle(heading - yaw)),
            Diagnosis("the yaws are right modulo 2 pi but not wrapped: wrap them to [-pi, pi) "
                      "((a + pi) % (2 pi) - pi).", predicate=lambda g: np.allclose(
                          wrap_angle(np.asarray(g, float) - want_yaw), 0, atol=1e-6)),
            Diagnosis("the world yaw is the ego-frame heading plus the ego's yaw; yours is the heading unchanged.",
                      variant=heading),
        ]
        expect_array(got_yaw, want_yaw, what + "[1], the world yaws", atol=1e-6, dtype="f", axes=("object",),
                     diagnoses=yaw_diagnoses)


# ---------------------------------------------------------------- task 2
def _associate_reference(predicted_xy: np.ndarray, detected_xy: np.ndarray, gate_m: float) -> np.ndarray:
    """`tracker.associate`'s (K, 2) [track, detection] pairs, sorted by track."""
    pairs = tracker.associate(predicted_xy, detected_xy, gate_m)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def _track_by_track(predicted_xy: np.ndarray, detected_xy: np.ndarray, gate_m: float) -> np.ndarray:
    """The pairs of a known mistake: each track in index order takes its nearest free detection within the gate."""
    dist = np.linalg.norm(predicted_xy[:, None] - detected_xy[None], axis=-1)
    used: set[int] = set()
    pairs = []
    for t in range(len(predicted_xy)):
        for d in np.argsort(dist[t], kind="stable") if len(detected_xy) else []:
            if dist[t, d] <= gate_m and int(d) not in used:
                used.add(int(d))
                pairs.append((t, int(d)))
                break
    return np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)


def _pair_set(pairs: np.ndarray) -> set[tuple[int, int]]:
    return set(map(tuple, pairs.tolist()))


def _association_cases() -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    rng = np.random.default_rng(1)
    crowd_t = rng.uniform(0, 12, (12, 2))
    crowd_d = np.concatenate([crowd_t[:9] + rng.normal(0, 0.9, (9, 2)), rng.uniform(0, 12, (4, 2))])
    rng.shuffle(crowd_d)
    return [
        # Track 0 is nearest to detection 0 but detection 0 is even nearer to track 1: greedy by distance
        # over all pairs gives 1-0 and 0-1; track by track (in index order) gives 0-0 and 1-nothing.
        ("a conflict: two tracks want the same detection",
         np.array([[0.0, 0.0], [1.6, 0.0]]), np.array([[1.0, 0.0], [-1.5, 0.0]]), 2.0),
        ("a detection exactly at the gate (2 m) and one just beyond it",
         np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[2.0, 0.0], [10.0, 2.01]]), 2.0),
        ("a crowded scene: 12 tracks, 13 detections", crowd_t, crowd_d, 2.0),
        ("the same crowd with a 1 m gate", crowd_t, crowd_d, 1.0),
        ("no detections", crowd_t[:3], np.zeros((0, 2)), 2.0),
    ]


@lesson.exercise(
    "associate", task=2,
    hints=[
        "Compute all distances at once: dist = np.linalg.norm(predicted_xy[:, None] - detected_xy[None], axis=-1), "
        "shape (T, N).",
        "Visit the pairs from the closest up: np.argsort(dist, axis=None) gives flat indices, np.divmod(flat, N) "
        "turns each into (track, detection). Stop at the first pair farther than the gate.",
        "Keep two sets of used tracks and used detections: take a pair only when neither is used yet. A pair "
        "exactly at the gate is taken (the gate excludes only distances > gate_m).",
    ],
    success="Each object keeps its identity from frame to frame, and when two tracks compete for one detection the "
            "closer pair wins - a greedy assignment that is optimal often enough at 2 Hz and costs one sort.",
    reference=tracker.associate,
)
def _check_associate(fn):
    for name, pred, det, gate in _association_cases():
        want = _associate_reference(pred, det, gate)
        what = f"associate(predicted_xy, detected_xy, gate_m={gate}) on {name}"
        got = call(fn, pred, det, gate, what=what)
        try:
            arr = np.asarray(got, dtype=np.int64).reshape(-1, 2) if got is not None else None
        except (TypeError, ValueError):
            arr = None
        if arr is None:
            expect_type(got, np.ndarray, what, "Return a (K, 2) integer array of [track, detection] pairs.")
            raise CheckFailure("wrong_shape", f"{what} should be a (K, 2) array of [track, detection] pairs.")
        arr = arr[np.lexsort((arr[:, 1], arr[:, 0]))] if len(arr) else arr
        # Invariants first: indices in range, each track and each detection at most once, pairs within the gate.
        if len(arr):
            swapped = len(want) > 0 and _pair_set(arr) == _pair_set(want[:, ::-1]) and not np.array_equal(arr, want)
            in_range = (arr[:, 0].min() >= 0 and arr[:, 0].max() < len(pred) and arr[:, 1].min() >= 0
                        and arr[:, 1].max() < len(det))
            expect(in_range and not swapped, "wrong_values",
                   f"{what}: " + (f"an index is out of range: column 0 indexes the tracks (0..{len(pred) - 1}), column "
                                  f"1 the detections (0..{len(det) - 1})" if not in_range else
                                  "every pair is right but reversed") +
                   ".\nLikely mistake: the columns are swapped; each row is [track, detection].")
            expect(len(set(arr[:, 1].tolist())) == len(arr), "wrong_values",
                   f"{what}: a detection is given to two tracks.\nLikely mistake: each track takes its nearest "
                   "detection without checking it is still free. Each detection (and each track) may be used at most "
                   "once: skip pairs whose track or detection is already taken.")
            expect(len(set(arr[:, 0].tolist())) == len(arr), "wrong_values",
                   f"{what}: a track takes two detections.\nLikely mistake: no record of the tracks already taken; "
                   "each track (and each detection) may be used at most once.")
            far = np.linalg.norm(pred[arr[:, 0]] - det[arr[:, 1]], axis=1) > gate + 1e-9
            expect(not far.any(), "wrong_values",
                   f"{what}: {int(far.sum())} pair(s) are farther apart than the gate.\nLikely mistake: the gate is "
                   f"not applied; stop at the first pair with distance > gate_m.")
        if not np.array_equal(arr, want):
            at_gate = np.isclose(np.linalg.norm(pred[want[:, 0]] - det[want[:, 1]], axis=1), gate) if len(want) else []
            missed_gate = len(arr) < len(want) and any(at_gate) and not _pair_set(arr) - _pair_set(want)
            squared = _associate_reference(pred, det, float(np.sqrt(gate)))
            if missed_gate:
                why = ("\nLikely mistake: `>=` against the gate: a pair exactly at the gate counts as inside it "
                       "(only distances > gate_m are excluded).")
            elif gate != 1.0 and np.array_equal(arr, squared):
                why = ("\nLikely mistake: your distances are squared (no np.sqrt), so the gate of "
                       f"{gate:g} m acts as one of {np.sqrt(gate):.2f} m: compare the distance itself with gate_m.")
            elif np.array_equal(arr, _track_by_track(pred, det, gate)):
                why = ("\nLikely mistake: you go track by track; take the pairs in order of increasing distance over "
                       "ALL (track, detection) pairs, not track by track: a track's nearest detection may be closer "
                       "still to another track.")
            else:
                why = (" Take the pairs in order of increasing distance over ALL (track, detection) pairs, not track "
                       "by track.")
            n_greedy = len(_pair_set(arr) & _pair_set(want))
            raise CheckFailure("wrong_values", f"{what}: you made {len(arr)} pair(s), {n_greedy} "
                                               f"of them as the greedy rule makes them; it makes {len(want)}.{why}")


# ---------------------------------------------------------------- task 3
def _history(seed: int, n: int, missed: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """A seeded accelerating, turning history of n observations at 2 Hz, minus the frames in `missed`."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + len(missed)) * 0.5 + rng.uniform(0, 100)
    keep = np.setdiff1d(np.arange(len(t)), missed)
    speed = rng.uniform(1, 8) + 0.6 * np.arange(len(t))
    yaw = rng.uniform(-np.pi, np.pi) + 0.15 * np.arange(len(t))
    steps = np.stack([np.cos(yaw), np.sin(yaw)], 1) * (speed * 0.5)[:, None]
    p = rng.uniform(-200, 200, 2) + np.cumsum(steps, axis=0) + rng.normal(0, 0.1, (len(t), 2))
    return t[keep], p[keep]


def _reference_forecast(times, positions, horizons, window):
    trk = Track(track_id=0, times=list(times), positions=[np.asarray(q) for q in positions], yaw_rad=0.0, length=4.0,
                width=2.0, kind=0, measured_speed=0.0, window=window)
    v = trk.velocity()
    return v, np.stack([trk.predict(times[-1] + h) for h in horizons])


def _forecast_with(times, positions, horizons, window, kind):
    """A known variant's (velocity, future) (for diagnoses only)."""
    t, p = np.asarray(times), np.asarray(positions)
    if kind == "last":
        v = (p[-1] - p[-2]) / (t[-1] - t[-2])
    elif kind == "all":
        v = (np.diff(p, axis=0) / np.diff(t)[:, None]).mean(0)
    elif kind == "span":
        k = min(len(t), window)
        v = (p[-1] - p[-k]) / (t[-1] - t[-k])
    elif kind in ("window_plus_one", "window_minus_one"):
        k = min(len(t), window + (1 if kind == "window_plus_one" else -1))
        v = (np.diff(p[-k:], axis=0) / np.diff(t[-k:])[:, None]).mean(0)
    elif kind == "fixed_dt":
        v = (np.diff(p[-window:], axis=0) / 0.5).mean(0)
    else:
        raise AssertionError(kind)
    return v, p[-1] + v * np.asarray(horizons)[:, None]


@lesson.exercise(
    "forecast", task=3,
    hints=[
        "Keep the last `window` observations: t = times_s[-window:], p = positions[-window:]. Their finite-difference "
        "velocities are np.diff(p, axis=0) / np.diff(t)[:, None] - window - 1 of them.",
        "The moving average is their plain mean (axis 0), not the displacement over the whole span: with a missed "
        "frame the gaps differ, and the two are not the same.",
        "The forecast starts from the LAST position: p_last + velocity * h for each horizon h (seconds after the "
        "last observation), shape (H, 2).",
    ],
    success="Every object now has a velocity estimate that one noisy frame cannot swing, and boxes 0.5, 1 and 2 s "
            "ahead - what the safety controller checks the ego's path against.",
    reference=_reference_forecast,
)
def _check_forecast(fn):
    horizons = np.array([0.5, 1.0, 2.0])
    cases = [(2, 8, (), 5, "8 observations at 2 Hz, window 5"),
             (3, 9, (5, 7), 5, "9 observations with two missed frames (gaps of 1 s), window 5"),
             (4, 3, (), 5, "3 observations, fewer than the window"),
             (5, 7, (3,), 3, "7 observations with a missed frame, window 3"),
             (6, 2, (), 5, "2 observations")]
    for seed, n, missed, window, name in cases:
        t, p = _history(seed, n, missed)
        want_v, want_f = _reference_forecast(t, p, horizons, window)
        what = f"forecast(times_s, positions, horizons_s=(0.5, 1, 2), window={window}) on {name}"
        got_v, got_f = _pair(call(fn, t, p, horizons, window, what=what), what)
        variants = {k: _forecast_with(t, p, horizons, window, k)
                    for k in ("last", "all", "span", "window_plus_one", "window_minus_one", "fixed_dt")}
        v_diagnoses = [
            Diagnosis("your velocity comes from the last two observations only; this moving average (the paper's, with "
                      "our window) averages the finite-difference velocities over the last `window` observations.",
                      variant=variants["last"][0]),
            Diagnosis("you average over the whole history; only the last `window` observations count (an object "
                      "that turned 3 s ago no longer moves the way it did).", variant=variants["all"][0]),
            Diagnosis("you take the displacement over the window's time span; the moving average is the plain MEAN "
                      "of the per-step velocities (they differ when a frame was missed and the gaps are unequal).",
                      variant=variants["span"][0]),
            Diagnosis("off by one: `window` observations give window - 1 velocities; you used window + 1 observations.",
                      variant=variants["window_plus_one"][0]),
            Diagnosis("off by one: the window is the last `window` OBSERVATIONS (times_s[-window:]), which give "
                      "window - 1 velocities; you used window - 1 observations.",
                      variant=variants["window_minus_one"][0]),
            Diagnosis("you divide every step by 0.5 s: a missed frame leaves a gap of 1 s, so each difference "
                      "divides by its own gap, np.diff(t) [s].", variant=variants["fixed_dt"][0]),
        ]
        expect_array(got_v, want_v, what + "[0], the velocity [m/s]", atol=1e-6, dtype="f", axes=("component",),
                     diagnoses=v_diagnoses)
        f_diagnoses = [
            Diagnosis("your forecasts start from the first observation; start from the last one (the object's "
                      "position now).", variant=p[0] + want_v * horizons[:, None]),
            Diagnosis("the horizons are seconds AFTER the last observation: position = p_last + velocity * h (not "
                      "h - t_last).", variant=p[-1] + want_v * (horizons - t[-1])[:, None]),
            Diagnosis("the forecast is (H, 2): one position per horizon; yours seems transposed.",
                      variant=want_f.T),
        ]
        expect_array(got_f, want_f, what + "[1], the forecast positions [m]", atol=1e-6, dtype="f",
                     axes=("horizon", "column"), diagnoses=f_diagnoses)
