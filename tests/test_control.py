"""The closed loop ([scenario.NAME.control], docs/control.md): the C engine's controller against the
Python reference to the bit; a rigid body under sampled-data PD against the exact discrete-time
response of the double integrator; the rate filters against scipy.signal; saturation and rate
limits active where expected; the noise reproducible; bad tables refused in one line."""

import math

import numpy as np
import pytest
import scipy.signal

from sloshgen import kernels, mission
from sloshgen.errors import InputError
from sloshgen.simulation import control, results
from sloshgen.simulation import run as sim

VEHICLE = """
[model]
name = "probe_loop"
frame = "body"
attitude = "quaternion"
gravity = "uniform"

[gravity]
g = [0.0, 0.0, 0.0]

[body]
mass = 1000.0
com = [0.0, 0.0, 0.0]
inertia = [[500.0, 0.0, 0.0], [0.0, 800.0, 0.0], [0.0, 0.0, 900.0]]

[[tank]]
name = "t1"
bob_mass = 50.0
length = 0.5
suspension = [1.0, 0.0, 0.0]
rest_direction = [-1.0, 0.0, 0.0]
"""

FULL = """
[scenario.full]
duration = 4.0
integrator = "rk4"
step = 0.002
output_step = 0.01

[scenario.full.initial]
attitude_deg = [3.0, 2.0, -1.0]
omega = [0.01, -0.02, 0.005]
deflection_deg = { t1 = [4.0, 30.0] }

[scenario.full.inputs]
R = [500.0, 0.0, 0.0]

[scenario.full.control]
rate_hz = 25.0
delay = 1
start_s = 0.5
target_deg = { t = [0.0, 2.0], value = [[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]], interpolation = "hold" }
kp = [500.0, 800.0, 900.0]
ki = [50.0, 80.0, 90.0]
kd = [1000.0, 1600.0, 1800.0]
integral_limit = [0.01, 0.01, 0.01]

[[scenario.full.control.filter]]
type = "lowpass"
hz = 5.0

[[scenario.full.control.filter]]
type = "notch"
hz = 0.6
zeta = 0.4
depth = 0.05

[scenario.full.control.actuator]
max = [20.0, 25.0, 30.0]
rate_max = [100.0, 100.0, 100.0]
tau = 0.05

[scenario.full.control.sensor]
rate_bias = [1e-4, -2e-4, 0.0]
rate_noise = [1e-3, 1e-3, 2e-3]
seed = 42
"""

RIGID = """
[scenario.rigid]
duration = 6.0
output_step = 0.02
rtol = 1e-12
atol = 1e-14

[scenario.rigid.initial]
attitude_deg = [0.0, 0.05, 0.0]

[scenario.rigid.parameters]
m_t1 = 1e-6

[scenario.rigid.control]
rate_hz = 50.0
kp = [0.0, 800.0, 0.0]
kd = [0.0, 960.0, 0.0]
"""


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    path = tmp_path_factory.mktemp("loop") / "loop.toml"
    path.write_text(VEHICLE + FULL + RIGID, encoding="utf-8")
    m = mission.load(path)
    return m, kernels.prepare(m.vehicle)


def test_the_c_engine_controller_gives_the_python_reference_bits(loop):
    """Every part at once (a held target program, PID with a clamped integral, a low-pass and a
    notch, bias and noise, saturation, rate limit, lag, one-sample delay): rk4 to the bit,
    DOP853 (scipy's against the engine's) to round-off."""
    m, k = loop
    sc = m.scenario("full")
    c = sim.run(m.vehicle, sc, kernels=k, engine="c")
    p = sim.run(m.vehicle, sc, kernels=k, engine="python")
    assert c.engine is not None and p.engine is None
    assert np.array_equal(c.trajectory.x, p.trajectory.x)
    assert np.array_equal(c.trajectory.held, p.trajectory.held)
    assert np.abs(c.trajectory.held[:, :3]).max() > 1.0  # the loop did act
    t = c.trajectory.t  # from start_s = 0.5 s on (delay = 1: the first command applies one sample later)
    assert np.all(c.trajectory.held[t <= 0.5 + 1 / 25.0, :3] == 0.0) and np.any(c.trajectory.held[t > 0.6, :3] != 0.0)
    sc = m.scenario("full", integrator="dop853")
    c = sim.run(m.vehicle, sc, kernels=k, engine="c")
    p = sim.run(m.vehicle, sc, kernels=k, engine="python")
    assert np.abs(c.trajectory.x - p.trajectory.x).max() < 1e-9
    assert np.abs(c.trajectory.held - p.trajectory.held).max() < 1e-7


