"""Tank fill level -> pendulum analogs and body mass properties, for burn scenarios.

The lateral slosh modes n = 1, 2, 3 of a flat-bottomed upright cylindrical tank of radius R
filled to height h, from H. N. Abramson (ed.), "The Dynamic Behavior of Liquids in Moving
Containers", NASA SP-106 (1966), ch. 6 (and its update, F. T. Dodge, SwRI 2000, ch. 3), with
xi_n = 1.841, 5.331, 8.536 the roots of J_1'(xi) = 0 and m = rho pi R^2 h the liquid mass, each
mode one pendulum:

* pendulum length             l_n = R / (xi_n tanh(xi_n h / R))
* sloshing (bob) mass         m_n = m 2 R tanh(xi_n h / R) / (xi_n (xi_n^2 - 1) h)
* bob height above the liquid's centre of mass
                              h_n = h / 2 - (2 R / xi_n) tanh(xi_n h / (2 R))
* hinge (suspension point)    a rod length above the bob, along the thrust axis;

so omega_n^2 = a / l_n = (a xi_n / R) tanh(xi_n h / R), SP-106's natural frequencies.

The rest of the liquid, m_0 = m - sum m_n, moves with the tank (part of the paper's body of variable
mass), placed so that the equivalent model keeps the liquid's centre of mass, and given the
inertia of a frozen cylinder of liquid (an upper bound: SP-106 notes the effective inertia of
the non-sloshing liquid is smaller; a simplification documented in the summary).

The liquid settles towards -x (thrust along +x), so a burn needs rest direction (-1, 0, 0).
Propellant leaves the tank at the drain rate; the level falls linearly in time. All functions
accept floats or CasADi SX, so the schedule differentiates them exactly (l-dot, l-ddot, the
suspension point's velocity and acceleration of eqs. (21)-(27)).
"""

from __future__ import annotations

import math

#: the first roots of J_1'(xi) = 0: lateral modes 1, 2, 3 (SP-106 ch. 6)
XIS = (1.841, 5.331, 8.536)
XI = XIS[0]
MAX_MODES = len(XIS)


def mode_tank(name: str, n: int) -> str:
    """The vehicle tank that carries mode ``n`` of burn tank ``name``: itself for the first mode,
    ``<name>_mode<n>`` for the others."""
    return name if n == 1 else f"{name}_mode{n}"


def pendulums(tanks: dict) -> dict[str, tuple[str, int]]:
    """Vehicle tank -> (burn tank, mode) for every pendulum that a burn's ``tanks`` drive."""
    return {mode_tank(k, n): (k, n) for k, tf in tanks.items() for n in range(1, tf.modes + 1)}


def _tanh(x):
    if isinstance(x, (int, float)):
        return math.tanh(x)
    import casadi

    return casadi.tanh(x)


def fill_height(tf, t):
    """Liquid height of tank ``tf`` at time ``t`` of a burn (constant drain rate)."""
    return tf.fill - tf.flow * t / (tf.density * math.pi * tf.radius ** 2)


def slosh_parameters(tf, h, mode: int = 1) -> dict:
    """SP-106 pendulum analog of mode ``mode`` of tank ``tf`` at fill height ``h``: l, its bob
    mass m1 and position x1, the hinge; and the liquid that moves with the tank (m0 at x0) once
    all the tank's ``tf.modes`` modes are taken out."""
    R = tf.radius
    m_liq = tf.density * math.pi * R * R * h
    x_cg = tf.bottom + h / 2

    def one(xi):
        th = _tanh(xi * h / R)
        l = R / (xi * th)
        m1 = m_liq * 2 * R * th / (xi * (xi * xi - 1) * h)
        x1 = x_cg + h / 2 - (2 * R / xi) * _tanh(xi * h / (2 * R))
        return l, m1, x1

    modes = [one(XIS[n]) for n in range(tf.modes)]
    l, m1, x1 = one(XIS[mode - 1])
    m0 = m_liq - sum(mm for _, mm, _ in modes)
    x0 = (m_liq * x_cg - sum(mm * xx for _, mm, xx in modes)) / m0
    return {"m_liq": m_liq, "l": l, "m1": m1, "x1": x1, "hinge": x1 + l, "m0": m0, "x0": x0, "h": h}


def _sinh_cosh(x):
    if isinstance(x, (int, float)):
        return math.sinh(x), math.cosh(x)
    import casadi

    return casadi.sinh(x), casadi.cosh(x)


def damping_ratio_sp106(tf, h, a):
    """Damping ratio of the first slosh mode of a smooth-walled flat-bottomed cylinder of radius R
    filled to ``h``, liquid of kinematic viscosity nu, under the specific force ``a``: the formula
    of Mikishev and Dorozhkin (1961) in NASA SP-106 (Abramson 1966), ch. 4, and Dodge (SwRI 2000),
    ch. 3 (its logarithmic decrement 4.98 sqrt(nu) R^(-3/4) a^(-1/4) [...] over 2 pi):

        zeta = 0.79 sqrt(nu / sqrt(a R^3)) (1 + 0.318 / sinh(1.84 h/R) (1 + (1 - h/R) / cosh(1.84 h/R)))

    Smooth walls give a few hundredths of a per cent; baffles raise it to several per cent (give
    ``damping_ratio`` instead)."""
    R = tf.radius
    sh, ch = _sinh_cosh(1.84 * h / R)
    return 0.79 * (tf.viscosity / (a * R ** 3) ** 0.5) ** 0.5 * (1 + 0.318 / sh * (1 + (1 - h / R) / ch))


def body_properties(burn, t, lateral: dict | None = None) -> dict:
    """Mass, centre of mass (from p) and inertia about it of the dry stage plus fixed liquid."""
    lateral = lateral or {}
    m = burn.dry_mass
    first = [burn.dry_mass * c for c in burn.dry_com]
    parts = []
    for name, tf in burn.tanks.items():
        h = fill_height(tf, t)
        sp = slosh_parameters(tf, h)
        y, z = lateral.get(name, (0.0, 0.0))
        pos = (sp["x0"], y, z)
        m = m + sp["m0"]
        first = [f + sp["m0"] * c for f, c in zip(first, pos)]
        R = tf.radius
        jax = sp["m0"] * R * R / 2
        jtr = sp["m0"] * (3 * R * R + h * h) / 12
        parts.append((sp["m0"], pos, (jax, jtr, jtr)))
    com = [f / m for f in first]

    def shifted(mass, pos, diag):
        d = [pos[k] - com[k] for k in range(3)]
        dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        return [[(diag[i] if i == j else 0.0) + mass * ((dd if i == j else 0.0) - d[i] * d[j])
                 for j in range(3)] for i in range(3)]

    Jd = burn.dry_inertia
    J = shifted(burn.dry_mass, burn.dry_com, (0.0, 0.0, 0.0))
    J = [[J[i][j] + Jd[i][j] for j in range(3)] for i in range(3)]
    for mass, pos, diag in parts:
        S = shifted(mass, pos, diag)
        J = [[J[i][j] + S[i][j] for j in range(3)] for i in range(3)]
    return {"m_e": m, "rho_pe": com,
            "J_com": [J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2]]}
