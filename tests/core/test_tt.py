"""TT engine: error guarantee, exact ranks, decoding, rounding, storage, accounting, errors."""

from __future__ import annotations

import gc
import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ttcore
from ttcore import Cancelled, TensorTrain, tt_svd
from ttcore.decompositions.tt import svd as ttmod
from ttcore.linalg import operands
from ttcore.linalg import eig
from ttcore.linalg import norms
from ttcore.linalg import randomized
from ttcore.linalg import truncation as trunc

SETTINGS = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def rel_err(ref: np.ndarray, approx: np.ndarray) -> float:
    ref64 = np.asarray(ref, dtype=np.float64)
    return float(np.linalg.norm(np.asarray(approx, dtype=np.float64) - ref64)
                 / np.linalg.norm(ref64))


def random_tt(rng: np.random.Generator, dims, ranks, dtype=np.float64) -> TensorTrain:
    full_ranks = (1,) + tuple(ranks) + (1,)
    cores = [rng.standard_normal((full_ranks[k], n, full_ranks[k + 1])).astype(dtype)
             for k, n in enumerate(dims)]
    return TensorTrain(cores)


def smooth_tensor(rng: np.random.Generator, shape) -> np.ndarray:
    """A tensor with decaying TT spectra (sum of separable terms plus noise)."""
    out = np.zeros(shape)
    for j in range(6):
        term = np.ones(())
        for n in shape:
            term = np.multiply.outer(term, rng.standard_normal(n))
        out += term * 0.5 ** j
    return out + 0.01 * rng.standard_normal(shape)


shapes = st.lists(st.integers(1, 6), min_size=2, max_size=6).filter(
    lambda s: math.prod(s) <= 3000)


# ---- error guarantee ----------------------------------------------------

@SETTINGS
@given(shape=shapes, eps=st.floats(0.0, 0.9), seed=st.integers(0, 2**31 - 1),
       budget=st.sampled_from(["adaptive", "uniform"]),
       sweep=st.sampled_from(["auto", "left", "right"]), data=st.data())
def test_error_bound_and_exact_error(shape, eps, seed, budget, sweep, data):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal(shape).astype(np.float32)
    order = data.draw(st.permutations(range(len(shape))))
    tt = tt_svd(a, eps, order=order, budget=budget, sweep=sweep)
    true = rel_err(a, tt.full())
    assert tt.order == tuple(order)
    assert tt.shape == tuple(shape)
    assert not tt.rank_capped
    assert true <= eps + 1e-5
    assert tt.error <= eps + 1e-6
    # the reported error is the measured one, not a bound (float32 energy rounding aside)
    assert abs(tt.error ** 2 - true ** 2) <= 1e-3 * true ** 2 + len(shape) * 1e-6


def test_adaptive_budget_never_bigger_than_uniform_on_smooth_data(rng):
    a = smooth_tensor(rng, (8, 9, 10, 7, 6)).astype(np.float32)
    ad = tt_svd(a, 0.05, budget="adaptive")
    un = tt_svd(a, 0.05, budget="uniform")
    assert ad.n_params <= un.n_params
    for tt in (ad, un):
        assert rel_err(a, tt.full()) <= 0.05
        assert tt.error == pytest.approx(rel_err(a, tt.full()), rel=1e-3)


@pytest.mark.parametrize("eps,method", [(0.3, "gram32"), (3e-3, "gram64"), (1e-7, "svd64")])
def test_each_factorisation_path_keeps_the_bound(rng, eps, method):
    a = smooth_tensor(rng, (7, 8, 9, 6)).astype(np.float32)
    tt = tt_svd(a, eps)
    assert tt.methods[0] == method
    true = rel_err(a, tt.full())
    assert true <= eps * (1 + 1e-4) + 2e-7
    assert tt.error == pytest.approx(true, rel=2e-3, abs=1e-6)  # + float32 core rounding


@pytest.mark.parametrize("eps", [0.02, 0.2])
@pytest.mark.parametrize("path,knobs", [
    ("gram32r", {"PARTIAL_EIGH_MIN": 16, "PARTIAL_K_MIN": 2, "PARTIAL_MAX": 2}),
    ("rand", {"_GRAM_MAX": 12}),
])
def test_fast_paths_agree_with_dense_reference(rng, monkeypatch, eps, path, knobs):
    a = smooth_tensor(rng, (9, 10, 11, 8)).astype(np.float32)
    ref = tt_svd(a, eps)
    for knob, value in knobs.items():
        monkeypatch.setattr(eig if knob.startswith("PARTIAL") else trunc, knob, value)
    fast = tt_svd(a, eps)
    assert any(m.startswith(path) for m in fast.methods)
    true = rel_err(a, fast.full())
    assert true <= eps + 1e-6
    assert fast.error == pytest.approx(true, rel=2e-3)
    # randomized bases are never better than the optimal one, and not much worse here
    assert sum(fast.ranks) >= sum(ref.ranks) - 1
    assert fast.n_params <= 1.3 * ref.n_params


