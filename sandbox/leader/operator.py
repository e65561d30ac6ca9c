"""What a human hand adds to a leader's reference: tremor, latency and speed (`leader.operator`).

`HumanOperator` wraps any leader and is applied before the safety layer, so the filter sees
the reference a real operator would give it:

- **Tremor**: band-limited physiological tremor, independent on each axis, `tremor_mm` RMS
  per axis around `tremor_hz` (8-12 Hz is typical). Each axis is white Gaussian noise
  through a two-pole resonator at the tick rate: x_k = a1 x_{k-1} + a2 x_{k-2} + w_k, with
  poles at r exp(+-i 2 pi f0 dt), r = exp(-pi B dt), B = `TREMOR_BANDWIDTH_HZ` (the -3 dB
  width of the band). The noise's standard deviation is set from the process's stationary
  variance (closed form below), so the RMS is `tremor_mm` exactly in expectation; the
  resonator starts from its stationary distribution (a burn-in of `BURN_IN_S`).
- **Latency**: the whole sample (position, gripper, staleness) arrives `latency_s` late:
  tick k gets the sample the leader gave at tick k - round(latency_s / dt); before that the
  first sample is held.
- **Speed** (scripted leaders): the waypoint and gripper times are divided by
  `speed_scale`, applied where the scripted leader is built (`Session`); the run's
  `duration_s` stays the scene's.

Seeded (`seed`): a run is reproducible. With every key at its default nothing is wrapped, so
a run is bitwise the run without `leader.operator`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from sandbox.errors import ConfigError
from sandbox.leader.base import Leader, LeaderSample

if TYPE_CHECKING:
    from sandbox.scene import OperatorSpec

TREMOR_BANDWIDTH_HZ = 4.0  # -3 dB width of the tremor band: 9 Hz tremor spans ~7-11 Hz [Hz]
BURN_IN_S = 2.0  # the resonator runs this long before the first sample: stationary [s]


def resonator(f0: float, bandwidth: float, dt: float) -> tuple[float, float]:
    """(a1, a2) of the two-pole resonator x_k = a1 x_{k-1} + a2 x_{k-2} + w_k.

    Args:
        f0: Centre frequency [Hz].
        bandwidth: -3 dB width [Hz].
        dt: Sample period [s].
    """
    r = math.exp(-math.pi * bandwidth * dt)
    return 2.0 * r * math.cos(2.0 * math.pi * f0 * dt), -r * r


def stationary_variance(a1: float, a2: float) -> float:
    """Var(x) / Var(w) of the stationary AR(2) process x_k = a1 x_{k-1} + a2 x_{k-2} + w_k
    (Yule-Walker): (1 - a2) / ((1 + a2) ((1 - a2)^2 - a1^2))."""
    return (1.0 - a2) / ((1.0 + a2) * ((1.0 - a2) ** 2 - a1 * a1))


class Tremor:
    """Band-limited tremor on `axes` axes, one sample per tick (module docstring).

    Args:
        rms_m: RMS per axis [m].
        f0: Centre frequency [Hz].
        dt: Tick [s].
        seed: Random stream.
        axes: Which of x, y, z shake (a planar robot: x and y).

    Raises:
        ConfigError: A negative RMS, or a centre frequency not in (0, Nyquist).
    """

    def __init__(
        self,
        rms_m: float,
        f0: float,
        dt: float,
        *,
        seed: int,
        axes: Sequence[bool] = (True, True, True),
    ) -> None:
        if not (math.isfinite(rms_m) and rms_m >= 0.0):
            raise ConfigError(f"tremor RMS must be >= 0 m, got {rms_m}")
        if not 0.0 < f0 < 0.5 / dt:
            raise ConfigError(
                f"tremor_hz must be in (0, {0.5 / dt:g}) Hz (the tick's Nyquist rate), got {f0}"
            )
        self.a1, self.a2 = resonator(f0, TREMOR_BANDWIDTH_HZ, dt)
        self.sigma = rms_m / math.sqrt(stationary_variance(self.a1, self.a2))
        self.mask = np.array([1.0 if a else 0.0 for a in axes])
        self._rng = np.random.default_rng(seed)
        self._x1 = self._x2 = np.zeros(3)
        for _ in range(int(round(BURN_IN_S / dt))):
            self.next()

    def next(self) -> np.ndarray:
        """The next tick's offset, (3,) [m]."""
        x = self.a1 * self._x1 + self.a2 * self._x2 + self.sigma * self._rng.standard_normal(3)
        self._x2, self._x1 = self._x1, x
        return x * self.mask


class HumanOperator:
    """A leader seen through a human hand: tremor added, samples delayed.

    Sampled once per tick by the loop (tick k at t = k dt); delegates the leader's optional
    capabilities (`send_force`, `faults`, `close`).

    Args:
        leader: The leader.
        model: The hand (`leader.operator` of the scene).
        dt: Tick [s].
        planar: No tremor on z (the point2d robot).
    """

    def __init__(
        self, leader: Leader, model: OperatorSpec, dt: float, *, planar: bool = False
    ) -> None:
        if not (math.isfinite(model.latency_s) and model.latency_s >= 0.0):
            raise ConfigError(f"latency_s must be >= 0 s, got {model.latency_s}")
        self.leader, self.model, self.dt = leader, model, dt
        self._tremor = (
            Tremor(
                model.tremor_mm * 1e-3,
                model.tremor_hz,
                dt,
                seed=model.seed,
                axes=(True, True, not planar),
            )
            if model.tremor_mm > 0.0
            else None
        )
        self._delay = int(round(model.latency_s / dt))
        self._queue: deque[LeaderSample] = deque()
        self._last: tuple[float, LeaderSample] | None = None

    def sample(self, t: float) -> LeaderSample:
        if self._last is not None and self._last[0] == t:
            return self._last[1]
        sample = self.leader.sample(t)
        if self._delay:
            self._queue.append(sample)
            sample = self._queue[0] if len(self._queue) <= self._delay else self._queue.popleft()
        if self._tremor is not None:
            offset = self._tremor.next()
            sample = LeaderSample(
                np.asarray(sample.position, dtype=float) + offset,
                sample.gripper_closed,
                sample.stale,
                sample.t,
                sample.yaw,
            )
        self._last = (t, sample)
        return sample

    def send_force(self, force: tuple[float, float, float]) -> None:
        send = getattr(self.leader, "send_force", None)
        if send is not None:
            send(force)

    def faults(self) -> dict[str, int]:
        faults = getattr(self.leader, "faults", None)
        return dict(faults()) if faults is not None else {}

    def close(self) -> None:
        close = getattr(self.leader, "close", None)
        if close is not None:
            close()
