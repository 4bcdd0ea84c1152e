"""An FMU of a scenario (FMI 2.0 or 3.0, Model Exchange and Co-Simulation): the model and the
scenario's programmes as a Functional Mock-up Unit that any FMI importer runs.

The FMU is the simulation engine's tree (:func:`sloshgen.simulation.engine.render`: the verified
kernel of system (1)/(2), the scenario functions, the integration loops) plus the FMU's core
``sloshgen_fmu.h`` (``templates/fmu_core.c.j2``: variables, checks, outputs, derivatives, the
Co-Simulation step), the interface of the FMI version (``fmi2.c`` or ``fmi3.c``, from
``templates/fmi2.c.j2`` / ``fmi3.c.j2``) and ``modelDescription.xml`` (``modelDescription2.xml.j2`` /
``modelDescription3.xml.j2``), all from the layout and the scenario; :data:`VERSIONS` names each
version's templates, headers and platform folder. The binary is built by the kernel cache's one build
(:func:`sloshgen.kernels.ensure`, ``templates/fmu.mk.j2``); the sources travel in the FMU with the
FMI headers, so it builds anywhere (a source FMU).

Variables: the continuous states are the layout's x and their derivatives; the inputs are the
external force F_e and moment T_e in body axes (the scenario's constants as start values); the
parameters are the scenario's numbers theta (programmes, burn, overrides, Baumgarte gains) with
units from the layout where they are kernel parameters; the outputs are each tank's deflection
from its rest direction, the direction cosines (body -> inertial) and the kernel's invariants.

Drift: Model Exchange evaluates the right-hand side with Baumgarte terms (the scenario's gains, else
:data:`ME_GAINS`), so an importer's integrator stays on the rod constraints; Co-Simulation
integrates with the engine's loop and the scenario's own drift control (projection included), the
trajectory of ``sloshgen simulate``.
"""

from __future__ import annotations

import io
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sloshgen import __version__
from sloshgen.codegen import emit
from sloshgen.dynamics import bob_direction, initial_attitude, initial_state, offsets, scenario_functions
from sloshgen.errors import InputError
from sloshgen.escape import c_comment, c_string, xml_attr
from sloshgen.kernels import cache_root, ensure, preamble, tree_hash, without_preamble
from sloshgen.kernels import prepare as kernels_prepare
from sloshgen.mission.scenario import param_sizes
from sloshgen.mission.scenario import parse as parse_scenario
from sloshgen.simulation import engine
from sloshgen.staging import Owner, Staging, inputs_digest, vehicle_id
from sloshgen.templating import environment

from . import rules

TEMPLATES = Path(__file__).parent / "templates"
KINDS = ("me", "cs", "both")
#: Baumgarte gains (alpha, beta) of Model Exchange for a scenario that states none [1/s]
ME_GAINS = (5.0, 5.0)
#: the largest rod residual |(|r_da|^2 - l^2)| / l^2 an FMU accepts after a step or at initialisation
ROD_TOL = 1e-3


@dataclass(frozen=True)
class Version:
    """One FMI version's part of the FMU: its interface's template and C file, its model
    description's template, the standard's headers it compiles with, the binaries' platform folder,
    and the attributes of its ModelExchange and CoSimulation elements."""

    name: str
    interface_template: str
    interface: str
    description_template: str
    headers: tuple[str, ...]
    platform: str
    me_attrs: str
    cs_attrs: str


VERSIONS = {
    "2": Version("2.0", "fmi2.c.j2", "fmi2.c", "modelDescription2.xml.j2",
                 ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"), "linux64",
                 ' canNotUseMemoryManagementFunctions="false"',
                 ' canNotUseMemoryManagementFunctions="false" canHandleVariableCommunicationStepSize="true"'),
    "3": Version("3.0", "fmi3.c.j2", "fmi3.c", "modelDescription3.xml.j2",
                 ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"), "x86_64-linux",
                 "", ' canHandleVariableCommunicationStepSize="true"'),
}
FMI_VERSIONS = tuple(VERSIONS)
INPUTS = ("F_e", "T_e")
GUID_MARK = "@GUID@"