def test_randomized_path_with_rank_cap_reports_exact_error(rng, monkeypatch):
    monkeypatch.setattr(trunc, "_GRAM_MAX", 12)
    a = rng.standard_normal((14, 15, 13)).astype(np.float32)
    tt = tt_svd(a, 0.01, max_rank=5)
    assert "rand32" in tt.methods or "rand64" in tt.methods
    assert tt.rank_capped and max(tt.ranks) <= 5
    assert tt.error == pytest.approx(rel_err(a, tt.full()), rel=1e-4)


def test_partial_eigensolver_falls_back_to_full(rng, monkeypatch):
    monkeypatch.setattr(eig, "PARTIAL_EIGH_MIN", 16)
    monkeypatch.setattr(eig, "PARTIAL_K_MIN", 8)
    q = np.linalg.qr(rng.standard_normal((300, 300)))[0]
    gram = ((q * 0.9 ** np.arange(300)) @ q.T).astype(np.float32)  # decaying spectrum
    norm2 = float(np.trace(gram.astype(np.float64)))
    # a budget only reached near full rank: the subspace would need > half the size
    lam, vec, partial = eig.eigh_desc(gram.copy(), norm2, 1e-6 * norm2, None)
    assert not partial and vec.shape == (300, 300)
    lam2, vec2, partial2 = eig.eigh_desc(gram.copy(), norm2, 0.01 * norm2, None)
    assert partial2 and vec2.shape[1] < 150
    np.testing.assert_allclose(lam2[:10], lam[:10], rtol=1e-3)
    assert np.all(lam2 <= lam[:lam2.size] * (1 + 1e-4))  # Ritz values never overshoot


def test_float32_gram_falls_back_when_budget_is_below_precision(rng):
    a = smooth_tensor(rng, (6, 7, 8)).astype(np.float32)
    loose = tt_svd(a, 0.2)
    tight = tt_svd(a, 0.005)
    assert set(loose.methods) == {"gram32"}
    assert "gram32" not in tight.methods
    assert rel_err(a, tight.full()) <= 0.005


def test_tall_unfoldings(rng):
    # first unfolding tall (40 x 6), last ones tall too
    a = smooth_tensor(rng, (40, 3, 2)).astype(np.float32)
    for eps in (0.0, 0.01, 0.2):
        tt = tt_svd(a, eps)
        assert rel_err(a, tt.full()) <= eps + 1e-5


def test_rank_cap_reports_exact_error(rng):
    a = rng.standard_normal((6, 7, 8, 5)).astype(np.float32)
    tt = tt_svd(a, 0.01, max_rank=3)
    assert max(tt.ranks) <= 3
    assert tt.rank_capped
    true = rel_err(a, tt.full())
    assert true > 0.01
    assert tt.error == pytest.approx(true, rel=1e-4)


def test_rank_cap_that_does_not_bind_is_not_reported(rng):
    a = random_tt(rng, (5, 6, 7), (2, 2)).full().astype(np.float32)
    tt = tt_svd(a, 1e-3, max_rank=4)
    assert tt.ranks == (2, 2)
    assert not tt.rank_capped


# ---- exact ranks, dtypes, orders -----------------------------------------

@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), n_modes=st.integers(2, 5),
       dtype=st.sampled_from([np.float32, np.float64]))
def test_exact_low_rank_recovered(seed, n_modes, dtype):
    rng = np.random.default_rng(seed)
    dims = tuple(int(d) for d in rng.integers(4, 8, n_modes))
    ranks = []
    for k in range(n_modes - 1):  # a rank can't exceed either side's product
        bound = min(math.prod(dims[:k + 1]), math.prod(dims[k + 1:]))
        ranks.append(int(rng.integers(1, min(3, bound) + 1)))
    a = random_tt(rng, dims, ranks).full()
    tt = tt_svd(a.astype(dtype), 1e-4, dtype=dtype)
    assert tt.ranks == tuple(ranks)
    assert rel_err(a, tt.full()) <= 1e-4


def test_uint8_input_matches_float_input(rng):
    a = (rng.random((9, 8, 3, 7, 6)) * 255).astype(np.uint8)
    t8 = tt_svd(a, 0.1, order=(3, 0, 2, 1, 4))
    t32 = tt_svd(a.astype(np.float32), 0.1, order=(3, 0, 2, 1, 4))
    assert t8.ranks == t32.ranks
    np.testing.assert_allclose(t8.full(), t32.full(), rtol=0, atol=1e-2)
    assert t8.norm == pytest.approx(np.linalg.norm(a.astype(np.float64)))


def test_blocked_reading_of_a_permuted_input_matches(rng, monkeypatch):
    a = (rng.random((6, 5, 3, 7, 4)) * 255).astype(np.uint8)
    order = (4, 1, 3, 0, 2)
    ref = tt_svd(a, 0.05, order=order)
    monkeypatch.setattr(operands, "BLOCK_ELEMS", 50)  # forces many strided blocks
    blocked = tt_svd(a, 0.05, order=order)
    assert blocked.ranks == ref.ranks
    np.testing.assert_allclose(blocked.full(), ref.full(), atol=1e-2)
    assert blocked.error == pytest.approx(ref.error, rel=1e-4)


