"""Several runs in one evaluation: CasADi's C of the engine's functions over GCC vector types.

A Monte Carlo batch integrates its runs with RK4 on one time grid, so the same operations
apply to every run at every step. ``lanes.c`` is CasADi's own code of the kernel (eqs. (1)/(2),
``<model>_ode``), of the scenario functions it calls per step (inputs, Baumgarte terms,
projection) and of the outputs along a trajectory (attitude, ``<model>_invariants``), compiled
with ``casadi_real`` a vector of :data:`LANES` doubles (GCC's ``vector_size``): one statement of
the generated code computes that statement for :data:`LANES` runs. Each lane performs the scalar
code's operations in its order, IEEE add, multiply, divide and square root being exact per lane
(no contraction into FMA under ``-std=c99``) and every other math function called per lane from
libm, so a lane gives the bits of the scalar engine (``tests/test_lanes.py``).

The rewriting is textual and small (broadcast constants, per-lane libm calls, comparisons and
logic as C computes them on doubles, private names). A comparison GCC would accept on vectors
gives -1 and converts it silently to a double (a NaN), so :func:`source` looks for any comparison
or branch on a real number the rewriting did not turn into a lane function and returns None, as
it does for code that does not compile (a helper it does not know); the engine then runs its
batches one run at a time.
"""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from sloshgen.codegen import emit

#: Runs per vector: four doubles (one AVX register; two SSE2 registers without AVX).
LANES = 4
#: The C name of the vector type (declared again in sloshgen_engine.c, with the entry points).
VECTOR = "sg_vd"
#: The prefix of the entry points in ``lanes.c`` (CasADi prefixes its helpers with ``lanes_``).
PREFIX = "sgl_"

#: libm functions of one argument CasADi's C calls, applied lane by lane.
_UNARY = ("sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "asinh",
          "acosh", "atanh", "exp", "log", "expm1", "log1p", "fabs", "floor", "ceil", "erf", "cbrt")
#: ... and of two.
_BINARY = ("fmin", "fmax", "pow", "atan2", "fmod", "copysign", "hypot")


def _prelude() -> str:
    lines = [# AVX2 where the compiler targets x86: the engine calls this code only after
             # __builtin_cpu_supports("avx2") (lanes_usable() in sloshgen_engine.c); without the
             # target the four lanes run as pairs of SSE2 operations, at half the speed
             "#if defined(__x86_64__) && defined(__GNUC__)",
             '#pragma GCC target("avx2")',
             "#endif",
             f"typedef double {VECTOR} __attribute__((vector_size({8 * LANES})));",
             f"#define casadi_real {VECTOR}",
             "#include <math.h>",
             # vectors returned by value: GCC notes the ABI without AVX, which does not concern
             # functions private to this file
             '#pragma GCC diagnostic ignored "-Wpsabi"',
             # the sparsity patterns and the zeros of the functions' exported part, removed here
             '#pragma GCC diagnostic ignored "-Wunused-const-variable"',
             '#pragma GCC diagnostic ignored "-Wmissing-braces"',
             f"#define SGL_LANES {LANES}",
             f"#define SGV(c) (({VECTOR}){{0}} + (c))"]
    for f in _UNARY:
        lines.append(f"static inline {VECTOR} sgl_{f}({VECTOR} x) {{ {VECTOR} r; int l; "
                     f"for (l = 0; l < SGL_LANES; ++l) r[l] = {f}(x[l]); return r; }}")
    for f in _BINARY:
        lines.append(f"static inline {VECTOR} sgl_{f}({VECTOR} x, {VECTOR} y) {{ {VECTOR} r; int l; "
                     f"for (l = 0; l < SGL_LANES; ++l) r[l] = {f}(x[l], y[l]); return r; }}")
    # comparisons and logic as C computes them on doubles (1 or 0): GCC's vector comparison gives
    # -1 and converts to double silently, as the bits of a NaN
    for name, expr in _LOGIC.items():
        args = f"{VECTOR} x, {VECTOR} y" if "y" in expr else f"{VECTOR} x"
        lines.append(f"static inline {VECTOR} sgl_{name}({args}) {{ {VECTOR} r; int l; "
                     f"for (l = 0; l < SGL_LANES; ++l) r[l] = {expr}; return r; }}")
    return "\n".join(lines) + "\n"


#: CasADi's comparison and logic operations (its C: ``(x<y)``, ``(!x)``, ``(x?y:0)``), lane by lane.
_LOGIC = {"lt": "x[l] < y[l]", "le": "x[l] <= y[l]", "gt": "x[l] > y[l]", "ge": "x[l] >= y[l]",
          "eq": "x[l] == y[l]", "ne": "x[l] != y[l]", "and": "x[l] && y[l]", "or": "x[l] || y[l]",
          "not": "!x[l]", "ifz": "x[l] ? y[l] : 0"}
