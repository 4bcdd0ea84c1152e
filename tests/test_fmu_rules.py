"""The FMU follows the FMI calling sequences and checks its parameters as the mission file does.

Calling sequences: an instance is driven into each state of the standard's state machine (FMI 2.0
sections 3.2.3 and 4.2.4, FMI 3.0 section 2.3) and every probe function is called there through
FMPy; a call the standard allows must succeed, any other must return an error with a log line
naming the function and the state. The expected verdicts are transcribed here from the standard's
tables, independently of ``sloshgen/fmu/rules.py``, which the FMU's C is generated from.

Parameters: a number the mission file refuses (a negative, asymmetric or impossible dry inertia,
knot times that do not increase, a mass or position outside the stated limits) is refused by the
FMU at the end of initialisation, with a log line naming the parameter; a changed number the
mission file takes, the FMU takes too.
"""

import contextlib
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import fmi3  # noqa: E402
from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE  # noqa: E402
from fmpy.model_description import read_model_description  # noqa: E402

from sloshgen import fmu, mission  # noqa: E402
from sloshgen.errors import InputError  # noqa: E402
from sloshgen.mission.dispersions import add_offset  # noqa: E402
from sloshgen.mission.scenario import param_sizes  # noqa: E402
from sloshgen.mission.scenario import parse as parse_scenario  # noqa: E402

HAVE_CC = shutil.which("cc") is not None and shutil.which("make") is not None
pytestmark = pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    m = mission.load()
    out = {}
    for fmi in ("2", "3"):
        f = fmu.build(m, "switch", fmi=fmi)
        d = tmp_path_factory.mktemp(f"fmu{fmi}")
        f.write(d / "o")
        path = d / "o" / f"{f.name}.fmu"
        unzip = d / "unzipped"
        zipfile.ZipFile(path).extractall(unzip)
        out[fmi] = (path, unzip, read_model_description(str(path)))
    return m, out


class Driver:
    """One FMU instance through FMPy's low-level classes, with its log lines collected."""

    def __init__(self, fmus, fmi: str, kind: str):
        _, made = fmus
        self.path, unzip, md = made[fmi]
        self.md, self.fmi, self.kind, self.lines = md, fmi, kind, []
        me = kind == "me"
        ident = (md.modelExchange if me else md.coSimulation).modelIdentifier
        args = dict(guid=md.guid, unzipDirectory=str(unzip), modelIdentifier=ident, instanceName="probe")
        if fmi == "2":
            self.fmu = (FMU2Model if me else FMU2Slave)(**args)
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: self.lines.append(msg.decode()))
            from fmpy.fmi2 import calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, free
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            from ctypes import byref

            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(cb))  # formats FMI 2's variadic message, as FMPy's simulate does
            self._cb = cb
            self.fmu.instantiate(callbacks=cb)
        else:
            self.fmu = (fmi3.FMU3Model if me else fmi3.FMU3Slave)(**args)
            self.fmu.instantiate(logMessage=lambda env, status, cat, msg: self.lines.append(msg.decode()))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.nx = sum(1 for v in md.modelVariables if v.name.startswith("der("))
        self.dt = md.defaultExperiment.stepSize

    def free(self):
        self.fmu.freeInstance()

    # the standard's transitions, as an importer makes them
    def enter_init(self):
        if self.fmi == "2":
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)

    def to(self, state: str):
        """Drive the fresh instance into ``state``."""
        if state == "instantiated":
            return
        self.enter_init()
        if state == "initialization":
            return
        self.fmu.exitInitializationMode()
        if state in ("event", "step"):
            return
        if state == "continuous":
            self.fmu.enterContinuousTimeMode()
            return
        if state == "terminated":
            self.fmu.terminate()
            return
        if state == "error":
            with pytest.raises(Exception):
                self.fmu.setReal([self.vr["burn.dry_mass"]], [2.0]) if self.fmi == "2" else \
                    self.fmu.setFloat64([self.vr["burn.dry_mass"]], [2.0])  # fixed after initialisation
            return
        raise ValueError(state)

    def get(self, refs):
        return self.fmu.getReal(refs) if self.fmi == "2" else self.fmu.getFloat64(refs)

    def set(self, refs, values):
        return self.fmu.setReal(refs, values) if self.fmi == "2" else self.fmu.setFloat64(refs, values)


@contextlib.contextmanager
def driven(fmus, fmi: str, kind: str):
    """A fresh :class:`Driver`, freed whatever the test does with it."""
    d = Driver(fmus, fmi, kind)
    try:
        yield d
    finally:
        d.free()