@SETTINGS
@given(data=st.data(), seed=st.integers(0, 2**31 - 1))
def test_any_order_round_trips(data, seed):
    rng = np.random.default_rng(seed)
    shape = data.draw(st.lists(st.integers(2, 5), min_size=2, max_size=5))
    order = data.draw(st.permutations(range(len(shape))))
    a = rng.standard_normal(shape)
    tt = tt_svd(a, 0.0, order=order)
    assert tt.shape == tuple(shape)
    assert [tt.cores[k].shape[1] for k in range(len(shape))] == [shape[ax] for ax in order]
    np.testing.assert_allclose(tt.full(), a, atol=1e-4)


def test_one_mode_tensor(rng):
    a = rng.standard_normal(7).astype(np.float32)
    tt = tt_svd(a, 0.1)
    assert tt.ranks == ()
    np.testing.assert_array_equal(tt.full(), a)
    assert tt.error == 0.0


# ---- decoding ------------------------------------------------------------

@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), data=st.data())
def test_evaluate_fibers_slices_equal_dense(seed, data):
    rng = np.random.default_rng(seed)
    n = data.draw(st.integers(2, 5))
    shape = tuple(data.draw(st.lists(st.integers(1, 6), min_size=n, max_size=n)))
    order = data.draw(st.permutations(range(n)))
    a = smooth_tensor(rng, shape).astype(np.float32)
    tt = tt_svd(a, data.draw(st.sampled_from([0.0, 0.05, 0.3])), order=order)
    full = tt.full()
    m = data.draw(st.integers(0, 40))
    idx = np.stack([rng.integers(0, s, m) for s in shape], axis=1).reshape(m, n)
    np.testing.assert_allclose(tt.evaluate(idx), full[tuple(idx.T)], rtol=1e-5, atol=1e-5)
    axis = data.draw(st.integers(0, n - 1))
    want = np.moveaxis(full, axis, -1)[tuple(np.delete(idx, axis, axis=1).T)]
    np.testing.assert_allclose(tt.fibers(idx, axis), want, rtol=1e-5, atol=1e-5)
    fixed_axes = data.draw(st.lists(st.integers(0, n - 1), unique=True))
    fixed = {ax: int(rng.integers(0, shape[ax])) for ax in fixed_axes}
    sel = tuple(fixed.get(ax, slice(None)) for ax in range(n))
    np.testing.assert_allclose(tt.slice(fixed), full[sel], rtol=1e-5, atol=1e-5)


def test_btf_like_queries_use_caches(rng):
    shape = (8, 8, 3, 9, 9)
    a = smooth_tensor(rng, shape).astype(np.float32)
    tt = tt_svd(a, 0.02)
    full = tt.full()
    idx = np.stack([rng.integers(0, s, 500) for s in shape], axis=1)
    np.testing.assert_allclose(tt.fibers(idx, 2),
                               full[idx[:, 0], idx[:, 1], :, idx[:, 3], idx[:, 4]], atol=1e-4)
    np.testing.assert_allclose(tt.evaluate(idx), full[tuple(idx.T)], atol=1e-4)
    assert tt._left_cache or tt._right_cache
    np.testing.assert_allclose(tt.slice({3: 4, 4: 2}), full[:, :, :, 4, 2], atol=1e-4)
    np.testing.assert_allclose(tt.slice({0: 1, 1: 5, 2: 0}), full[1, 5, 0], atol=1e-4)


def test_caches_are_bought_after_repeated_queries_and_by_warm_up(rng):
    shape = (16, 16, 3, 9, 9)
    a = smooth_tensor(rng, shape).astype(np.float32)
    tt = tt_svd(a, 0.0)  # full ranks: the (x, y, c) prefix cache is costly to build
    idx = np.stack([rng.integers(0, s, 50) for s in shape], axis=1)
    def caches(t: TensorTrain) -> set:
        return {("L", k) for k in t._left_cache} | {("R", k) for k in t._right_cache}

    first = tt.fibers(idx, 2)
    built_after_one = caches(tt)
    for _ in range(50):
        again = tt.fibers(idx, 2)
    np.testing.assert_allclose(again, first, rtol=1e-5, atol=1e-5)
    assert caches(tt) > built_after_one  # bought once the regret paid for it
    fresh = TensorTrain(tt.cores, tt.order)
    fresh.warm_up(axis=2, queries=50)
    assert caches(fresh) <= caches(tt) and caches(fresh) - built_after_one
    np.testing.assert_allclose(fresh.fibers(idx, 2), first, rtol=1e-5, atol=1e-5)


def test_single_index_row_and_empty_query(rng):
    tt = random_tt(rng, (3, 4, 5), (2, 3))
    full = tt.full()
    assert tt.evaluate([1, 2, 3]) == pytest.approx(full[1, 2, 3])
    assert tt.evaluate(np.zeros((0, 3), dtype=int)).shape == (0,)
    assert tt.slice({0: 1, 1: 2, 2: 3}) == pytest.approx(full[1, 2, 3])