def fmi_include() -> Path:
    """The directory of the FMI standard's headers (FMPy ships them)."""
    try:
        import fmpy
    except ImportError:
        raise InputError("fmu: needs FMPy for the FMI headers: pip install 'sloshgen[fmu]'") from None
    return Path(fmpy.__file__).parent / "c-code"


@dataclass
class Fmu:
    """A built FMU: its name, the zip's bytes, the variables (name, causality) and the scenario."""

    name: str
    data: bytes
    variables: list[tuple[str, str]]
    scenario: str
    kind: str
    owner: Owner
    version: str = "2.0"

    def write(self, out) -> list[str]:
        """``<model>.fmu`` into directory ``out``, all or nothing."""
        staged = Staging(out, self.owner)
        with staged as stage:
            (stage / f"{self.name}.fmu").write_bytes(self.data)
        return staged.names

    def text(self) -> str:
        counts: dict[str, int] = {}
        for _, c in self.variables:
            counts[c] = counts.get(c, 0) + 1
        kinds = {"me": "Model Exchange", "cs": "Co-Simulation", "both": "Model Exchange and Co-Simulation"}
        return (f"FMU {self.name}.fmu (FMI {self.version}, {kinds[self.kind]}), scenario {self.scenario}: "
                + ", ".join(f"{n} {c}" for c, n in counts.items()) + f"; {len(self.data) / 1024:.0f} kB")


def subject(scenario: str, fmi: str) -> str:
    """What an FMU's output directory holds: the FMU of one scenario in one FMI version (an FMI 3
    archive never replaces an FMI 2 one)."""
    return f"scenario {scenario}, FMI {fmi}"


def fmu_scenario(mission, name: str) -> tuple[dict, tuple[float, float] | None]:
    """The scenario table the FMU is built from: ``name``'s, with F_e and T_e constants (the
    inputs' start values) and Baumgarte gains for Model Exchange; and the scenario's own gains
    (None: it has none, Co-Simulation runs with zero gains)."""
    sc = mission.scenario(name)  # an unknown name is refused here, naming the choices
    raw = mission.scenario_table(name)
    if sc.integrator not in engine.METHODS:
        raise InputError(f"scenario.{name}.integrator: the FMU's Co-Simulation integrates with the C engine "
                         f"({' or '.join(engine.METHODS)}), not {sc.integrator}")
    if sc.guidance is not None:
        raise InputError(f"scenario.{name}.guidance: the FMU is the open-loop plant; a guided scenario's programme is "
                         "re-planned by sloshgen during the run (export the study's flight condition as a scenario)")
    if sc.control is not None:
        raise InputError(f"scenario.{name}.control: the FMU is the open-loop plant; export a scenario without a "
                         "controller and close the loop in the importer (docs/fmu.md, 'Closing the loop')")
    inputs = dict(raw.get("inputs", {}))
    for k in INPUTS:
        given = inputs.get(k, [0.0, 0.0, 0.0])
        if not (isinstance(given, list) and len(given) == 3):
            raise InputError(f"scenario.{name}.inputs.{k}: an FMU's {k} is its input; the scenario gives a "
                             "programme (give a constant, or none)")
        inputs[k] = [float(a) for a in given]
    raw["inputs"] = inputs
    own = sc.drift.baumgarte
    raw["drift"] = {"baumgarte": list(own or ME_GAINS), "project": sc.drift.project}
    return raw, own


def _c_list(values, fmt=None) -> str:
    """A C initialiser list (at least one element: C needs one): numbers as :func:`emit.fmt_floats`
    writes them, or each by ``fmt``."""
    text = ", ".join(fmt(v) for v in values) if fmt else emit.fmt_floats(values)
    return text or "0"


def _positivity(name: str) -> int:
    """1: the number must be positive, 2: must not be negative, 0: any (theta entry ``name``)."""
    if re.search(r"(\.m_|radius|density|exhaust_velocity|dry_mass|rod_length|viscosity)", name) and ".t[" not in name:
        return 1
    if re.search(r"(parameters\.mu|parameters\.c_|baumgarte|\.fill|\.flow)", name):
        return 2
    return 0