# probe -> the states the standard allows it in (transcribed from the standard's tables)
PROBES_2 = {
    "setupExperiment": {"instantiated"},
    "enterInitializationMode": {"instantiated"},
    "exitInitializationMode": {"initialization"},
    "terminate": {"event", "continuous", "step"},
    "getReal": {"initialization", "event", "continuous", "step", "terminated", "error"},
    "setReal(input)": {"instantiated", "initialization", "event", "continuous", "step"},
    "enterEventMode": {"event", "continuous"},
    "newDiscreteStates": {"event"},
    "enterContinuousTimeMode": {"event"},
    "completedIntegratorStep": {"continuous"},
    "setTime": {"event", "continuous"},
    "setContinuousStates": {"continuous"},
    "getDerivatives": {"event", "continuous", "terminated", "error"},
    "getContinuousStates": {"initialization", "event", "continuous", "terminated", "error"},
    "doStep": {"step"},
    "reset": {"instantiated", "initialization", "event", "continuous", "step", "terminated", "error"},
}
PROBES_3 = {
    "enterInitializationMode": {"instantiated"},
    "exitInitializationMode": {"initialization"},
    "terminate": {"event", "continuous", "step"},
    "getFloat64": {"initialization", "event", "continuous", "step", "terminated", "error"},
    "setFloat64(input)": {"instantiated", "initialization", "event", "continuous", "step"},
    "enterEventMode": {"continuous"},  # and Step Mode when event mode is used, which this FMU offers not
    "updateDiscreteStates": {"event"},
    "enterContinuousTimeMode": {"event"},
    "completedIntegratorStep": {"continuous"},
    "setTime": {"event", "continuous"},
    "setContinuousStates": {"continuous"},
    "getContinuousStateDerivatives": {"initialization", "event", "continuous", "terminated", "error"},
    "getContinuousStates": {"initialization", "event", "continuous", "terminated", "error"},
    "enterStepMode": set(),  # from Co-Simulation's event mode only
    "doStep": {"step"},
    "reset": {"instantiated", "initialization", "event", "continuous", "step", "terminated", "error"},
}
ME_ONLY = {"enterEventMode", "newDiscreteStates", "updateDiscreteStates", "enterContinuousTimeMode",
           "completedIntegratorStep", "setTime", "setContinuousStates", "getDerivatives",
           "getContinuousStateDerivatives", "getContinuousStates"}
CS_ONLY = {"doStep", "enterStepMode"}


def _call(d: Driver, probe: str):
    from ctypes import POINTER, c_double

    f = d.fmu
    buf = np.zeros(d.nx)
    x = buf.ctypes.data_as(POINTER(c_double))
    if probe == "setupExperiment":
        f.setupExperiment(startTime=0.0)
    elif probe == "enterInitializationMode":
        d.enter_init()
    elif probe in ("getReal", "getFloat64"):
        d.get([d.vr["burn.dry_mass"]])
    elif probe.startswith("set") and probe.endswith("(input)"):
        d.set([d.vr["F_e[0]"]], [1.0])
    elif probe == "setTime":
        f.setTime(0.0)
    elif probe in ("setContinuousStates", "getDerivatives", "getContinuousStateDerivatives", "getContinuousStates"):
        getattr(f, probe)(x, d.nx)
    elif probe == "completedIntegratorStep":
        f.completedIntegratorStep()
    elif probe == "doStep":
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=float(d.dt))
    else:
        getattr(f, probe)()


@pytest.mark.parametrize("fmi", ["2", "3"])
@pytest.mark.parametrize("kind", ["me", "cs"])
def test_every_probe_in_every_state_follows_the_standard(fmus, fmi, kind):
    probes = PROBES_2 if fmi == "2" else PROBES_3
    states = ["instantiated", "initialization"] + (["event", "continuous"] if kind == "me" else ["step"]) + [
        "terminated", "error"]
    wrong = []
    for state in states:
        for probe, allowed in probes.items():
            if (kind == "cs" and probe in ME_ONLY) or (kind == "me" and probe in CS_ONLY):
                continue
            with driven(fmus, fmi, kind) as d:
                d.to(state)
                d.lines.clear()
                try:
                    _call(d, probe)
                    ok = True
                except Exception:
                    ok = False
                expected = state in allowed
                if ok != expected:
                    wrong.append(f"{probe} in {state}: {'accepted' if ok else 'refused'} ({d.lines[-1:]})")
                elif not ok and not any("not allowed in the " + state in ln for ln in d.lines):
                    wrong.append(f"{probe} in {state}: refused without the log line ({d.lines})")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_out_of_order_calls_from_the_probe_are_errors_with_a_log_line(fmus, fmi):
    """The cases reported: exitInitializationMode without enter, doStep after terminate,
    setTime(-100), an unknown value reference."""
    with driven(fmus, fmi, "cs") as d:
        with pytest.raises(Exception):
            d.fmu.exitInitializationMode()
        assert any("ExitInitializationMode: not allowed in the instantiated state" in ln for ln in d.lines), d.lines
    with driven(fmus, fmi, "cs") as d:
        d.to("terminated")
        with pytest.raises(Exception):
            d.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=float(d.dt))
        assert any("DoStep: not allowed in the terminated state" in ln for ln in d.lines), d.lines
        d.fmu.reset()  # reset is allowed anywhere, and starts over
        d.to("step")
        d.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=float(d.dt))
    with driven(fmus, fmi, "me") as d:
        d.to("continuous")
        with pytest.raises(Exception):
            d.fmu.setTime(-100.0)
        assert any("the time must be finite and not before the start" in ln for ln in d.lines), d.lines
    with driven(fmus, fmi, "cs") as d:
        d.to("step")
        with pytest.raises(Exception):
            d.get([10 ** 6])
        assert any("unknown value reference 1000000" in ln for ln in d.lines), d.lines