def test_full_refused_when_too_big(rng):
    tt = random_tt(rng, (10, 10, 10), (2, 2))
    with pytest.raises(ttcore.InsufficientMemoryError, match="slice"):
        tt.full(max_bytes=100)


# ---- rounding ------------------------------------------------------------

@pytest.mark.filterwarnings("ignore::ttcore.ToleranceWarning")  # a binding cap warns
@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), eps1=st.sampled_from([0.0, 0.02, 0.1]),
       eps2=st.floats(0.0, 0.8), max_rank=st.one_of(st.none(), st.integers(1, 6)))
def test_rounding_never_increases_ranks_and_respects_tolerance(seed, eps1, eps2, max_rank):
    rng = np.random.default_rng(seed)
    a = smooth_tensor(rng, (5, 6, 4, 5)).astype(np.float32)
    tt = tt_svd(a, eps1)
    r = tt.round(eps2, max_rank=max_rank)
    assert all(x <= y for x, y in zip(r.ranks, tt.ranks, strict=True))
    if max_rank is not None:
        assert max(r.ranks) <= max_rank
    f1, f2 = tt.full(), r.full()
    d = rel_err(f1, f2)
    assert d == pytest.approx(r.rounding_error, rel=1e-3, abs=1e-5)
    if max_rank is None or not r.rank_capped:
        assert d <= eps2 + 1e-5
    # the reported error after rounding is an upper bound against the original
    assert rel_err(a, f2) <= r.error + 1e-5
    assert r.error_exact == (r.rounding_error == 0.0)


def test_round_relative_to_original_guarantees_eps(rng):
    a = smooth_tensor(rng, (6, 7, 5, 6)).astype(np.float32)
    tt = tt_svd(a, 0.01)
    r = tt.round(0.08, relative_to="original")
    assert r.n_params < tt.n_params
    assert r.error <= 0.08 + 1e-9
    assert rel_err(a, r.full()) <= 0.08
    assert not r.error_exact
    with pytest.raises(ValueError, match="below this TT's error"):
        tt.round(tt.error / 2, relative_to="original")


def test_round_sweep_is_monotone(rng):
    a = smooth_tensor(rng, (6, 7, 5, 6)).astype(np.float32)
    tt = tt_svd(a, 0.005)
    sizes = [tt.round(e).n_params for e in (0.01, 0.05, 0.2)]
    assert sizes == sorted(sizes, reverse=True)


# ---- storage ---------------------------------------------------------------

def test_float16_storage_of_a_large_norm_tensor(rng):
    a = (smooth_tensor(rng, (8, 9, 3, 10, 10)) * 3e5).astype(np.float32)
    tt = tt_svd(a, 0.02)
    assert max(float(np.abs(c).max()) for c in tt.cores) > 65504  # a naive cast overflows
    with np.errstate(over="ignore"):
        assert not all(np.isfinite(c.astype(np.float16)).all() for c in tt.cores)
    h = tt.astype("float16")
    assert h.dtype == np.float16
    assert all(np.isfinite(c).all() for c in h.cores)
    f16 = h.full()
    assert f16.dtype == np.float32  # decoded from cores upcast once
    measured = float(np.linalg.norm((f16 - tt.full()).astype(np.float64))
                     / np.linalg.norm(a.astype(np.float64)))
    assert h.storage_error == pytest.approx(measured, rel=0.02)
    # documented: at most N * 2**-11 (one float16 rounding per core, relative)
    assert h.storage_error <= tt.ndim * 2.0 ** -11
    assert rel_err(a, f16) <= tt.error + h.storage_error + 1e-7
    # evaluation on float16 storage matches its own dense decode
    idx = np.stack([rng.integers(0, s, 50) for s in a.shape], axis=1)
    np.testing.assert_allclose(h.evaluate(idx), f16[tuple(idx.T)], rtol=1e-4, atol=1e-2)
    assert h.nbytes() == 2 * tt.n_params
    assert h.compression_ratio() == pytest.approx(a.size / (2 * tt.n_params))


def test_astype_rejects_other_dtypes(rng):
    tt = random_tt(rng, (3, 4), (2,))
    with pytest.raises(ValueError, match="float16, float32 or float64"):
        tt.astype(np.int16)


def test_to_from_arrays_round_trip_and_validation(rng):
    a = smooth_tensor(rng, (5, 6, 4)).astype(np.float32)
    tt = tt_svd(a, 0.05, order=(2, 0, 1)).astype(np.float16)
    meta, arrays = tt.to_arrays()
    import json
    meta = json.loads(json.dumps(meta))
    back = TensorTrain.from_arrays(meta, arrays)
    assert back.shape == tt.shape and back.order == tt.order and back.ranks == tt.ranks
    assert back.error == tt.error and back.storage_error == tt.storage_error
    np.testing.assert_array_equal(back.full(), tt.full())
    bad = dict(arrays)
    bad["core_1"] = bad["core_1"][:, :-1]
    with pytest.raises(ValueError, match="core_1 has shape"):
        TensorTrain.from_arrays(meta, bad)
    with pytest.raises(ValueError, match="missing"):
        TensorTrain.from_arrays(meta, {"core_0": arrays["core_0"]})
    with pytest.raises(ValueError, match="dtype"):
        TensorTrain.from_arrays(meta, {k: v.astype(np.float32) for k, v in arrays.items()})
    with pytest.raises(ValueError, match="ranks"):
        TensorTrain.from_arrays(dict(meta, ranks=[1]), arrays)