def test_a_rigid_body_under_sampled_pd_follows_the_exact_discrete_response(loop):
    """Pitch of a (nearly) rigid body, J theta'' = u, u held over each sample: the exact ZOH
    discretisation x_{k+1} = A x_k + B u_k, u_k = -(kp e_k + kd omega_k), a linear recursion
    computed here by numpy, against the C engine's nonlinear run (e = 2 sin(theta / 2): 1e-7
    of the amplitude at 0.05 deg)."""
    m, k = loop
    sc = m.scenario("rigid")
    r = sim.run(m.vehicle, sc, kernels=k, engine="c")
    d = results.evaluate(r, k.external("invariants"))
    J, kp, kd, T = 800.0, 800.0, 960.0, 1.0 / 50.0
    A = np.array([[1.0, T], [0.0, 1.0]])
    B = np.array([T * T / (2 * J), T / J])
    x = np.array([math.radians(0.05), 0.0])
    pitch = [x[0]]
    for _ in range(int(round(sc.duration / T))):
        u = -(kp * x[0] + kd * x[1])  # small angle: e = theta to 1e-7
        x = A @ x + B * u
        pitch.append(x[0])
    t = d.get("t")
    every = int(round(T / sc.output_step))
    got = np.radians(d.get("pitch"))[::every]
    amp = math.radians(0.05)
    assert got.size == len(pitch)
    assert np.abs(got - np.array(pitch)).max() < 1e-6 * amp
    # the response is the second-order one of the gains: wn = sqrt(kp / J), zeta = kd / (2 sqrt(kp J))
    wn, zeta = math.sqrt(kp / J), kd / (2 * math.sqrt(kp * J))
    poles = np.log(np.linalg.eigvals(A - np.outer(B, [kp, kd]))) / T
    assert abs(abs(poles[0]) - wn) < 0.02 * wn and abs(-poles[0].real / abs(poles[0]) - zeta) < 0.02
    assert t[-1] == pytest.approx(6.0)


