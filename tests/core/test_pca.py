"""The PCA / matrix-SVD baseline (ttcore.decompositions.pca), added through the registry only:
error bounds, exact component counts, random access against the dense decode, float16
storage, the file format, Table 1's PCA rows, the sweep and the command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ttcore import ToleranceWarning, codec, methods
from ttcore import format as fmt
from ttcore.bench import table1
from ttcore.btf import BTF, bonn81
from ttcore.decompositions import MatrixSVD, pca
from ttcore.decompositions.pca.match import sweep_pca

pytestmark = pytest.mark.filterwarnings("ignore::ttcore.codec.CompressionWarning")

SHAPE = (8, 6, 3, 9, 7)


def tiny_btf(rng: np.random.Generator, shape=SHAPE, noise: float = 3.0) -> BTF:
    """A small structured 8-bit BTF: a few separable terms plus noise."""
    data = np.zeros(shape)
    for k in range(4):
        data += 60.0 / (k + 1) * np.einsum("a,b,c,d,e->abcde",
                                           *[rng.random(n) + 0.2 for n in shape])
    data += rng.normal(0, noise, shape)
    dirs = bonn81()
    return BTF(np.clip(np.rint(data), 0, 255).astype(np.uint8),
               dirs.subset(np.linspace(0, 80, shape[3]).round().astype(int)),
               dirs.subset(np.linspace(0, 80, shape[4]).round().astype(int)), "srgb8", "tiny",
               {"generator": "tests.test_pca"})


def rel(a: np.ndarray, b: np.ndarray) -> float:
    a64, b64 = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.linalg.norm(a64 - b64) / np.linalg.norm(b64))


def unfolded(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, np.float64).reshape(math.prod(a.shape[:3]), -1)


@pytest.fixture
def btf(rng) -> BTF:
    return tiny_btf(rng)


def test_registered_third_through_the_registry_only():
    m = methods.get("pca")
    assert methods.names() == ("tt", "tucker", "pca")
    assert methods.default().name == "tt" and methods.baseline().name == "tucker"
    assert m.decomposition is MatrixSVD and m.ranks.name == "components"
    assert m.ranks.flag == "--components" and m.match is not None and m.sweep is not None
    assert not m.order_sensitive and m.options == {"channels": "joint"}


@pytest.mark.parametrize("group_axis", [None, 2])
@pytest.mark.parametrize("eps", [0.0, 0.02, 0.1, 0.3])
def test_error_bound_holds(btf, eps, group_axis):
    dec = pca(btf.data, eps, group_axis=group_axis)
    dense = dec.full()
    # the achieved error is measured, not estimated: the dense decode agrees with it and
    # stays within eps (float32 decoding adds ~1e-7)
    assert rel(dense, btf.data) <= eps + 1e-5
    assert dec.error == pytest.approx(rel(dense, btf.data), abs=1e-5)
    # and no smaller number of components would do (the truncated SVD is optimal)
    s = np.linalg.svd(unfolded(btf.data), compute_uv=False)
    k = dec.ranks[0]
    if group_axis is None and eps > 0:
        assert math.sqrt(np.sum(s[k - 1:] ** 2) / np.sum(s ** 2)) > eps


def test_components_are_exact_and_optimal(btf):
    s = np.linalg.svd(unfolded(btf.data), compute_uv=False)
    for k in (1, 3, 10):
        dec = pca(btf.data, components=k)
        assert dec.ranks == (k,)
        best = math.sqrt(np.sum(s[k:] ** 2) / np.sum(s ** 2))
        assert dec.error == pytest.approx(best, rel=1e-4, abs=1e-6)
        assert rel(dec.full(), btf.data) == pytest.approx(best, rel=1e-4, abs=1e-6)
        u = np.asarray(dec.bases[0], np.float64)
        assert np.allclose(u.T @ u, np.eye(k), atol=1e-5)
    # more components than the matrix has: all of them, error ~0
    dec = pca(btf.data, components=10_000)
    assert dec.ranks == (min(SHAPE[0] * SHAPE[1] * SHAPE[2], SHAPE[3] * SHAPE[4]),)
    assert dec.error < 1e-5


def test_a_binding_component_cap_warns(btf):
    with pytest.warns(ToleranceWarning, match="components=1 binds"):
        dec = pca(btf.data, 0.01, 1)
    assert dec.ranks == (1,) and dec.error > 0.01


def test_bad_parameters(btf):
    with pytest.raises(ValueError, match="eps or components"):
        pca(btf.data)
    with pytest.raises(ValueError, match="at least 1"):
        pca(btf.data, components=0)
    with pytest.raises(ValueError, match="split"):
        pca(btf.data, 0.1, split=5)
    with pytest.raises(ValueError, match="group_axis"):
        pca(btf.data, 0.1, group_axis=3)
    with pytest.raises(ValueError, match="one number of components"):
        codec.compress(btf, "pca", components=[2, 3])
    with pytest.raises(ValueError, match="channels"):
        codec.compress(btf, "pca", channels="yuv")
    # non-finite values are refused before any SVD (gesdd on an Inf never returned)
    for bad in (np.nan, np.inf):
        a = btf.data.astype(np.float32)
        a[1, 2, 0, 3, 4] = bad
        with pytest.raises(ValueError, match="1 NaN or Inf"):
            pca(a, 0.1)


@pytest.mark.parametrize("group_axis", [None, 2])
def test_random_access_equals_the_dense_decode(btf, rng, group_axis):
    dec = pca(btf.data, 0.05, group_axis=group_axis)
    dense = dec.full()
    idx = np.stack([rng.integers(0, n, 200) for n in SHAPE], axis=1)
    assert np.allclose(dec.evaluate(idx), dense[tuple(idx.T)], atol=1e-4)
    for axis in range(5):
        want = np.moveaxis(dense, axis, -1)[tuple(np.delete(idx, axis, axis=1).T)]
        assert np.allclose(dec.fibers(idx, axis), want, atol=1e-4)
    assert np.allclose(dec.grouped_fibers(idx, 2, (3, 4)), dec.fibers(idx, 2))
    for fixed in ({3: 4, 4: 2}, {0: 1}, {2: 1}, {0: 7, 2: 0, 4: 6}, {1: 2, 3: 8}, {}):
        where = tuple(fixed.get(a, slice(None)) for a in range(5))
        assert np.allclose(dec.slice(fixed), dense[where], atol=1e-4)
    with pytest.raises(IndexError):
        dec.slice({3: SHAPE[3]})
    with pytest.raises(IndexError):
        dec.evaluate([[0, 0, 3, 0, 0]])


def test_ops_per_texel_is_one_dot_product_per_colour(btf):
    joint = pca(btf.data, components=5)
    assert joint.ops_per_texel(2) == 3 * (2 * 5 - 1) and joint.ops_per_texel(None) == 9
    per = pca(btf.data, components=4, group_axis=2)
    assert per.ranks == (4, 4, 4) and per.ops_per_texel(2) == 3 * 7


def test_float16_storage_is_balanced_and_measured(btf):
    # a BTF in physical units: coefficients far beyond float16's range before balancing
    big = np.asarray(btf.data, np.float32) * 1e4
    dec = pca(big, 0.05)
    assert float(np.abs(dec.coefs[0]).max()) > 65504
    half = dec.astype(np.float16)
    assert half.dtype == np.float16 and all(u.dtype == np.float16 for u in half.bases)
    assert np.isfinite(half.astype(np.float32).full()).all()
    err = rel(half.astype(np.float32).full(), dec.full())
    assert half.storage_error == pytest.approx(err * np.linalg.norm(dec.full())
                                               / dec.norm, rel=1e-3)
    assert half.storage_error < 1e-3
    assert half.nbytes() == 2 * half.n_params


def test_compress_records_and_measures(btf):
    c = codec.compress(btf, "pca", eps=0.1)
    assert c.method == "pca" and c.settings["channels"] == "joint"
    m = c.metrics
    assert m["algorithm_error"] <= 0.1
    assert m["relative_error"] <= m["algorithm_error"] + m["storage_error"] + 1e-6
    assert m["ops_per_texel"] == 3 * (2 * c.ranks[0] - 1)
    k = codec.compress(btf, "pca", components=4)
    assert k.ranks == (4,) and k.settings["components"] == 4 and k.settings["eps"] is None
    assert codec.compress(btf, "pca", ranks=4).ranks == (4,)
    sep = codec.compress(btf, "pca", eps=0.1, channels="separate")
    assert len(sep.ranks) == 3 and sep.metrics["algorithm_error"] <= 0.1
    auto = codec.compress(btf, "pca", eps=0.1, order="auto")
    assert "order-invariant" in auto.settings["order_mode"]
    # the compressed BTF's texels and images are the decoder's
    q = np.array([[1, 2, 3, 4], [7, 5, 8, 6]])
    want = c.decoder.full()
    assert np.allclose(c.texels(q), want[q[:, 0], q[:, 1], :, q[:, 2], q[:, 3]], atol=1e-4)
    assert np.allclose(c.image(3, 2), want[:, :, :, 3, 2].transpose(1, 0, 2), atol=1e-4)


@pytest.mark.parametrize("channels", ["joint", "separate"])
def test_round_trip_through_the_file_format(btf, tmp_path, channels):
    c = codec.compress(btf, "pca", eps=0.05, channels=channels)
    path = fmt.save(tmp_path / "p.ttbtf", c)
    back = fmt.load(path)
    assert back.method == "pca" and back.ranks == c.ranks
    assert back.decomposition.dtype == np.float16
    assert back.decomposition.group_axis == c.decomposition.group_axis
    for a, b in zip(back.decomposition.coefs + back.decomposition.bases,
                    c.decomposition.coefs + c.decomposition.bases, strict=True):
        assert np.array_equal(a, b)
    assert back.decomposition.storage_error == c.decomposition.storage_error
    assert back.metrics["psnr"] == c.metrics["psnr"]
    assert np.array_equal(back.decoder.full(), c.decoder.full())
    # float32 storage too
    c32 = codec.compress(btf, "pca", components=3, storage="float32")
    back32 = fmt.load(fmt.save(tmp_path / "p32.ttbtf", c32))
    assert back32.decomposition.dtype == np.float32 and back32.ranks == (3,)


def test_from_arrays_checks_every_shape(btf):
    meta, arrays = pca(btf.data, components=3).to_arrays()
    MatrixSVD.from_arrays(meta, arrays)
    with pytest.raises(ValueError, match="missing"):
        MatrixSVD.from_arrays(meta, {"basis0": arrays["basis0"]})
    with pytest.raises(ValueError, match="basis must be"):
        MatrixSVD.from_arrays(meta, {**arrays, "basis0": arrays["basis0"][:-1]})
    with pytest.raises(ValueError, match="metadata says"):
        MatrixSVD.from_arrays({**meta, "ranks": [4]}, arrays)
    with pytest.raises(ValueError, match="finite"):
        MatrixSVD.from_arrays(meta, {**arrays, "coef0": arrays["coef0"] * np.nan})
    with pytest.raises(ValueError, match="not 'pca'"):
        MatrixSVD.from_arrays({**meta, "method": "tt"}, arrays)


def test_table1_has_the_pca_rows(btf):
    ref = codec.compress(btf, "tucker", ranks=(3, 3, 3, 3, 3))
    first, second = codec.match(btf, ref, "pca")
    assert first.metrics["psnr"] >= ref.metrics["psnr"]
    assert second.metrics["nbytes"] <= ref.metrics["nbytes"]
    # PCA(1) is the fewest components that reach the reference's error
    k1 = first.ranks[0]
    if k1 > 1:
        fewer = codec.compress(btf, "pca", components=k1 - 1)
        assert fewer.metrics["relative_error"] > ref.metrics["relative_error"]
    # PCA(2): one more component would not fit
    per = second.decomposition.component_nbytes("float16")
    assert second.metrics["nbytes"] + per > ref.metrics["nbytes"]
    rows, _ = table1.matched_rows(btf, ref)
    assert [r["algorithm"] for r in rows] == ["N-SVD", "TT (1)", "TT (2)", "PCA (1)",
                                              "PCA (2)"]
    assert rows[3]["method"] == "pca" and rows[3]["ranks"] == [k1]


def test_matching_takes_one_svd_when_pca1_is_a_prefix_of_pca2(btf, monkeypatch):
    from ttcore.decompositions.pca import match as pca_match
    calls = []

    def counted(*args, **kwargs):
        calls.append(kwargs)
        return pca(*args, **kwargs)

    monkeypatch.setattr(pca_match, "pca", counted)
    s = np.linalg.svd(unfolded(btf.data), compute_uv=False)
    err = [math.sqrt(np.sum(s[k:] ** 2) / np.sum(s ** 2)) for k in range(len(s))]
    per = 2 * (math.prod(SHAPE[:3]) + math.prod(SHAPE[3:]))       # float16 bytes a component
    data = btf.data

    def run(target_error, target_nbytes):
        calls.clear()
        return pca_match.match_pca(
            data, order=(0, 1, 2, 3, 4), target_error=target_error,
            target_nbytes=target_nbytes, storage="float16", progress=None,
            measure=lambda d: {"relative_error": rel(d.full(), data)})

    # 6 components reach 0.8 of the target: PCA(1) is a prefix of PCA(2)'s SVD, one pass
    one, two = run(1.01 * err[6] / 0.8, 6 * per + per // 2)
    assert [c.get("components") for c in calls] == [6]
    assert two.decomposition.ranks == (6,) and one.decomposition.ranks[0] <= 6
    assert one.errors["relative_error"] <= 1.01 * err[6] / 0.8
    # the target needs more than 6: a second SVD to eps (with the margin) holds both
    one, two = run(0.5 * err[6], 6 * per)
    assert len(calls) == 2 and calls[1]["eps"] == pytest.approx(0.4 * err[6])
    assert one.decomposition.ranks[0] > 6 and two.decomposition.ranks == (6,)
    assert one.errors["relative_error"] <= 0.5 * err[6]
    # no component fits the bytes: PCA(2) is empty, only the SVD to eps
    one, two = run(err[3], per - 1)
    assert len(calls) == 1 and "eps" in calls[0] and two.decomposition.ranks == (0,)


def test_sweep_points_are_prefixes_within_their_ratio(btf):
    pts = list(sweep_pca(btf.data, points=(50.0, 12.0, 6.0, 1e9), progress=None))
    assert [p.label for p in pts] == ["PCA 1:12", "PCA 1:6"]        # 1:50 and 1:1e9: < 1 each
    for p in pts:
        ratio = float(p.label.split(":")[1])
        assert p.decomposition.nbytes() <= btf.data.size / ratio
        assert p.decomposition.error == pytest.approx(rel(p.decomposition.full(), btf.data),
                                                      abs=1e-5)
    assert pts[0].t_decompose == pts[1].t_decompose
    rows = table1.sweep(btf, eps=[0.2], ratios=[12.0])
    assert {r["method"] for r in rows} == {"tt", "tucker", "pca"}


def test_the_command_line_takes_method_pca(btf, tmp_path, capsys):
    from ttbtf_app.cli import main

    tiny = ["--size", "8", "--views", "0:81:10", "--lights", "0:81:10"]
    out = tmp_path / "p.ttbtf"
    assert main(["compress", *tiny, "--method", "pca", "--components", "4", "-o", str(out),
                 "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["method"] == "pca" and obj["ranks"] == [4] and obj["settings"]["components"] == 4
    assert main(["info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["method"] == "pca"
    assert main(["compress", *tiny, "--method", "pca", "--eps", "0.1", "-o", str(out)]) == 0
    assert "pca" in capsys.readouterr().out
    assert main(["compress", *tiny, "--method", "pca", "--ranks", "4", "-o", str(out)]) == 2
    assert "--ranks does not apply to --method pca" in capsys.readouterr().err
    assert main(["compress", *tiny, "--method", "tt", "--components", "4", "-o", str(out)]) == 2
    assert "--components does not apply" in capsys.readouterr().err
    assert main(["compress", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())    # argparse wraps lines
    assert "pca (matrix SVD baseline)" in text and "--components K" in text


def test_a_reference_smaller_than_one_component_gets_the_empty_pca2(btf, tmp_path):
    ref = codec.compress(btf, "tucker", ranks=(1, 1, 1, 1, 1))
    assert ref.metrics["nbytes"] < 2 * (SHAPE[0] * SHAPE[1] * SHAPE[2] + SHAPE[3] * SHAPE[4])
    first, second = codec.match(btf, ref, "pca")
    assert second.ranks == (0,) and second.metrics["nbytes"] == 0
    assert second.metrics["relative_error"] == pytest.approx(1.0)
    assert second.metrics["ops_per_texel"] == 0 and not second.decoder.full().any()
    assert first.metrics["psnr"] >= ref.metrics["psnr"]
    back = fmt.load(fmt.save(tmp_path / "empty.ttbtf", second))
    assert back.ranks == (0,) and not back.decoder.full().any()
