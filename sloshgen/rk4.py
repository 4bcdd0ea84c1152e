"""The one classical Runge-Kutta step of sloshgen: simulation (``--integrator rk4``), the optimal
control transcription (multiple shooting substeps, rigid-body programmes) and the generated C
driver (``templates/rk4_driver.c.j2``, whose loop is this step written in C with the same
operation order, so both give bit-identical trajectories: tested).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

X = TypeVar("X")


def rk4_step(f: Callable, t, x: X, h) -> X:
    """One RK4 step of dx/dt = f(t, x) from (t, x) with step h (CasADi expressions or numpy)."""
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
