"""Diagnosis before the solve: a study that no programme can fly, refused in one line before any
NLP is built, from the vehicle's numbers at the manoeuvre's start (``Problem.x0`` at
``study.start``, body axes), in milliseconds.

Two necessary conditions, each of the rigid body (the bobs frozen where they hang at the start):

* :func:`steady_moment`: the moment about the vehicle's centre of mass of what acts on it all
  the time, the settling force R with its moment T_R about p, the scenario's own F_e and T_e and
  the gravity gradient, held on each axis by the torque's bound (a torque study): where
  |M_i| >= b_i the vehicle turns about axis i whatever the control does, so it never comes to
  rest (IPOPT ended such studies in ``Restoration_Failed`` after minutes);
* :func:`rigid_min_time`: the least time in which the torque turns the frozen body by the
  target's angle from rest to rest, against the horizon.

and, for a robust study, :func:`moment_spread`: the members' steady moments, which one shared
torque programme cannot trim for all of them, against the end conditions (an estimate, judged
with :data:`SPREAD_MARGIN`, not a necessary condition).

:func:`before` refuses; :func:`report` gives the numbers (what ``solution.json`` records as its
``diagnosis``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from sloshgen.dynamics import offsets
from sloshgen.validate import ConfigError

from .problem import Member, Problem, ensemble
from .rigid import rigid_torque

#: A moment below this fraction of the magnitudes it is formed from (|T_R| + |c| |R| + ...) is a
#: rounding residue, not a moment: 1e-9, as :func:`sloshgen.ocp.problem.pitch_symmetric` judges
#: a vehicle's symmetry.
ROUNDING = 1e-9

#: Points of the quadrature of the momentum bound (:func:`rigid_min_time`), odd: the middle of the
#: manoeuvre, where the bound from the start meets the bound from the end, is a node, so a
#: torque without rate bound (H piecewise linear) is integrated exactly.
QUADRATURE = 2001

AXES = "xyz"


@dataclass(frozen=True)
class Frozen:
    """The vehicle with its bobs frozen where they are in ``x0``, body axes from p: ``mass``, the
    centre of mass ``com``, the inertia ``J`` about it, ``J_points`` the inertia of the point
    masses alone (the body's centre of mass and the bobs: all that gravity acts on in the
    kernels), and per tank (bob mass, position, rod length)."""

    mass: float
    com: np.ndarray
    J: np.ndarray
    J_points: np.ndarray
    bobs: tuple[tuple[float, np.ndarray, float], ...]


def _at_start(s: Problem, member: Member | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The kernel inputs u and parameters p at the manoeuvre's start (of a robust study's
    ``member``: its own scenario numbers and initial state; default the study's vehicle)."""
    t = s.study.start
    if member is None:
        u, p = s.functions.inputs(t, s.x0, t)
    else:
        u, p = s.functions.shape.inputs(t, member.x0, t, member.theta)
    return np.array(u.full()).ravel(), np.array(p.full()).ravel()


def frozen(s: Problem, u: np.ndarray, p: np.ndarray, x0: np.ndarray | None = None) -> Frozen:
    """The frozen vehicle at the start, from the parameters ``p`` (the vehicle's own numbers where
    the kernels bake them) and the bobs' positions in ``x0`` (default ``s.x0``); at rest at the
    start of a torque study these are :func:`~sloshgen.ocp.rigid.rigid_properties`' (each bob
    hanging along its rest direction)."""
    v, m = s.vehicle, s.model
    x0 = s.x0 if x0 is None else x0
    ox, ou, op = offsets(m.layout_x), offsets(m.layout_u), offsets(m.layout_p)

    def par(name: str, default) -> np.ndarray:
        return p[op[name][0]:op[name][0] + op[name][1]] if name in op else np.ravel(np.asarray(default, float))

    m_e = float(par("m_e", v.body_mass)[0])
    r_e = par("rho_pe", v.body_com)
    if "J_com" in op:
        a = par("J_com", ())
        J_e = np.array([[a[0], a[3], a[4]], [a[3], a[1], a[5]], [a[4], a[5], a[2]]])
    else:
        J_e = np.array(v.body_inertia, dtype=float)
    bobs = tuple((float(p[op[f"m_{tk.name}"][0]]), x0[ox[f"r_{tk.name}"][0]:ox[f"r_{tk.name}"][0] + 3].copy(),
                  float(u[ou[f"l_{tk.name}"][0]])) for tk in v.tanks)
    points = [(m_e, r_e)] + [(mb, r) for mb, r, _ in bobs]
    M = sum(a for a, _ in points)
    c = sum(a * r for a, r in points) / M
    Jp = sum(a * (np.dot(r - c, r - c) * np.eye(3) - np.outer(r - c, r - c)) for a, r in points)
    return Frozen(M, c, J_e + Jp, Jp, bobs)


