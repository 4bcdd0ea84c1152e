"""The sampled-data controller of a closed-loop scenario, in Python: the reference the C engine's
controller (``templates/engine.c.j2``, ``#if SG_CONTROL``) is tested against bit for bit, and the
filter design the docs and the linear analysis use.

At every sample j (time t_j = j / rate_hz; with rk4 the start of every ``steps_per_sample``-th
step) :meth:`Controller.sample` takes the true measurement y = (e, omega_body) of
:func:`sloshgen.dynamics.functions.measurement` and returns the interval's held values (applied
command, actuator output at t_j, t_j), which the engines write into theta
(:data:`sloshgen.dynamics.theta.HELD`); between samples the actuator's output is
:func:`sloshgen.dynamics.functions.actuator_output`. Every operation below is the C code's, in the
same order, so both give the same bits (IEEE doubles, the same libm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sloshgen.dynamics.theta import HELD

MASK = (1 << 64) - 1
TWO_PI = 6.283185307179586
#: 2^-53: a 53-bit integer to a double in [0, 1)
ULP53 = 1.1102230246251565e-16


def splitmix64(x: int) -> int:
    """Steele, Lea & Flood's SplitMix64 finaliser of ``x + golden gamma`` (mod 2^64)."""
    z = (x + 0x9E3779B97F4A7C15) & MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def gauss(seed: float, j: int, axis: int) -> float:
    """The standard normal draw of sample ``j``, axis ``axis`` (counter-based: no state, so every
    engine, chunk and thread draws the same): Box-Muller on two SplitMix64 outputs."""
    key = splitmix64(int(seed))
    n = 2 * (3 * j + axis)
    u1 = ((splitmix64((key + n) & MASK) >> 11) + 1) * ULP53  # (0, 1]: log(u1) is finite
    u2 = (splitmix64((key + n + 1) & MASK) >> 11) * ULP53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * u2)


def biquad(kind: str, hz: float, zeta: float, depth: float, period: float) -> tuple[float, ...]:
    """(b0, b1, b2, a1, a2) of a rate filter discretised by Tustin's rule prewarped at its
    frequency w = 2 pi hz: s = K (z - 1) / (z + 1), K = w / tan(w T / 2), so the discrete filter's
    response at w is the analog one's. lowpass: w / (s + w); notch:
    (s^2 + 2 depth zeta w s + w^2) / (s^2 + 2 zeta w s + w^2)."""
    w = TWO_PI * hz
    K = w / math.tan(w * period / 2)
    if kind == "lowpass":
        d = K + w
        return (w / d, w / d, 0.0, (w - K) / d, 0.0)
    K2 = K * K
    w2 = w * w
    n1 = 2 * depth * zeta * w * K
    d1 = 2 * zeta * w * K
    a0 = K2 + d1 + w2
    return ((K2 + n1 + w2) / a0, 2 * (w2 - K2) / a0, (K2 - n1 + w2) / a0, 2 * (w2 - K2) / a0,
            (K2 - d1 + w2) / a0)


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)  # C's fmin(fmax(x, lo), hi) on finite x


