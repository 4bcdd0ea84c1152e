"""The constraints of a study, written on any transcription's states: the slosh path bound, the
end conditions of each ``terminal`` mode, and the terminal measures a robust study bounds."""

from __future__ import annotations

import math

import casadi as ca

from sloshgen.dynamics import offsets

from .problem import Problem, quat_conj_mul, slosh_terms, target_quaternion


def slosh_path(s: Problem):
    """Every deflection within ``slosh_max_deg``: |lateral offset|^2 / (l sin theta_max)^2 <= 1."""
    lim = math.sin(math.radians(s.study.slosh_max_deg)) ** 2
    x, t = ca.MX.sym("x", s.model.layout_x.size), ca.MX.sym("t")
    th = ca.MX.sym("theta", s.functions.theta.size)
    terms = slosh_terms(s, x, t, th)
    # one SX function per point: one call node in the NLP's graph instead of a few dozen MX nodes
    # (a third of the constraint Jacobian's time in CasADi's virtual machine)
    f = ca.Function("slosh_path", [x, t, th], [ca.vertcat(*[ca.sumsqr(lat) / (l ** 2 * lim)
                                                             for tk, lat, rd, l, mb in terms])]).expand()

    names = [(f"tank {tk.name}: deflection during the manoeuvre", "slosh_max_deg", 2) for tk, *_ in terms]

    def path(xk, tk, theta):
        return [(f(xk, tk, theta), -ca.inf, 1.0, names)]
    return path


def terminal_names(s: Problem) -> list[tuple[str, str]] | None:
    """The rows of the "hard" end conditions by name (the attitude error's vector part, the body
    rates): what a failed solve reports."""
    if s.study.terminal != "hard":
        return None
    return [(f"the end attitude ({a})", "angle_deg") for a in "xyz"] + [(f"the end rate ({a})", "") for a in "xyz"]


def end_conditions(s: Problem):
    """``terminal(xN, tN, theta)``: the equalities at the end of the manoeuvre, and
    ``soft(xN, tN, theta)``: (cost, [(expr, lo, hi)]), for the study's ``terminal`` mode: "hard"
    (at the target at rest, slosh within its boxes), "bounds" (every member within the pointing,
    rate and slosh bounds) or "soft" (terminal error and slosh energy in the cost)."""
    st = s.study
    m = s.model
    ox = offsets(m.layout_x)
    qT = target_quaternion(st)
    oq, ow = ox["q"][0], ox["omega"][0]

    def attitude_rate(xN):
        return ca.vertcat(quat_conj_mul(ca.DM(qT), xN[oq:oq + 4])[1:4], xN[ow:ow + 3])

    pos = math.sin(math.radians(st.slosh_deg))
    rate = math.radians(st.slosh_rate_deg)
    if st.terminal == "hard":
        def terminal(xN, tN, th):
            return attitude_rate(xN)

        def soft(xN, tN, th):
            cons = []
            for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th):
                cons.append((lat / l, [-pos] * 3, [pos] * 3, (f"tank {tk.name}: deflection at the end", "slosh_deg")))
                cons.append((rd / l, [-rate] * 3, [rate] * 3,
                             (f"tank {tk.name}: deflection rate at the end", "slosh_rate_deg")))
            return 0, cons
    elif st.terminal == "bounds":  # every member within the bounds: squared norms (smooth) over
        def terminal(xN, tN, th):  # the squared bound, so IPOPT's absolute tolerance is relative
            return ca.MX.zeros(0, 1)

        def soft(xN, tN, th):
            e = attitude_rate(xN)
            cons = [(ca.sumsqr(e[0:3]) / math.sin(math.radians(st.pointing_deg) / 2) ** 2, -ca.inf, 1.0,
                     ("the attitude error at the end", "pointing_deg", 2)),
                    (ca.sumsqr(e[3:6]) / math.radians(st.pointing_rate_deg) ** 2, -ca.inf, 1.0,
                     ("the rate at the end", "pointing_rate_deg", 2))]
            for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th):
                cons.append((ca.sumsqr(lat) / (l * pos) ** 2, -ca.inf, 1.0,
                             (f"tank {tk.name}: deflection at the end", "slosh_deg", 2)))
                cons.append((ca.sumsqr(rd) / (l * rate) ** 2, -ca.inf, 1.0,
                             (f"tank {tk.name}: deflection rate at the end", "slosh_rate_deg", 2)))
            return 0, cons
    else:
        def terminal(xN, tN, th):
            return ca.MX.zeros(0, 1)

        def soft(xN, tN, th):
            err = attitude_rate(xN)
            cost = 0
            for tk, lat, rd, l, mb in slosh_terms(s, xN, tN, th):
                cost = cost + (ca.sumsqr(lat / l) / math.radians(st.slosh_deg) ** 2
                               + ca.sumsqr(rd / l) / math.radians(st.slosh_rate_deg) ** 2)
            # attitude in units of 0.01 deg, rate in 0.01 deg/s: terminal error dominates slosh
            cost = cost + ca.sumsqr(err[0:3]) / math.radians(0.005) ** 2 \
                + ca.sumsqr(err[3:6]) / math.radians(0.01) ** 2
            return cost, []
    return terminal, soft


def terminal_measures(s: Problem, shape) -> ca.Function:
    """(x, t, theta) -> [attitude error (deg), rate (deg/s), then per tank deflection (deg) and
    r-dot_da across the rod / l (deg/s)]: the quantities a robust study bounds at the end, for
    the numbers theta of scenario shape ``shape``."""
    m = s.model
    ox = offsets(m.layout_x)
    x = ca.MX.sym("x", m.layout_x.size)
    t = ca.MX.sym("t")
    th = ca.MX.sym("theta", len(shape.theta_names))
    qT = target_quaternion(s.study)
    e = quat_conj_mul(ca.DM(qT), x[ox["q"][0]:ox["q"][0] + 4])
    d = 180 / math.pi
    out = [2 * d * ca.asin(ca.fmin(1, ca.norm_2(e[1:4]))), d * ca.norm_2(x[ox["omega"][0]:ox["omega"][0] + 3])]
    for tk, lat, rd, l, mb in slosh_terms(s, x, t, th, shape):
        out += [d * ca.asin(ca.fmin(1, ca.norm_2(lat) / l)), d * ca.norm_2(rd) / l]
    return ca.Function("terminal_measures", [x, t, th], [ca.vertcat(*out)])
