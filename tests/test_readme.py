"""The README's errata table names only formulas the verification finds wrong."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_errata_table_matches_verdicts(result):
    text = README.read_text(encoding="utf-8")
    table = text.split("<!-- errata-table")[1].split("<!-- end errata-table -->")[0]
    rows = [line for line in table.splitlines() if line.startswith("| (") or line.startswith("| S")]
    verdicts = {v.label: v.verdict for v in result.verdicts}
    named = []
    for row in rows:
        cell = row.split("|")[1]
        for label in re.split(r",\s*", cell.strip()):
            named.append(label)
    assert named
    for label in named:
        assert verdicts[label] == "erratum", label


def test_readme_counts_match(result):
    text = README.read_text(encoding="utf-8")
    n = len(result.verdicts)
    rep = sum(v.verdict == "reproduced" for v in result.verdicts)
    err = sum(v.verdict == "erratum" for v in result.verdicts)
    nc = sum(v.verdict == "not comparable" for v in result.verdicts)
    assert f"{n} displayed formulas: {rep} reproduced, {err} errata, {nc} not comparable" in text
    assert f"{len(result.checks)} consistency checks" in text
