"""TT kernels of issue 21: the split random-access kernel and its cost model, the sampled sweep."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ttcore import TensorTrain
from ttcore.decompositions.tt import access

SHAPE = (5, 6, 3, 7, 4)


def _train(order=None, ranks=(3, 4, 5, 2), seed=0, dtype=np.float32) -> TensorTrain:
    rng = np.random.default_rng(seed)
    r = (1, *ranks, 1)
    dims = [SHAPE[a] for a in (order or range(5))]
    return TensorTrain([rng.standard_normal((r[k], n, r[k + 1])).astype(dtype)
                        for k, n in enumerate(dims)], order)


def _queries(m: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([rng.integers(0, s, m) for s in SHAPE], axis=1)


@pytest.mark.parametrize("order", [None, (4, 0, 1, 2, 3), (2, 4, 0, 3, 1)])
def test_split_kernel_equals_the_dense_fibres_at_every_bond_and_fibre(order):
    tt = _train(order)
    full = tt.full().astype(np.float64)
    idx = _queries(3000)  # more than one block of the kernel
    for axis, b in itertools.product(range(5), range(6)):
        f = tt._pos[axis]
        got = tt._split(idx, b, f)  # indices in the tensor's axis order
        want = np.moveaxis(full, axis, -1)[tuple(np.delete(idx, axis, axis=1).T)]
        np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-5 * np.abs(full).max())


def test_fibers_take_the_split_kernel_once_both_caches_fit(monkeypatch):
    tt = _train((4, 0, 1, 2, 3))  # l, x, y, c, v: the grouped (v, l) are at both ends
    tt.cache_limit = 1 << 20
    calls = []
    real = tt._split
    monkeypatch.setattr(tt, "_split", lambda t, b, f: calls.append(b) or real(t, b, f))
    idx = _queries(500)
    tt.warm_up(axis=2, queries=500)
    got = tt.fibers(idx, 2)
    assert calls, "the split kernel was not used"
    full = tt.full()
    np.testing.assert_allclose(got, full[idx[:, 0], idx[:, 1], :, idx[:, 3], idx[:, 4]],
                               rtol=1e-5, atol=1e-5)
    # grouped queries in this order are answered by the same kernel
    idx[:, 3:] = idx[:7, 3:].repeat(72, axis=0)[:500]
    np.testing.assert_allclose(tt.grouped_fibers(idx, 2, (3, 4)),
                               full[idx[:, 0], idx[:, 1], :, idx[:, 3], idx[:, 4]],
                               rtol=1e-5, atol=1e-5)


def test_split_kernel_reads_float16_cores_upcast_once():
    tt = _train(dtype=np.float32).astype(np.float16)
    tt.cache_limit = 1 << 20
    idx = _queries(200)
    ref = TensorTrain([c.astype(np.float32) for c in tt.cores]).full()
    for b in range(3):
        got = tt._split(idx, b, 2)
        assert got.dtype == np.float32
        np.testing.assert_allclose(got, ref[idx[:, 0], idx[:, 1], :, idx[:, 3], idx[:, 4]],
                                   rtol=1e-5, atol=1e-5)


def test_access_cost_of_the_split_plan_counts_its_rows_and_multiply_adds():
    tt = _train()
    tt.cache_limit = 1 << 20
    m = 10_000
    cost = tt.access_cost(m, axis=2)
    assert cost.plan.startswith("split at bond")
    b = int(cost.plan.split()[3].rstrip(":"))
    r = tt.cores[b].shape[0]
    assert cost.flops == 2.0 * m * 3 * r
    assert cost.bytes == 4.0 * m * (r + 3 * r + 3)
    assert cost.seconds(gflops=1.0, gbs=1e9) == pytest.approx(cost.flops / 1e9)
    assert cost.seconds(gflops=1e9, gbs=1.0) == pytest.approx(cost.bytes / 1e9)
    before = (set(tt._left_cache), set(tt._right_cache), dict(tt._regret))
    tt.access_cost(m, axis=None)  # a model only: builds and charges nothing
    assert (set(tt._left_cache), set(tt._right_cache), dict(tt._regret)) == before


def test_access_cost_without_caches_counts_the_middle_cores():
    tt = _train()
    tt.cache_limit = 1  # no cache beyond a single core
    cost = tt.access_cost(100, axis=2)
    assert not cost.plan.startswith("split")
    assert cost.flops >= 2.0 * 100 * sum(tt.cores[k].shape[0] * tt.cores[k].shape[2]
                                         for k in range(1, 4))
    assert access.AccessCost("x", 1.0, 2.0).seconds(1.0, 1.0) == pytest.approx(2e-9)


def _low_rank_end(rng: np.random.Generator, shape: tuple[int, ...], end: int) -> np.ndarray:
    """Noise everywhere except along axis ``end``, which has rank 2 (a cheap first step)."""
    a = rng.standard_normal(shape)
    other = np.moveaxis(a, end, -1).reshape(-1, shape[end])
    u, s, vt = np.linalg.svd(other, full_matrices=False)
    low = (u[:, :2] * s[:2]) @ vt[:2]
    return np.moveaxis(low.reshape(*np.delete(shape, end), shape[end]), -1, end)


@pytest.mark.parametrize("end, want", [(4, "right"), (0, "left")])
def test_sampled_sweep_starts_at_the_end_that_compresses(end, want):
    from ttcore.decompositions.tt import svd as ttsvd

    rng = np.random.default_rng(3)
    shape = (12, 12, 3, 12, 12)  # the worst case alone cannot tell the ends apart
    a = (_low_rank_end(rng, shape, end) * 20 + 128).astype(np.float32)
    assert ttsvd._end_rank(a, "left" if end == 0 else "right", 1e-4, None) <= 3
    assert ttsvd._sampled_sweep(a, 0.01, None) == want
    assert ttsvd._choose_sweep(shape) == "left"


def _count_calls(monkeypatch, module, name, calls):
    real = getattr(module, name)

    def counted(g, k, *args, **kwargs):
        calls.append((name, k))
        return real(g, k, *args, **kwargs)

    monkeypatch.setattr(module, name, counted)


def test_a_rank_near_half_the_gram_goes_to_the_full_eigh_after_the_probe(monkeypatch):
    from ttcore.linalg import eig

    s = 1100  # above the size where the randomized partial eigensolver is tried
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.standard_normal((s, s)))
    lam = np.linspace(1.0, 1e-3, s)
    gram = ((q * lam) @ q.T).astype(np.float32)
    norm2 = float(lam.sum())
    allowance = float(lam[500:].sum())  # needs about 500 of 1100 eigenvectors
    calls = []
    _count_calls(monkeypatch, eig, "probe", calls)
    _count_calls(monkeypatch, eig, "subspace_eigh", calls)
    got, vec, partial = eig.eigh_desc(gram.copy(), norm2, allowance, None)
    assert calls == [("probe", max(eig.PARTIAL_K_MIN, s // 8))] and not partial
    np.testing.assert_allclose(got, lam, rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("deflate", [True, False])
def test_a_probe_too_small_sizes_one_subspace_from_the_decay_of_its_ritz_values(monkeypatch,
                                                                                deflate):
    # the probe (s / 8 = 150) cannot hold rank 170: the power law of its Ritz values predicts
    # it, and the one subspace refined is OVERSAMPLE times that, not a doubling of the probe -
    # on the Gram deflated by its top eigenvalue (61 % of the trace here) or, that out of
    # reach (DOMINANT_SHARE above 1), on the Gram itself with the float64 refinement
    from ttcore.linalg import eig

    s = 1200
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.standard_normal((s, s)))
    lam = np.arange(1, s + 1, dtype=np.float64) ** -2.0  # power-law decay
    gram64 = (q * lam) @ q.T
    gram = gram64.astype(np.float32)
    norm2 = float(lam.sum())
    rank = 170
    allowance = float(lam[rank:].sum()) * 1.001
    if not deflate:
        monkeypatch.setattr(eig, "DOMINANT_SHARE", 2.0)
    calls = []
    _count_calls(monkeypatch, eig, "probe", calls)
    _count_calls(monkeypatch, eig, "subspace_eigh", calls)
    real = eig.deflated_subspace
    monkeypatch.setattr(eig, "deflated_subspace", lambda work, lam1, u1, k, *a, **kw:
                        calls.append(("deflated_subspace", k + 1))
                        or real(work, lam1, u1, k, *a, **kw))
    got, vec, partial = eig.eigh_desc(gram.copy(), norm2, allowance, None, gram64=gram64)
    second = "deflated_subspace" if deflate else "subspace_eigh"
    assert partial and [c[0] for c in calls] == ["probe", second]
    assert calls[0][1] == s // 8
    assert 1.25 * rank <= calls[1][1] == vec.shape[1] < 2 * calls[0][1]
    assert eig.select_rank(got, norm2, allowance, None)[0] == rank
    # refined on the float64 Gram or deflated: the rank-170 basis leaves the exact tail to
    # 1e-3 (1.7e-4 here, a slow i^-2 decay; without either the float32 Gram's rounding adds
    # more)
    assert _tail_energy(gram64, vec[:, :rank]) <= float(lam[rank:].sum()) * (1 + 1e-3)


def test_subspace_eigh_returns_float64_ritz_pairs_of_the_gram():
    from ttcore.linalg import eig

    rng = np.random.default_rng(1)
    s = 300
    q, _ = np.linalg.qr(rng.standard_normal((s, s)))
    lam = 0.9 ** np.arange(s)
    gram = ((q * lam) @ q.T).astype(np.float32)
    got, vec = eig.subspace_eigh(gram, 40)
    assert vec.dtype == np.float64 and got.shape == (40,)
    np.testing.assert_allclose(vec.T @ vec, np.eye(40), atol=1e-10)
    assert (got <= lam[:40] * (1 + 1e-5) + 1e-6).all()  # Ritz values never exceed
    np.testing.assert_allclose(got[:10], lam[:10], rtol=1e-4)


def _tail_energy(gram: np.ndarray, vec: np.ndarray) -> float:
    """Energy a rank-``r`` basis ``vec`` leaves outside: trace(G) - trace(V^T G V)."""
    v = np.linalg.qr(vec)[0]
    return float(np.trace(gram) - np.trace(v.T @ gram @ v))


def test_refine_sharpens_float32_eigenvectors_on_the_float64_gram():
    # perturbed eigenvectors (as a float32 eigh gives) leak energy into the tail; one power
    # step and a float64 Rayleigh-Ritz bring the rank-20 tail back to the exact one
    from ttcore.linalg import eig

    rng = np.random.default_rng(3)
    s, r = 200, 20
    q, _ = np.linalg.qr(rng.standard_normal((s, s)))
    lam = 0.8 ** np.arange(s)
    gram64 = (q * lam) @ q.T
    rough = np.linalg.qr(q + 1e-3 * rng.standard_normal((s, s)))[0]
    norm2, allowance = float(lam.sum()), float(lam[r:].sum()) * 1.0001
    exact = float(lam[r:].sum())
    assert _tail_energy(gram64, rough[:, :r]) > exact * (1 + 1e-3)  # the input is rough
    got, vec, partial = eig.refine(gram64, (lam.copy(), rough, False), norm2, allowance,
                                      None)
    assert vec.dtype == np.float64 and vec.shape[1] < s // 2 and not partial
    assert _tail_energy(gram64, vec[:, :r]) <= exact * (1 + 1e-6)
    assert (got <= lam[:got.size] * (1 + 1e-9)).all()  # Ritz values never exceed
    same = (lam, rough, False)
    assert eig.refine(None, same, norm2, allowance, None) is same


def test_float32_steps_reach_the_exact_error_at_their_ranks(monkeypatch):
    # float32 eigenvectors forced rough (1e-3 noise, as a float32 eigh of a large Gram gives)
    # and refined on the float64 Gram: the error at the ranks chosen is the exact float64
    # truncations' to 1e-6 relative (unrefined: 3e-4 above it here)
    from ttcore import tt_svd
    from ttcore.linalg import eig

    real = eig.full_eigh

    def rough(gram, *args, **kwargs):
        lam, vec, partial = real(gram, *args, **kwargs)
        if gram.dtype == np.float32:
            noise = np.random.default_rng(5).standard_normal(vec.shape)
            vec = np.linalg.qr(vec + 1e-3 * noise)[0]
        return lam, vec, partial

    monkeypatch.setattr(eig, "full_eigh", rough)
    rng = np.random.default_rng(4)
    a = np.einsum("ia,ja,ka->ijk", *(rng.standard_normal((n, 12)) for n in (30, 40, 50)))
    a += 0.05 * rng.standard_normal(a.shape)
    tt = tt_svd(a, 0.1, sweep="left")
    assert tt.methods[0].startswith("gram32")
    r1, r2 = tt.ranks
    m = a.reshape(30, -1)
    u = np.linalg.svd(m, full_matrices=False)[0][:, :r1]
    c = (u.T @ m).reshape(r1 * 40, 50)
    sv = np.linalg.svd(c, compute_uv=False)
    exact = np.sqrt((np.sum(m ** 2) - np.sum(c ** 2) + np.sum(sv[r2:] ** 2)) / np.sum(a ** 2))
    assert tt.error <= exact * (1 + 1e-6)


def test_the_right_sweep_reports_a_near_zero_error_exactly():
    # float32 Gram steps of the right sweep measure ||M - C V^T|| instead of the cancelling
    # ||M||^2 - ||C||^2 (which reported 2.5e-4 here for a true 1.3e-7)
    from ttcore import tt_svd

    a = np.full((6, 5, 4, 3), 7.0)
    tt = tt_svd(a, 0.01, sweep="right")
    assert "gram32" in tt.methods  # the float32 path is the one under test
    true = float(np.linalg.norm(tt.full().astype(np.float64) - a) / np.linalg.norm(a))
    assert tt.error == pytest.approx(true, abs=3e-6)


def test_the_ladder_never_trims_back_to_a_rank_measured_too_small():
    # projections that say rank 5 suffices and settled residuals that refuse anything below
    # 12: the ladder must climb to 12 and stop (trimming back to 5 each time looped forever)
    from ttcore.linalg import truncation as trunc

    s, norm2, allowance = 40, 1.0, 0.01
    lam = np.r_[np.full(5, 0.198), np.full(35, 0.01 / 35)]
    vec = np.eye(s)
    tried = []

    def project(v, r):
        tried.append(r)
        return r, lam[:r].copy()

    def settle(state, r, kept):
        return state, kept if state >= 12 else 0.5

    out = trunc._ladder(np.eye(s), (lam, vec, False), s, norm2, allowance, None, "test",
                        project, lambda state, r: r, settle)
    assert out[1] == 12 and len(tried) < 40


def test_bond_spectra_are_the_unfoldings_singular_values_and_predict_the_rounding():
    from ttcore.decompositions.tt.rounding import bond_spectra, predict_rounding

    tt = _train(ranks=(4, 6, 5, 3), dtype=np.float64)
    dense = tt.full().transpose(np.argsort(tt.order)) if tt.order else tt.full()
    spectra = bond_spectra(tt)
    for k, lam in enumerate(spectra):
        sv = np.linalg.svd(dense.reshape(int(np.prod(dense.shape[:k + 1])), -1),
                           compute_uv=False)
        np.testing.assert_allclose(lam, (sv ** 2)[:lam.size], rtol=1e-9, atol=1e-9 * sv[0] ** 2)
    for eps in (0.05, 0.2, 0.5):
        ranks, drift = predict_rounding(spectra, eps)
        real = tt.round(eps)
        assert ranks[0] == real.ranks[0]  # the first bond sees the very same spectrum
        assert all(p >= r for p, r in zip(ranks, real.ranks, strict=True))  # never under
        assert drift <= eps * (1 + 1e-9)


@pytest.mark.parametrize("dtype,lo,hi", [(np.uint8, 0, 255), (np.int8, -128, 127)])
def test_byte_gram_is_exact_for_one_byte_integers(dtype, lo, hi):
    # the extremes make every float32 chunk sum reach 256 * 255^2 (or 256 * 128^2), the
    # largest partial sum the chunking allows; the reference is integer arithmetic
    from ttcore.linalg import operands

    rng = np.random.default_rng(6)
    rows = rng.integers(lo, hi + 1, (1000 + operands.BYTE_CHUNK // 3, 9)).astype(dtype)
    rows[:600, :3] = lo if lo < 0 else hi
    want = rows.astype(np.int64).T @ rows.astype(np.int64)
    got = np.zeros((9, 9))
    blk = rows.astype(np.float32)
    operands.byte_gram_add(got, blk.T)  # the rows' Gram, as the right sweep passes it
    np.testing.assert_array_equal(got, want.astype(np.float64))
    wide = np.zeros((9, 9))
    operands.byte_gram_add(wide, np.ascontiguousarray(blk.T))  # a C-ordered wide block
    np.testing.assert_array_equal(wide, want.astype(np.float64))


def test_a_uint8_input_takes_the_exact_gram_and_agrees_with_its_float64_copy(monkeypatch):
    from ttcore import tt_svd
    from ttcore.linalg import truncation as trunc

    rng = np.random.default_rng(7)
    smooth = np.einsum("ia,ja,ka,la->ijkl", *(rng.random((n, 3)) for n in (6, 7, 8, 9)))
    a = np.clip(60 * smooth + rng.integers(0, 8, smooth.shape), 0, 255).astype(np.uint8)
    calls = []
    real = trunc.byte_gram_add
    monkeypatch.setattr(trunc, "byte_gram_add", lambda g, m: calls.append(m.shape) or real(g, m))
    tt8 = tt_svd(a, 0.05, sweep="right")
    assert calls and all(shape[0] == 9 for shape in calls)  # the first step: 9 x 9 Gram
    calls.clear()
    tt64 = tt_svd(a.astype(np.float64), 0.05, sweep="right")
    assert not calls
    assert tt8.ranks == tt64.ranks
    assert tt8.error == pytest.approx(tt64.error, rel=1e-5)
    true = float(np.linalg.norm(tt8.full().astype(np.float64) - a) / np.linalg.norm(a * 1.0))
    assert tt8.error == pytest.approx(true, rel=2e-3) and true <= 0.05


def test_syrk_add_accumulates_wide_float32_grams_in_place():
    # the in-place ssyrk branch (float32 Gram, an F-ordered block at least _GEMM_GRAM_MIN
    # wide): two blocks summed into the upper triangle of the very array passed in
    from ttcore.linalg import operands

    rng = np.random.default_rng(8)
    s = operands._GEMM_GRAM_MIN + 7
    blocks = [rng.standard_normal((40, s)).astype(np.float32) for _ in range(2)]
    g = np.zeros((s, s), np.float32)
    buf = g.ctypes.data
    for blk in blocks:
        operands.syrk_add(g, blk.T)  # blk.T: F-ordered, s x 40
    assert g.ctypes.data == buf
    operands.symmetrize_upper(g)
    want = sum(b.astype(np.float64).T @ b.astype(np.float64) for b in blocks)
    np.testing.assert_allclose(g, want, rtol=0, atol=1e-4 * np.abs(want).max())


@pytest.mark.parametrize("s", [1, 7, 256, 257, 600])
def test_symmetrize_upper_copies_the_upper_triangle_down_across_its_bands(s):
    from ttcore.linalg import operands

    g = np.random.default_rng(s).standard_normal((s, s)).astype(np.float32)
    want = np.triu(g) + np.triu(g, 1).T
    assert operands.symmetrize_upper(g) is g
    np.testing.assert_array_equal(g, want)


def test_a_built_plan_is_remembered_per_batch_size_and_cache_limit():
    tt = _train((4, 0, 1, 2, 3))
    tt.cache_limit = 1 << 20
    f = tt._pos[2]
    tt._plan(f, 500)  # caches not built: rent-or-buy bookkeeping, nothing remembered
    assert tt._plans == {} and tt._regret
    tt.warm_up(axis=2, queries=500)
    plan = tt._plan(f, 500)
    assert tt._plans[(f, 500)] == (1 << 20, plan)
    # the remembered plan is what a repeated batch size gets (a marker plan shows it) ...
    tt._plans[(f, 500)] = (1 << 20, (0, 5, False))
    assert tt._plan(f, 500) == (0, 5, False)
    # ... and a changed cache limit searches again
    tt.cache_limit = (1 << 20) + 1
    assert tt._plan(f, 500) == plan
    assert tt._plans[(f, 500)] == ((1 << 20) + 1, plan)
    for m in range(1, 3 * access._PLANS_KEPT):
        tt._plan(f, m)
        assert len(tt._plans) <= access._PLANS_KEPT


def test_split_kernel_does_not_read_the_fibre_column():
    tt = _train((2, 4, 0, 3, 1))
    tt.cache_limit = 1 << 20
    idx = _queries(300)
    f = tt._pos[2]
    want = [tt._split(idx, b, f) for b in range(6)]
    idx[:, 2] = np.arange(300) - 150  # out of range either way: never used
    for b in range(6):
        np.testing.assert_array_equal(tt._split(idx, b, f), want[b])


def _dominated_gram(s: int, top: float, seed: int = 2, decay: float = 0.8):
    """A float64 Gram with one eigenvalue ``top`` over a tail ``decay**i`` (<= 1), its
    eigenvectors and eigenvalues (descending)."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((s, s)))
    lam = np.concatenate(([top], decay ** np.arange(s - 1)))
    return (q * lam) @ q.T, q, lam


