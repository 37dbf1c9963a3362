"""Tracking and forecasting decoded objects (paper Section 3.3; docs/DESIGN.md section 6).

Each frame the ego-frame detections are moved to the world frame with the ego pose
(`world.geometry.ego_to_world`), then associated greedily to existing tracks: all
(track, detection) pairs closer than the gate (2 m, measured from the track's position
predicted to this frame) are taken in order of increasing distance, each track and each
detection at most once. Unmatched detections start tracks; a track missing more than
`max_missed` frames is dropped.

A track's velocity is the moving average of the finite-difference velocities over its
last `window` observations (equal weights, so with equal frame gaps it is the mean
displacement per second). A track seen once has no history yet and uses the decoded
speed along the decoded heading. Forecasts propagate that velocity: constant velocity,
heading and extents (the reference blends speed into the heading channel by mistake).

No torch here: numbers in, numbers out.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from interfuser_lite.driving.decode import Detections
from interfuser_lite.world.geometry import ego_to_world, world_to_ego, wrap_angle

GATE_M = 2.0                   # [m] association gate
WINDOW = 5                     # observations in the moving average of velocity (the paper gives no window)
MAX_MISSED = 3                 # frames a track survives without a detection
HORIZONS_S = (0.5, 1.0, 2.0)   # [s] forecast horizons (t0, t1, t2 of the mind map)


@dataclass
class Track:
    """One tracked object; positions in the world frame [m], times [s]."""

    track_id: int
    times: list[float]
    positions: list[np.ndarray]        # each (2,) world
    yaw_rad: float                     # world frame, last observation
    length: float                      # [m] full safety extents, last observation
    width: float
    kind: int
    measured_speed: float              # [m/s] decoded speed channel, last observation
    missed: int = 0
    window: int = WINDOW
    _velocity: np.ndarray | None = None  # cache, cleared by each new observation

    def velocity(self) -> np.ndarray:
        """(2,) [m/s] world: mean of the finite-difference velocities over the last `window`
        observations (the decoded speed along the heading while there is only one)."""
        if self._velocity is None:
            self._velocity = self._moving_average()
        return self._velocity

    def _moving_average(self) -> np.ndarray:
        window = self.window
        if len(self.times) < 2:
            return self.measured_speed * np.array([np.cos(self.yaw_rad), np.sin(self.yaw_rad)])
        t = np.asarray(self.times[-window:])
        p = np.asarray(self.positions[-window:])
        dt = np.diff(t)
        ok = dt > 1e-9
        if not ok.any():
            return np.zeros(2)
        v = np.diff(p, axis=0)[ok] / dt[ok, None]  # (K-1, 2)
        return v.mean(axis=0)

    def predict(self, t_s: float) -> np.ndarray:
        """(2,) [m] world: constant-velocity position at time t_s."""
        return self.positions[-1] + self.velocity() * (t_s - self.times[-1])


@dataclass
class Forecast:
    """Boxes of every live track at each horizon.

    boxes[h]: (N, 5) [x, y, yaw, length, width] at time t + horizons[h], in the frame
    they were requested in (world, or the ego frame of `Tracker.forecast(..., ego pose)`).
    """

    horizons_s: tuple[float, ...]
    now: np.ndarray                     # (N, 5) at the current time
    boxes: list[np.ndarray]             # one (N, 5) per horizon
    track_ids: np.ndarray               # (N,)
    velocities: np.ndarray              # (N, 2) [m/s] in the same frame
    kinds: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def at(self, horizon_s: float) -> np.ndarray:
        """(N, 5) boxes at the given horizon (one of horizons_s)."""
        for h, b in zip(self.horizons_s, self.boxes):
            if abs(h - horizon_s) < 1e-9:
                return b
        raise ValueError(f"horizon {horizon_s} s was not forecast; available: {self.horizons_s}")


def associate(predicted_xy: np.ndarray, detected_xy: np.ndarray, gate_m: float = GATE_M) -> np.ndarray:
    """Greedy nearest-neighbour association (the module docstring's rule).

    predicted_xy: (T, 2) [m] the tracks' positions predicted to this frame; detected_xy: (N, 2) [m]
    this frame's detections, same frame. All pairs no farther apart than gate_m are taken in order
    of increasing distance (ties in raster order of the (T, N) table), each track and each
    detection at most once. Returns (K, 2) int64 [track, detection] pairs in the order taken.
    """
    T, N = len(predicted_xy), len(detected_xy)
    pairs: list[tuple[int, int]] = []
    if T and N:
        dist = np.linalg.norm(np.asarray(predicted_xy)[:, None, :] - np.asarray(detected_xy)[None, :, :], axis=-1)
        used_trk, used_det = np.zeros(T, dtype=bool), np.zeros(N, dtype=bool)
        for flat in np.argsort(dist, axis=None, kind="stable"):
            ti, di = divmod(int(flat), N)
            if dist[ti, di] > gate_m:
                break
            if used_trk[ti] or used_det[di]:
                continue
            used_trk[ti] = used_det[di] = True
            pairs.append((ti, di))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


class Tracker:
    """Greedy nearest-neighbour tracker with moving-average constant-velocity forecasts."""

    def __init__(self, gate_m: float = GATE_M, window: int = WINDOW, max_missed: int = MAX_MISSED):
        if gate_m <= 0 or window < 2 or max_missed < 0:
            raise ValueError(f"need gate_m > 0, window >= 2, max_missed >= 0; got {gate_m}, {window}, {max_missed}")
        self.gate_m, self.window, self.max_missed = gate_m, window, max_missed
        self.reset()

    def reset(self) -> None:
        self.tracks: list[Track] = []
        self.t_s: float | None = None
        self._next_id = 0

    def update(self, detections: Detections, ego_xy: np.ndarray, ego_yaw: float, t_s: float) -> list[Track]:
        """Add one frame of ego-frame detections taken at time t_s with the ego pose.

        ego_xy: (2,) [m] world; ego_yaw [rad] world. Returns the live tracks.
        """
        if self.t_s is not None and t_s < self.t_s:
            raise ValueError(f"time went backwards ({t_s} s after {self.t_s} s); call reset() for a new route")
        self.t_s = t_s
        n = len(detections)
        pos_w = ego_to_world(detections.xy, ego_xy, ego_yaw) if n else np.zeros((0, 2))
        yaw_w = wrap_angle(detections.heading + ego_yaw) if n else np.zeros(0)

        matched_det = np.zeros(n, dtype=bool)
        matched_trk = np.zeros(len(self.tracks), dtype=bool)
        if n and self.tracks:
            pred = np.stack([trk.predict(t_s) for trk in self.tracks])  # (T, 2)
            for ti, di in associate(pred, pos_w, self.gate_m):
                matched_trk[ti] = matched_det[di] = True
                trk = self.tracks[ti]
                trk.times.append(t_s)
                trk.positions.append(pos_w[di])
                del trk.times[: -self.window], trk.positions[: -self.window]
                self._observe(trk, detections, di, yaw_w[di])
                trk._velocity = None
                trk.missed = 0

        for ti, trk in enumerate(self.tracks):
            if not matched_trk[ti]:
                trk.missed += 1
        self.tracks = [trk for trk in self.tracks if trk.missed <= self.max_missed]
        for di in np.nonzero(~matched_det)[0]:
            trk = Track(self._next_id, [t_s], [pos_w[di]], 0.0, 0.0, 0.0, 0, 0.0, window=self.window)
            self._observe(trk, detections, di, yaw_w[di])
            self.tracks.append(trk)
            self._next_id += 1
        return self.tracks

    @staticmethod
    def _observe(trk: Track, det: Detections, di: int, yaw_w: float) -> None:
        trk.yaw_rad = float(yaw_w)
        trk.length = float(2 * det.half_length[di])
        trk.width = float(2 * det.half_width[di])
        trk.kind = int(det.kind[di])
        trk.measured_speed = float(det.speed[di])

    def forecast(
        self,
        horizons_s: tuple[float, ...] = HORIZONS_S,
        ego_xy: np.ndarray | None = None,
        ego_yaw: float | None = None,
        include_missed: bool = True,
    ) -> Forecast:
        """Constant-velocity boxes of the live tracks at t + each horizon.

        With ego_xy/ego_yaw given, boxes and velocities are returned in that ego frame,
        else in the world frame. include_missed: also forecast tracks not seen this frame
        (an object briefly lost behind another is still there).
        """
        t = self.t_s if self.t_s is not None else 0.0
        tracks = [trk for trk in self.tracks if include_missed or trk.missed == 0]
        N = len(tracks)
        vel = np.stack([trk.velocity() for trk in tracks]) if N else np.zeros((0, 2))
        pos = np.stack([trk.predict(t) for trk in tracks]) if N else np.zeros((0, 2))
        yaw = np.array([trk.yaw_rad for trk in tracks], dtype=np.float64)
        ext = np.array([[trk.length, trk.width] for trk in tracks], dtype=np.float64).reshape(N, 2)
        to_ego = ego_xy is not None and ego_yaw is not None

        def boxes_at(h: float) -> np.ndarray:
            p = pos + vel * h
            y = yaw
            if to_ego and N:
                p = world_to_ego(p, ego_xy, ego_yaw)
                y = wrap_angle(yaw - ego_yaw)
            return np.concatenate([p, y[:, None], ext], axis=1) if N else np.zeros((0, 5))

        v_out = vel
        if to_ego and N:
            c, s = np.cos(ego_yaw), np.sin(ego_yaw)
            v_out = np.stack([c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1]], axis=-1)
        return Forecast(
            horizons_s=tuple(float(h) for h in horizons_s),
            now=boxes_at(0.0),
            boxes=[boxes_at(float(h)) for h in horizons_s],
            track_ids=np.array([trk.track_id for trk in tracks], dtype=np.int64),
            velocities=v_out,
            kinds=np.array([trk.kind for trk in tracks], dtype=np.int64),
        )