def gravity_gradient(s: Problem, fz: Frozen, p: np.ndarray) -> tuple[np.ndarray, float]:
    """The gravity-gradient moment about the centre of mass at the start, body axes, and the
    largest it can be at any attitude at that distance: 3 mu / |r|^3 (r^ x J r^) with r the
    centre of mass's position from the central body (system (2) carries p's position in body
    axes, ``rho_op``, so the attitude is already in it) and J the inertia of the point masses
    the kernels put gravity on, the body's centre of mass and the bobs (codegen/model.py: the
    body's own J_com feels no gradient there). Its largest magnitude over all directions r^ is
    3 mu / |r|^3 (lambda_max - lambda_min) / 2. Zero without central gravity (a uniform field
    acts at the centre of mass) and with ``gravity = "off"`` (mu = 0)."""
    v, m = s.vehicle, s.model
    if v.gravity != "central":
        return np.zeros(3), 0.0
    op, ox = offsets(m.layout_p), offsets(m.layout_x)
    mu = float(p[op["mu"][0]]) if "mu" in op else float(v.mu)
    r = s.x0[ox["rho_op"][0]:ox["rho_op"][0] + 3] + fz.com
    if mu == 0.0 or not np.any(r):
        return np.zeros(3), 0.0
    k = 3 * mu / np.linalg.norm(r) ** 3
    rh = r / np.linalg.norm(r)
    lam = np.linalg.eigvalsh(fz.J_points)
    return k * np.cross(rh, fz.J_points @ rh), float(k * (lam[-1] - lam[0]) / 2)