def test_fmi3_co_simulation_refuses_event_mode_it_does_not_offer(fmus):
    _, made = fmus
    path, unzip, md = made["3"]
    lines = []
    f = fmi3.FMU3Slave(guid=md.guid, unzipDirectory=str(unzip), modelIdentifier=md.coSimulation.modelIdentifier,
                       instanceName="probe")
    with pytest.raises(Exception):
        f.instantiate(eventModeUsed=True, logMessage=lambda env, status, cat, msg: lines.append(msg.decode()))
    assert any("event mode is not offered" in ln for ln in lines), lines


# ---------------------------------------------------------------------------------------------
# Parameters: the mission file's rules, in C
# ---------------------------------------------------------------------------------------------

# (theta name, new value or a function of the scenario's value, the FMU's words)
CASES = [
    ("burn.dry_inertia[0][0]", -5.0, "not positive definite"),
    ("burn.dry_inertia[0][1]", 40.0, "not symmetric"),
    ("burn.dry_inertia[2][2]", lambda v: 40 * v, "triangle inequality"),
    ("burn.dry_inertia[1][1]", 1e19, "outside the stated limits"),
    ("burn.gimbal_deg.t[2]", lambda v: v - 3.0, "must increase strictly"),
    ("burn.dry_mass", 2e9, "outside the stated limits"),
    ("burn.dry_com[0]", 2e9, "outside the stated limits"),
]


def _theta_names(m):
    from sloshgen.dynamics import scenario_functions
    from sloshgen.kernels import prepare

    return list(scenario_functions(prepare(m.vehicle).model, m.scenario("switch")).shape.theta_names)


def _mission_refuses(m, name: str, value: float) -> str | None:
    """The mission file's verdict on scenario switch with theta entry ``name`` = ``value``: the
    refusal's message, or None when it takes it."""
    from sloshgen.mission.dispersions import _get

    raw = m.scenario_table("switch")
    add_offset(raw, name, value - float(_get(raw, name)))  # theta's names are the table's paths
    try:
        parse_scenario("switch", raw, m.vehicle, param_sizes(m.vehicle))
    except InputError as exc:
        return str(exc)
    return None


def _fmu_refuses(fmus, fmi: str, name: str, value: float):
    m, made = fmus
    path = made[fmi][0]
    lines = []

    def logger(*args):
        message = args[-1]
        lines.append(message.decode() if isinstance(message, bytes) else str(message))

    try:
        # FMI's structured names: a[i,j] for theta's a[i][j]
        fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=0.1,
                          start_values={name.replace("][", ","): value}, logger=logger, debug_logging=False)
    except Exception as exc:
        return lines or [f"(no log line: {exc})"]
    return None


@pytest.mark.parametrize("fmi", ["2", "3"])
@pytest.mark.parametrize("name, value, words", CASES, ids=[c[0] + "-" + c[2].split()[0] for c in CASES])
def test_a_number_the_mission_file_refuses_the_fmu_refuses(fmus, fmi, name, value, words):
    m, _ = fmus
    theta0 = dict(zip(_theta_names(m), _theta_values(m)))
    v = value(theta0[name]) if callable(value) else value
    why = _mission_refuses(m, name, v)
    assert why is not None and name.split("[")[0] in why, f"the mission file's verdict: {why}"
    lines = _fmu_refuses(fmus, fmi, name, v)
    assert lines is not None, f"the FMU took {name} = {v}"
    field = name.split("[")[0]
    assert any(field in ln and words in ln for ln in lines), lines


def _theta_values(m):
    from sloshgen.dynamics import scenario_functions
    from sloshgen.kernels import prepare

    return [float(a) for a in np.asarray(scenario_functions(prepare(m.vehicle).model, m.scenario("switch")).theta)]


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_a_number_the_mission_file_takes_the_fmu_takes(fmus, fmi):
    m, _ = fmus
    theta0 = dict(zip(_theta_names(m), _theta_values(m)))
    name = "burn.dry_inertia[2][2]"
    v = theta0[name] * 1.001
    assert _mission_refuses(m, name, v) is None
    assert _fmu_refuses(fmus, fmi, name, v) is None


def test_the_rules_cover_the_reported_fields(fmus):
    from sloshgen.fmu import rules

    m, _ = fmus
    got = {(c.kind, c.what) for c in rules.checks(_theta_names(m))}
    assert {("CK_INERTIA33", "burn.dry_inertia"), ("CK_INCREASING", "burn.gimbal_deg.t"),
            ("CK_RANGE", "burn.dry_mass"), ("CK_RANGE", "burn.dry_com")} <= got
    assert Path(rules.__file__).is_file()
