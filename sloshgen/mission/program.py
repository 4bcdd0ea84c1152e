"""A program of time: an input of a scenario, a burn's gimbal angles, a controller's target (a leaf
of the mission layer, so each of them may hold one)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Program:
    """A piecewise-linear program: value(t) interpolates the table, held constant outside it."""

    t: tuple[float, ...]
    value: tuple[tuple[float, ...], ...]
    hold: bool = False  # piecewise constant: value[k] on [t[k], t[k+1])

    @property
    def width(self) -> int:
        return len(self.value[0])

    def breakpoints(self) -> tuple[float, ...]:
        return self.t if len(self.t) > 1 else ()
