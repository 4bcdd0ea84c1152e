"""TOML fragments for the tests' mission files, merged into a file's text table by table; a
scenario table of the built-in vehicle flown free, and its parse."""

import re

from sloshgen.codegen.model import layouts
from sloshgen.mission import scenario

#: The built-in vehicle flown free for a second: held and linear programs of torque and force,
#: slosh started off its rest direction (the C engine's tests, body and inertial axes).
FREE = {"duration": 1.0, "output_step": 0.05, "rtol": 1e-10, "atol": 1e-10, "step": 0.005,
        "initial": {"omega": [0.03, 0.08, -0.05],
                    "deflection_deg": {"oxidizer": [12.0, 30.0], "fuel": [7.0, 200.0]}},
        "parameters": {"mu": 0.0},
        "inputs": {"T_e": {"t": [0.0, 0.25, 0.6], "value": [[0, 0, 0], [300.0, -800.0, 500.0], [0, 0, 0]],
                           "interpolation": "hold"},
                   "F_e": {"t": [0.2, 0.9], "value": [[100.0, 0, 0], [0, 50.0, -20.0]]}},
        "drift": {"baumgarte": [5.0, 5.0]}}


def parsed(v, raw: dict, name: str = "t") -> scenario.Scenario:
    """Scenario table ``raw`` of vehicle ``v``, parsed and validated."""
    psizes = {e.name: e.size for e in layouts(v)[2].entries}
    return scenario.parse(name, raw, v, psizes)

#: The built-in stage's actuator and slew flight condition (sloshgen/mission/upper_stage.toml):
#: what a [study.slew] table of a test vehicle built on the built-in vehicle states.
SLEW = "bound = 1500.0\nrate_bound = 1500.0\nsettling_force = [2000.0, 0.0, 0.0]\n"


def merged(text: str, fragment: str) -> str:
    """``text`` with the TOML ``fragment`` ("[table]" then "key = value" lines) merged in: each key
    replaces the same key of that table in ``text`` or is added to it; a table ``text`` does not
    have, or an array of tables ("[[...]]"), is appended."""
    lines = fragment.strip("\n").splitlines()
    head = lines[0].strip() if lines else ""
    if not head.startswith("[") or head.startswith("[[") or f"\n{head}\n" not in f"\n{text}\n":
        return text + "\n" + fragment.strip("\n") + "\n"
    out = text.splitlines()
    start = next(i for i, ln in enumerate(out) if ln.strip() == head)
    end = next((i for i in range(start + 1, len(out)) if out[i].lstrip().startswith("[")), len(out))
    for ln in lines[1:]:
        key = ln.split("=", 1)[0].strip()
        hit = next((i for i in range(start + 1, end) if re.match(rf"\s*{re.escape(key)}\s*=", out[i])), None)
        if hit is None:
            out.insert(start + 1, ln)
            end += 1
        else:
            out[hit] = ln
    return "\n".join(out) + "\n"