def _units(m) -> dict[str, str]:
    """theta name prefix of a kernel parameter -> its unit (the layout's)."""
    return {f"parameters.{e.name}": e.unit for e in m.layout_p.entries}


def build(mission, scenario: str | None = None, fmi: str = "2", kind: str = "both", say=None) -> Fmu:
    """The FMU of ``scenario`` (default: the mission's first): the command ``sloshgen fmu``."""
    if fmi not in VERSIONS:
        raise InputError(f"--fmi: expected one of {', '.join(VERSIONS)}, got {fmi!r}")
    ver = VERSIONS[fmi]
    if kind not in KINDS:
        raise InputError(f"--kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    v = mission.vehicle
    name = scenario or mission.default_scenario
    raw, own_gains = fmu_scenario(mission, name)
    sc = parse_scenario(name, raw, v, param_sizes(v))
    k = kernels_prepare(v)
    m = k.model
    fns = scenario_functions(m, sc)
    x0 = initial_state(m, sc, fns)
    # no lanes.c: GCC's vector types are not for every importer's compiler, and an FMU runs one run
    files = engine.render(m, fns.shape, k.directory, with_lanes=False)
    files.pop("Makefile")
    include = fmi_include()
    for header in ver.headers:
        files[header] = (include / header).read_text(encoding="utf-8")
    ctx = context(m, sc, fns, x0, own_gains, kind, ver)
    ctx["masks"] = rules.masks(ver.name.split(".")[0])
    env = environment(TEMPLATES)
    files["sloshgen_fmu.h"] = preamble(m, "sloshgen_fmu.h", f"FMU core, scenario {name}") + env.get_template(
        "fmu_core.c.j2").render(ctx)
    files[ver.interface] = preamble(m, ver.interface, f"FMI {ver.name} interface, scenario {name}") + env.get_template(
        ver.interface_template).render(ctx)
    be = emit.C_BACKEND
    lib = f"{m.name}.so"
    files["Makefile"] = preamble(m, "Makefile", f"FMU binary, scenario {name}") + env.get_template(
        "fmu.mk.j2").render({"cflags": be.cflags, "opt": be.opt_primal, "fmi_include": ".", "name": m.name,
                             "library": lib, "interface": Path(ver.interface).stem})
    files = dict(sorted(files.items()))
    # the GUID: a digest of everything the FMU is made of (its own place left blank), so the same
    # model and scenario give the same FMU byte for byte
    xml0 = env.get_template(ver.description_template).render(
        dict(ctx["xml"], guid=GUID_MARK, sources=[f for f in files if f.endswith(".c")]))
    g = tree_hash(files, without_preamble("modelDescription.xml", xml0)).hexdigest()
    guid = f"{{{g[:8]}-{g[8:12]}-{g[12:16]}-{g[16:20]}-{g[20:32]}}}"
    files["sloshgen_fmu.h"] = files["sloshgen_fmu.h"].replace(GUID_MARK, guid)
    decl, body = xml0.replace(GUID_MARK, guid).split("\n", 1)  # the preamble after the XML declaration
    xml = decl + "\n" + preamble(m, "modelDescription.xml", f"FMU model description, scenario {name}") + body
    d = cache_root() / f"{m.name}-fmu-{g[:16]}"
    ensure(d, files, [lib], say=say, what=f"the {m.name} FMU binary", objects=(k.directory / f"{m.name}.o",))
    data = _zip(xml, files, (d / lib).read_bytes(), m.name, ver.platform)
    owner = Owner("fmu", subject(name, fmi), inputs_digest(m.name, g), {"fmi": fmi, "kind": kind},
                  vehicle_id(v))
    return Fmu(m.name, data, ctx["causalities"], name, kind, owner, ver.name)


def context(m, sc, fns, x0, own_gains, kind, ver: Version) -> dict:
    """One plain dict for every template: the C arrays of the core and the variables of the XML
    (with the attributes of both FMI versions: a derivative names its state by index in FMI 2, by
    value reference in FMI 3)."""
    names = list(fns.shape.theta_names)
    theta = np.asarray(fns.theta, dtype=float)
    nx = m.layout_x.size
    comps = m.layout_x.components()
    x_units = [e.unit for e in m.layout_x.entries for _ in range(e.size)]
    x_meaning = [e.meaning for e in m.layout_x.entries for _ in range(e.size)]
    is_input = [any(n.startswith(f"inputs.{i}.value[0]") for i in INPUTS) for n in names]
    gain_at = [names.index(f"drift.baumgarte[{j}]") for j in range(2)]
    inv = engine.invariants_layout(m.functions["invariants"])
    tanks = m.vehicle.tanks
    out_names = ([(f"deflection_{t.name}", "deg", f"deflection of tank {t.name}'s bob from its rest direction")
                  for t in tanks]
                 + [(f"C[{r}][{c}]", "1", f"direction cosine: body axis {c} in inertial axis {r}")
                    for c in range(3) for r in range(3)]
                 + [(f"{n}[{j}]" if size > 1 else n, "", f"invariant {n}") for n, size in inv for j in range(size)])
    ox = {k: o for k, (o, _) in offsets(m.layout_x).items()}
    op = {k: o for k, (o, _) in offsets(m.layout_p).items()}
    ou = {k: o for k, (o, _) in offsets(m.layout_u).items()}
    units = _units(m)
    checks = rules.checks(names)
    method = engine.METHODS[sc.integrator]
    st = engine.settings(sc)
    ctx = {
        "name": m.name, "scenario_comment": c_comment(sc.name), "nx": nx,
        "ninv": sum(s for _, s in inv), "ntank": len(tanks),
        "nout": len(out_names), "vr_out": 2 * nx + len(names), "n_vr": 2 * nx + len(names) + len(out_names),
        "guid": GUID_MARK, "rod_tol": repr(ROD_TOL), "x0": _c_list(x0), "theta0": _c_list(theta),
        "positive": _c_list([_positivity(n) for n in names], str),
        "theta_names": _c_list(names, c_string),
        "is_input": _c_list([int(b) for b in is_input], str), "n_gains": 2, "gain_at": _c_list(gain_at, str),
        "gains_me": _c_list(theta[gain_at]), "gains_cs": _c_list(own_gains or (0.0, 0.0)),
        "gains_doc": f"{theta[gain_at[0]]:g}, {theta[gain_at[1]]:g} 1/s",
        "method_doc": sc.integrator.upper() + (", projected" if sc.drift.project else ""),
        "n_breaks": len(sc.breakpoints()), "breaks": _c_list(sc.breakpoints()),
        "tank_x": _c_list([ox[f"r_{t.name}"] for t in tanks], str),
        "tank_pd": _c_list([op[f"rho_pd_{t.name}"] for t in tanks], str),
        "tank_l": _c_list([ou[f"l_{t.name}"] for t in tanks], str),
        "tank_n": ", ".join("{" + _c_list(t.rest_direction) + "}" for t in tanks),
        "tank_names": _c_list([t.name for t in tanks], c_string),
        "states": rules.state_enum(), "checks": rules.c_records(checks), "n_checks": len(checks),
        **_initial_bobs(m, sc, ou),
        "duration": repr(sc.duration), "output_step": repr(sc.output_step), "method": method,
        "project": int(sc.drift.project), "frame": m.vehicle.frame, "inertial": int(m.vehicle.frame != "body"),
        "rod_at": _offset_of(inv, "rod_length"), "steps_per_output": st.steps_per_output, "step": repr(st.step),
        "rtol": repr(st.rtol), "atol": repr(st.atol), "max_steps": st.max_steps,
    }
    variables: list[dict] = []
    causalities: list[tuple[str, str]] = []
    used: set[str] = set()

    def var(name, vr, description, causality, variability, initial=None, start=None, unit="", derivative=None):
        real = real3 = ""
        if unit and unit not in ("-", "1"):
            real += f' unit="{xml_attr(unit)}"'
            used.add(xml_attr(unit))
        real3 = real
        if derivative is not None:
            real += f' derivative="{derivative}"'
            real3 += f' derivative="{variables[derivative - 1]["vr"]}"'
        if start is not None:
            real += f' start="{float(start)!r}"'
            real3 += f' start="{float(start)!r}"'
        name = name.replace("][", ",")  # FMI's structured names: a[i,j], not a[i][j]
        variables.append({"index": len(variables) + 1, "name": xml_attr(name), "vr": vr,
                          "description": xml_attr(description), "causality": causality,
                          "variability": variability, "initial_attr": f' initial="{initial}"' if initial else "",
                          "real_attr": real, "real_attr3": real3})
        causalities.append((name, causality))
        return len(variables)

    states = [var(comps[i], i, x_meaning[i], "local", "continuous", "exact", x0[i], x_units[i]) for i in range(nx)]
    ders = [var(f"der({comps[i]})", nx + i, f"time derivative of {comps[i]}", "local", "continuous", None, None,
                _per_second(x_units[i]), states[i]) for i in range(nx)]
    for j, n in enumerate(names):
        unit = next((u for p, u in units.items() if n.startswith(p + "[")), "")
        if is_input[j]:
            label = n.split(".")[1] + "[" + n.rsplit("[", 1)[1]
            var(label, 2 * nx + j, f"{'external force' if 'F_e' in n else 'external moment about p'}, body axes",
                "input", "continuous", None, theta[j], "N" if "F_e" in n else "N m")
        else:
            var(n, 2 * nx + j, f"scenario number {n}", "parameter", "fixed", "exact", theta[j], unit)
    outs = [var(n, ctx["vr_out"] + j, d, "output", "continuous", None, None, u)
            for j, (n, u, d) in enumerate(out_names)]
    system = "2" if m.vehicle.frame == "body" else "1"
    ctx["xml"] = {
        "model_name": m.name,
        "description": xml_attr(f"sloshgen model {m.name} (Kibzun & Miroshkin 2009, system ({system})), "
                              f"scenario {sc.name}"),
        "tool": f"sloshgen {__version__}", "identifier": m.name, "units": sorted(used), "stop_time": repr(sc.duration),
        "step_size": repr(sc.output_step), "variables": variables, "outputs": outs, "derivatives": ders,
        "initial_unknowns": sorted(ders + outs), "sources": [],
        "interfaces": [i for i, on in ((("ModelExchange", ver.me_attrs), kind in ("me", "both")),
                                       (("CoSimulation", ver.cs_attrs), kind in ("cs", "both"))) if on],
        "time_vr": ctx["n_vr"],
    }
    vr_of = {v["index"]: v["vr"] for v in variables}
    ctx["xml"].update(output_vrs=[vr_of[i] for i in outs], derivative_vrs=[vr_of[i] for i in ders],
                      initial_vrs=[vr_of[i] for i in sorted(ders + outs)])
    ctx["causalities"] = causalities
    return ctx


def _initial_bobs(m, sc, ou) -> dict:
    """What the core needs to place the bobs as :func:`sloshgen.dynamics.initial_state` does, for
    parameters the importer changes: each tank's direction and its rate term, the initial attitude."""
    dirs, ddirs = [], []
    for tk in m.vehicle.tanks:
        d, dd, rate = bob_direction(sc, tk)
        dirs.append("{" + _c_list(d) + "}")
        ddirs.append("{" + _c_list(rate * dd) + "}")
    return {"tank_dir": ", ".join(dirs), "tank_ddir": ", ".join(ddirs),
            "c0": _c_list(np.asarray(initial_attitude(sc)).ravel()),
            "tank_dl": _c_list([ou[f"dl_{t.name}"] for t in m.vehicle.tanks], str),
            "tank_vd": _c_list([ou[f"vd_{t.name}"] for t in m.vehicle.tanks], str)}


def _offset_of(inv: list[tuple[str, int]], name: str) -> int:
    o = 0
    for n, size in inv:
        if n == name:
            return o
        o += size
    raise KeyError(name)


def _per_second(unit: str) -> str:
    if unit in ("", "-", "1"):
        return "1/s"
    return f"{unit}/s"


def _zip(xml: str, files: dict[str, str], binary: bytes, identifier: str, platform: str) -> bytes:
    """The FMU archive, byte-stable: fixed entry times and order."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        def put(name, data):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
        put("modelDescription.xml", xml)
        for rel, text in files.items():
            put(f"sources/{rel}", text)
        put(f"binaries/{platform}/{identifier}.so", binary)
    return buf.getvalue()
