"""TT(1)/TT(2) matching (decompositions/tt/match.py): each row from a TT-SVD at about its own
tolerance, never from one near-full-rank TT-SVD (issue 21)."""

from __future__ import annotations

import numpy as np
import pytest

from ttcore.decompositions.tt import match as tt_match
from ttcore.decompositions.tt import tt_svd


def decaying(rng: np.random.Generator, shape=(10, 12, 3, 9, 9), terms: int = 12) -> np.ndarray:
    """Separable terms of slowly decaying weight: the TT's size grows steadily as eps falls."""
    out = np.zeros(shape)
    for j in range(terms):
        term = np.ones(())
        for n in shape:
            term = np.multiply.outer(term, rng.standard_normal(n))
        out += term * 0.8 ** j
    return out + 0.05 * rng.standard_normal(shape)


def exact_measure(a: np.ndarray):
    """The measured relative error of a train stored in float16."""
    norm = float(np.linalg.norm(a))

    def measure(tt) -> dict[str, float]:
        dense = tt.astype(np.float16).astype(np.float32).full().astype(np.float64)
        return {"relative_error": float(np.linalg.norm(dense - a)) / norm}
    return measure


@pytest.fixture
def spy(monkeypatch):
    """The tolerances of the TT-SVDs the matching runs."""
    calls: list[float] = []

    def recording(array, eps, **kw):
        calls.append(float(eps))
        return tt_svd(array, eps, **kw)
    monkeypatch.setattr(tt_match, "tt_svd", recording)
    return calls


def run(a: np.ndarray, target: float, nbytes: int, measure=None):
    return tt_match.match_train(a, order=tuple(range(a.ndim)), target_error=target,
                                target_nbytes=nbytes, storage="float16",
                                measure=measure or exact_measure(a), progress=None)


def test_each_row_gets_a_tt_svd_at_about_its_own_tolerance(rng, spy):
    a = decaying(rng)
    target = 0.2
    at_target = tt_svd(a, target).nbytes("float16")
    budget = 4 * at_target                   # TT(2) needs a tighter TT-SVD of its own
    tt1, tt2 = run(a, target, budget)
    # TT(1): one TT-SVD just inside the reference's error, not a fraction of it
    assert spy[0] == pytest.approx(0.99 * target)
    assert tt1.errors["relative_error"] <= target
    assert tt1.decomposition.nbytes("float16") <= at_target
    # TT(2): its own TT-SVD(s), tighter, then rounded into the budget
    assert len(spy) == 1 + tt2.settings["tt_svd_runs"] and tt2.settings["tt_svd_runs"] >= 1
    assert all(e < spy[0] for e in spy[1:])
    assert tt2.decomposition.nbytes("float16") <= budget
    assert tt2.errors["relative_error"] < tt1.errors["relative_error"]
    assert tt2.stats["tt2_at_tucker_size"]      # its TT-SVD was larger than the budget
    # the records: a row's time covers its TT-SVDs; TT(2)'s includes TT(1)'s TT-SVD
    for m in (tt1, tt2):
        assert m.settings["t_row_s"] >= m.settings["t_svd_s"] > 0
    assert tt2.settings["t_row_s"] >= tt1.settings["t_svd_s"] + tt2.settings["t_svd_s"]


def test_tt2_rounds_tt1s_train_when_that_is_already_too_large(rng, spy):
    a = decaying(rng)
    target = 0.2
    budget = tt_svd(a, target).nbytes("float16") // 3
    tt1, tt2 = run(a, target, budget)
    assert len(spy) == 1 and tt2.settings["tt_svd_runs"] == 0
    assert tt2.stats["tt2_at_tucker_size"]
    assert tt2.decomposition.nbytes("float16") <= budget
    assert tt1.errors["relative_error"] <= target < tt2.errors["relative_error"]


def test_tt1_tightens_its_tt_svd_when_the_stored_dtype_takes_it_over(rng, spy):
    a = decaying(rng)
    target = 0.2
    # every train of the first TT-SVD measures just above the target, as if the stored
    # dtype's rounding had taken it over; the next TT-SVD's are measured exactly
    honest = exact_measure(a)

    def measure(tt):
        m = dict(honest(tt))
        if len(spy) == 1:
            m["relative_error"] = max(m["relative_error"], target * 1.001)
        return m
    tt1, _ = run(a, target, 2000, measure)     # (TT(2) from rounding: no TT-SVD of its own)
    assert tt1.settings["tt_svd_runs"] >= 2
    assert spy[1] < spy[0]
    assert tt1.errors["relative_error"] <= target


def biased_measure(a: np.ndarray, excess: float, calls: list[float]):
    """The float16 train's measured error with ``excess`` added to its square (a cross term
    or stored-dtype error the prediction does not know); records each measured error."""
    honest = exact_measure(a)

    def measure(tt) -> dict[str, float]:
        err = float(np.sqrt(max(0.0, honest(tt)["relative_error"] ** 2 + excess)))
        calls.append(err)
        return {"relative_error": err}
    return measure


def test_tt1_measures_its_pick_and_corrects_the_prediction_by_the_excess(rng):
    a = decaying(rng)
    target = 0.2
    e0 = float(tt_svd(a, 0.99 * target).error)
    room = target ** 2 - e0 ** 2
    picks = {}
    for excess in (-4 * room, 0.0, 0.5 * room):   # the first: a next rounding step fits
        calls: list[float] = []
        ladder, eps1, _ = tt_match._tt1(a, tuple(range(a.ndim)), target, "float16",
                                        biased_measure(a, excess, calls), None, 10)
        # accurate by the measure it was given, found with few measurements
        assert ladder.errors(eps1)["relative_error"] <= target
        assert 1 <= len(calls) <= 3
        picks[excess] = (ladder.nbytes(eps1), eps1)
    (n_lo, e_lo), (n_0, e_0), (n_hi, e_hi) = (picks[x] for x in sorted(picks))
    # a pessimistic prediction (measured below it) gives a smaller train, an optimistic one
    # a larger train: the correction moved the search both ways
    assert n_lo < n_0 < n_hi and e_lo > e_0 > e_hi