def test_the_rate_filters_are_tustin_with_prewarping_as_scipy_computes_it():
    """Our biquad coefficients against scipy.signal.bilinear of the analog filter at the
    prewarped sample rate K / 2, and the controller's filter loop against scipy.signal.lfilter."""
    T = 1.0 / 40.0
    for kind, hz, zeta, depth in (("lowpass", 3.0, 0.5, 0.0), ("notch", 0.7, 0.3, 0.0), ("notch", 4.0, 0.8, 0.2)):
        w = 2 * math.pi * hz
        if kind == "lowpass":
            b_s, a_s = [w], [1.0, w]
        else:
            b_s, a_s = [1.0, 2 * depth * zeta * w, w * w], [1.0, 2 * zeta * w, w * w]
        K = w / math.tan(w * T / 2)
        bz, az = scipy.signal.bilinear(b_s, a_s, fs=K / 2)
        b0, b1, b2, a1, a2 = control.biquad(kind, hz, zeta, depth, T)
        n = len(bz)
        assert np.allclose([b0, b1, b2][:n], bz, rtol=1e-12, atol=1e-14)
        assert np.allclose([1.0, a1, a2][:n], az, rtol=1e-12, atol=1e-14)
        # the discrete response at the filter's frequency is the analog one's (prewarping)
        _, hd = scipy.signal.freqz([b0, b1, b2], [1.0, a1, a2], worN=[w * T])
        _, ha = scipy.signal.freqs(b_s, a_s, worN=[w])
        assert abs(hd[0] - ha[0]) < 1e-12
    # the controller's cascade (kd = 1: u = -filtered rate) is lfilter's
    names = ["control.rate_hz", *(f"control.{g}[{i}]" for g in ("kp", "ki", "kd", "integral_limit") for i in range(3)),
             *(f"control.filter[0].{f}" for f in ("hz", "zeta", "depth")),
             *(f"control.filter[1].{f}" for f in ("hz", "zeta", "depth")),
             *(f"control.actuator.{g}[{i}]" for g in ("max", "rate_max") for i in range(3)), "control.actuator.tau",
             *(f"control.sensor.{g}[{i}]" for g in ("rate_bias", "rate_noise") for i in range(3)), "control.sensor.seed",
             "control.start_s"]
    vals = [40.0, 0, 0, 0, 0, 0, 0, 1, 1, 1, math.inf, math.inf, math.inf, 3.0, 0.5, 0.0, 0.7, 0.3, 0.1,
            *[math.inf] * 6, 0.0, *[0.0] * 6, 0.0, 0.0]
    ctl = control.Controller(tuple(names), np.array(vals), ("lowpass", "notch"), 0, False)
    rng = np.random.default_rng(3)
    w_in = rng.normal(size=(200, 3))
    out = np.array([ctl.sample(j, j * T, [0, 0, 0, *w_in[j]])[:3] for j in range(200)])
    ref = w_in
    for kind, hz, zeta, depth in (("lowpass", 3.0, 0.5, 0.0), ("notch", 0.7, 0.3, 0.1)):
        b0, b1, b2, a1, a2 = control.biquad(kind, hz, zeta, depth, T)
        ref = scipy.signal.lfilter([b0, b1, b2], [1.0, a1, a2], ref, axis=0)
    assert np.allclose(out, -ref, rtol=1e-12, atol=1e-14)


def test_saturation_and_rate_limit_are_active_where_expected(loop):
    m, k = loop
    raw = m.scenario_table("full")
    raw["control"] = dict(raw["control"], delay=0, actuator={"max": [0.5, 1.0, 1.5], "rate_max": [5.0, 5.0, 5.0]},
                          sensor={})
    raw["control"].pop("filter")
    sc = mission.scenario.parse("sat", raw, m.vehicle, mission.scenario.param_sizes(m.vehicle))
    r = sim.run(m.vehicle, sc, kernels=k, engine="c")
    held = r.trajectory.held[1:, :3]
    T = 1.0 / 25.0
    assert np.all(np.abs(held) <= np.array([0.5, 1.0, 1.5]) + 1e-12)
    for i, mx in enumerate((0.5, 1.0, 1.5)):
        assert np.isclose(np.abs(held[:, i]).max(), mx)  # the saturation is reached
    steps = np.abs(np.diff(held, axis=0))
    assert steps.max() <= 5.0 * T * (1 + 1e-9) and np.isclose(steps.max(), 5.0 * T)  # and the rate limit
    # the ideal actuator of the same law asks for far more
    raw["control"] = dict(raw["control"], actuator={})
    sc = mission.scenario.parse("ideal", raw, m.vehicle, mission.scenario.param_sizes(m.vehicle))
    ideal = sim.run(m.vehicle, sc, kernels=k, engine="c").trajectory.held[1:, :3]
    assert np.abs(ideal).max() > 10.0


def test_the_noise_is_seeded_reproducible_and_standard_normal(loop):
    draws = np.array([control.gauss(7.0, j, i) for j in range(4000) for i in range(3)])
    assert abs(draws.mean()) < 0.05 and abs(draws.std() - 1.0) < 0.03
    assert control.gauss(7.0, 5, 1) == control.gauss(7.0, 5, 1) != control.gauss(8.0, 5, 1)
    m, k = loop
    raw = m.scenario_table("full")
    a = sim.run(m.vehicle, m.scenario("full"), kernels=k).trajectory.x
    raw["control"]["sensor"] = dict(raw["control"]["sensor"], seed=43)
    sc = mission.scenario.parse("seed", raw, m.vehicle, mission.scenario.param_sizes(m.vehicle))
    b = sim.run(m.vehicle, sc, kernels=k).trajectory.x
    assert np.array_equal(a, sim.run(m.vehicle, m.scenario("full"), kernels=k).trajectory.x)
    assert not np.array_equal(a, b)