def _leak(q: np.ndarray, lam: np.ndarray, vec: np.ndarray, r: int) -> float:
    """Energy a rank-``r`` basis leaves outside, from the exact eigenpairs: sum of
    ``lam_i (1 - |V^T q_i|^2)`` (no cancellation against the dominant eigenvalue)."""
    v = np.linalg.qr(vec[:, :r].astype(np.float64))[0]
    return float(np.sum(lam * (1.0 - np.sum((v.T @ q) ** 2, axis=0))))


def test_dominant_pair_only_for_an_eigenvalue_of_half_the_trace_that_converges():
    from ttcore.linalg import eig

    g, q, lam = _dominated_gram(200, 50.0)  # 50 of a trace of 55
    got = eig.dominant_pair(g)
    assert got is not None
    assert got[0] == pytest.approx(50.0, rel=1e-10)
    assert abs(got[1] @ q[:, 0]) == pytest.approx(1.0, abs=1e-10)
    assert eig.dominant_pair((q * lam[::-1]) @ q.T) is not None  # any position of the top
    g2, _, _ = _dominated_gram(200, 2.0)  # 2 of 7: not dominant
    assert eig.dominant_pair(g2) is None
    # 0.52 and 0.46 of the trace: dominant, but 16 power steps cannot separate them
    slow = (q[:, :3] * [0.52, 0.46, 0.02]) @ q[:, :3].T
    assert eig.dominant_pair(slow) is None
    assert eig.dominant_pair(slow, max_iter=400) is not None
    assert eig.dominant_pair(np.zeros((5, 5))) is None


