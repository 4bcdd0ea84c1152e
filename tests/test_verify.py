"""The verdict engine and the verdicts: every comparison can fail, errata carry checked corrections."""

import dataclasses

import pytest
import sympy as sp

from sloshgen.derivation import printed as P
from sloshgen.derivation import verify as V

COMPARABLE = [e.label for e in P.ENTRIES if e.build is not None]


def test_every_printed_formula_has_a_derived_counterpart():
    assert set(COMPARABLE) == set(V.DERIVED)


def test_every_formula_gets_a_computed_verdict(result):
    assert [v.label for v in result.verdicts] == [e.label for e in P.ENTRIES]
    for v in result.verdicts:
        assert v.verdict in ("reproduced", "erratum", "not comparable")
        assert (v.verdict == "not comparable") == (P.BY_LABEL[v.label].build is None)


def test_consistency_checks_hold(result):
    failed = [c.name for c in result.checks if not c.holds]
    assert not failed


def test_errata_have_checked_corrected_forms_and_witnesses(result):
    for v in result.verdicts:
        if v.verdict != "erratum":
            continue
        assert v.derived, v.label
        assert "FAILED" not in v.note, v.label
        assert v.witness or v.members or "ill-formed" in v.how, v.label


def _perturb(obj, eps):
    if isinstance(obj, P.Eq):
        return P.Eq(obj.lhs, _perturb(obj.rhs, eps))
    if isinstance(obj, P.Chain):
        return P.Chain((_perturb(obj.members[0], eps),) + tuple(obj.members[1:]))
    if isinstance(obj, P.Malformed):
        return obj
    if isinstance(obj, sp.MatrixBase):
        m = sp.Matrix(obj)
        m[0] = m[0] + eps
        return m
    return obj + eps


@pytest.mark.parametrize("label", COMPARABLE)
def test_a_perturbed_transcription_is_an_erratum(ctx, label):
    """Adding a stray term to the printed side must turn the verdict into an erratum."""
    e = P.BY_LABEL[label]
    eps = sp.Symbol("epsilon_stray", real=True)
    bad = dataclasses.replace(e, build=lambda c, b=e.build: _perturb(b(c), eps))
    v = V.check_one(ctx, bad)
    assert v.verdict == "erratum"


def test_zero_test_finds_small_witness():
    x, y, z = sp.symbols("x y z")
    zt = V.zero_test(sp.Matrix([(x + y) ** 2 - x**2 - y**2 - 2 * x * y + z * x / (y + 1)]), "w")
    assert not zt.zero
    assert zt.witness == {"x": 1, "z": 1}
    assert zt.value == 1
    assert V.zero_test(sp.Matrix([(x + y) ** 2 - x**2 - 2 * x * y - y**2]), "z").zero


def test_report_is_up_to_date(result, update, tmp_path):
    """docs/derivation.md is regenerated and diffed; run pytest --update to rewrite it."""
    from pathlib import Path

    from sloshgen.derivation import report

    text = report.render(result)
    path = Path(__file__).resolve().parents[1] / "docs" / "derivation.md"
    if update:
        path.write_text(text, encoding="utf-8")
    assert path.read_text(encoding="utf-8") == text, "docs/derivation.md is stale: pytest --update"


def test_an_ill_formed_printed_expression_is_said_in_words():
    """sympy's refusal of a printed form becomes what a reader of the paper would say (docs/derivation.md
    showed "TypeError: unsupported operand type(s) for +: 'Add' and 'MutableDenseMatrix'" for (23))."""
    import sympy as sp

    from sloshgen.derivation.printed import Malformed, attempt

    x = sp.Symbol("x") + 1
    said = attempt(lambda: x + sp.Matrix([1, 2, 3]))
    assert said == Malformed("a scalar added to a vector or matrix")
    shapes = attempt(lambda: sp.Matrix([1, 2]) + sp.Matrix([1, 2, 3]))
    assert isinstance(shapes, Malformed) and shapes.reason.startswith("the shapes do not match")