@pytest.mark.parametrize("edit, field", [
    ({"rate_hz": -5.0}, "control.rate_hz: must be positive"),
    ({"rate_hz": 30.0}, "control.rate_hz: the sample period"),  # 1/30 s is not a multiple of 2 ms
    ({"delay": 2}, "control.delay: expected 0 or 1"),
    ({"delay": 1.0}, "control.delay: expected 0 or 1"),
    ({"acts_on": "gimbal"}, "control.acts_on: gimbal needs a burn"),
    ({"acts_on": "wheels"}, "control.acts_on: expected one of moment, gimbal"),
    ({"kp": [1.0, -2.0, 3.0]}, "control.kp[1]: must not be negative"),
    ({"filter": [{"type": "notch", "hz": 20.0}]}, "control.filter[0].hz: 20 Hz is not below the Nyquist"),
    ({"filter": [{"type": "lowpass", "hz": 2.0, "zeta": 0.3}]}, "control.filter[0].zeta: a lowpass filter has"),
    ({"filter": [{"type": "notch", "hz": 2.0, "depth": 1.5}]}, "control.filter[0].depth"),
    ({"actuator": {"tau": -1.0}}, "control.actuator.tau: must not be negative"),
    ({"sensor": {"seed": 1.5}}, "control.sensor.seed: expected an integer"),
    ({"gains": 3.0}, "control.gains: unknown key"),
    ({"law": "state_feedback"}, "control.kp: a state_feedback law has no kp"),
    ({"states": ["theta_x"]}, "control.states: only a state_feedback law takes states"),
    ({"law": "state_feedback", "kp": None, "ki": None, "kd": None, "integral_limit": None,
      "states": ["theta_x", "theta_y", "theta_z", "omega_x", "omega_y", "omega_z", "t1_defl_y", "t1__defl_z"]},
     "control.states[7]: expected 't1_defl_z', got 't1__defl_z'"),
])
def test_a_bad_control_table_is_refused_in_one_line(loop, edit, field):
    m, _ = loop
    raw = m.scenario_table("full")
    raw["control"] = {k: v for k, v in dict(raw["control"], **edit).items() if v is not None}
    with pytest.raises(InputError) as exc:
        mission.scenario.parse("full", raw, m.vehicle, mission.scenario.param_sizes(m.vehicle))
    msg = str(exc.value)
    assert f"scenario.full.{field}" in msg and "\n" not in msg


def test_cvodes_is_refused_for_a_closed_loop(loop):
    m, _ = loop
    with pytest.raises(InputError, match=r"scenario\.full\.integrator: a closed-loop scenario"):
        m.scenario("full", integrator="cvodes")


LINEAR = """
[scenario.lin]
duration = 8.0
output_step = 0.04
rtol = 1e-12
atol = 1e-14

[scenario.lin.initial]
attitude_deg = [0.01, -0.02, 0.015]

[scenario.lin.inputs]
R = [500.0, 0.0, 0.0]

[scenario.lin.parameters]
c_t1 = 0.05

[scenario.lin.control]
rate_hz = 25.0
delay = 1
kp = [400.0, 700.0, 800.0]
ki = [40.0, 70.0, 80.0]
kd = [900.0, 1500.0, 1700.0]

[[scenario.lin.control.filter]]
type = "lowpass"
hz = 4.0

[[scenario.lin.control.filter]]
type = "notch"
hz = 0.9
zeta = 0.5
depth = 0.1

[scenario.lin.control.actuator]
tau = 0.08

[condition.lin]
scenario = "lin"
attitude_deg = [0.0, 0.0, 0.0]
"""


@pytest.fixture(scope="module")
def linear_loop(tmp_path_factory):
    from sloshgen.linearize import linearize

    path = tmp_path_factory.mktemp("linloop") / "loop.toml"
    path.write_text(VEHICLE.replace("frame = \"body\"", "frame = \"body\"\ndamping = true") + LINEAR, encoding="utf-8")
    m = mission.load(path)
    return m, linearize(m, "lin")


