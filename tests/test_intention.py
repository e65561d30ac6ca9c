"""Intention detection (eqs. 14-17), quantification (18-19) and adaptation (20-21)."""

from __future__ import annotations

import itertools
import math

import pytest

from sandbox.safety.intention import AdaptationParams, IntentionState, detect

THRESHOLDS = dict(p_ref=0.02, h_ref=0.0025, u_ref1=0.5, u_ref2=0.4)


def events_for(e1: bool, e2: bool, e3: bool, e4: bool):
    """Inputs built to make each event true or false on purpose."""
    p_follower = (0.01, 0.0, 0.0) if e1 else (0.03, 0.0, 0.0)
    h = 0.001 if e2 else 0.004
    u_no = (2.0, 0.0, 0.0) if e3 else (0.3, 0.0, 0.0)
    u_safe = (u_no[0] * (0.2 if e4 else 0.9), 0.0, 0.0)
    return detect(
        p_proxy=(0.0, 0.0, 0.0),
        p_follower=p_follower,
        h_tilde=(h,),
        u_nominal=u_no,
        u_safe=u_safe,
        **THRESHOLDS,
    )


@pytest.mark.parametrize("e1,e2,e3,e4", list(itertools.product([False, True], repeat=4)))
def test_events_truth_table(e1, e2, e3, e4):
    events = events_for(e1, e2, e3, e4)
    assert (events.e1, events.e2[0], events.e3, events.e4) == (e1, e2, e3, e4)
    assert events.interaction == ((e1 and e2 and e3 and e4),)


def test_event_thresholds_are_inclusive_and_per_boundary():
    events = detect(
        p_proxy=(0.0, 0.0, 0.0),
        p_follower=(0.02, 0.0, 0.0),
        h_tilde=(0.0025, 0.0026, -0.01),
        u_nominal=(0.5, 0.0, 0.0),
        u_safe=(0.2, 0.0, 0.0),
        **THRESHOLDS,
    )
    assert events.e1 and events.e3 and events.e4
    assert events.e2 == (True, False, True)
    assert events.interaction == (True, False, True)
    assert events.rho == pytest.approx(0.4)


def test_rho_is_the_share_of_u_no_that_survives():
    events = detect(
        p_proxy=(0, 0, 0),
        p_follower=None,
        h_tilde=(),
        u_nominal=(3.0, 4.0, 0.0),
        u_safe=(3.0, 0.0, 0.0),
        **THRESHOLDS,
    )
    assert events.rho == pytest.approx(9.0 / 25.0)
    assert events.e1  # no follower: assumed synchronised
    still = detect(
        p_proxy=(0, 0, 0),
        p_follower=None,
        h_tilde=(),
        u_nominal=(0.0, 0.0, 0.0),
        u_safe=(0.0, 0.0, 0.0),
        **THRESHOLDS,
    )
    assert still.rho == 1.0 and not still.e4 and not still.e3


def params(n=1, r=5.0, d=2.0, k=1e-4, c1=0.1, c2=0.95, low=0.0, high=0.05):
    return AdaptationParams(*((v,) * n for v in (r, d, k, c1, c2, low, high)))


def test_confidence_follows_eqs_18_and_19_through_phase_switches():
    dt, r, d = 0.002, 5.0, 2.0
    p = params(r=r, d=d)
    state = IntentionState(1)
    schedule = [True] * 150 + [False] * 100 + [True] * 200 + [False] * 300
    c_prev, c0, t, phase = 0.0, 0.0, 0.0, False
    for now in schedule:
        if now != phase:
            c0, t, phase = c_prev, 0.0, now
        t += dt
        expected = (1 - c0) * (1 - math.exp(-r * t)) + c0 if now else c0 * math.exp(-d * t)
        state.update((now,), p, dt, adapt=False)
        c = state.confidence[0]
        assert c == pytest.approx(expected, rel=1e-12, abs=1e-15)
        # continuous at a switch: one tick changes c by at most rate * dt
        assert abs(c - c_prev) <= max(r, d) * dt + 1e-12
        c_prev = c
    assert 0.0 < state.confidence[0] < 1.0


def test_decay_time_is_not_reset_every_tick():
    """t grows within the decay phase (the paper's pseudo-code would freeze it)."""
    state = IntentionState(1)
    p = params()
    for _ in range(1000):
        state.update((True,), p, 0.002, adapt=False)
    high = state.confidence[0]
    for _ in range(500):
        state.update((False,), p, 0.002, adapt=False)
    assert state.confidence[0] == pytest.approx(high * math.exp(-2.0 * 1.0), rel=1e-9)


def test_delta_h_steps_by_k_and_saturates():
    k, high = 1e-3, 0.0105
    p = params(k=k, high=high)
    state = IntentionState(1)
    history = []
    for _ in range(2000):
        state.update((True,), p, 0.002)
        history.append(state.delta_h[0])
    steps = [b - a for a, b in zip(history, history[1:], strict=False)]
    assert set(round(s / k, 9) for s in steps) <= {0.0, 1.0, 0.5}  # +k, then clipped
    assert max(history) == pytest.approx(high)
    assert history.index(k) == next(i for i, _ in enumerate(history) if state_conf_reached(i, p))
    for _ in range(3000):
        state.update((False,), p, 0.002)
    assert state.delta_h[0] == 0.0  # back to the lower saturation, never below


def state_conf_reached(i, p, dt=0.002):
    """Whether the growth phase has reached c2 at tick i (0-based)."""
    t = (i + 1) * dt
    return 1 - math.exp(-p.growth_rate[0] * t) >= p.c2[0]


def test_between_thresholds_delta_h_holds():
    p = params(c1=0.1, c2=0.95, k=1e-3)
    state = IntentionState(1)
    while state.confidence[0] < 0.5:
        state.update((True,), p, 0.002)
    assert state.delta_h[0] == 0.0
    state.delta_h[0] = 0.004
    state.update((True,), p, 0.002)
    assert state.delta_h[0] == 0.004