_OPS = {"<=": "le", ">=": "ge", "<": "lt", ">": "gt", "==": "eq", "!=": "ne", "&&": "and", "||": "or"}
_REAL = r"(a\d+)"  # CasADi's SX code compares its local real variables only
_BINOP = re.compile(r"\(" + _REAL + r"(<=|>=|==|!=|&&|\|\||<|>)" + _REAL + r"\)")
_NOT = re.compile(r"\(!" + _REAL + r"\)")
_IFZ = re.compile(r"\(" + _REAL + r"\?" + _REAL + r":0\)")
# what would still compare or branch on reals after the rewriting: refused (no lanes)
_CMP = r"(?:<=|>=|==|!=|&&|\|\||<|>|\?)"
_LEFT = re.compile(r"\b(?:a\d+|w\d+|w\[[^\]]*\])\s*" + _CMP + r"|(?:" + _CMP + r"|!)\s*\(?(?:a\d+|w\d+)\b")

_CALL = re.compile(r"\b(" + "|".join(_UNARY + _BINARY) + r")\(")
# a real variable of CasADi's code given a constant: a local aNN or a work entry wNN / w[..]
_CONST = re.compile(r"((?:\*\w+\+\+|\ba\d+|\bw\w*(?:\[[^;=]*\])?)\s*=\s*)(-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*;")
# a function CasADi exports (names, sparsity, defaults, work sizes): none is needed here, and
# their scalar returns do not type as vectors
_EXPORTED = re.compile(r"^CASADI_SYMBOL_EXPORT [^\n]*\{\n(?:.*\n)*?\}\n|^CASADI_SYMBOL_EXPORT [^\n]*\}\n", re.M)
_ENTRY = re.compile(r"^CASADI_SYMBOL_EXPORT int (\w+)\(const casadi_real\*\* arg, casadi_real\*\* res, "
                    r"casadi_int\* iw, casadi_real\* w, int mem\)\{\n"
                    r"  return (casadi_f\d+)\(arg, res, iw, w, mem\);\n\}", re.M)
# an input read with a default of 0 (an absent argument)
_READ = re.compile(r"(arg\[\d+\]\s*\?\s*arg\[\d+\]\[\d+\]\s*:\s*)0\b")


def rewrite(code: str) -> tuple[str, dict[str, str]]:
    """CasADi's C ``code`` (``casadi.CodeGenerator.dump``) over :data:`VECTOR`: the libm calls
    lane by lane, the constants broadcast, the exported functions removed; and the internal
    function each exported one calls."""
    body = code.replace("#include <math.h>", "")
    body = _BINOP.sub(lambda m: f"sgl_{_OPS[m.group(2)]}({m.group(1)},{m.group(3)})", body)
    body = _NOT.sub(lambda m: f"sgl_not({m.group(1)})", body)
    body = _IFZ.sub(lambda m: f"sgl_ifz({m.group(1)},{m.group(2)})", body)
    body = _CALL.sub(lambda m: f"sgl_{m.group(1)}(", body)
    body = _CONST.sub(lambda m: f"{m.group(1)}SGV({m.group(2)});", body)
    body = _READ.sub(lambda m: f"{m.group(1)}SGV(0)", body)
    entries = {m.group(1): m.group(2) for m in _ENTRY.finditer(body)}
    body = _EXPORTED.sub("", body)
    return _prelude() + body, entries


def covered(text: str) -> bool:
    """Whether rewritten code compares or branches on no real number but through the lane
    functions (the only check between GCC's silent conversion and a wrong lane)."""
    return _LEFT.search(_functions_only(text)) is None


def _functions_only(text: str) -> str:
    """The bodies of CasADi's internal functions in ``text``, without their loops' headers (the
    helpers' and the loops' integer and pointer comparisons are not on reals)."""
    bodies = "\n".join(m.group(0) for m in re.finditer(r"^static int casadi_f\d+\(.*?^\}", text, re.M | re.S))
    return re.sub(r"\bfor\s*\((?:[^()]|\([^()]*\))*\)", "for (...)", bodies)


def entry(f: ca.Function) -> str:
    """The C entry point of ``f``'s lane version: ``sgl_<name>(arg, res, iw, w, mem)``."""
    return f"{PREFIX}{f.name()}"


def source(functions: list[ca.Function], cc: str | None = None) -> str | None:
    """``lanes.c`` for ``functions`` (entry points :func:`entry`), or None when the rewritten
    code does not compile (checked with ``cc -fsyntax-only`` and the C backend's flags)."""
    cg = ca.CodeGenerator("lanes.c", {**emit.C_BACKEND.codegen_options(), "with_header": False})
    for f in functions:
        cg.add(f)
    text, entries = rewrite(cg.dump())
    if not covered(text):  # GCC would compile it, with a comparison's -1 as a NaN
        return None
    for f in functions:
        text += (f"\nint {entry(f)}(const {VECTOR}** arg, {VECTOR}** res, casadi_int* iw, {VECTOR}* w, int mem) "
                 f"{{ return {entries[f.name()]}(arg, res, iw, w, mem); }}\n")
    return text if compiles(text, cc) else None


def compiles(text: str, cc: str | None = None) -> bool:
    """Whether C ``text`` compiles with the C backend's flags (warnings allowed)."""
    cc = cc or os.environ.get("CC", "cc")
    be = emit.C_BACKEND
    with tempfile.TemporaryDirectory(prefix="sloshgen-lanes-") as tmp:
        path = Path(tmp) / "lanes.c"
        path.write_text(text, encoding="utf-8")
        proc = subprocess.run([cc, *be.cflags.split(), "-fsyntax-only", str(path)], capture_output=True,
                              text=True, check=False)
    return proc.returncode == 0