def test_the_closed_loop_linear_model_is_the_nonlinear_loop_at_small_amplitude(linear_loop):
    """The discrete closed loop (plant on the manifold, lag, filters, integral, delay) propagated
    from the scenario's initial attitude error, against the nonlinear closed loop in the C engine:
    every attitude and rate component at every sample, to 1e-3 of the amplitude (the nonlinearity
    at 0.02 deg is 3e-4 of it). So every closed-loop pole is the nonlinear loop's."""
    m, lin = linear_loop
    cl = lin.closed
    assert cl is not None and cl.stable
    sc = m.scenario("lin")
    k = kernels.prepare(m.vehicle)
    r = sim.run(m.vehicle, sc, kernels=k, engine="c")
    d = results.evaluate(r, k.external("invariants"))
    err = np.radians(np.array([d.get(f"attitude_error[{j}]") for j in range(3)]).T)
    X = np.zeros(cl.A.shape[0])
    e0 = err[0]  # e = 2 q_v of R(dtheta), q = (1, dtheta / 2) / norm: the linear model's dtheta at t = 0
    X[0:3] = e0 / np.sqrt(1 - e0 @ e0 / 4)
    ang = np.radians(sc.initial["attitude_deg"])
    every = int(round(sc.control.period / sc.output_step))
    n = int(round(sc.duration * sc.control.rate_hz))
    lin_theta, lin_rate = [], []
    for _ in range(n + 1):
        lin_theta.append(X[0:3].copy())
        lin_rate.append(X[3:6].copy())
        X = cl.A @ X
    err = err[::every]
    rate = np.radians(np.array([d.get(f"omega_body[{j}]") for j in range(3)]).T)[::every]
    amp = np.abs(ang).max()
    assert np.abs(err - np.array(lin_theta)).max() < 1e-3 * amp
    assert np.abs(rate - np.array(lin_rate)).max() < 1e-3 * amp
    # and the loop did something: the error decays by a factor of 5 or more in 8 s
    assert np.abs(err[-1]).max() < 0.2 * amp


def test_the_gain_margin_is_where_a_closed_loop_pole_reaches_the_unit_circle(linear_loop):
    """Scaled by its gain margin, loop i's closed loop has a pole on |z| = 1: stable 2 % below,
    unstable 2 % above (eigenvalues, independent of the frequency sweep)."""
    _, lin = linear_loop
    cl = lin.closed
    for i in cl.channels:
        gm = cl.margins["xyz"[i]]["gain_margin"]
        assert gm is not None and gm > 1.0
        Ai, Bi, Ci = cl.loop_gain(i)
        rho = [np.max(np.abs(np.linalg.eigvals(Ai - f * gm * Bi @ Ci))) for f in (0.98, 1.0, 1.02)]
        assert rho[0] < 1.0 < rho[2] and abs(rho[1] - 1.0) < 1e-6


def test_the_margins_are_python_controls_on_the_loops_frequency_response(linear_loop):
    """python-control's margins of its own frequency response of L_i (an FRD on a dense grid)
    against ours (its state-space method misplaces crossings when L has poles on |z| = 1)."""
    import control as pyct

    _, lin = linear_loop
    cl = lin.closed
    for i in cl.channels:
        Ai, Bi, Ci = cl.loop_gain(i)
        L = pyct.ss(Ai, Bi, Ci, np.zeros((1, 1)), cl.period)
        w = np.logspace(-3, np.log10(np.pi / cl.period * 0.999999), 20000)
        gm, pm, _, wpc, wgc, _ = pyct.stability_margins(pyct.frd(L, w))
        ours = cl.margins["xyz"[i]]
        assert pm == pytest.approx(ours["phase_margin_deg"], abs=0.05)
        assert wgc / (2 * np.pi) == pytest.approx(ours["phase_margin_at_hz"], rel=1e-3)
        assert gm == pytest.approx(ours["gain_margin"], rel=1e-3)


