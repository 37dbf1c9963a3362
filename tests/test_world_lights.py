"""Traffic light phase timing (world/lights.py)."""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.lights import ALL_RED_S, GREEN_S, PHASE_S, YELLOW_S, LightSystem, approach_state
from interfuser_lite.world.scene import GREEN, RED, YELLOW
from interfuser_lite.world.town_builder import load_town


def test_phase_sequence_of_one_approach():
    n = 4
    assert approach_state(0.0, n, 0) == GREEN
    assert approach_state(GREEN_S - 0.01, n, 0) == GREEN
    assert approach_state(GREEN_S, n, 0) == YELLOW
    assert approach_state(GREEN_S + YELLOW_S - 0.01, n, 0) == YELLOW
    assert approach_state(GREEN_S + YELLOW_S, n, 0) == RED
    assert approach_state(PHASE_S, n, 1) == GREEN and approach_state(PHASE_S, n, 0) == RED
    assert approach_state(n * PHASE_S, n, 0) == GREEN          # the cycle repeats


def test_protected_phases_and_all_red_clearance():
    n = 3
    for t in np.arange(0.0, 3 * n * PHASE_S, 0.05):
        states = [approach_state(t, n, a, offset_s=7.0) for a in range(n)]
        assert sum(s != RED for s in states) <= 1          # never two approaches moving at once
    tau = GREEN_S + YELLOW_S + 0.5 * ALL_RED_S
    assert all(approach_state(tau, n, a) == RED for a in range(n))


def test_green_share_per_cycle():
    n = 4
    ts = np.arange(0.0, n * PHASE_S, 0.01)
    share = np.mean([approach_state(t, n, 2) == GREEN for t in ts])
    assert np.isclose(share, GREEN_S / (n * PHASE_S), atol=0.01)


def test_force_green_overrides_then_clears_with_yellow():
    town = load_town("town05")
    lights = LightSystem(town.junctions)
    jid = next(iter(lights.junctions))
    lights.force_green(jid, 1, 10.0, 20.0)
    assert lights.state(jid, 1, 15.0) == GREEN and lights.state(jid, 0, 15.0) == RED
    assert lights.state(jid, 1, 20.0 + 0.5 * YELLOW_S) == YELLOW
    n, off = lights.junctions[jid]
    t = 20.0 + YELLOW_S + ALL_RED_S + 1.0
    assert lights.state(jid, 1, t) == approach_state(t, n, 1, off)
