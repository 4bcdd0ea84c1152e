"""A trajectory and the error of an integration that failed: what every integrator returns or raises."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sloshgen.errors import RunError


@dataclass
class Trajectory:
    t: np.ndarray  # (K,)
    x: np.ndarray  # (K, nx)
    integrator: str
    stats: dict = field(default_factory=dict)
    #: closed loop: the controller's held values in force just before each output (rows of
    #: :data:`sloshgen.dynamics.theta.HELD`; row 0 those at t = 0, before the first sample)
    held: np.ndarray | None = None
    #: a run whose scenario numbers change along it (guidance re-planning its programme): the
    #: theta in force just before each output (row 0: at t = 0)
    theta: np.ndarray | None = None


class SimulationError(RunError):
    """The integration (or the C driver) failed on a valid scenario."""