@dataclass
class Controller:
    """The controller of one run: its numbers read from theta by name, as the C engine reads them
    by offset, and its memory (:meth:`memory` is the C engine's ``mem`` array, in its order)."""

    names: tuple[str, ...]
    theta: np.ndarray
    kinds: tuple[str, ...]  # the filters' kinds, in order (the shape's)
    delay: int
    lag: bool
    nz: int = 0  # a state-feedback law's coordinates (0: the PID law)

    def __post_init__(self):
        self.index = {n: k for k, n in enumerate(self.names)}
        nf = len(self.kinds)
        self.integ = [0.0] * 3
        self.filt = [[[0.0, 0.0] for _ in range(3)] for _ in range(nf)]
        self.last = [0.0] * 3
        self.pending = [0.0] * 3
        self.held = [0.0] * 7

    @classmethod
    def of(cls, sc, names, theta) -> Controller:
        c = sc.control
        return cls(tuple(names), np.asarray(theta, dtype=float), tuple(f.kind for f in c.filters), c.delay, c.lag,
                   len(c.states) if c.law == "state_feedback" else 0)

    def get(self, name: str) -> float:
        return float(self.theta[self.index["control." + name]])

    def vec(self, name: str) -> list[float]:
        return [self.get(f"{name}[{i}]") for i in range(3)]

    def memory(self) -> np.ndarray:
        """integral (3), filter states (filters x 3 axes x 2), last command (3), pending (3),
        held (7): the C engine's layout."""
        flat = [s for f in self.filt for ax in f for s in ax]
        return np.array(self.integ + flat + self.last + self.pending + self.held)

    def sample(self, j: int, t: float, y) -> list[float]:
        """Sample ``j`` at time ``t`` with the true measurement ``y``: the held values of the
        interval it starts (:data:`sloshgen.dynamics.theta.HELD`)."""
        period = 1.0 / self.get("rate_hz")
        kp, ki, kd = self.vec("kp"), self.vec("ki"), self.vec("kd")
        ilim, umax, rmax = self.vec("integral_limit"), self.vec("actuator.max"), self.vec("actuator.rate_max")
        bias, noise = self.vec("sensor.rate_bias"), self.vec("sensor.rate_noise")
        seed = self.get("sensor.seed")
        e = [float(y[i]) for i in range(3)]
        wf = [float(y[3 + i]) + bias[i] + noise[i] * gauss(seed, j, i) for i in range(3)]
        for k, kind in enumerate(self.kinds):
            b0, b1, b2, a1, a2 = biquad(kind, self.get(f"filter[{k}].hz"), self.get(f"filter[{k}].zeta"),
                                        self.get(f"filter[{k}].depth"), period)
            for i in range(3):
                s = self.filt[k][i]
                x = wf[i]
                yv = b0 * x + s[0]
                s[0] = b1 * x - a1 * yv + s[1]
                s[1] = b2 * x - a2 * yv
                wf[i] = yv
        u = [0.0] * 3
        start = self.get("start_s")
        for i in range(3):
            if t < start:  # not yet acting: no command, the integral at rest
                v = 0.0
            elif not self.nz:
                self.integ[i] = _clamp(self.integ[i] + period * e[i], -ilim[i], ilim[i])
                v = -(kp[i] * e[i] + ki[i] * self.integ[i] + kd[i] * wf[i])
            else:  # the measured state: e, the filtered rates, the tanks' coordinates
                acc = 0.0
                for k in range(self.nz):
                    z = e[k] if k < 3 else wf[k - 3] if k < 6 else float(y[k])
                    acc += self.get(f"gain[{i}][{k}]") * (z - self.get(f"reference[{k}]"))
                v = -acc
            v = _clamp(v, -umax[i], umax[i])
            step = rmax[i] * period
            v = self.last[i] + _clamp(v - self.last[i], -step, step)
            self.last[i] = v
            u[i] = v
        h = self.held
        if self.lag:  # the actuator's output now, from the interval that ends here
            tau = self.get("actuator.tau")
            out = [h[i] + (h[3 + i] - h[i]) * math.exp(-(t - h[6]) / tau) for i in range(3)]
        else:
            out = [h[i] for i in range(3)]
        applied: list[float] = list(self.pending) if self.delay else u
        self.pending = u
        self.held = applied + out + [t]
        return list(self.held)


def held_theta(names, theta: np.ndarray, held) -> np.ndarray:
    """``theta`` (one, or rows) with the controller's held values ``held`` (7, or rows (n, 7)) written in."""
    idx = [list(names).index(f"control.held.{n}") for n in HELD]
    held = np.asarray(held, dtype=float)
    theta = np.asarray(theta, dtype=float)
    out = np.array(np.broadcast_to(theta, held.shape[:-1] + (theta.shape[-1],)), dtype=float)
    out[..., idx] = held
    return out


def sample_times(a: float, e: float, period: float) -> list[tuple[int, float]]:
    """The samples (index, time) in the output interval [a, e) of an adaptive integration: j T
    within 1e-9 T of a is taken at a, within 1e-9 T of e belongs to the next interval (the C
    engine's rule)."""
    tol = 1e-9 * period
    j = math.ceil(a / period - 1e-9)
    out: list[tuple[int, float]] = []
    while True:
        ts = j * period
        if abs(ts - a) <= tol:
            ts = a
        if ts >= e - tol:
            return out
        out.append((j, ts))
        j += 1
