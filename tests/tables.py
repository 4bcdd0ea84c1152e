"""TOML fragments for the tests' mission files, merged into a file's text table by table."""

import re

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
