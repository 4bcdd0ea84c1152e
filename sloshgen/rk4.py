"""The one classical Runge-Kutta step of sloshgen: simulation (``--integrator rk4``), the optimal
control transcription (multiple shooting substeps, rigid-body programmes) and the generated C
driver (``templates/rk4_driver.c.j2``, whose loop is this step written in C with the same
operation order, so both give bit-identical trajectories: tested).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

X = TypeVar("X")


def rk4_step(f: Callable, t, x: X, h, t_end=None) -> X:
    """One RK4 step of dx/dt = f(t, x) from (t, x) with step h (CasADi expressions or numpy).
    ``t_end``: the time the step ends at, t + h unless given; a grid whose times come from the step
    index gives the next step's start (t + h up to its rounding), so that a function of time alone
    evaluated at a step's end is the one at the next step's start, the same bits (the C engine
    computes it once)."""
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h if t_end is None else t_end, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def grid_step(k: int, j: int, per: int, h: float) -> tuple[float, float]:
    """Start and end of step ``j`` of output interval ``k`` on a grid of ``per`` RK4 steps of ``h``
    per output, from the step index as the C engine computes them (not by accumulation): each
    step ends where the next starts, the last where the next output interval's first does."""
    t0 = k * (per * h)
    return t0 + j * h, (t0 + (j + 1) * h if j + 1 < per else (k + 1) * (per * h))
