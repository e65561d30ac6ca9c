"""IA-ACBF: intention detection (eqs. 14-17), quantification (18-19) and adaptation (20-21).

Everything here is per boundary and vectorised over the n boundaries.

`detect` evaluates the paper's events, and, for `SafetyConfig.intention_filter`
`lowpass-hysteresis` (ours), Event 2 with a release threshold above h_ref on inputs the
caller low-passes with `lowpass3` (`docs/safety.md`, "Intention detection under tremor").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple


class Events(NamedTuple):
    """The four events of the intention detection of one tick (eqs. 14-17).

    Attributes:
        e1: Proxy and follower synchronised, ||p_p - p_f|| <= p_ref, eq. (14).
        e2: Per boundary: proxy near boundary i, h~_i <= h_ref, eq. (15) (with hysteresis:
            or E2_i held last tick and h~_i <= h_release).
        e3: Operator input effective, ||u_no|| >= u_ref1, eq. (16) (with `u_effective`: and
            ||u_effective|| >= u_ref1).
        e4: Operator input constrained, rho <= u_ref2, eq. (17).
        rho: u_p . u_no / ||u_no||^2, the share of u_no that survives the filter
            (1 when u_no = 0).
    """

    e1: bool
    e2: tuple[bool, ...]
    e3: bool
    e4: bool
    rho: float

    @property
    def interaction(self) -> tuple[bool, ...]:
        """Transient intention per boundary: True = object interaction (all four events)."""
        common = self.e1 and self.e3 and self.e4
        return tuple(common and e2 for e2 in self.e2)


def detect(
    *,
    p_proxy: Sequence[float],
    p_follower: Sequence[float] | None,
    h_tilde: Sequence[float],
    u_nominal: Sequence[float],
    u_safe: Sequence[float],
    p_ref: float,
    h_ref: float,
    u_ref1: float,
    u_ref2: float,
    e2_held: Sequence[bool] | None = None,
    h_release: float = 0.0,
    u_effective: Sequence[float] | None = None,
    h_lowpass: Sequence[float] | None = None,
) -> Events:
    """Evaluate Events 1-4 (eqs. 14-17).

    With `e2_held`, Event 2 has hysteresis: it holds when h~_i <= h_ref, and stays held while
    h~_i <= h_release (a tremor that pulls the proxy out by less than h_release - h_ref does
    not end it), or, with `h_lowpass`, while h~_i low-passed is (it ends only when both are
    above: a tremor's excursions past h_release are filtered out, a departure is not).
    Without, it is eq. (15).

    With `u_effective`, Event 3 needs both ||u_nominal|| and ||u_effective|| >= u_ref1: for
    `lowpass-hysteresis`, u_nominal low-passed and u_effective this tick's, so that Event 3
    ends as soon as the operator's pull is satisfied (the proxy within u_ref1 / K_p of the
    reference), not a filter lag later.

    Args:
        p_proxy: (3,) proxy position [m].
        p_follower: (3,) follower tool point [m]; None: assumed synchronised.
        h_tilde: n adaptive barrier values [m].
        u_nominal: (3,) nominal input [N].
        u_safe: (3,) filtered input [N].
        p_ref: Event 1 threshold [m].
        h_ref: Event 2 threshold [m].
        u_ref1: Event 3 threshold [N].
        u_ref2: Event 4 threshold [-].
        e2_held: n values of Event 2 at the previous tick; None: no hysteresis.
        h_release: With `e2_held`: the threshold at which a held Event 2 ends [m], >= h_ref.
        u_effective: (3,) a second input Event 3 requires above u_ref1 [N]; None: none.
        h_lowpass: With `e2_held`: n values of h~ low-passed [m]; None: release on h~ alone.

    Returns:
        The events.
    """
    if p_follower is None:
        e1 = True
    else:
        gx, gy, gz = (a - b for a, b in zip(p_proxy, p_follower, strict=True))
        e1 = gx * gx + gy * gy + gz * gz <= p_ref * p_ref
    nx, ny, nz = u_nominal
    norm2 = nx * nx + ny * ny + nz * nz
    rho = (u_safe[0] * nx + u_safe[1] * ny + u_safe[2] * nz) / norm2 if norm2 > 0.0 else 1.0
    if e2_held is None:
        e2 = tuple(h <= h_ref for h in h_tilde)
    elif h_lowpass is None:
        pairs = zip(h_tilde, e2_held, strict=True)
        e2 = tuple(h <= h_ref or (held and h <= h_release) for h, held in pairs)
    else:
        triples = zip(h_tilde, e2_held, h_lowpass, strict=True)
        e2 = tuple(
            h <= h_ref or (held and (h <= h_release or low <= h_release))
            for h, held, low in triples
        )
    e3 = norm2 >= u_ref1 * u_ref1
    if u_effective is not None:
        ex, ey, ez = u_effective
        e3 = e3 and ex * ex + ey * ey + ez * ez >= u_ref1 * u_ref1
    return Events(
        e1=bool(e1),
        e2=e2,
        e3=e3,
        e4=rho <= u_ref2,
        rho=rho,
    )


def lowpass_gain(cutoff_hz: float, dt: float) -> float:
    """Gain g of the first-order low-pass filter y_k = y_{k-1} + g (x_k - y_{k-1}).

    g = 1 - exp(-2 pi f_c dt): the exact discretisation of 1 / (1 + s / (2 pi f_c)) for an
    input held over each tick. Its step response from 0 is 1 - exp(-2 pi f_c k dt) after k
    ticks; at f >> f_c it attenuates by about f_c / f (1 Hz: 9 Hz tremor by 19 dB).

    Args:
        cutoff_hz: Cut-off f_c [Hz], > 0.
        dt: Tick [s], > 0.
    """
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


def lowpass3(
    previous: Sequence[float], sample: Sequence[float], gain: float
) -> tuple[float, float, float]:
    """One tick of the first-order low-pass filter of `lowpass_gain` on a 3-vector.

    Args:
        previous: (3,) the filter's output at the previous tick.
        sample: (3,) this tick's input.
        gain: g of `lowpass_gain`.

    Returns:
        (3,) y_k = y_{k-1} + g (x_k - y_{k-1}).
    """
    return (
        previous[0] + gain * (sample[0] - previous[0]),
        previous[1] + gain * (sample[1] - previous[1]),
        previous[2] + gain * (sample[2] - previous[2]),
    )


class AdaptationParams(NamedTuple):
    """Per-boundary parameters of eqs. (18)-(21), n values each."""

    growth_rate: tuple[float, ...]  # r [1/s]
    decay_rate: tuple[float, ...]  # D [1/s]
    learning_gain: tuple[float, ...]  # k [m per tick]
    c1: tuple[float, ...]
    c2: tuple[float, ...]
    delta_h_min: tuple[float, ...]  # [m]
    delta_h_max: tuple[float, ...]  # [m]


class IntentionState:
    """Confidence and boundary adaptation of n boundaries.

    Two phases per boundary, growth (interaction) and decay (avoidance). On a phase switch
    the phase starts from the confidence reached, c0 <- c_t, with its time t <- 0; within a
    phase t grows by dt every tick (the paper's pseudo-code resets t on every decay tick,
    which would freeze the decay; this follows the text). Initially: decay
    phase, c = c0 = 0, t = 0, Delta h = 0 (the Algorithm's Initialize line).

    Args:
        n: Number of boundaries.
    """

    def __init__(self, n: int) -> None:
        self.growing = [False] * n
        self.c0 = [0.0] * n
        self.t = [0.0] * n
        self.confidence = [0.0] * n
        self.delta_h = [0.0] * n

    def update(
        self,
        interaction: Sequence[bool],
        params: AdaptationParams,
        dt: float,
        *,
        adapt: bool = True,
        room: Sequence[float] | None = None,
    ) -> None:
        """Advance one tick.

        Args:
            interaction: n transient intentions, True = object interaction.
            params: Per-boundary parameters.
            dt: Tick [s].
            adapt: Update Delta h (eqs. 20-21); False keeps it (the fixed-boundary methods
                still report their confidence).
            room: Per boundary, how far it may grow back this tick (`recovery: safe`) [m]:
                Delta h decreases by min(k, room); None: by k (the paper's eq. 20).
        """
        growing, c0, t, conf, delta_h = self.growing, self.c0, self.t, self.confidence, self.delta_h
        r, d, k, c1, c2, low, high = params
        exp = math.exp
        for i, now in enumerate(interaction):
            if now != growing[i]:  # phase switch
                growing[i], c0[i], t[i] = now, conf[i], 0.0
            ti = t[i] = t[i] + dt
            if now:
                c = conf[i] = (1.0 - c0[i]) * (1.0 - exp(-r[i] * ti)) + c0[i]  # (18)
            else:
                c = conf[i] = c0[i] * exp(-d[i] * ti)  # (19)
            if adapt:
                if c >= c2[i]:  # (20)
                    value = delta_h[i] + k[i]
                elif c <= c1[i]:
                    step = k[i] if room is None or room[i] >= k[i] else room[i]
                    value = delta_h[i] - step
                else:
                    continue
                delta_h[i] = min(max(value, low[i]), high[i])  # (21)
