"""TT-SVD and Tucker from a factored BTF's factors equal the dense algorithms, errors exact."""

from __future__ import annotations

import numpy as np
import pytest

import ttcore.btf as tb
from ttcore import tt_svd
from ttcore.btf import from_factors as ff
from ttcore.btf import ubo2014
from ttcore.btf.factored import FactoredBTF
from ttcore.codec.factored import compress_factored
from ttcore.decompositions.tucker import tucker

W, H, V, L = 16, 12, 6, 5


def _smooth(rng: np.random.Generator, n: int, k: int, freq: float) -> np.ndarray:
    """Factors with decaying columns, so truncation happens at moderate eps."""
    x = np.linspace(0, 1, n)[:, None]
    return (np.cos(np.pi * freq * x * np.arange(k)) * 0.5 ** np.arange(k)
            + 0.01 * rng.standard_normal((n, k)))


def _source(shared: bool = False, seed: int = 3) -> FactoredBTF:
    rng = np.random.default_rng(seed)
    if shared:
        u = [_smooth(rng, V * L, 7, 1.3 + c) for c in range(3)]
        w = [_smooth(rng, W * H, 7, 3.0)]
    else:
        ks = (6, 4, 5)
        u = [_smooth(rng, V * L, k, 1.0 + 0.3 * c) for c, k in enumerate(ks)]
        w = [_smooth(rng, W * H, k, 3.0 + c) for c, k in enumerate(ks)]
    return FactoredBTF(u, w, width=W, height=H, n_views=V, n_lights=L, shared=shared)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("order", [(0, 1, 2, 3, 4), (1, 0, 3, 4, 2), (3, 2, 4, 0, 1)])
def test_tt_from_factors_is_tt_svd_of_the_dense_tensor(shared: bool, order: tuple) -> None:
    src = _source(shared)
    dense = np.asarray(src).astype(np.float64)
    for eps in (0.01, 0.05, 0.2):
        tt = ff.tt_from_factors(src, eps, order)
        ref = tt_svd(dense, eps, order=order, dtype=np.float64, sweep="left")
        # the same truncations as TT-SVD of the dense unfoldings (a near-tie at a threshold
        # may move a rank by one, so that much is allowed)
        assert all(abs(a - b) <= 1 for a, b in zip(tt.ranks, ref.ranks, strict=True))
        got = _rel(tt.slice({}), dense)
        assert tt.error == pytest.approx(got, rel=1e-6, abs=1e-9)  # exact, stated
        assert tt.error <= eps
        assert ff.stored_error(src, tt) == pytest.approx(got, rel=1e-5, abs=1e-8)
        half = tt.astype(np.float16)
        assert ff.stored_error(src, half) == pytest.approx(
            _rel(half.astype(np.float64).slice({}), dense), rel=1e-5)


def test_an_order_with_the_texels_inside_is_refused() -> None:
    with pytest.raises(ValueError, match="x and y at one end"):
        ff.tt_from_factors(_source(), 0.05, (2, 0, 1, 3, 4))


@pytest.mark.parametrize("shared", [False, True])
def test_tucker_from_factors_is_the_dense_tucker(shared: bool) -> None:
    src = _source(shared)
    dense = np.asarray(src).astype(np.float64)
    for eps in (0.02, 0.1):
        tk = ff.tucker_from_factors(src, eps=eps)
        ref = tucker(dense, eps=eps)
        assert all(abs(a - b) <= 1 for a, b in zip(tk.ranks, ref.ranks, strict=True))
        got = _rel(tk.slice({}), dense)
        assert tk.error == pytest.approx(got, rel=1e-6, abs=1e-9)
        if tk.ranks == ref.ranks:
            assert tk.error == pytest.approx(ref.error, rel=1e-4)
        assert tk.error <= eps
    tk = ff.tucker_from_factors(src, ranks=(4, 3, 2, 3, 2), iters=2)
    got = _rel(tk.slice({}), dense)
    assert tk.error == pytest.approx(got, rel=1e-6)
    assert tk.errors_per_iteration == sorted(tk.errors_per_iteration, reverse=True)
    half = tk.astype(np.float16)
    assert ff.stored_error(src, half) == pytest.approx(
        _rel(half.slice({}).astype(np.float64), dense), rel=1e-5)


def test_compress_factored_measures_exactly(tmp_path) -> None:
    src = _source()
    btf = tb.BTF(src, ubo2014.directions151().subset(range(V)),
                 ubo2014.directions151().subset(range(L)), "linear", "smooth")
    dense = np.asarray(src).astype(np.float64)
    for method in ("tt", "tucker"):
        c = compress_factored(btf, method, eps=0.05)
        dec = c.decoder.slice({}).astype(np.float64)
        rel = _rel(dec, dense)
        m = c.metrics
        assert m["relative_error"] == pytest.approx(rel, rel=1e-5)
        assert m["peak"] == pytest.approx(float(dense.max()), rel=1e-6)
        assert m["peak_kind"] == "data maximum" and m["from_factors"]
        rmse = np.sqrt(np.mean((dec - dense) ** 2))
        assert m["psnr"] == pytest.approx(20 * np.log10(dense.max() / rmse), abs=1e-3)
        assert c.encoding == "linear" and c.settings["from_factors"]
    auto = compress_factored(btf, "tt", eps=0.05, order="auto")
    assert ff.supported_order(auto.order)