def steady_moment(s: Problem, fz: Frozen, u: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
    """The steady moment about the centre of mass c at the start, body axes, by source: the
    settling force (``settling``: T_R - c x R; a gimbal study's thrust is its control, so none),
    the scenario's external force and moment (``external``: T_e - c x F_e; a torque study's control
    adds to T_e), and the gravity gradient (``gravity``, :func:`gravity_gradient`)."""
    ou = offsets(s.model.layout_u)

    def vec(name: str) -> np.ndarray:
        return u[ou[name][0]:ou[name][0] + 3]
    c = fz.com
    settling = vec("T_R") - np.cross(c, vec("R")) if s.study.control == "torque" else np.zeros(3)
    return {"settling": settling, "external": vec("T_e") - np.cross(c, vec("F_e")),
            "gravity": gravity_gradient(s, fz, p)[0]}


def inertia_range(fz: Frozen, slosh_max_deg: float, axis: int | None = None) -> tuple[float, float]:
    """Bounds on the least and the largest principal inertia of the vehicle (or, given ``axis``, its
    inertia about that body axis) while each bob stays within ``slosh_max_deg`` of where it hangs
    (the study's path bound): a bob of mass m at rho from the centre of mass moved by e changes the
    inertia by m ((2 rho.e + |e|^2) I - (rho+e) (rho+e)^T + rho rho^T), whose eigenvalues are
    within m (3 |rho| |e| + |e|^2) of zero; the centre of mass moves by sum m e / M, which lowers
    the inertia about it by at most M times its square. Here |e| <= 2 l sin(slosh_max_deg / 2),
    the chord of the rod's swing from its rest direction, where a torque study's bobs start."""
    if axis is None:
        lam = np.linalg.eigvalsh(fz.J)
        least, most = float(lam[0]), float(lam[-1])
    else:
        least = most = float(fz.J[axis, axis])
    shift, moved = 0.0, 0.0
    for mb, r, l in fz.bobs:
        e = 2 * l * math.sin(math.radians(slosh_max_deg) / 2)
        shift += mb * (3 * float(np.linalg.norm(r - fz.com)) * e + e * e)
        moved += mb * e
    return least - shift - moved ** 2 / fz.mass, most + shift


def planar(s: Problem, fz: Frozen, parts: dict[str, np.ndarray], scale: float, gradient: bool) -> bool:
    """Whether the rigid body turns about body y alone: a pitch-only torque (``axes = "y"``), an
    inertia without xy and yz products, no body-fixed moment about x or z, and the central body
    (if gravity acts) in the pitch plane, so that the gravity gradient of every pitch attitude is
    about y. From rest such a body keeps omega along y (Euler's equations with omega = (0, w, 0)
    and J y = J_yy y leave omega-dot along y), and |omega| = |H| / J_yy. ``gradient``: whether the
    gravity gradient acts."""
    if s.study.control_axes != (1,):
        return False
    J = fz.J
    if max(abs(J[0, 1]), abs(J[1, 2])) > ROUNDING * float(np.max(np.abs(J))):
        return False
    fixed = parts["settling"] + parts["external"]
    if max(abs(fixed[0]), abs(fixed[2])) > ROUNDING * scale:
        return False
    if gradient:
        o = offsets(s.model.layout_x)["rho_op"][0]
        r = s.x0[o:o + 3] + fz.com
        return abs(r[1]) <= ROUNDING * float(np.linalg.norm(r))
    return True


def rigid_min_time(angle: float, inertia: float, bounds, rates=None, disturbance: float = 0.0,
                   intervals: int | None = None, end_momentum: float = 0.0) -> float:
    """The least time T in which a rigid body whose |omega| is at most |H| / ``inertia`` (its least
    principal inertia, or J_yy for one that turns about y alone, :func:`planar`; kg m^2) can turn
    by ``angle`` [rad] from rest, ending with angular momentum at most ``end_momentum``
    [N m s] (zero: at rest), under a torque within ``bounds`` on each controlled axis [N m],
    ramped by ``rates`` [N m/s] from and back to rest on a grid of ``intervals`` piecewise-constant
    intervals (None: continuous), with a further moment of at most ``disturbance`` [N m] acting.
    A necessary condition: no programme of the rigid body does it faster (inf if none can).

    Why: H(t), the angular momentum about the centre of mass (inertial axes), starts at 0 and
    |dH/dt| = |torque + moment| <= tau(t) = |T(t)| + disturbance, so |H(t)| <= H+(t) = integral_0^t
    tau; it ends within end_momentum, so |H(t)| <= H-(t) = end_momentum + integral_t^T tau. The
    angle between two attitudes is at most the length of any path between them, integral |omega|
    dt, and |omega| = |J^-1 H| <= |H| / lambda_min(J) (= |H| / J_yy about y alone). Hence

        angle <= (1 / lambda_min) integral_0^T min(H+(t), H-(t)) dt,

    whose right-hand side grows with T: the least T that meets it is found by bisection. The
    torque's magnitude: |T_i(s)| <= min(b_i, r_i (s + h), r_i (T - s + h)) on each axis, h = T /
    intervals, since the rate bound holds between neighbouring intervals and from and to rest
    (the k-th interval's value is at most (k + 1) h r_i). Without rate bound and disturbance, one
    axis, this is the bang-bang time 2 sqrt(angle J / b)."""
    b = np.asarray(bounds, dtype=float)
    r = None if rates is None else np.asarray(rates, dtype=float)
    need = angle * inertia
    if need <= 0:
        return 0.0

    def reach(T: float) -> float:
        """integral_0^T min(H+, H-) dt for the horizon T."""
        t = np.linspace(0.0, T, QUADRATURE)
        if r is None:
            torque = np.full(t.size, float(np.linalg.norm(b)))
        else:
            h = T / intervals if intervals else 0.0
            ramp = np.minimum(t, T - t)[:, None] + h
            torque = np.linalg.norm(np.minimum(b[None, :], r[None, :] * ramp), axis=1)
        tau = torque + disturbance
        dt = T / (QUADRATURE - 1)
        up = np.concatenate(([0.0], np.cumsum((tau[1:] + tau[:-1]) * dt / 2)))
        hold = np.minimum(up, end_momentum + up[-1] - up)
        return float(np.sum((hold[1:] + hold[:-1]) * dt / 2))

    lo, hi = 0.0, 2 * math.sqrt(need / (float(np.linalg.norm(b)) + disturbance))  # bang-bang: a first guess
    for _ in range(200):
        if reach(hi) >= need:
            break
        lo, hi = hi, 2 * hi
    else:
        return math.inf
    for _ in range(60):
        mid = (lo + hi) / 2
        if reach(mid) >= need:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-12 * hi:
            break
    return hi


@dataclass(frozen=True)
class Numbers:
    """What the diagnosis computed (:func:`report` gives it as plain numbers)."""

    frozen: Frozen
    parts: dict[str, np.ndarray]
    moment: np.ndarray  # the steady moment about the centre of mass at the start, N m, body axes
    gradient_max: float  # the largest gravity-gradient moment at any attitude, N m
    forces: tuple[float, float]  # |R| and the distance of its line from the centre of mass (m)
    scale: float  # the magnitudes the body-fixed moment is formed from (ROUNDING's reference)
    inertia: tuple[float, float] | None  # least and largest inertia within the path bound (torque)
    about: str  # what ``inertia`` is about: "y" (the rigid body turns about y, :func:`planar`) or "least"
    angle: float  # the angle the end conditions need at least, rad
    min_time: float | None  # the rigid body's least time (a torque study), s
    gimbal_range: tuple[float, float] | None  # the gimbal's moment about y within its bound, N m


def _numbers(s: Problem) -> Numbers:
    st = s.study
    u, p = _at_start(s)
    fz = frozen(s, u, p)
    parts = steady_moment(s, fz, u, p)
    moment = parts["settling"] + parts["external"] + parts["gravity"]
    gmax = gravity_gradient(s, fz, p)[1]
    ou = offsets(s.model.layout_u)
    R, F_e = u[ou["R"][0]:ou["R"][0] + 3], u[ou["F_e"][0]:ou["F_e"][0] + 3]
    T_R, T_e = u[ou["T_R"][0]:ou["T_R"][0] + 3], u[ou["T_e"][0]:ou["T_e"][0] + 3]
    c = float(np.linalg.norm(fz.com))
    if st.control == "torque":
        scale = float(np.linalg.norm(T_R) + c * np.linalg.norm(R) + np.linalg.norm(T_e) + c * np.linalg.norm(F_e))
    else:
        scale = float(np.linalg.norm(T_e) + c * np.linalg.norm(F_e))
    f = float(np.linalg.norm(R))
    forces = (f, float(np.linalg.norm(parts["settling"])) / f if f > 0 else 0.0)
    axis, angle = st.rotation
    inertia = min_time = gimbal = None
    about = "least"
    if st.control == "torque":
        if planar(s, fz, parts, scale, gmax > 0):
            about = "y"
        inertia = inertia_range(fz, st.slosh_max_deg, 1 if about == "y" else None)
        end = 0.0
        if st.terminal == "bounds":  # within pointing_deg of the target, turning at pointing_rate_deg
            angle = max(0.0, angle - math.radians(st.pointing_deg))
            end = inertia[1] * math.radians(st.pointing_rate_deg)
        if st.terminal != "soft" and inertia[0] > 0:
            fixed = float(np.linalg.norm(parts["settling"] + parts["external"]))
            min_time = rigid_min_time(angle, inertia[0], st.control_bounds, st.control_rate_bounds, fixed + gmax,
                                      st.intervals, end)
    else:
        # the thrust through the gimbal: (g - c) x R(delta), its y part F (a_z cos delta - a_x sin delta)
        # extreme at the bound's ends or where its derivative vanishes, at delta = atan2(-a_x, a_z)
        b = s.scenario.burn
        assert b is not None  # a gimbal study runs on a burn (checked by study_from_config)
        a = np.array(b.gimbal_point) - fz.com
        ws = [-1.0, 1.0]
        for w in (math.atan2(-a[0], a[2]), math.atan2(a[0], -a[2])):
            w /= math.radians(st.control_bounds[0])
            if -1 < w < 1:
                ws.append(w)
        ys = [float(rigid_torque(s, w, st.start, ca.DM(fz.com), u)[1]) for w in ws]
        gimbal = (min(ys), max(ys))
    return Numbers(fz, parts, moment, gmax, forces, scale, inertia, about, angle, min_time, gimbal)


def report(s: Problem) -> dict:
    """The diagnosis's numbers, plain (``solution.json``'s ``diagnosis``): the frozen vehicle at the
    start (mass, centre of mass from p, inertia about it; body axes), the steady moment about the
    centre of mass and its parts (``settling_force``, ``external``, ``gravity_gradient``), the
    control's axes and bounds, and for a torque study the least and largest inertia within the path
    bound, the angle the end conditions need and the rigid body's least time against the horizon;
    for a gimbal study the gimbal's moment about y within its bound; for a robust torque study the
    two members whose steady moments differ most (:func:`moment_spread`, at the rigid time)."""
    st = s.study
    n = _numbers(s)
    fz = n.frozen
    out = {
        "time_s": st.start,
        "mass_kg": fz.mass,
        "centre_of_mass_m": fz.com.tolist(),
        "inertia_kg_m2": fz.J.tolist(),
        "steady_moment_N_m": n.moment.tolist(),
        "steady_moment_parts_N_m": {"settling_force": n.parts["settling"].tolist(),
                                    "external": n.parts["external"].tolist(),
                                    "gravity_gradient": n.parts["gravity"].tolist()},
        "gravity_gradient_max_N_m": n.gradient_max,
        "control": st.control,
        "control_axes": [AXES[i] for i in st.control_axes],
        "control_bounds": list(st.control_bounds),
        "control_rate_bounds": None if st.control_rate_bounds is None else list(st.control_rate_bounds),
        "horizon_s": st.horizon,
    }
    if n.inertia is not None:
        out.update({"least_inertia_kg_m2": float(np.linalg.eigvalsh(fz.J)[0]),
                    "rigid_inertia_about": n.about, "inertia_within_path_bound_kg_m2": list(n.inertia),
                    "angle_deg": math.degrees(n.angle), "rigid_time_lower_bound_s": n.min_time})
    if n.gimbal_range is not None:
        out["gimbal_moment_y_N_m"] = list(n.gimbal_range)
    if st.robust and n.min_time is not None:
        sp = moment_spread(s, ensemble(s), n.min_time)
        out["members_moment_spread"] = None if sp is None else {
            "members": list(sp.members), "difference_N_m": sp.difference.tolist(), "inertia_kg_m2": sp.inertia,
            "rate_apart_deg_s_at_rigid_time": math.degrees(sp.rate)}
    return out


#: The robust check of :func:`before` refuses only where the rate (or angle) the members' moments
#: build is this many times what the end conditions allow. The estimate is the rigid body's in
#: body axes (:func:`moment_spread`): two members' replays through the simulator gave the rate
#: between them to 0.2 % under the rigid programme and to 0.7 % under the nominal optimum (the
#: lander of tests/missions). What it leaves out (the gyroscopic coupling of an unequal inertia,
#: the slosh) turns or trims a fraction of the drift, not a factor. On that lander the pressurant
#: bob at -+2.73 kg came out at 5.0 x: the solve and its relaxed problem found nothing in 443 s.
#: The three-tank stage's largest pair, at 0.08 x, solves.
SPREAD_MARGIN = 3.0


@dataclass(frozen=True)
class Spread:
    """How far apart the steady moments of a robust ensemble's members are (:func:`moment_spread`):
    the two members whose steady moments about their own centres of mass differ most, that
    difference (N m, body axes, the first's minus the second's), their mean frozen inertia about
    its direction and the angular rate that difference alone builds between them over ``T``
    (rad/s)."""

    members: tuple[str, str]
    difference: np.ndarray
    inertia: float
    rate: float


def steady(s: Problem, member: Member | None = None) -> tuple[np.ndarray, Frozen]:
    """The steady moment about the centre of mass at the start (:func:`steady_moment`'s parts
    summed) and the frozen vehicle, of a robust study's ``member`` (default: the study's vehicle)."""
    u, p = _at_start(s, member)
    fz = frozen(s, u, p, None if member is None else member.x0)
    parts = steady_moment(s, fz, u, p)
    return parts["settling"] + parts["external"] + parts["gravity"], fz


def moment_spread(s: Problem, members: list[Member], T: float) -> Spread | None:
    """Of ``members`` (a robust ensemble's), the two whose steady moments about their own centres
    of mass differ most: a dispersed mass or centre of mass moves the centre of mass off the
    settling force's line. One open-loop programme drives every member with the same torque, so
    such a difference dM is trimmed for one of them at most: alone, it turns the two apart at
    ``|dM| T / J`` by the end of a manoeuvre of ``T`` seconds, J their mean frozen inertia about
    dM's direction (the rigid body's estimate, the bobs frozen where they hang). None for a gimbal
    study, with fewer than two members, or where no two moments differ."""
    if s.study.control != "torque" or len(members) < 2:
        return None
    got = [(mb.label, *steady(s, mb)) for mb in members]
    best: Spread | None = None
    size_best = 0.0
    for i, (a, Ma, fa) in enumerate(got):
        for b, Mb, fb in got[i + 1:]:
            d = Ma - Mb
            size = float(np.linalg.norm(d))
            if size <= size_best:
                continue
            n = d / size
            J = float(n @ (fa.J + fb.J) @ n) / 2
            best, size_best = Spread((a, b), d, J, size * T / J), size
    return best


def _sources(st, n: Numbers, i: int) -> tuple[str, list[str]]:
    """What makes the steady moment about axis ``i`` (the parts above a hundredth of it) and the
    study keys that move it."""
    whole = abs(n.moment[i])
    said, keys = [], []
    f, miss = n.forces
    if abs(n.parts["settling"][i]) > 0.01 * whole:
        at = "at settling_point" if st.settling_point is not None else "its line"
        said.append(f"the settling force {f:.4g} N {at} {miss:.3g} m off the centre of mass")
        keys.append(f"move study.{st.name}.settling_point")
    if abs(n.parts["external"][i]) > 0.01 * whole:
        said.append("the scenario's external force and moment")
    if abs(n.parts["gravity"][i]) > 0.01 * whole:
        said.append(f"the gravity gradient {abs(n.parts['gravity'][i]):.3g} N m")
        keys.append(f'set study.{st.name}.gravity = "off"')
    return ", ".join(said), keys


def before(s: Problem) -> None:
    """Refuse in one line (:class:`~sloshgen.validate.ConfigError`, ``study.NAME: ...``) a torque
    study that no programme can fly, before any NLP is built; return quietly otherwise.

    1. The steady moment about the centre of mass (:func:`steady_moment`, at the start) on each
       controlled axis must be below the torque's bound there, and about an axis the control does
       not act about (``axes = "y"``) its body-fixed part must be nil (above :data:`ROUNDING`):
       else the vehicle turns about that axis whatever the control, and cannot end at rest. (The
       gravity gradient turns with the vehicle and changes sign within a quarter turn: about an
       uncontrolled axis its value at the start decides nothing, and it is left to the solve.)
    2. The rigid body's least time (:func:`rigid_min_time`) for the target's angle, from rest to
       rest (``terminal = "bounds"``: to within pointing_deg, at up to pointing_rate_deg), must be
       within the horizon (fixed, or the free time's upper bound). The torque's magnitude is the
       norm of its bounds over its axes, ramped by its rate bound; the steady moment's largest
       magnitude over the manoeuvre is added (it may help as well as hinder); the inertia is the
       least principal one, or J_yy where the body turns about y alone (:func:`planar`), at its
       lowest while the bobs stay within slosh_max_deg of rest (:func:`inertia_range`). A
       necessary condition for the rigid body, with the propellant's swing within the path bound
       allowed for in the inertia; the bobs' momentum relative to the body is left out (it is
       small against the body's: the swing is bounded and ends at rest).

    3. A robust study with terminal bounds: the members' steady moments about their own centres of
       mass (a dispersed mass or centre of mass moves it off the settling force's line) must not
       differ so much that one torque leaves two of them turning apart (or turned apart) at the
       rigid body's least time (:func:`moment_spread`) by :data:`SPREAD_MARGIN` times the
       2 pointing_rate_deg (2 pointing_deg) their end rates (attitudes) may differ by.

    A gimbal study is not refused: its end conditions are soft (in the cost), so a moment the gimbal
    cannot trim makes a poorer optimum, not an infeasible NLP, and its burn changes the mass
    properties over the horizon, so the frozen body at the start bounds nothing; its numbers are in
    :func:`report`. With soft end conditions a torque study is checked by neither."""
    st = s.study
    if st.control != "torque" or st.terminal == "soft":
        return
    n = _numbers(s)
    name = st.name
    for i in range(3):
        mi = float(n.moment[i])
        why, keys = _sources(st, n, i)
        if i in st.control_axes:
            b = st.control_bounds[st.control_axes.index(i)]
            if abs(mi) >= b:
                fix = " or ".join([f"raise study.{name}.bound"] + keys)
                raise ConfigError(f"study.{name}: the steady moment about the centre of mass is {abs(mi):.3g} N m "
                                  f"about {AXES[i]} ({why}), beyond the {b:g} N m torque bound on {AXES[i]}: no "
                                  f"control can hold it; {fix}")
        else:
            fixed = float(n.parts["settling"][i] + n.parts["external"][i])
            if abs(fixed) > ROUNDING * n.scale:
                fix = " or ".join([f'set study.{name}.axes = "xyz"'] + [k for k in keys if "gravity" not in k])
                raise ConfigError(f"study.{name}: the steady moment about the centre of mass is {abs(fixed):.3g} N m "
                                  f"about {AXES[i]} ({why}), an axis the control (a torque about body y) does not "
                                  f"act about: nothing can hold it; {fix}")
    if st.robust and st.terminal == "bounds" and n.min_time is not None:
        _spread_check(s, n.min_time)
    if n.min_time is not None and n.min_time > st.horizon:
        b = float(np.linalg.norm(st.control_bounds))
        rates = st.control_rate_bounds
        rate = f" ({float(np.linalg.norm(rates)):.4g} N m/s)" if rates is not None else ""
        lam = n.inertia[0] if n.inertia is not None else math.nan
        about = "y, its inertia" if n.about == "y" else "its least inertia"
        keys = [f"study.{name}.horizon", f"study.{name}.bound"] + ([f"study.{name}.rate_bound"] if rates else [])
        axes = "".join(AXES[i] for i in st.control_axes)
        whole = f"the norm of the bounds on {', '.join(axes)}: " if len(axes) > 1 else ""
        raise ConfigError(f"study.{name}: even a rigid body needs at least {n.min_time:.3g} s (a lower bound) to "
                          f"turn {math.degrees(n.angle):.3g} deg with {whole}{b:.4g} N m{rate}, about {about} "
                          f"{lam:.2g} kg m^2 (the propellant within {st.slosh_max_deg:g} deg of rest); the horizon "
                          f"is {st.horizon:g} s: raise {', '.join(keys[:-1])} or {keys[-1]}")


def pair(members: tuple[str, str]) -> str:
    """Two members' labels as a message names them: one dispersion at its two ends once
    ("parameters.m_fuel[0] -45 and +45"), else both labels."""
    (a, b), (ta, _, oa), (tb, _, ob) = members, members[0].rpartition(" "), members[1].rpartition(" ")
    return f"{ta} {oa} and {ob}" if ta and ta == tb else f"{a} and {b}"


def _spread_check(s: Problem, T_min: float) -> None:
    """Check 3 of :func:`before`: a robust ensemble whose members' steady moments differ so much
    that one programme cannot bring them all to rest together. The difference dM turns two
    members apart at |dM| t / J and through |dM| t^2 / (2 J) by time t; at the end each may be
    pointing_deg off the target and turning at pointing_rate_deg, so two may differ by twice
    each."""
    st = s.study
    sp = moment_spread(s, ensemble(s), T_min)
    if sp is None:
        return
    angle = sp.rate * T_min / 2
    checks = [(sp.rate / (2 * math.radians(st.pointing_rate_deg)), f"turning apart at "
               f"{math.degrees(sp.rate):.3g} deg/s", "pointing_rate_deg", st.pointing_rate_deg),
              (angle / (2 * math.radians(st.pointing_deg)), f"{math.degrees(angle):.3g} deg apart",
               "pointing_deg", st.pointing_deg)]
    ratio, what, key, bound = max(checks, key=lambda c: c[0])
    if ratio <= SPREAD_MARGIN:
        return
    raise ConfigError(
        f"study.{st.name}: the steady moments of members {pair(sp.members)} differ by "
        f"{float(np.linalg.norm(sp.difference)):.3g} N m; one torque leaves them {what} by the rigid body's "
        f"least time {T_min:.3g} s, {ratio:.3g} x what {key} = {bound:g} allows, so no programme holds both: "
        f"loosen study.{st.name}.{key} or narrow study.{st.name}.dispersion")