MONTECARLO = """
[montecarlo]
scenario = "mc"
batch = 4

[[montecarlo.dispersion]]
target = "control.kp[1]"
distribution = "normal"
sigma = 100.0

[[montecarlo.dispersion]]
target = "control.filter[0].hz"
distribution = "uniform"
low = -1.0
high = 1.0

[[montecarlo.dispersion]]
target = "control.sensor.rate_noise[1]"
distribution = "uniform"
low = 0.0
high = 1e-3
"""


def test_a_closed_loop_monte_carlo_disperses_gains_filters_and_noise(loop, tmp_path):
    """Gains, a filter's frequency and the sensor's noise as dispersion targets; each run its own
    noise (seed + 1 + run index); every run of the batch engine is the single-run engine's."""
    from sloshgen import montecarlo

    mc = FULL.replace("[scenario.full", "[scenario.mc").replace('duration = 4.0', 'duration = 2.0')
    path = tmp_path / "mc.toml"
    path.write_text(VEHICLE + mc + MONTECARLO, encoding="utf-8")
    m = mission.load(path)
    res = montecarlo.monte_carlo(m, tmp_path / "out", runs=6, seed=3, resources=montecarlo.Resources(workers=0))
    t = res.outcome.table.to_pydict()
    assert t["status"] == ["ok"] * 6
    kp = t["d:control.kp[1]"]
    assert len(set(kp)) == 6
    # run 2 again by itself: its dispersed table, its own seed
    raw = m.nominal_table(m.dispersions())
    raw["control"]["kp"][1] += kp[2]
    raw["control"]["filter"][0]["hz"] += t["d:control.filter[0].hz"][2]
    raw["control"]["sensor"]["rate_noise"][1] += t["d:control.sensor.rate_noise[1]"][2]
    raw["control"]["sensor"]["seed"] = 42 + 1 + 2
    sc = mission.scenario.parse("mc", raw, m.vehicle, mission.scenario.param_sizes(m.vehicle))
    r = sim.run(m.vehicle, sc, kernels=kernels.prepare(m.vehicle))
    d = results.evaluate(r, kernels.prepare(m.vehicle).external("invariants"))
    assert t["omega_body_1_deg_s"][2] == pytest.approx(d.get("omega_body[1]")[-1], rel=1e-12, abs=1e-15)
    assert t["omega_body_1_deg_s"][2] != pytest.approx(t["omega_body_1_deg_s"][3], rel=1e-6)


def test_the_builtin_rigid_tvc_design_destabilises_a_slosh_mode_and_the_notches_restore_it():
    """docs/control.md's worked example, from the built-in mission: linear (the closed loop's
    slosh mode of negative damping, then none with the notches) and nonlinear (the deflection
    grows over the burn without them, stays bounded with them)."""
    from sloshgen.linearize import linearize

    m = mission.load()
    rigid, notched = linearize(m, "tvc_rigid").closed, linearize(m, "tvc").closed
    assert not rigid.stable and notched.stable
    worst = min(rigid.modes, key=lambda md: md["damping_ratio"])
    assert worst["damping_ratio"] < -0.005 and 0.45 < worst["frequency_hz"] < 0.55
    assert min(md["damping_ratio"] for md in notched.modes) > 0
    k = kernels.prepare(m.vehicle)
    peak = {}
    for name in ("tvc_rigid", "tvc"):
        r = sim.run(m.vehicle, m.scenario(name, duration=50.0), kernels=k)
        d = results.evaluate(r, k.external("invariants"))
        t, defl = d.get("t"), d.get("deflection_oxidizer")
        peak[name] = (defl[(t > 10) & (t < 20)].max(), defl[t > 40].max())
    assert peak["tvc_rigid"][1] > 2.0 * peak["tvc_rigid"][0]  # growing
    assert peak["tvc"][1] < 1.2 * peak["tvc"][0] and peak["tvc"][1] < 0.5 * peak["tvc_rigid"][1]


