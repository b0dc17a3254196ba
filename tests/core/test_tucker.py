"""Tucker / N-SVD: error guarantees, HOOI monotonicity, decoding, storage, accounting, errors."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

import ttcore
from ttcore import Cancelled, InsufficientMemoryError, Tucker
from ttcore.decompositions import tucker as tucker_fn
from ttcore.decompositions.tucker import hooi as tk_hooi
from ttcore.decompositions.tucker import paper_ranks, plan_memory
from ttcore.decompositions.tucker import plan as tk_plan
from ttcore.decompositions.tucker import ranks as tk_ranks
from ttcore.decompositions.tucker import streamed as tk_streamed
from ttcore.linalg import unfoldings
from ttcore.linalg.unfoldings import gram as _gram
from ttcore.linalg.unfoldings import ttm as _ttm


def dense(t: Tucker) -> np.ndarray:
    """Independent reconstruction with einsum in float64."""
    letters = "abcdefgh"[: t.ndim]
    upper = "ABCDEFGH"[: t.ndim]
    pairs = ",".join(u + lo for u, lo in zip(upper, letters, strict=True))
    spec = letters + "," + pairs + "->" + upper
    return np.einsum(spec, np.asarray(t.core, np.float64),
                     *[np.asarray(f, np.float64) for f in t.factors], optimize=True)


def low_rank(rng, shape, ranks, noise=0.0):
    core = rng.standard_normal(ranks)
    fs = [np.linalg.qr(rng.standard_normal((n, r)))[0] for n, r in zip(shape, ranks, strict=True)]
    a = dense(Tucker(core, fs))
    return a + noise * np.linalg.norm(a) / math.sqrt(a.size) * rng.standard_normal(shape)


def rel(a, b):
    return float(np.linalg.norm(np.asarray(a, np.float64) - b) / np.linalg.norm(b))


@pytest.fixture(autouse=True)
def one_worker(monkeypatch):
    """The streamed passes on the calling thread: the tiny blocks of these tests would
    spend their time handing work between threads (two workers: their own tests below)."""
    monkeypatch.setattr(tk_plan, "n_workers", lambda: 1)


@pytest.fixture
def btf_like(rng):
    """A small 5-mode tensor with decaying spectra, stored as uint8 like a BTF."""
    a = low_rank(rng, (12, 11, 3, 9, 10), (6, 6, 3, 5, 5), noise=0.3)
    a = (a - a.min()) / (a.max() - a.min()) * 255
    return np.rint(a).astype(np.uint8)


# ---- error guarantees -------------------------------------------------------

@pytest.mark.parametrize("eps", [0.02, 0.1, 0.3])
def test_sthosvd_error_bound_holds_and_is_reported_exactly(rng, eps):
    a = low_rank(rng, (14, 13, 3, 12, 11), (7, 7, 3, 6, 6), noise=0.2).astype(np.float32)
    t = ttcore.tucker(a, eps=eps, iters=0)
    true = rel(dense(t), a)
    assert true <= eps
    assert t.error == pytest.approx(true, rel=1e-3, abs=1e-6)
    assert t.errors_per_iteration == [t.error]
    assert all(r <= n for r, n in zip(t.ranks, a.shape, strict=True))


def test_hooi_error_never_increases_and_matches_dense(rng):
    a = low_rank(rng, (15, 14, 3, 13, 12), (8, 8, 3, 7, 7), noise=0.5)
    t = ttcore.tucker(a, ranks=(4, 5, 2, 3, 4), iters=4)
    errs = t.errors_per_iteration
    assert len(errs) == 5
    assert all(b <= a_ for a_, b in zip(errs, errs[1:], strict=False))
    assert errs[-1] < errs[0]  # HOOI does improve on the initialisation here
    assert t.error == errs[-1]
    assert t.error == pytest.approx(rel(dense(t), a), rel=1e-6)


def test_tol_stops_early(rng):
    a = low_rank(rng, (10, 10, 3, 9, 9), (5, 5, 3, 4, 4), noise=0.5)
    t = ttcore.tucker(a, ranks=(3, 3, 2, 3, 3), iters=50, tol=1e-2)
    assert len(t.errors_per_iteration) < 51


def test_exact_recovery_of_known_multilinear_rank(rng):
    shape, ranks = (10, 12, 3, 14, 9), (4, 5, 3, 6, 2)
    a = low_rank(rng, shape, ranks)
    t = ttcore.tucker(a, ranks=ranks)
    assert t.error < 1e-6
    assert rel(t.full(), a) < 1e-10
    found = ttcore.tucker(a, eps=1e-6)
    assert found.ranks == ranks
    assert rel(found.full(), a) < 1e-6


def test_uint8_input_is_streamed_and_matches_float32(btf_like):
    r = (4, 4, 3, 3, 3)
    t8 = ttcore.tucker(btf_like, ranks=r)
    t32 = ttcore.tucker(btf_like.astype(np.float32), ranks=r)
    assert t8.core.dtype == np.float32
    assert t8.error == pytest.approx(t32.error, rel=1e-5)
    assert rel(t8.full(), t32.full()) < 1e-5
    assert t8.norm == pytest.approx(np.linalg.norm(btf_like.astype(np.float64)))


def test_tight_eps_works_in_float64(rng):
    a = low_rank(rng, (8, 9, 3, 7, 6), (8, 9, 3, 7, 6)).astype(np.float32)
    t = ttcore.tucker(a, eps=1e-4)
    assert t.core.dtype == np.float64
    assert t.error <= 1e-4


# ---- streaming kernels against dense references (the full-size paths) -----------

@pytest.mark.parametrize("budget", [50, 300, 1 << 22])
@pytest.mark.parametrize("mode", range(4))
def test_blocked_gram_and_projection_match_dense(rng, monkeypatch, budget, mode):
    monkeypatch.setattr(unfoldings, "BLOCK_VALUES", budget)  # forces row and column splits
    a = rng.integers(0, 256, size=(5, 7, 3, 300)).astype(np.uint8)
    ad = a.astype(np.float64)
    axes = [k for k in range(4) if k != mode]
    g = _gram(a, mode, np.dtype(np.float32), None, "")
    ref = np.tensordot(ad, ad, axes=(axes, axes))
    assert np.abs(g - ref).max() <= 1e-6 * np.abs(ref).max()
    u = np.linalg.qr(rng.standard_normal((a.shape[mode], 2)))[0]
    y = _ttm(a, mode, u, np.dtype(np.float32), None, "")
    yref = np.moveaxis(np.tensordot(ad, u, axes=([mode], [0])), -1, mode)
    assert np.abs(y - yref).max() <= 1e-5 * np.abs(yref).max()


def traced_peak(job):
    """``(job(), peak bytes traced while it ran)``."""
    tracemalloc.start()
    try:
        out = job()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return out, peak


@pytest.mark.parametrize("ranks", [(6, 4, 3, 3, 3), (20, 20, 3, 15, 15), (45, 5, 3, 17, 4)])
def test_working_set_stays_within_the_plan(rng, monkeypatch, ranks):
    monkeypatch.setattr(unfoldings, "BLOCK_VALUES", 8192)  # so the arrays, not the blocks, dominate
    a = rng.integers(0, 256, size=(48, 22, 3, 18, 20)).astype(np.uint8)
    t, peak = traced_peak(lambda: ttcore.tucker(a, ranks=ranks))
    plan = plan_memory(a.shape, t.ranks, 3, 4)
    assert 0.5 * plan <= peak <= plan


def test_refuses_up_front_when_memory_would_not_fit(btf_like, monkeypatch):
    monkeypatch.setenv("TTBTF_MAX_BYTES", "1000")
    calls = []
    with pytest.raises(InsufficientMemoryError, match=r"needs about .* only 1000 B may be used"):
        ttcore.tucker(btf_like, ranks=(4, 4, 3, 3, 3), progress=lambda f, m: calls.append(f))
    assert calls == []


# ---- decoding -----------------------------------------------------------------

@pytest.fixture
def small_tucker(rng, btf_like):
    return ttcore.tucker(btf_like, ranks=(5, 4, 2, 3, 4), iters=1)


def test_evaluate_fibers_slice_full_equal_dense(small_tucker, rng):
    t = small_tucker
    ref = dense(t)
    assert np.abs(t.full() - ref).max() < 1e-3
    idx = np.stack([rng.integers(0, s, 200) for s in t.shape], axis=1)
    assert np.abs(t.evaluate(idx) - ref[tuple(idx.T)]).max() < 1e-3
    for axis in range(t.ndim):
        fib = t.fibers(idx, axis)
        want = _fibre_ref(ref, idx, axis)
        assert fib.shape == (len(idx), t.shape[axis])
        assert np.abs(fib - want).max() < 1e-3
    assert np.abs(t.slice({3: 2, 4: 7}) - ref[:, :, :, 2, 7]).max() < 1e-3
    assert np.abs(t.slice({0: 1, 2: 2}) - ref[1, :, 2]).max() < 1e-3
    assert t.slice({k: 0 for k in range(5)}).shape == ()
    assert t.evaluate(np.zeros((0, 5), int)).shape == (0,)


def _fibre_ref(ref, idx, axis):
    out = []
    for row in idx:
        key = tuple(slice(None) if k == axis else int(i) for k, i in enumerate(row))
        out.append(ref[key])
    return np.array(out)


def test_float16_storage_is_balanced_and_storage_error_measured(rng):
    # Values near 60000 on 20k entries: the leading core entry (~ ||A||) overflows float16.
    a = 6e4 * (1 + 0.05 * rng.standard_normal((20, 18, 3, 9, 8))).astype(np.float32)
    t = ttcore.tucker(a, ranks=(5, 5, 3, 4, 4))
    assert np.abs(t.core).max() > np.finfo(np.float16).max
    h = t.astype("float16")
    assert h.core.dtype == np.float16 and all(f.dtype == np.float16 for f in h.factors)
    assert all(np.isfinite(x).all() for x in [h.core, *h.factors])
    measured = np.linalg.norm(dense(h) - dense(t)) / t.norm  # relative to ||A||
    assert 0 < h.storage_error < 2e-3
    assert h.storage_error == pytest.approx(measured, rel=1e-3)
    assert h.nbytes() == t.nbytes("float16") == 2 * t.n_params
    assert np.abs(h.evaluate([[1, 2, 0, 3, 4]]) - dense(t)[1, 2, 0, 3, 4]) < 2e-3 * 6e4
    assert h.astype(np.float32).storage_error == h.storage_error  # widening adds nothing
    with pytest.raises(ValueError, match="floating"):
        t.astype(np.int16)


def test_balancing_keeps_the_product_and_refuses_what_cannot_fit():
    from ttcore.decompositions.base import balance_powers_of_two

    a, b = np.full((2, 2), 3e6), np.full((2, 2), 1e-3)
    sa, sb = balance_powers_of_two([a, b], np.float16)
    assert np.allclose(sa @ sb, a @ b, rtol=0) and max(sa.max(), sb.max()) < 65504
    with pytest.raises(ValueError, match="float16"):
        balance_powers_of_two([np.full(3, 1e12), np.full(3, 1e12)], np.float16)


# ---- accounting ---------------------------------------------------------------

TABLE1 = [  # N-SVD rows of the seed paper: ranks, operations, space (MB)
    ((96, 96, 3, 30, 30), 50_028_537, 47.6),
    ((71, 71, 3, 22, 22), 14_743_781, 14.0),
    ((93, 93, 3, 30, 30), 46_958_637, 44.6),
    ((111, 111, 3, 35, 35), 90_971_227, 86.5),
    ((74, 74, 3, 23, 23), 17_500_030, 16.7),
    ((78, 78, 3, 25, 25), 22_963_322, 21.8),
]
UBO = (256, 256, 3, 81, 81)


def _stub(ranks, shape=UBO):
    z = np.float32(0)
    return Tucker(np.broadcast_to(z, ranks),
                  [np.broadcast_to(z, (i, r)) for i, r in zip(shape, ranks, strict=True)])


@pytest.mark.parametrize(("ranks", "ops", "mb"), TABLE1)
def test_ops_and_size_reproduce_the_papers_table1(ranks, ops, mb):
    t = _stub(ranks)
    assert t.ops_per_texel() == ops
    assert round(t.nbytes() / 2**20, 1) == mb
    assert t.compression_ratio() == pytest.approx(math.prod(UBO) / t.nbytes())


def test_ops_formula_parts():
    # one scalar: every mode contracted, (2R-1) x the core entries left each time
    t = _stub((2, 3, 4), (5, 5, 5))
    assert t.ops_per_texel(colour_axis=None) == 3 * 12 + 5 * 4 + 7
    with pytest.raises(ValueError, match="colour_axis"):
        t.ops_per_texel(colour_axis=3)
    # keeping mode 1 (3 colours): modes 0 and 2 contracted, then the 5 x 3 colour factor
    c = _stub((2, 3, 4), (5, 5, 5))
    kept = 3 * 12 + 7 * 3  # mode 0: (2*2-1) x 12 entries left; mode 2: (2*4-1) x 3
    assert c.ops_per_texel(colour_axis=1, convention="minimal") == kept + 5 * 5
    assert c.ops_per_texel(colour_axis=1) == kept + 5 * 4
    with pytest.raises(ValueError, match="convention"):
        c.ops_per_texel(convention="fast")


def test_paper_ranks_for_a_size_and_for_an_error(btf_like):
    assert paper_ranks(UBO, target_nbytes=int(47.6 * 2**20)) == (96, 96, 3, 30, 30)
    assert paper_ranks(UBO, target_nbytes=int(14.1 * 2**20)) == (71, 71, 3, 22, 22)
    r = paper_ranks(btf_like.shape, target_error=0.08, array=btf_like)
    assert r[2] == 3
    assert ttcore.tucker(btf_like, ranks=r, iters=0).error <= 0.08
    smaller = tk_ranks._paper_shape_ranks(btf_like.shape, r[0] - 1, 2)
    if r[0] > 1:
        assert ttcore.tucker(btf_like, ranks=smaller, iters=0).error > 0.08
    loose = paper_ranks(btf_like.shape, target_error=0.08, array=btf_like, refine=False)
    assert loose[0] >= r[0]
    with pytest.raises(ValueError, match="exactly one"):
        paper_ranks(UBO)
    with pytest.raises(ValueError, match="array"):
        paper_ranks(UBO, target_error=0.1)
    with pytest.raises(ValueError, match="smallest"):
        paper_ranks(UBO, target_nbytes=10)


# ---- serialisation ------------------------------------------------------------

def test_to_arrays_from_arrays_roundtrip(small_tucker):
    h = small_tucker.astype(np.float16)
    meta, arrays = h.to_arrays()
    import json
    meta = json.loads(json.dumps(meta))
    back = Tucker.from_arrays(meta, arrays)
    assert back.shape == h.shape and back.ranks == h.ranks
    assert back.error == h.error and back.storage_error == h.storage_error
    assert back.errors_per_iteration == h.errors_per_iteration
    np.testing.assert_array_equal(back.full(), h.full())
    bad = dict(arrays, factor1=arrays["factor1"][:-1])
    with pytest.raises(ValueError, match="factor1"):
        Tucker.from_arrays(meta, bad)
    with pytest.raises(ValueError, match="missing"):
        Tucker.from_arrays(meta, {"core": arrays["core"]})
    with pytest.raises(ValueError, match="tt"):
        Tucker.from_arrays(dict(meta, method="tt"), arrays)


# ---- bad input ----------------------------------------------------------------

def test_ranks_larger_than_a_mode_clip_with_a_warning(rng):
    a = rng.random((6, 5, 3, 4))
    with pytest.warns(UserWarning, match="clipped"):
        t = ttcore.tucker(a, ranks=(9, 2, 7, 4))
    assert t.ranks == (6, 2, 3, 4)
    with pytest.warns(UserWarning, match="clipped"):
        assert ttcore.tucker(a, ranks=5).ranks == (5, 5, 3, 4)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({}, "exactly one"),
    ({"ranks": 2, "eps": 0.1}, "exactly one"),
    ({"ranks": (2, 2)}, "one per mode"),
    ({"ranks": (2, 0, 2)}, ">= 1"),
    ({"ranks": "abc"}, "ranks"),
    ({"eps": 1.5}, r"\[0, 1\)"),
    ({"ranks": 2, "iters": -1}, "iters"),
    ({"ranks": 2, "tol": -1.0}, "tol"),
])
def test_bad_arguments_are_refused(rng, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ttcore.tucker(rng.random((4, 5, 3)), **kwargs)


def test_bad_arrays_are_refused():
    with pytest.raises(ValueError, match="0-d"):
        ttcore.tucker(np.float32(3), ranks=1)
    with pytest.raises(ValueError, match="NaN"):
        ttcore.tucker(np.array([[1.0, np.nan], [0, 1]]), ranks=1)
    zero = ttcore.tucker(np.zeros((3, 4)), ranks=1)  # all zeros is exact, not an error
    assert zero.error == 0.0 and not zero.full().any() and zero.ranks == (1, 1)


def test_bad_queries_are_refused(small_tucker):
    with pytest.raises(IndexError, match="axis 3"):
        small_tucker.evaluate([[0, 0, 0, 99, 0]])
    with pytest.raises(ValueError, match="shape"):
        small_tucker.evaluate([[0, 0, 0]])
    with pytest.raises(ValueError, match="axis"):
        small_tucker.fibers([[0, 0, 0, 0, 0]], axis=7)
    with pytest.raises(IndexError, match="axis 1"):
        small_tucker.slice({1: 50})
    with pytest.raises(ValueError, match="one factor per mode"):
        Tucker(np.zeros((2, 2)), [np.zeros((3, 2))])


# ---- progress and cancellation ------------------------------------------------

def test_progress_is_reported_per_block_and_cancellation_is_prompt(btf_like, monkeypatch):
    monkeypatch.setattr(unfoldings, "BLOCK_VALUES", 256)
    seen = []

    def record(fraction, message):
        seen.append(fraction)

    ttcore.tucker(btf_like, ranks=(4, 4, 3, 3, 3), progress=record)
    assert len(seen) > 100 and seen[-1] == 1.0
    assert all(b >= a - 1e-12 for a, b in zip(seen, seen[1:], strict=False))

    calls = []

    def stop_in_first_gram(fraction, message):
        calls.append(message)
        return not message.startswith("HOSVD: Gram")

    with pytest.raises(Cancelled):
        ttcore.tucker(btf_like, ranks=(4, 4, 3, 3, 3), progress=stop_in_first_gram)
    assert calls[-1].startswith("HOSVD: Gram") and sum(c.startswith("HOSVD") for c in calls) == 1


def test_public_names():
    assert ttcore.tucker is tucker_fn
    assert issubclass(ttcore.Tucker, ttcore.Decomposition)
    assert ttcore.Tucker.method == "tucker"


@pytest.mark.parametrize("shape", [(7,), (6, 5), (6, 5, 4)])
def test_decoding_low_order_tensors(rng, shape):
    ranks = [1] if len(shape) == 1 else [s - 2 for s in shape]
    t = ttcore.tucker(rng.random(shape), ranks=ranks)
    ref = dense(t)
    idx = np.stack([rng.integers(0, s, 30) for s in shape], axis=1)
    assert np.allclose(t.evaluate(idx), ref[tuple(idx.T)])
    assert np.allclose(t.fibers(idx, axis=0), _fibre_ref(ref, idx, 0))
    assert np.allclose(t.full(), ref)


def test_float32_miss_falls_back_to_float64(rng, monkeypatch, caplog):
    # float32 may fail to resolve a tight error (||A||^2 - ||G||^2 loses it): the job is then
    # redone in float64 instead of returning a result that breaks the bound. Whether float32
    # misses depends on the CPU's BLAS kernels, so the miss is injected: the float32 pass
    # reports an error above eps, whatever this machine computed.
    monkeypatch.setattr(tk_hooi, "FLOAT64_EPS", 0.0)
    real = tk_hooi._tucker
    works = []

    def float32_misses(a, fixed, eps, iters, progress, tol, work):
        works.append(np.dtype(work))
        result = real(a, fixed, eps, iters, progress, tol, work)
        if work != np.float64:
            result.error = 2 * eps
        return result

    monkeypatch.setattr(tk_hooi, "_tucker", float32_misses)
    a = low_rank(rng, (8, 9, 3, 7, 6), (3, 3, 2, 3, 3)).astype(np.float32)
    seen = []
    with caplog.at_level("INFO", logger="ttcore.decompositions.tucker"):
        t = ttcore.tucker(a, eps=1e-5, progress=lambda f, m: seen.append(f))
    assert works == [np.float32, np.float64]
    assert "redoing in float64" in caplog.text
    assert all(b >= a_ - 1e-12 for a_, b in zip(seen, seen[1:], strict=False))  # no jump back
    assert t.core.dtype == np.float64
    assert t.error <= 1e-5
    assert rel(dense(t), a.astype(np.float64)) <= 1e-5


def test_float32_meeting_eps_is_kept(rng, monkeypatch, caplog):
    # the other branch, forced the same way: a float32 pass that meets eps is not redone
    monkeypatch.setattr(tk_hooi, "FLOAT64_EPS", 0.0)
    real = tk_hooi._tucker
    works = []

    def float32_meets(a, fixed, eps, iters, progress, tol, work):
        works.append(np.dtype(work))
        result = real(a, fixed, eps, iters, progress, tol, work)
        result.error = min(result.error, eps / 2)
        return result

    monkeypatch.setattr(tk_hooi, "_tucker", float32_meets)
    a = low_rank(rng, (8, 9, 3, 7, 6), (3, 3, 2, 3, 3)).astype(np.float32)
    with caplog.at_level("INFO", logger="ttcore.decompositions.tucker"):
        t = ttcore.tucker(a, eps=1e-5)
    assert works == [np.float32]
    assert "redoing in float64" not in caplog.text
    assert t.core.dtype == np.float32


# ---- streamed HOOI (large fixed-rank jobs) -------------------------------------------

@pytest.fixture
def streamed(monkeypatch):
    """Every fixed-rank job takes the streamed path."""
    monkeypatch.setattr(tk_plan, "STREAM_ABOVE_BYTES", 0)


@pytest.mark.parametrize("ranks,iters", [((6, 5, 3, 4, 4), 0), ((6, 5, 3, 4, 4), 3),
                                         ((11, 10, 3, 8, 9), 3), ((4, 10, 2, 9, 3), 2)])
def test_streamed_path_agrees_with_dense_reference_and_sequential(btf_like, monkeypatch,
                                                                  ranks, iters):
    seq = ttcore.tucker(btf_like, ranks=ranks, iters=iters)
    monkeypatch.setattr(tk_plan, "STREAM_ABOVE_BYTES", 0)
    assert tk_plan._streams(btf_like.shape, ranks, iters, 4)
    st = ttcore.tucker(btf_like, ranks=ranks, iters=iters)
    ref = btf_like.astype(np.float64)
    true = float(np.linalg.norm(st.full().astype(np.float64) - ref) / np.linalg.norm(ref))
    assert st.ranks == seq.ranks
    assert st.error == pytest.approx(true, rel=1e-3)
    errs = st.errors_per_iteration
    assert len(errs) == max(1, iters + 1)
    assert all(b <= a for a, b in zip(errs, errs[1:], strict=False))
    # per-iteration errors come from float32 Gram traces: the discarded energy to ~1e-6
    # of ||A||^2; the result's error is measured from the core
    assert errs[-1] ** 2 == pytest.approx(st.error ** 2, abs=2e-6)
    # HOSVD init instead of ST-HOSVD: after HOOI both reach the same error (within 1%)
    if iters:
        assert st.error <= seq.error * 1.01
    for f in st.factors:
        np.testing.assert_allclose(f.T.astype(np.float64) @ f, np.eye(f.shape[1]), atol=1e-5)


def test_streamed_path_stays_within_its_plan_and_below_the_sequential_one(rng, monkeypatch):
    monkeypatch.setattr(unfoldings, "BLOCK_VALUES", 2048)
    a = rng.integers(0, 256, size=(48, 22, 3, 18, 20)).astype(np.uint8)
    ranks = (40, 20, 3, 16, 18)  # near-full ranks: sequential intermediates ~ the input
    seq_plan = plan_memory(a.shape, ranks, 3, 4)
    monkeypatch.setattr(tk_plan, "STREAM_ABOVE_BYTES", 0)
    plan = plan_memory(a.shape, ranks, 3, 4)
    assert plan < 0.8 * seq_plan
    # the first streamed run's one-time allocations (lazy imports, the worker pool, the BLAS
    # controller) are no part of the plan: run alone, this test saw them push the peak 32 %
    # over it; in the suite an earlier test had paid them
    ttcore.tucker(a[:8, :6, :, :5, :5], ranks=(4, 3, 3, 3, 3))
    t, peak = traced_peak(lambda: ttcore.tucker(a, ranks=ranks))
    # then the peak is 0.97-1.02 of the plan from run to run (when the garbage collector
    # happens to run; a gc.collect() just before gives 1.0196 every time): the Python objects
    # of ~100 blocks of 2048 values, which the plan leaves out, are 2 % at this toy size
    assert peak <= 1.05 * plan
    assert t.error is not None


def test_streamed_path_reports_progress_and_cancels_promptly(btf_like, streamed, monkeypatch):
    monkeypatch.setattr(unfoldings, "BLOCK_VALUES", 256)
    seen = []
    ttcore.tucker(btf_like, ranks=(4, 4, 3, 3, 3), progress=lambda f, m: seen.append((f, m)))
    fr = [f for f, _ in seen]
    assert len(fr) > 50 and fr[-1] == 1.0
    assert all(b >= a - 1e-12 for a, b in zip(fr, fr[1:], strict=False))
    assert any("ETA" in m for _, m in seen)
    calls = []

    def stop_in_hooi(fraction, message):
        calls.append(message)
        return "HOOI 1" not in message

    with pytest.raises(Cancelled):
        ttcore.tucker(btf_like, ranks=(4, 4, 3, 3, 3), progress=stop_in_hooi)
    assert sum("HOOI" in c for c in calls) == 1


def test_streamed_path_with_tol_and_all_full_ranks(btf_like, streamed):
    t = ttcore.tucker(btf_like, ranks=(4, 4, 3, 3, 3), iters=20, tol=1e-3)
    assert len(t.errors_per_iteration) < 21
    full = ttcore.tucker(btf_like, ranks=btf_like.shape, iters=2)
    assert full.error == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("shape,axis,r", [((7, 5, 6), 0, 3), ((7, 5, 6), 2, 4), ((4, 9, 40), 1, 5),
                                          ((4, 9, 6), 1, 5), ((1, 6, 1), 1, 2)])
def test_projection_steps_match_tensordot(rng, shape, axis, r):
    # every BLAS form of one projection step: last axis, first axis, stacked middle, and a
    # middle axis with a short trailing extent (moved last first)
    x = rng.standard_normal(shape).astype(np.float32)
    u = np.linalg.qr(rng.standard_normal((shape[axis], r)))[0].astype(np.float32)
    out = np.empty(shape[:axis] + (r,) + shape[axis + 1:], np.float32)
    tk_streamed._contract(x, axis, u, out)
    ref = np.moveaxis(np.tensordot(x.astype(np.float64), u, axes=([axis], [0])), -1, axis)
    assert np.abs(out - ref).max() <= 1e-5 * np.abs(ref).max()


@pytest.mark.parametrize("shape,ranks", [
    ((10, 9, 7, 8, 6), (5, 4, 7, 3, 3)),   # the full-rank mode (7) cut in chunks of 3, 3, 1
    ((9, 8, 7, 6), (4, 4, 3, 3)),          # no full-rank mode: one chunk
    ((9, 3, 8), (4, 3, 3)),                # the full-rank mode in the middle, last mode 2
    ((12, 5), (4, 5)),                     # one mode with a factor
])
@pytest.mark.parametrize("iters", [0, 2])
def test_streamed_layouts_agree_with_dense_reference(rng, streamed, shape, ranks, iters):
    a = low_rank(rng, shape, tuple(max(1, r - 1) for r in ranks), noise=0.3).astype(np.float32)
    st = ttcore.tucker(a, ranks=ranks, iters=iters)
    ref = a.astype(np.float64)
    assert st.ranks == ranks
    assert st.error == pytest.approx(rel(dense(st), ref), rel=1e-4, abs=1e-6)
    assert st.core.shape == ranks
    for f in st.factors:
        np.testing.assert_allclose(f.T.astype(np.float64) @ f, np.eye(f.shape[1]), atol=1e-5)
    # the same job in float64 on the in-memory path: HOOI from HOSVD or ST-HOSVD ends alike
    seq = ttcore.tucker(ref, ranks=ranks, iters=max(iters, 8))
    assert st.error >= seq.error * (1 - 1e-4) - 1e-6
    if iters:
        assert st.error <= seq.error * 1.02 + 1e-6


def test_streamed_core_is_made_in_place_or_by_one_more_pass(btf_like, streamed, monkeypatch):
    # the last sweep's projection becomes the core (also when tol stops early); iters=0, or a
    # last sweep worse than the best one, takes one more pass - all give the dense error
    ref = btf_like.astype(np.float64)
    ranks = (6, 5, 3, 4, 4)

    def run(**kwargs):
        msgs = []
        t = ttcore.tucker(btf_like, ranks=ranks, progress=lambda f, m: msgs.append(m), **kwargs)
        assert t.error == pytest.approx(rel(dense(t), ref), rel=1e-4)
        return t, any("projecting for the core" in m for m in msgs)

    assert run(iters=2)[1] is False
    t, extra = run(iters=5, tol=1.0)  # stops after one iteration
    assert len(t.errors_per_iteration) == 2 and extra is False
    assert run(iters=0)[1] is True
    good = run(iters=2)[0]

    calls = [0]
    real = tk_streamed.leading

    def worse_in_the_last_sweep(g, rank):  # 4 HOSVD + 4 + 4 calls: spoil the last sweep
        calls[0] += 1
        u, lam = real(g, rank)
        if calls[0] > 8:
            u = np.ascontiguousarray(np.linalg.eigh(g)[1][:, :rank])  # the weakest directions
        return u, lam

    monkeypatch.setattr(tk_streamed, "leading", worse_in_the_last_sweep)
    t, extra = run(iters=2)
    assert extra is True
    assert t.errors_per_iteration[-1] == t.errors_per_iteration[-2]
    assert t.error == pytest.approx(good.errors_per_iteration[1], rel=1e-3)


def test_full_size_btf_plan_holds_one_projection_below_a_float32_copy():
    # 256 x 256 x 3 x 81 x 81 at the 30 dB ranks: the plan is the shared projection T of the
    # last two modes (236 x 236 x 3 x 81 x 81 float32) plus slabs - less than the input as
    # float32, and below the 6 GB target with the memory-mapped uint8 input (1.29 GB) added
    shape, ranks = (256, 256, 3, 81, 81), (236, 236, 3, 75, 75)
    assert tk_plan._streams(shape, ranks, 3, 4)
    plan = plan_memory(shape, ranks, 3, 4)
    t_bytes = 236 * 236 * 3 * 81 * 81 * 4
    assert t_bytes <= plan <= t_bytes + 0.5e9
    assert plan < math.prod(shape) * 4 and plan + math.prod(shape) < 6e9


@pytest.mark.parametrize("n", [1, 2])
def test_streamed_workers_agree_and_cancel(btf_like, streamed, monkeypatch, n):
    # one worker (no threadpoolctl) or two threads with BLAS on one thread: the same blocks,
    # combined in the same order, so the same result; a cancel stops within the pass
    if n == 2:
        pytest.importorskip("threadpoolctl")
    monkeypatch.setattr(tk_plan, "n_workers", lambda: n)
    monkeypatch.setattr(unfoldings, "BLOCK_VALUES", 512)  # many blocks per pass
    ranks = (6, 5, 3, 4, 4)
    t = ttcore.tucker(btf_like, ranks=ranks, iters=2)
    monkeypatch.setattr(tk_plan, "n_workers", lambda: 1)
    ref = ttcore.tucker(btf_like, ranks=ranks, iters=2)
    assert t.errors_per_iteration == pytest.approx(ref.errors_per_iteration, rel=1e-6)
    np.testing.assert_allclose(t.full(), ref.full(), rtol=0, atol=1e-3)
    monkeypatch.setattr(tk_plan, "n_workers", lambda: n)
    seen = []

    def stop_in_hooi(fraction, message):
        seen.append(message)
        return "HOOI 1" not in message

    with pytest.raises(Cancelled):
        ttcore.tucker(btf_like, ranks=ranks, progress=stop_in_hooi)
    assert sum("HOOI" in m for m in seen) == 1


def test_worker_results_come_in_order_and_are_combined(monkeypatch):
    pytest.importorskip("threadpoolctl")
    w = tk_streamed._Workers(np.dtype(np.float32), 2)
    try:
        tasks = [lambda k=k: k * k for k in range(20)]
        assert w.run(tasks) == [k * k for k in range(20)]
        got = []
        assert w.run(tasks, combine=got.append) == [] and got == [k * k for k in range(20)]
    finally:
        w.close()