def test_a_method_compresses_from_the_factors_through_what_it_registered(monkeypatch) -> None:
    """compress_factored and compress take a method's factor-based algorithm from
    ttcore.methods (no method named in the codec): one without is refused by
    compress_factored naming those with one (compress decodes it densely instead); one that
    registers a FromFactors runs through it with only the options it declares."""
    from ttcore import codec, methods

    src = _source()
    btf = tb.BTF(src, ubo2014.directions151().subset(range(V)),
                 ubo2014.directions151().subset(range(L)), "linear", "smooth")
    assert methods.from_factors_names() == ("tt", "tucker")
    assert methods.get("tucker").from_factors is methods.from_factors("tucker")
    assert methods.get("pca").from_factors is None
    with pytest.raises(ValueError, match="method must be 'tt' or 'tucker', got 'pca'"):
        compress_factored(btf, "pca", eps=0.05)
    dense_pca = codec.compress(btf, "pca", eps=0.05)  # decoded densely: no factor algorithm
    assert not dense_pca.settings.get("from_factors")

    seen: dict = {}

    def compress(src, *, eps, ranks, order, progress, **options):
        seen.update(options, eps=eps, ranks=ranks, order=order)
        dec, _ = methods.get("pca").compress(np.asarray(src), eps=eps, ranks=ranks,
                                             order=order, progress=None)
        return dec, {"by": "the test's hook"}

    monkeypatch.setitem(methods._FROM_FACTORS, "pca",
                        methods.FromFactors(compress=compress, options=("iters",),
                                            error=lambda src, dec: _rel(
                                                dec.slice({}).astype(np.float64),
                                                np.asarray(src).astype(np.float64))))
    c = compress_factored(btf, "pca", eps=0.05, iters=7, budget="uniform")
    assert seen == {"iters": 7, "eps": 0.05, "ranks": None, "order": (0, 1, 2, 3, 4)}
    assert c.method == "pca" and c.settings["by"] == "the test's hook"
    assert c.settings["from_factors"] and c.metrics["relative_error"] <= 0.05 + 1e-4


def test_nonlinear_sources_are_refused_with_the_reason() -> None:
    rng = np.random.default_rng(0)
    u = [0.1 * rng.standard_normal((V * L, 2)) for _ in range(3)]
    w = [0.1 * rng.standard_normal((W * H, 2)) for _ in range(3)]
    src = FactoredBTF(u, w, width=W, height=H, n_views=V, n_lights=L, color_model=11)
    btf = tb.BTF(src, ubo2014.directions151().subset(range(V)),
                 ubo2014.directions151().subset(range(L)), "linear")
    with pytest.raises(tb.NotLinearError, match="not linear in them: colour model 11"):
        compress_factored(btf, "tt", eps=0.05)
    with pytest.raises(tb.NotLinearError, match="decode the values densely"):
        ff.tucker_from_factors(src, eps=0.05)


def test_a_nonlinear_source_is_decoded_densely_when_it_fits_and_refused_as_too_large_else(
        monkeypatch) -> None:
    import ttcore._validate as v
    from ttcore import InsufficientMemoryError, codec
    from ttcore.codec.factored import DecodeTooLargeError

    rng = np.random.default_rng(1)
    u = [0.1 * rng.standard_normal((V * L, 2)) for _ in range(3)]
    w = [0.1 * rng.standard_normal((W * H, 2))]
    src = FactoredBTF(u, w, width=W, height=H, n_views=V, n_lights=L, shared=True, drr=True)
    dirs = ubo2014.directions151()
    btf = tb.BTF(src, dirs.subset(range(V)), dirs.subset(range(L)), "linear", "drr")
    c = codec.compress(btf, "tt", eps=0.05)   # dense in memory: the exact error of the values
    assert not c.metrics.get("from_factors") and c.metrics["relative_error"] <= 0.05
    monkeypatch.setattr(v, "available_memory", lambda: 1000)
    with pytest.raises(DecodeTooLargeError, match="compress it streamed") as info:
        codec.compress(btf, "tt", eps=0.05)
    # both: the reason (not linear) and an out-of-memory refusal a streamed path may take
    assert isinstance(info.value, tb.NotLinearError)
    assert isinstance(info.value, InsufficientMemoryError)


def test_a_nonlinear_btf_compresses_streamed_through_a_store_with_its_peak_stated(tmp_path
                                                                                  ) -> None:
    pytest.importorskip("zarr")
    from ttcore.scale import LocalEngine
    from ttcore.scale.codec import compress_store

    rng = np.random.default_rng(2)
    u = [0.1 * rng.standard_normal((V * L, 2)) for _ in range(3)]
    src = FactoredBTF(u, [0.1 * rng.standard_normal((W * H, 2))], width=W, height=H,
                      n_views=V, n_lights=L, shared=True, drr=True)
    dirs = ubo2014.directions151()
    btf = tb.BTF(src, dirs.subset(range(V)), dirs.subset(range(L)), "linear", "drr")
    tb.save(btf, tmp_path / "s.zarr", tile=4)   # decoded tile by tile from the factors
    c = compress_store(str(tmp_path / "s.zarr"), "tt", eps=0.05, engine=LocalEngine(1))
    dense = np.asarray(src)
    assert c.metrics["peak_kind"] == "data maximum"
    assert c.metrics["peak"] == pytest.approx(float(dense.max()), rel=1e-6)
    approx = np.asarray(c.decoder.full(), np.float64)  # the values, not the factors, met eps
    assert _rel(approx, dense.astype(np.float64)) <= 0.05 + 1e-3