# ---- accounting ------------------------------------------------------------

def test_ops_per_texel_reproduces_seed_paper_table1():
    # shapes of the paper's TT(1) rows (256 x 256 x 3 x 81 x 81, order x, y, c, v, l)
    paper = {(61, 488, 131, 23): 450467, (41, 44, 19, 38): 10281, (60, 36, 13, 27): 7967,
             (84, 1690, 1004, 44): 10565189}
    for ranks, ops in paper.items():
        full = (1,) + ranks + (1,)
        # the count depends on the ranks and the colour count only (other modes kept small)
        cores = [np.zeros((full[k], 3 if k == 2 else 1, full[k + 1]), np.float16)
                 for k in range(5)]
        tt = TensorTrain(cores)
        assert tt.ops_per_texel() == ops
        r3 = ranks[2]
        assert tt.ops_per_texel(convention="minimal") == ops - 6 * (2 * r3 - 1)


def test_ops_per_value_formula(rng):
    tt = random_tt(rng, (3, 4, 5, 2), (2, 3, 2))
    # sum (R_i - 1) R_{i+1} sums + sum R_i R_{i+1} products, i = 1..N-1
    ranks = (2, 3, 2, 1)
    want = sum((ranks[i] - 1) * ranks[i + 1] + ranks[i] * ranks[i + 1] for i in range(3))
    assert tt.ops_per_texel(None) == want


def test_counts_and_sizes(rng):
    tt = random_tt(rng, (3, 4, 5), (2, 3))
    assert tt.n_params == 3 * 2 + 2 * 4 * 3 + 3 * 5
    assert tt.nbytes("float32") == 4 * tt.n_params
    assert tt.ranks == (2, 3)


# ---- bad input ----------------------------------------------------------------

@pytest.mark.parametrize("arr,match", [
    (np.zeros(()), "0-d"), (np.zeros((0, 3)), "empty"), (np.array([[1.0, np.nan]]), "NaN"),
    (np.array([[np.inf, 1.0]]), "NaN or Inf"),
])
def test_bad_arrays(arr, match):
    with pytest.raises(ValueError, match=match):
        tt_svd(arr, 0.1)


