"""The scenario's numbers as the runtime vector theta.

Every number the scenario functions read (program knots and values, parameter overrides,
Baumgarte gains, the burn's numbers, constant rod lengths) is an entry of theta, so the functions
are built once per scenario *shape* (:func:`shape_key`) and serve every scenario of it, e.g. every
run of a Monte Carlo study.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sloshgen.mission.control import Control, Filter
from sloshgen.mission.scenario import Burn, Drift, Program, Scenario, TankFill

#: Names of a controller's held values in theta (:attr:`sloshgen.mission.control.Control.held`).
HELD = ("command[0]", "command[1]", "command[2]", "actuator[0]", "actuator[1]", "actuator[2]", "t")


def map_numbers(sc: Scenario, f) -> Scenario:
    """``sc`` with every number the scenario functions read replaced by ``f(name, value)``: the
    programs' times and values, parameter overrides, Baumgarte gains and the burn's numbers.

    The one traversal behind :func:`theta_of` (the values, in this order) and the symbolic
    scenario the functions are built from, so the two can never disagree on the order.
    """
    def prog(where: str, pr: Program) -> Program:
        t = tuple(f(f"{where}.t[{k}]", a) for k, a in enumerate(pr.t))
        val = tuple(tuple(f(f"{where}.value[{k}][{j}]", a) for j, a in enumerate(row))
                    for k, row in enumerate(pr.value))
        return Program(t, val, pr.hold)

    def vec(where: str, xs) -> tuple:
        return tuple(f(f"{where}[{k}]", a) for k, a in enumerate(xs))

    inputs = {k: prog(f"inputs.{k}", pr) for k, pr in sorted(sc.inputs.items())}
    parameters = {k: vec(f"parameters.{k}", vals) for k, vals in sorted(sc.parameters.items())}
    baum = sc.drift.baumgarte
    drift = Drift(None if baum is None else vec("drift.baumgarte", baum), sc.drift.project)
    burn = None
    if sc.burn is not None:
        b = sc.burn
        tanks = {}
        for name, tf in b.tanks.items():
            w = f"burn.tank.{name}"
            def num(fld, w=w, tf=tf):
                return f(f"{w}.{fld}", getattr(tf, fld))

            def opt(fld, tf=tf):
                return None if getattr(tf, fld) is None else num(fld)

            tanks[name] = TankFill(radius=num("radius"), density=num("density"), bottom=num("bottom"),
                                   fill=num("fill"), flow=num("flow"), damping_ratio=opt("damping_ratio"),
                                   viscosity=opt("viscosity"), modes=tf.modes)
        burn = Burn(f("burn.exhaust_velocity", b.exhaust_velocity),
                    vec("burn.gimbal_point", b.gimbal_point), prog("burn.gimbal_deg", b.gimbal_deg),
                    f("burn.dry_mass", b.dry_mass), vec("burn.dry_com", b.dry_com),
                    tuple(vec(f"burn.dry_inertia[{i}]", row) for i, row in enumerate(b.dry_inertia)),
                    tanks)
    rods = {k: f(f"rod_length.{k}", val) for k, val in sorted(sc.rod_length.items())}
    ctl = None
    if sc.control is not None:
        c = sc.control
        ctl = Control(
            f("control.rate_hz", c.rate_hz), c.delay, c.acts_on, prog("control.target_deg", c.target_deg),
            vec("control.kp", c.kp), vec("control.ki", c.ki), vec("control.kd", c.kd),
            vec("control.integral_limit", c.integral_limit),
            tuple(Filter(fl.kind, f(f"control.filter[{k}].hz", fl.hz), f(f"control.filter[{k}].zeta", fl.zeta),
                         f(f"control.filter[{k}].depth", fl.depth)) for k, fl in enumerate(c.filters)),
            vec("control.actuator.max", c.max), vec("control.actuator.rate_max", c.rate_max),
            f("control.actuator.tau", c.tau), vec("control.sensor.rate_bias", c.rate_bias),
            vec("control.sensor.rate_noise", c.rate_noise), f("control.sensor.seed", c.seed), c.lag,
            law=c.law, states=c.states, gain=tuple(vec(f"control.gain[{i}]", row) for i, row in enumerate(c.gain)),
            reference=vec("control.reference", c.reference),
            held=tuple(f(f"control.held.{n}", a) for n, a in zip(HELD, c.held)),
            start_s=f("control.start_s", c.start_s))
    return replace(sc, inputs=inputs, parameters=parameters, drift=drift, burn=burn, rod_length=rods,
                   control=ctl)


def theta_of(sc: Scenario) -> tuple[tuple[str, ...], np.ndarray]:
    """The names (scenario-table paths) and values of the scenario's runtime vector theta."""
    names: list[str] = []
    vals: list[float] = []

    def take(name, value):
        names.append(name)
        vals.append(float(value))
        return value

    map_numbers(sc, take)
    return tuple(names), np.array(vals)


def shape_key(sc: Scenario) -> str:
    """What the scenario functions are built from, without the numbers (theta carries those):
    which inputs and programs (with their lengths and interpolation), parameters, burn, drift."""
    return key_and_theta(sc)[0]


def key_and_theta(sc: Scenario) -> tuple[str, tuple[str, ...], np.ndarray]:
    """:func:`shape_key` and theta's names and values (:func:`theta_of`) from one traversal (a
    Monte Carlo run and a cached engine's lookup need both)."""
    names: list[str] = []
    vals: list[float] = []

    def take(name, value):
        names.append(name)
        vals.append(float(value))
        return 0.0

    skeleton = map_numbers(sc, take)
    skeleton = replace(skeleton, name="", description="", duration=0.0, output_step=0.0,
                       integrator="", rtol=0.0, atol=0.0, step=0.0, initial={}, sources={}, warnings=())
    return repr(skeleton), tuple(names), np.array(vals)

