"""Phased traffic lights: each approach of a junction gets its own green in turn.

One phase per approach (protected: only that approach moves), so turning traffic never
meets oncoming traffic on a green. A phase is green, then yellow, then an all-red
clearance; the cycle of a junction with n approaches lasts n * PHASE_S:

    approach k is GREEN  for (t + offset) mod cycle in [k P, k P + GREEN_S)
                  YELLOW for the next YELLOW_S, RED otherwise.

Scenarios may force a junction's phase for a while (`LightSystem.force_green`), as
CARLA's leaderboard scenarios do to set up a red-light runner.
"""
from __future__ import annotations

from interfuser_lite.world.scene import GREEN, RED, YELLOW

GREEN_S = 6.0     # [s]
YELLOW_S = 2.5    # [s]
ALL_RED_S = 1.5   # [s] clearance after yellow
PHASE_S = GREEN_S + YELLOW_S + ALL_RED_S


def approach_state(t_s: float, n_approaches: int, approach: int, offset_s: float = 0.0) -> str:
    """The state of approach `approach` (0..n-1) of a junction at time t_s [s]."""
    tau = (t_s + offset_s) % (n_approaches * PHASE_S) - approach * PHASE_S
    if 0.0 <= tau < GREEN_S:
        return GREEN
    if GREEN_S <= tau < GREEN_S + YELLOW_S:
        return YELLOW
    return RED


class LightSystem:
    """States of every light-controlled approach of a town, with scenario overrides."""

    def __init__(self, junctions: list) -> None:
        # junction id -> (n approaches, offset); only light-controlled junctions
        self.junctions = {j.junction_id: (len(j.approaches), j.light_offset_s) for j in junctions
                          if j.control == "lights"}
        self._forced: dict[int, tuple[int, float, float]] = {}   # jid -> (approach, t_from, t_until)
        self._memo_t: float | None = None       # states are asked many times per step: memoise
        self._memo: dict[tuple[int, int], str] = {}

    def force_green(self, junction_id: int, approach: int, t_from: float, t_until: float) -> None:
        """From t_from to t_until [s] the approach shows green and every other approach red."""
        self._forced[junction_id] = (approach, t_from, t_until)
        self._memo_t = None

    def state(self, junction_id: int, approach: int, t_s: float) -> str:
        """State of one approach at t_s [s]. Raises KeyError for a junction without lights."""
        if t_s != self._memo_t:
            self._memo_t, self._memo = t_s, {}
        key = (junction_id, approach)
        state = self._memo.get(key)
        if state is None:
            state = self._memo[key] = self._state(junction_id, approach, t_s)
        return state

    def _state(self, junction_id: int, approach: int, t_s: float) -> str:
        n, offset = self.junctions[junction_id]
        forced = self._forced.get(junction_id)
        if forced is not None and forced[1] <= t_s < forced[2] + YELLOW_S + ALL_RED_S:
            fa, _t0, t1 = forced
            if t_s < t1:
                return GREEN if approach == fa else RED
            if approach == fa:
                return YELLOW if t_s < t1 + YELLOW_S else RED
            return RED
        return approach_state(t_s, n, approach, offset)
