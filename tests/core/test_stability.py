"""One test per row of the stability matrix (docs/STABILITY.md): the documented outcome."""

import pytest

from ttcore.bench.stability import CASES, METHODS, run_case, to_markdown

ROWS = [pytest.param(case, method, id=f"{case.name}-{method}")
        for case in CASES for method in METHODS]


@pytest.mark.parametrize(("case", "method"), ROWS)
def test_documented_outcome(case, method):
    outcome = run_case(case, method)
    assert outcome.kind != "WRONG", outcome.detail
    assert outcome.kind == case.expect[method], outcome
    if outcome.kind in ("ok", "warned"):
        assert outcome.reported_error == pytest.approx(outcome.true_error, abs=3e-5)
    if outcome.kind == "refused":
        assert outcome.detail  # a message a user can act on


def test_the_classifier_catches_a_lie(monkeypatch):
    # a decomposition that under-reports its error must be classified WRONG
    import ttcore.bench.stability as st

    real = st._compress

    def lying(case, method, a):
        dec = real(case, method, a)
        dec.error = 0.0
        return dec

    monkeypatch.setattr(st, "_compress", lying)
    case = next(c for c in CASES if c.name == "white-noise")
    assert run_case(case, "tt").kind == "WRONG"


def test_markdown_has_one_row_per_case_and_method():
    outcomes = [run_case(c, "tt") for c in CASES[:3]]
    text = to_markdown(outcomes)
    assert text.count("\n| ") == 1 + 3  # header + rows
