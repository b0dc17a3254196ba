"""One test per row of the stability matrix (docs/STABILITY.md): the documented outcome."""

import pytest

from ttcore.bench.stability import CASES, methods, run_case, to_markdown

ROWS = [pytest.param(case, method, id=f"{case.name}-{method}")
        for case in CASES for method in methods()]


@pytest.mark.parametrize(("case", "method"), ROWS)
def test_documented_outcome(case, method):
    outcome = run_case(case, method)
    assert outcome.kind != "WRONG", outcome.detail
    assert outcome.kind == case.expected(method), outcome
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


def test_the_columns_are_the_registered_methods_with_a_kernel():
    import dataclasses

    from ttcore import methods as registry

    assert methods() == tuple(m.name for m in registry.all_methods() if m.kernel is not None)
    assert {"tt", "tucker"} <= set(methods())
    # a method registered with a kernel joins the matrix with no change to the matrix's code
    copy = dataclasses.replace(registry.get("tt"), name="tt-copy", position=99)
    registry.register(copy)
    try:
        assert methods()[-1] == "tt-copy"
        case = next(c for c in CASES if c.name == "rank-cap-binds")
        assert case.expected("tt-copy") == "warned"          # a cap, as the TT's
        mine, theirs = run_case(case, "tt-copy"), run_case(case, "tt")
        assert (mine.kind, mine.ranks, mine.true_error) == (theirs.kind, theirs.ranks,
                                                            theirs.true_error)
    finally:
        registry.unregister("tt-copy")
    assert "tt-copy" not in methods()


def test_a_method_without_a_kernel_is_refused_by_name():
    import dataclasses

    from ttcore import methods as registry

    registry.register(dataclasses.replace(registry.get("tt"), name="no-kernel", kernel=None))
    try:
        assert "no-kernel" not in methods()
        with pytest.raises(ValueError, match="'no-kernel' declares no kernel.*tt"):
            run_case(CASES[0], "no-kernel")
    finally:
        registry.unregister("no-kernel")