def test_a_state_feedback_lqr_is_the_linear_closed_loop_and_the_same_bits_in_python(linear_loop, tmp_path):
    """An LQR designed with python-control on `sloshgen linearize`'s model (its states without the
    velocity, the tank's coordinates included) as [scenario.NAME.control] law = "state_feedback":
    the nonlinear closed loop from an attitude error and a slosh deflection follows the discrete
    linear closed loop to 1e-3 of the amplitude, and the C engine's controller is the Python
    reference's to the bit (rk4)."""
    import control as pyct

    m, lin = linear_loop
    keep = [k for k, n in enumerate(lin.states) if not n.startswith("v_")]
    A = lin.A[np.ix_(keep, keep)]
    B = lin.B[np.ix_(keep, [lin.inputs.index(f"T_e_{a}") for a in "xyz"])]
    states = [lin.states[k] for k in keep]
    T = 1.0 / 25.0  # a sampled-data design: the LQR of the plant discretised by the zero-order hold
    n = A.shape[0]
    from scipy.linalg import expm

    E = expm(np.block([[A, B], [np.zeros((3, n + 3))]]) * T)
    K, _, _ = pyct.dlqr(E[:n, :n], E[:n, n:], np.diag([1e4] * 3 + [1e3] * 3 + [1e2] * (n - 6)), np.eye(3) * 1e-2)
    rows = "[" + ", ".join("[" + ", ".join(repr(float(a)) for a in row) + "]" for row in K) + "]"
    text = (VEHICLE.replace('frame = "body"', 'frame = "body"\ndamping = true') + LINEAR
            + LINEAR.replace("[scenario.lin", "[scenario.sf").replace("[condition.lin]", "[condition.sf]")
            .replace('scenario = "lin"', 'scenario = "sf"'))
    sf = text[text.index("[scenario.sf.control]"):text.index("[condition.sf]")]
    text = text.replace(sf, f"""[scenario.sf.control]
rate_hz = 25.0
law = "state_feedback"
states = {states!r}
gain = {rows}

""".replace("'", '"'))
    text = text.replace("[scenario.sf.initial]\n", "[scenario.sf.initial]\ndeflection_deg = { t1 = [0.02, 90.0] }\n")
    path = tmp_path / "sf.toml"
    path.write_text(text, encoding="utf-8")
    ms = mission.load(path)
    from sloshgen.linearize import linearize

    cl = linearize(ms, "sf").closed
    assert cl.stable and cl.channels == [0, 1, 2]
    sc = ms.scenario("sf")
    k = kernels.prepare(ms.vehicle)
    r = sim.run(ms.vehicle, sc, kernels=k, engine="c")
    d = results.evaluate(r, k.external("invariants"))
    err = np.radians(np.array([d.get(f"attitude_error[{j}]") for j in range(3)]).T)
    # the linear model's state at t = 0 from the nonlinear one: the attitude from e, the tank's
    # coordinates from the deflection (about z of 0.02 deg: alpha = 0, beta = tan(0.02 deg))
    X = np.zeros(cl.A.shape[0])
    e0 = err[0]
    X[0:3] = e0 / np.sqrt(1 - e0 @ e0 / 4)
    meas = np.array(r.functions.shape.measure(0.0, r.trajectory.x[0], r.functions.theta)).ravel()
    X[6:10] = meas[6:10]
    assert abs(meas[6]) < 1e-12 and abs(meas[7]) == pytest.approx(np.tan(np.radians(0.02)), rel=1e-9)
    every = int(round(sc.control.period / sc.output_step))
    pred = []
    for _ in range(int(round(sc.duration * sc.control.rate_hz)) + 1):
        pred.append(X[0:6].copy())
        X = cl.A @ X
    pred = np.array(pred)
    rate = np.radians(np.array([d.get(f"omega_body[{j}]") for j in range(3)]).T)
    amp = max(np.abs(err).max(), np.abs(rate).max())
    assert np.abs(err[::every] - pred[:, 0:3]).max() < 1e-3 * amp
    assert np.abs(rate[::every] - pred[:, 3:6]).max() < 1e-3 * amp
    bits = ms.scenario("sf", integrator="rk4")
    assert np.array_equal(sim.run(ms.vehicle, bits, kernels=k, engine="c").trajectory.x,
                          sim.run(ms.vehicle, bits, kernels=k, engine="python").trajectory.x)