@pytest.mark.parametrize("kwargs,exc,match", [
    ({"eps": -0.1}, ValueError, "eps"), ({"eps": 1.0}, ValueError, "eps"),
    ({"eps": 0.1, "order": (0, 0, 1)}, ValueError, "permutation"),
    ({"eps": 0.1, "order": (0, 1)}, ValueError, "permutation"),
    ({"eps": 0.1, "max_rank": 0}, ValueError, "max_rank"),
    ({"eps": 0.1, "dtype": np.float16}, ValueError, "float32 or float64"),
    ({"eps": 0.1, "budget": "greedy"}, ValueError, "budget"),
])
def test_bad_arguments(rng, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        tt_svd(rng.random((3, 4, 5)), **kwargs)


def test_bad_queries(rng):
    tt = random_tt(rng, (3, 4, 5), (2, 3))
    with pytest.raises(IndexError, match="index 4 out of range for axis 1"):
        tt.evaluate([[0, 4, 0]])
    with pytest.raises(ValueError, match=r"shape \(M, 3\)"):
        tt.evaluate([[0, 1]])
    with pytest.raises(ValueError, match="axis 3 out of range"):
        tt.fibers([[0, 0, 0]], 3)
    with pytest.raises(IndexError, match="index 9 out of range for axis 2"):
        tt.slice({2: 9})
    with pytest.raises(ValueError, match="axis"):
        tt.slice({7: 0})
    with pytest.raises(ValueError, match="rank mismatch"):
        TensorTrain([np.ones((1, 2, 2)), np.ones((3, 2, 1))])


# ---- progress and cancellation --------------------------------------------------

def test_progress_is_monotone_and_reaches_one(rng):
    seen: list[float] = []
    tt_svd(smooth_tensor(rng, (6, 7, 8, 5)).astype(np.float32), 0.05,
           progress=lambda f, m: seen.append(f))
    assert seen[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in seen)
    assert seen == sorted(seen)


@pytest.mark.parametrize("stop_after", [1, 3, 8])
def test_cancellation_raises_and_leaves_nothing(rng, stop_after):
    a = smooth_tensor(rng, (8, 9, 10, 7)).astype(np.float32)
    calls = []

    def cb(f: float, m: str) -> bool:
        calls.append(f)
        return len(calls) < stop_after

    gc.collect()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    with pytest.raises(Cancelled):
        tt_svd(a, 0.05, progress=cb)
    gc.collect()
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert len(calls) == stop_after
    assert after - before < 64 * 1024  # nothing half-built is kept alive


def test_rounding_can_be_cancelled(rng):
    tt = tt_svd(smooth_tensor(rng, (5, 6, 7)).astype(np.float32), 0.0)
    with pytest.raises(Cancelled):
        tt.round(0.1, progress=lambda f, m: False)


# ---- memory ------------------------------------------------------------------------

def test_uint8_input_is_never_copied_to_float32_in_full(rng, monkeypatch):
    monkeypatch.setattr(operands, "BLOCK_ELEMS", 1 << 13)
    a = (smooth_tensor(rng, (5, 80, 6, 10, 10)) * 40 + 100).clip(0, 255).astype(np.uint8)
    f32 = a.size * 4
    tracemalloc.start()
    # threads=None: the arrays of the algorithm only (no BLAS thread control, whose one-time
    # scan of the loaded libraries is 0.8 MB once an earlier test has loaded Qt and VTK)
    tt = tt_svd(a, 0.05, order=(1, 0, 2, 3, 4), threads=None)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # blocks are converted one at a time; the first projection C1 (R1 x 3000) is small
    c1 = tt.ranks[0] * (a.size // 80) * 4
    assert c1 < 0.25 * f32
    assert peak < 0.5 * f32  # any full float32 copy of the input alone would exceed f32


def test_refused_up_front_when_the_first_step_cannot_fit(monkeypatch):
    monkeypatch.setenv("TTBTF_MAX_BYTES", str(10**6))
    a = np.zeros((64, 64, 64), dtype=np.uint8)
    with pytest.raises(ttcore.InsufficientMemoryError, match="TT-SVD of a"):
        tt_svd(a, 0.1)


@pytest.mark.parametrize("sweep", ["left", "right"])
@pytest.mark.parametrize("gram_max", [None, 4])
def test_a_small_job_fits_a_small_budget(rng, monkeypatch, sweep, gram_max):
    """The memory plans count blocks of at most the matrix's size: a 40 kB input is not
    refused under a 20 MiB limit (a fixed 3 x 2^23-element block floor, 96-192 MiB, did)."""
    monkeypatch.setenv("TTBTF_MAX_BYTES", str(20 * 2**20))
    if gram_max is not None:  # the randomized range finder's plan too
        monkeypatch.setattr(trunc, "_GRAM_MAX", gram_max)
    a = smooth_tensor(rng, (6, 7, 3, 9, 9)).astype(np.float32)
    tt = tt_svd(a, 0.05, sweep=sweep)
    assert rel_err(a, tt.full()) <= 0.05 * (1 + 1e-4)


def test_randomized_path_refuses_growth_that_cannot_fit(rng, monkeypatch):
    monkeypatch.setattr(trunc, "_GRAM_MAX", 12)
    a = rng.standard_normal((40, 40, 40)).astype(np.float32)
    for module in (trunc, randomized):  # neither the range finder nor a Gram fits
        monkeypatch.setattr(module, "check_memory", _fake_limit(2_000_000, "Gram"))
    with pytest.raises(ttcore.InsufficientMemoryError, match="randomized range finder"):
        tt_svd(a, 0.01)


def _fake_limit(limit: int, *also: str):
    def check(nbytes: int, what: str, fraction: float = 0.9) -> None:
        if any(w in what for w in ("randomized", *also)) and nbytes > limit:
            raise ttcore.InsufficientMemoryError(f"{what} needs {nbytes} bytes")
    return check


@pytest.mark.parametrize("side", ["left", "right"])
def test_range_finder_gives_way_to_the_gram_near_full_rank(rng, monkeypatch, side):
    """A short side above the Gram limit whose rank turns out near full: the range finder
    stops at a sixth of it (a rank-7936 range finder on a full-size step needed 19.7 GiB
    where a Gram of the same side fits) and the Gram answers, to the same bound."""
    monkeypatch.setattr(trunc, "_GRAM_MAX", 16)
    shape = (600, 300)
    a = rng.standard_normal(shape).astype(np.float32)  # full rank
    if side == "left":
        op, kw = operands.Matrix(a.T), {}             # short side 300 (> one 256 block)
    else:
        op, kw = operands.Rows(a.reshape(20, 30, 300), 2), {"side": "right", "keep_c": True}
    rel = 0.05 ** 2
    tr = trunc.truncate(op, None, rel, None, np.dtype(np.float32), None, "test", **kw)
    assert tr.method.startswith("gram"), tr.method
    full = float(np.sum(a.astype(np.float64) ** 2))
    assert tr.discarded <= rel * full * (1 + 1e-4)
    approx = tr.basis @ tr.coef if side == "left" else tr.coef @ tr.basis.T
    truth = float(np.sum(((a.T if side == "left" else a).astype(np.float64) - approx) ** 2))
    assert truth == pytest.approx(tr.discarded, rel=1e-2, abs=1e-3 * full * rel)
    # without room for the Gram it carries on (and the range finder's own plan decides)
    monkeypatch.setattr(trunc, "_fits", lambda nbytes: False)
    tr2 = trunc.truncate(op, None, rel, None, np.dtype(np.float32), None, "test", **kw)
    assert tr2.method.startswith("rand") and tr2.discarded <= rel * full * (1 + 1e-4)


def test_a_tight_right_truncation_keeps_c_in_the_output_dtype(rng, monkeypatch):
    """A float32 job at a budget below the float32 Gram's (eps 0.0155 at full size) sums a
    float64 Gram: its kept C is stored in float32 as it is computed, never as a float64
    matrix cast afterwards (11 GB at ribbed_pullover's step 3), and the plan says so."""
    monkeypatch.setattr(operands, "BLOCK_ELEMS", 1 << 12)
    monkeypatch.setattr(norms, "CHUNK", 1 << 12)  # the norm's buffer small, as at full size
    a = rng.standard_normal((4000, 100)).astype(np.float32)  # C dominates: m >> s
    op = operands.Rows(a.reshape(40, 100, 100), 2)
    rel = 0.5 * trunc._GRAM32_MIN_BUDGET  # the float64 Gram
    f32, f64 = np.dtype(np.float32), np.dtype(np.float64)
    plan = trunc._right_work(op.shape, f64, f32, None, True)
    trunc.truncate(op, None, rel, None, f32, None, "warm-up", side="right", keep_c=True)
    tracemalloc.start()
    try:
        tr = trunc.truncate(op, None, rel, None, f32, None, "test", side="right", keep_c=True)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert tr.method == "gram64" and tr.coef.dtype == np.float32
    assert plan < 4000 * 100 * 8  # a float64 C (3.2 MB) would not fit in the plan ...
    assert peak <= plan           # ... and the job stays within it
    assert tr.c_norm2 == pytest.approx(float(np.sum(tr.coef.astype(np.float64) ** 2)),
                                       rel=1e-12)
    truth = float(np.sum((a.astype(np.float64) - tr.coef @ tr.basis.T) ** 2))
    full = float(np.sum(a.astype(np.float64) ** 2))
    assert tr.discarded <= rel * full * (1 + 1e-6)
    assert truth == pytest.approx(tr.discarded, rel=1e-3, abs=1e-4 * rel * full)


def test_range_finder_keeps_a_low_rank_side(rng, monkeypatch):
    monkeypatch.setattr(trunc, "_GRAM_MAX", 16)
    low = (rng.standard_normal((600, 12)) @ rng.standard_normal((12, 300))).astype(np.float32)
    tr = trunc.truncate(operands.Matrix(low.T), None, 1e-4, None, np.dtype(np.float32), None,
                        "test")
    assert tr.method.startswith("rand") and tr.rank == 12


def test_rounding_a_float16_tt_keeps_its_storage_error_in_the_bound(rng):
    a = (smooth_tensor(rng, (6, 7, 5, 6)) * 1e4).astype(np.float32)
    h = tt_svd(a, 0.01).astype(np.float16)
    r = h.round(0.05)
    assert r.dtype == np.float32 and r.storage_error == 0.0
    assert r.error >= h.error + h.storage_error
    assert rel_err(a, r.full()) <= r.error
    assert not r.error_exact


def test_full_size_pipeline_in_miniature(rng, monkeypatch):
    """uint8 input, a mode order, blocked reading and the randomized path, all at once."""
    monkeypatch.setattr(operands, "BLOCK_ELEMS", 1 << 12)
    monkeypatch.setattr(trunc, "_GRAM_MAX", 30)
    a = (smooth_tensor(rng, (12, 10, 3, 9, 8)) * 30 + 120).clip(0, 255).astype(np.uint8)
    order = (1, 0, 2, 4, 3)
    ref = tt_svd(a.astype(np.float64), 0.03, order=order, dtype=np.float64)
    tt = tt_svd(a, 0.03, order=order)
    assert any(m.startswith("rand") for m in tt.methods)
    true = rel_err(a, tt.full())
    assert true <= 0.03 + 1e-6
    assert tt.error == pytest.approx(true, rel=2e-3)
    assert tt.n_params <= 1.3 * ref.n_params


# ---- right-to-left sweep (the full-size BTF path) -------------------------------------

def btf_like(rng: np.random.Generator, shape=(10, 9, 3, 12, 11)) -> np.ndarray:
    return (smooth_tensor(rng, shape) * 30 + 120).clip(0, 255).astype(np.uint8)


def test_auto_sweep_goes_right_for_a_btf_and_left_on_ties():
    assert ttmod._choose_sweep((256, 256, 3, 81, 81)) == "right"
    assert ttmod._choose_sweep((128, 128, 3, 81, 81)) == "right"
    assert ttmod._choose_sweep((81, 81, 3, 256, 256)) == "left"
    assert ttmod._choose_sweep((4, 5, 5, 4)) == "left"
    assert ttmod._choose_sweep((30, 40, 50)) == "left"


@pytest.mark.parametrize("eps", [0.2, 0.03, 3e-3, 1e-7])
def test_right_sweep_keeps_the_bound_and_matches_the_left_one(rng, eps):
    a = btf_like(rng)
    left = tt_svd(a, eps, sweep="left")
    right = tt_svd(a, eps, sweep="right")
    true = rel_err(a, right.full())
    assert true <= eps * (1 + 1e-4) + 5e-7
    assert right.error == pytest.approx(true, rel=2e-3, abs=1e-6)
    assert right.n_params <= 1.3 * left.n_params
    assert len(right.methods) == a.ndim - 1
    # right-orthonormal cores 2..N-1: each (R_k, I_k R_k+1) unfolding has orthonormal rows
    for core in right.cores[2:]:  # core 1 may hold B of a wide last step
        g = core.reshape(core.shape[0], -1).astype(np.float64)
        np.testing.assert_allclose(g @ g.T, np.eye(core.shape[0]), atol=1e-4)


@pytest.mark.parametrize("eps", [0.02, 0.2])
@pytest.mark.parametrize("path,knobs", [
    ("gram32r", {"PARTIAL_EIGH_MIN": 16, "PARTIAL_K_MIN": 2, "PARTIAL_MAX": 2}),
    ("rand", {"_GRAM_MAX": 8}),
])
def test_right_sweep_fast_paths_agree_with_dense_reference(rng, monkeypatch, eps, path, knobs):
    a = smooth_tensor(rng, (6, 7, 9, 10)).astype(np.float32)
    ref = tt_svd(a.astype(np.float64), eps, sweep="right", dtype=np.float64)
    for knob, value in knobs.items():
        monkeypatch.setattr(eig if knob.startswith("PARTIAL") else trunc, knob, value)
    fast = tt_svd(a, eps, sweep="right")
    assert any(m.startswith(path) for m in fast.methods)
    true = rel_err(a, fast.full())
    assert true <= eps + 1e-6
    assert fast.error == pytest.approx(true, rel=2e-3)
    assert fast.n_params <= 1.3 * ref.n_params


def test_right_sweep_falls_back_to_an_exact_svd_when_lapack_fails(rng, monkeypatch):
    a = btf_like(rng)

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("eigh did not converge (simulated)")

    monkeypatch.setattr(trunc, "eigh_desc", broken)
    tt = tt_svd(a, 0.05, sweep="right")
    assert all(m.endswith("-fallback") for m in tt.methods)
    true = rel_err(a, tt.full())
    assert true <= 0.05 + 1e-6
    assert tt.error == pytest.approx(true, rel=2e-3)


def test_right_sweep_rank_cap_reports_exact_error(rng):
    a = rng.standard_normal((6, 7, 8, 9)).astype(np.float32)
    with pytest.warns(ttcore.ToleranceWarning):
        tt = tt_svd(a, 0.01, max_rank=4, sweep="right")
    assert tt.rank_capped and max(tt.ranks) <= 4
    assert tt.error == pytest.approx(rel_err(a, tt.full()), rel=1e-3)


def test_right_sweep_never_stores_the_first_projection(rng, monkeypatch):
    """uint8 in, blocked reading, a mode order: no float32 copy, no stored A V either."""
    monkeypatch.setattr(operands, "BLOCK_ELEMS", 1 << 12)
    a = btf_like(rng, (40, 30, 3, 10, 12))
    f32 = a.size * 4
    tracemalloc.start()
    tt = tt_svd(a, 0.05, order=(1, 0, 2, 3, 4), sweep="right", threads=None)  # see above
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    first_projection = a.size // 12 * tt.ranks[-1] * 4
    assert peak < 0.8 * first_projection  # A V (36000 x R4) was never held
    assert peak < 0.25 * f32
    assert rel_err(a, tt.full()) <= 0.05 + 1e-6


def test_right_sweep_cancels_inside_a_step(rng):
    a = btf_like(rng, (12, 10, 3, 20, 20))
    seen = []

    def stop_in_step_two(fraction, message):
        seen.append(message)
        return "step 2/4" not in message

    with pytest.raises(Cancelled):
        tt_svd(a, 0.05, sweep="right", progress=stop_in_step_two)
    assert "Gram" in seen[-1] and "ETA" in seen[-1]


def test_bad_sweep_is_refused():
    with pytest.raises(ValueError, match="sweep"):
        tt_svd(np.ones((2, 3, 4)), 0.1, sweep="up")


@pytest.mark.parametrize("m,big,r", [(1000, 37, 20), (5, 3, 1), (30000, 50, 49)])
def test_compacting_columns_in_place_keeps_the_values(rng, m, big, r):
    c = rng.standard_normal((m, big)).astype(np.float32)
    ref = c[:, :r].copy()
    out = operands.compact_columns(c, r)
    assert np.shares_memory(out, c) and out.flags.c_contiguous
    np.testing.assert_array_equal(out, ref)