def test_the_deflated_subspace_resolves_a_tail_float32_cannot_see_beside_the_top():
    # top 1e8 over a tail below 1: float32 products with G round at ~1e8 * 6e-8 per entry,
    # far above the tail; with G - lam1 u1 u1^T they round relative to the tail itself
    from ttcore.linalg import eig

    g64, q, lam = _dominated_gram(200, 1e8)
    r = 20
    exact = float(lam[r:].sum())
    lam1, u1 = eig.dominant_pair(g64)
    work = eig._deflated(g64, lam1, u1)
    assert work.dtype == np.float32 and np.abs(work).max() < 2.0
    got, vec = eig.deflated_subspace(work, lam1, u1, 39, 3)
    assert vec.dtype == np.float64 and got.shape == (40,)
    np.testing.assert_allclose(vec.T @ vec, np.eye(40), atol=1e-12)
    assert got[0] == pytest.approx(1e8, rel=1e-12)
    np.testing.assert_allclose(got[1:11], lam[1:11], rtol=1e-6)
    assert (got <= lam[:40] * (1 + 1e-6) + 1e-6).all()  # Ritz values, up to float32 rounding
    assert _leak(q, lam, vec, r) <= exact * (1 + 1e-5)
    # the same float32 work without the deflation leaks most of the kept energy's tail
    _, rough = eig.probe(g64.astype(np.float32), 40)
    assert _leak(q, lam, rough, r) > 2 * exact


@pytest.mark.parametrize("s, path", [(300, "deflated_eigh"), (120, "deflated_full_eigh")])
def test_eigh_desc_deflates_a_dominant_eigenvalue_on_both_paths(monkeypatch, s, path):
    # above PARTIAL_EIGH_MIN the partial solver, below it the full float32 eigh: deflated
    # and refined, the rank-20 basis keeps the exact energy to 1e-5; not deflated
    # (DOMINANT_SHARE out of reach) the float32 eigh's vectors leak more than the whole tail
    # again after the float64 refinement (the partial path's float64 products resolve it)
    from ttcore.linalg import eig

    monkeypatch.setattr(eig, "PARTIAL_EIGH_MIN", 200)
    monkeypatch.setattr(eig, "PARTIAL_K_MIN", 8)
    g64, q, lam = _dominated_gram(s, 1e8)
    r = 20
    exact = float(lam[r:].sum())
    norm2, allowance = float(lam.sum()), exact * 1.0001
    calls = []
    for name in ("deflated_eigh", "deflated_full_eigh", "subspace_eigh", "full_eigh"):
        real = getattr(eig, name)
        monkeypatch.setattr(eig, name, lambda *a, _n=name, _f=real, **k: calls.append(_n)
                            or _f(*a, **k))
    got, vec, partial = eig.eigh_desc(g64.astype(np.float32), norm2, allowance, None,
                                      gram64=g64)
    assert calls[0] == path and "subspace_eigh" not in calls
    assert partial == (path == "deflated_eigh")
    assert eig.select_rank(got, norm2, allowance, None)[0] == r
    assert _leak(q, lam, vec, r) <= exact * (1 + 1e-5)
    monkeypatch.setattr(eig, "DOMINANT_SHARE", 2.0)
    calls.clear()
    _, vec, _ = eig.eigh_desc(g64.astype(np.float32), norm2, allowance, None, gram64=g64)
    assert "deflated_eigh" not in calls and "deflated_full_eigh" not in calls
    if path == "deflated_full_eigh":  # the float32 eigh cannot see a tail below 1e8 * 6e-8
        assert _leak(q, lam, vec, r) > 1.5 * exact


def test_a_deflated_rank_near_half_the_size_goes_to_the_deflated_full_eigh(monkeypatch):
    from ttcore.linalg import eig

    monkeypatch.setattr(eig, "PARTIAL_EIGH_MIN", 200)
    monkeypatch.setattr(eig, "PARTIAL_K_MIN", 8)
    g64, q, lam = _dominated_gram(300, 1e3, decay=0.995)  # a slow tail: rank 150 of 300
    r = 150
    norm2, allowance = float(lam.sum()), float(lam[r:].sum()) * 1.0001
    assert eig.deflated_eigh(g64, eig.dominant_pair(g64), norm2, allowance, None) is None
    got, vec, partial = eig.eigh_desc(g64.astype(np.float32), norm2, allowance, None,
                                      gram64=g64)
    assert not partial and eig.select_rank(got, norm2, allowance, None)[0] == r
    assert _leak(q, lam, vec, r) <= float(lam[r:].sum()) * (1 + 1e-5)
