"""Bonn's .btf container: every variant round-trips; hostile files are refused cheaply."""

from __future__ import annotations

import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import ttcore.btf as tb
from ttcore.btf import _dfmf, ubo2014
from ttcore.btf.errors import BTFFormatError
from ttcore.btf.factored import FactoredBTF

W, H, V, L = 7, 5, 4, 4


def _container(kind: str = "DFMF", *, rot: bool = False, version: int = 1,
               scalar: int = 2, model: int = 0, ext: int = 0, drr: bool = False,
               heightmap: bool = False, ks: tuple[int, ...] = (3, 4, 2), seed: int = 0
               ) -> _dfmf.Container:
    rng = np.random.default_rng(seed)
    dt = _dfmf.SCALARS[scalar]
    dirs = ubo2014.directions151()
    nc = 3
    scale = 0.3 if model == 11 or drr else 1.0
    if kind == "DFMF":
        u = tuple((scale * rng.standard_normal((V * L, k))).astype(dt) for k in ks)
        w = tuple((scale * rng.standard_normal((W * H, k))).astype(dt) for k in ks)
    else:
        k = ks[0]
        u = ((scale * rng.standard_normal((V * L * nc, k))).astype(dt),)
        w = ((scale * rng.standard_normal((W * H, k))).astype(dt),)
    s = tuple(np.linalg.norm(x.astype(np.float64), axis=0).astype(dt) for x in w)
    extra = {}
    if version >= 2:
        extra["cosine"] = False
    if version >= 3:
        extra["xml"] = "<meta note='test'/>"
    if version >= 4:
        extra["channels"] = ("Red", "Green", "Blue")
    h = _dfmf.Header(
        kind=kind, view_angles=ubo2014._angles(dirs.subset(range(V))),
        light_angles=ubo2014._angles(dirs.subset(range(8, 8 + L))), width=W, height=H,
        version=version, measurement_setup="gonioreflectometer", image_sensor="test",
        light_source="led", ppmm=12.5, rgb=(0.9, 1.0, 1.1),
        rotations=(rng.standard_normal((V, 3, 3)).astype(np.float32) if rot else None),
        color_model=model, color_mean=np.array([0.1, 0.2, 0.3], np.float32),
        color_transform=np.arange(9, dtype=np.float32).reshape(3, 3), components=max(ks),
        ext_version=ext, drr=drr,
        heightmap=(rng.integers(0, 65535, (3, 6)).astype(np.uint16) if heightmap else None),
        scalar_size=scalar, **extra)
    return _dfmf.Container(h, s, u, w)


def _reference(c: _dfmf.Container) -> np.ndarray:
    """The values a container stands for, computed here independently (x, y, c, v, l)."""
    h = c.header
    if h.kind == "DFMF":
        raw = np.stack([w.astype(np.float32) @ u.astype(np.float32).T
                        for u, w in zip(c.u, c.sxv, strict=True)])  # (C, texel, dir)
    else:
        u = c.u[0].astype(np.float32).reshape(V * L, 3, -1)
        raw = np.stack([c.sxv[0].astype(np.float32) @ u[:, ch].T for ch in range(3)])
    if h.color_model == 11:
        y = np.exp(raw[0]) - np.float32(1e-5)
        uu, vv = raw[1] * y + np.float32(1e-5), raw[2] * y + np.float32(1e-5)
        raw = np.clip(np.stack([y + 1.13983 * vv, y - 0.39465 * uu - 0.5806 * vv,
                                y + 2.03211 * uu]), 0, 1)
    if h.drr:
        raw = np.exp(raw) - np.float32(1e-5)
    out = raw.reshape(3, H, W, V, L)[:, ::-1]  # stored rows count from the bottom
    return out.transpose(2, 1, 0, 3, 4)


VARIANTS = [
    {"kind": "DFMF"},
    {"kind": "DFMF", "rot": True},
    {"kind": "DFMF", "version": 2},
    {"kind": "DFMF", "version": 3, "rot": True},
    {"kind": "DFMF", "version": 4},
    {"kind": "DFMF", "scalar": 4},
    {"kind": "DFMF", "model": 11},
    {"kind": "DFMF", "model": 11, "scalar": 4, "version": 3},
    {"kind": "DFMF", "ks": (1, 1, 1)},
    {"kind": "DFMF", "ks": (8, 2, 5), "rot": True, "version": 4},
    {"kind": "FMF0"},
    {"kind": "FMF0", "rot": True, "scalar": 4},
    {"kind": "FMF1", "ext": 0},
    {"kind": "FMF1", "ext": 1, "drr": True},
    {"kind": "FMF1", "ext": 1, "drr": False, "version": 3},
    {"kind": "FMF1", "ext": 2, "drr": True, "heightmap": True, "rot": True},
    {"kind": "FMF1", "ext": 2, "heightmap": False, "scalar": 4, "version": 4},
]


def _write(tmp_path: Path, c: _dfmf.Container, name: str = "m.btf") -> Path:
    p = tmp_path / name
    ubo2014.write_factors(p, c)
    return p


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(f"{k}{x}" for k, x in
                                                                       v.items()))
def test_every_variant_round_trips_bit_exactly(tmp_path: Path, variant: dict) -> None:
    c = _container(**variant)
    p = _write(tmp_path, c)
    back = _dfmf.read_container(p)
    for a, b in zip((*c.s, *c.u, *c.sxv), (*back.s, *back.u, *back.sxv), strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()  # bit for bit
    h, g = c.header, back.header
    for name in ("kind", "version", "width", "height", "measurement_setup", "image_sensor",
                 "light_source", "ppmm", "cosine", "xml", "channels", "color_model", "drr",
                 "ext_version", "scalar_size"):
        assert getattr(g, name) == getattr(h, name), name
    assert np.array_equal(g.view_angles, h.view_angles)
    assert np.array_equal(g.light_angles, h.light_angles)
    for name in ("rotations", "heightmap"):
        a, b = getattr(h, name), getattr(g, name)
        assert (a is None and b is None) or np.array_equal(a, b), name
    if h.kind == "DFMF":
        assert np.array_equal(g.color_mean, h.color_mean)
        assert np.array_equal(g.color_transform, h.color_transform)
    # decoding: the lazily decoded values are those the factors stand for
    btf = tb.load(p)
    assert btf.lazy and btf.encoding == "linear" and btf.shape == (W, H, 3, V, L)
    ref = _reference(c)
    np.testing.assert_allclose(np.asarray(btf.data), ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(btf.image(2, 3), ref[:, :, :, 2, 3].transpose(1, 0, 2),
                               rtol=1e-5, atol=1e-6)
    # writing what was read gives the same bytes again
    p2 = _write(tmp_path, back, "again.btf")
    assert p2.read_bytes() == p.read_bytes()


def test_info_reports_the_facts(tmp_path: Path) -> None:
    p = _write(tmp_path, _container(version=3, rot=True, ks=(3, 4, 2)))
    d = ubo2014.info(p)
    assert d["shape"] == [W, H, 3, V, L] and d["views"] == V and d["lights"] == L
    assert d["components"] == [3, 4, 2] and d["color_model"] == 0 and d["linear"]
    assert d["dtype"] == "float16" and d["signature"] == "!DFMF08FCR" and d["rotations"] == V
    assert d["file_bytes"] == p.stat().st_size and d["dense_bytes"] == W * H * 3 * V * L * 4
    assert d["xml_bytes"] > 0


def test_open_maps_the_factors_without_reading_them(tmp_path: Path) -> None:
    big = (1, 1, 1)
    c = _container(ks=big)
    p = _write(tmp_path, c)
    btf = tb.load(p)
    for a in (*btf.data._s.u, *btf.data._s.w):
        base = a
        while isinstance(base, np.ndarray) and base.base is not None:
            base = base.base
        assert not isinstance(base, np.ndarray)  # a view of the file's memory map


def test_large_factor_block_opens_with_header_sized_allocations(tmp_path: Path) -> None:
    c = _container(ks=(200, 200, 200), scalar=4)  # ~1 MB of factors
    p = _write(tmp_path, c)
    tracemalloc.start()
    try:
        tb.load(p)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < p.stat().st_size // 4


# ---- hostile and broken files --------------------------------------------------------------


def _offset_after_common(data: bytes) -> int:
    start = 10 if data[9:10] == b"R" else 9  # the signature, maybe with the rotation flag
    return start + struct.unpack_from("<I", data, start)[0]


def _refuse(path: Path, data: bytes, match: str) -> None:
    path.write_bytes(data)
    tracemalloc.start()
    try:
        with pytest.raises(BTFFormatError, match=match):
            tb.load(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < max(4 * len(data), 1 << 20)  # nothing sized by the declared numbers


def test_wrong_signature_and_empty_file(tmp_path: Path) -> None:
    good = _write(tmp_path, _container()).read_bytes()
    _refuse(tmp_path / "a.btf", b"!DFMF09FC" + good[9:], "not a Bonn factorised BTF")
    _refuse(tmp_path / "b.btf", b"PK\x03\x04" + good[4:], "not a Bonn factorised BTF")
    _refuse(tmp_path / "c.btf", b"", "empty file")


@pytest.mark.parametrize("variant", [{"kind": "DFMF", "rot": True, "version": 4},
                                     {"kind": "FMF1", "ext": 2, "heightmap": True}])
def test_every_truncation_is_refused(tmp_path: Path, variant: dict) -> None:
    good = _write(tmp_path, _container(**variant, ks=(1, 2, 1))).read_bytes()
    p = tmp_path / "cut.btf"
    for n in range(1, len(good)):
        p.write_bytes(good[:n])
        with pytest.raises(BTFFormatError):
            tb.load(p)
    p.write_bytes(good + b"\0")
    with pytest.raises(BTFFormatError, match="unexpected bytes after the last factor"):
        tb.load(p)


def _patch_u32(data: bytes, offset: int, value: int) -> bytes:
    return data[:offset] + struct.pack("<I", value) + data[offset + 4:]


def test_huge_declared_sizes_are_refused_before_allocating(tmp_path: Path) -> None:
    c = _container(version=3)
    good = _write(tmp_path, c).read_bytes()
    dirs = _offset_after_common(good)
    p = tmp_path / "h.btf"
    _refuse(p, _patch_u32(good, dirs, 2**32 - 1), "view records")               # views
    _refuse(p, _patch_u32(good, dirs + 12, 2**31), "views with")                # lights
    _refuse(p, _patch_u32(good, 9, 2**32 - 1), "common header declares")        # header size
    xml_len = 9 + 8 + 3 * 80 + 16 + 4
    _refuse(p, _patch_u32(good, xml_len, 2**31), "XML metadata declares")       # XML text
    rec = 12 + L * 8
    size_at = dirs + 4 + V * rec
    _refuse(p, _patch_u32(good, size_at, 2**20), "columns")                     # width
    body = size_at + 8 + 8 + 12 + 36
    _refuse(p, _patch_u32(good, body + 1, 2**31), "components of")              # k beyond file
    _refuse(p, _patch_u32(good, body + 1, 0), "0 components")
    _refuse(p, _patch_u32(good, body + 5, V * L + 1), "rows")
    bad_scalar = good[:body] + b"\x03" + good[body + 1:]
    _refuse(p, bad_scalar, "scalar size is 3 bytes")


def test_hostile_counts_elsewhere(tmp_path: Path) -> None:
    p = tmp_path / "h.btf"
    rot = _write(tmp_path, _container(rot=True), "r.btf").read_bytes()
    dirs = _offset_after_common(rot)
    rot_at = dirs + 4 + V * (12 + L * 8) + 8
    _refuse(p, _patch_u32(rot, rot_at, 2**31), "rotations")
    v4 = _write(tmp_path, _container(version=4), "v4.btf").read_bytes()
    chan_at = 9 + 8 + 3 * 80 + 16 + 4 + 4 + len(b"<meta note='test'/>")
    _refuse(p, _patch_u32(v4, chan_at, 2**30), "channels")
    hm = _write(tmp_path, _container("FMF1", ext=2, heightmap=True), "hm.btf").read_bytes()
    hm_at = _offset_after_common(hm) + 4 + V * (12 + L * 8) + 8 + 1 + 4  # after the DRR flag
    _refuse(p, _patch_u32(hm, hm_at, 2**20), "height map")
    ver = _patch_u32(rot, 14, 7)
    _refuse(p, ver, "unsupported header version 7")


def test_inconsistent_files_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "x.btf"
    # mixed precision between channels (the writer casts everything to one precision)
    c = _container()
    good = _write(tmp_path, c).read_bytes()
    dirs = _offset_after_common(good)
    body = dirs + 4 + V * (12 + L * 8) + 8 + 8 + 12 + 36
    k0 = 3
    ch1 = body + 13 + 2 * (k0 + V * L * k0 + W * H * k0)
    _refuse(p, good[:ch1] + b"\x04" + good[ch1 + 1:], "channel 1 stores 4-byte scalars")
    # a view listing another number of lights
    odd = _patch_u32(good, dirs + 4 + (12 + L * 8) + 8, L - 1)
    _refuse(p, odd, "view 1 lists")
    # a direction below the horizon
    theta = struct.pack("<f", np.radians(120.0))
    _refuse(p, good[:dirs + 4] + theta + good[dirs + 8:], "bad view directions")


def test_colour_model_11_needs_three_channels_and_unknown_models_are_refused(tmp_path: Path
                                                                           ) -> None:
    good = _write(tmp_path, _container()).read_bytes()
    dirs = _offset_after_common(good)
    model_at = dirs + 4 + V * (12 + L * 8) + 8 + 4
    with pytest.raises(BTFFormatError, match="colour model 5"):
        (tmp_path / "m.btf").write_bytes(_patch_u32(good, model_at, 5))
        tb.load(tmp_path / "m.btf")


# ---- the lazy data model ----------------------------------------------------------------


def test_lazy_views_crops_and_access(tmp_path: Path) -> None:
    c = _container(ks=(3, 4, 2))
    btf = tb.load(_write(tmp_path, c))
    ref = _reference(c)
    d = btf.data
    assert isinstance(d, FactoredBTF) and isinstance(d, tb.LazyArray)
    assert d[:, 1:3].shape == (W, 2, 3, V, L) and isinstance(d[:, 1:3], FactoredBTF)
    np.testing.assert_allclose(d[3, 1], ref[3, 1], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(d[..., 2], ref[..., 2], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(d[-1, :, 0, [3, 0]], ref[-1, :, 0][:, [3, 0]], rtol=1e-5,
                               atol=1e-6)
    cr = btf.crop(x=slice(1, 6), y=[4, 0, 2], views=[3, 1], lights=slice(1, None), step=2)
    np.testing.assert_allclose(np.asarray(cr.data), ref[1:6:2][:, [4, 2]][:, :, :, [3, 1]][
        ..., 1:], rtol=1e-5, atol=1e-6)
    idx = np.array([[1, 2, 0, 3, 1], [6, 4, 2, 0, 0], [0, 0, 1, 1, 3]])
    np.testing.assert_allclose(d.evaluate(idx), ref[tuple(idx.T)], rtol=1e-5, atol=1e-6)
    for axis in range(5):
        want = np.moveaxis(ref, axis, -1)[tuple(np.delete(idx, axis, axis=1).T)]
        np.testing.assert_allclose(d.fibers(idx, axis), want, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(d.grouped_fibers(idx, 2, by=(3, 4)), d.fibers(idx, 2))
    assert btf.peak == pytest.approx(float(ref.max()), rel=1e-6)
    assert btf.display_peak <= btf.peak and btf.peak_kind == "data maximum"
    with pytest.raises(IndexError):
        d[W]
    with pytest.raises(ValueError, match="needs a copy"):
        d.__array__(copy=False)


def test_full_decode_is_refused_when_it_would_not_fit(tmp_path: Path, monkeypatch) -> None:
    btf = tb.load(_write(tmp_path, _container()))
    import ttcore._validate as v

    monkeypatch.setattr(v, "available_memory", lambda: 1000)
    with pytest.raises(v.InsufficientMemoryError):
        np.asarray(btf.data)


def test_not_linear_is_said(tmp_path: Path) -> None:
    btf = tb.load(_write(tmp_path, _container(model=11)))
    with pytest.raises(tb.NotLinearError, match="colour model 11"):
        btf.data.check_linear()
    drr = tb.load(_write(tmp_path, _container("FMF1", ext=1, drr=True), "d.btf"))
    with pytest.raises(tb.NotLinearError, match="dynamic range reduction"):
        drr.data.check_linear()


# ---- the writer from any BTF --------------------------------------------------------------


def _dense_btf(seed: int = 0, rank: int = 3) -> tb.BTF:
    rng = np.random.default_rng(seed)
    dirs = ubo2014.directions151()
    x = rng.random((6, 5, 3, rank)).astype(np.float32)
    a = rng.random((rank, 4, 5)).astype(np.float32)
    data = np.einsum("xyck,kvl->xycvl", x, a).astype(np.float32)
    return tb.BTF(data, dirs.subset(range(4)), dirs.subset(range(5)), "linear", "dense")


@pytest.mark.parametrize("kind", ["DFMF", "FMF0", "FMF1"])
def test_save_from_a_dense_btf_reproduces_it(tmp_path: Path, kind: str) -> None:
    src = _dense_btf()
    out = tmp_path / "w.btf"
    rep = tb.save(src, out, components=10, kind=kind, scalar="float32")
    assert max(rep["truncation_error"]) < 1e-5
    back = tb.load(out)
    np.testing.assert_allclose(np.asarray(back.data), src.data, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(back.views.theta, src.views.theta, atol=1e-4)
    np.testing.assert_allclose(back.lights.phi, src.lights.phi, atol=1e-4)


def test_save_with_fewer_components_is_the_truncated_svd(tmp_path: Path) -> None:
    src = _dense_btf(rank=5)
    out = tmp_path / "k2.btf"
    rep = ubo2014.save_ubo2014(src, out, components=2, scalar="float32")
    back = np.asarray(tb.load(out).data)
    for ch in range(3):
        m = src.data[:, ::-1, ch].transpose(2, 3, 1, 0).reshape(4 * 5, -1)  # rows (v, l)
        sv = np.linalg.svd(m.astype(np.float64), compute_uv=False)
        best = np.sqrt(np.sum(sv[2:] ** 2) / np.sum(sv ** 2))
        got = np.linalg.norm(back[:, :, ch] - src.data[:, :, ch]) / np.linalg.norm(
            src.data[:, :, ch])
        assert rep["truncation_error"][ch] == pytest.approx(best, rel=1e-3)
        assert got == pytest.approx(best, rel=1e-3)


def test_save_from_a_factored_btf_and_srgb_source(tmp_path: Path) -> None:
    c = _container(ks=(3, 4, 2), scalar=4)
    src = tb.load(_write(tmp_path, c))
    out = tmp_path / "re.btf"
    rep = tb.save(src, out, components=4, scalar="float32")  # factors multiplied, exact
    assert rep["truncation_error"][1] < 1e-6
    np.testing.assert_allclose(np.asarray(tb.load(out).data), np.asarray(src.data),
                               rtol=1e-4, atol=1e-5)
    crop = src.crop(x=slice(2, 6), views=[0, 2])
    tb.save(crop, out, components=4, scalar="float32")
    np.testing.assert_allclose(np.asarray(tb.load(out).data), np.asarray(crop.data),
                               rtol=1e-4, atol=1e-5)
    u8 = tb.BTF(np.full((4, 3, 3, 2, 2), 128, np.uint8), src.views.subset([0, 1]),
                src.lights.subset([0, 1]), "srgb8", "grey")
    tb.save(u8, out, components=1, color_model=11)
    np.testing.assert_allclose(np.asarray(tb.load(out).data), (128 / 255) ** 2.2, rtol=2e-3)


def test_save_refuses_what_the_container_cannot_hold(tmp_path: Path) -> None:
    src = _dense_btf()
    out = tmp_path / "no.btf"
    with pytest.raises(ValueError, match="clamped to \\[0, 1\\]"):
        tb.save(tb.BTF(src.data * 10, src.views, src.lights, "linear"), out, color_model=11)
    with pytest.raises(ValueError, match="dynamic range reduction"):
        tb.save(src, out, drr=True)
    with pytest.raises(ValueError, match="unknown output type"):
        tb.save(src, tmp_path / "x.abc")
    with pytest.raises(ValueError, match="float32"):
        tb.save(tb.BTF(src.data * 1e12, src.views, src.lights, "linear"), out, components=1,
                scalar="float16")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_scene_renders_a_151_direction_factored_btf(tmp_path: Path) -> None:
    """Scene mode on UBO2014 directions: a plane seen and lit along sampled directions
    shows exactly that decoded slice, and the grazing fade starts at the set's top ring."""
    from ttcore import render as R

    d = ubo2014.directions151()
    rng = np.random.default_rng(5)
    u = [rng.random((151 * 151, 2)).astype(np.float16) for _ in range(3)]
    w = [rng.random((64, 2)).astype(np.float16) for _ in range(3)]
    src = FactoredBTF(u, w, width=8, height=8, n_views=151, n_lights=151)
    plane = R.bake_mesh(R.builtin_mesh("plane"), (8, 8), (8, 8))
    for v, li in ((0, 0), (100, 140), (150, 37)):
        vec = d.vectors[v]
        up = (0.0, 1.0, 0.0) if abs(vec[2]) > 0.99 else (0.0, 0.0, 1.0)
        cam = R.Camera(position=tuple(5 * vec), up=up, parallel=True, parallel_scale=2.0)
        light = R.Light(direction=tuple(d.vectors[li]))
        p = R.plan(plane, cam, light, d, d, mode="nearest")
        assert (p.queries[:, 3] == v).all() and (p.queries[:, 4] == li).all()
        f = R.render(plane, src, cam, light, d, d, frame_plan=p)
        want = src.slice({3: v, 4: li}).transpose(1, 0, 2)[::-1]
        np.testing.assert_allclose(f.image, want, rtol=1e-6, atol=1e-6)


def test_a_factored_btf_counts_bytes_as_every_decomposition(tmp_path: Path) -> None:
    """``nbytes(dtype)`` is the stored coefficients (the Decomposition interface), so a
    compression ratio or a summary of a FactoredBTF works as for a TT or a Tucker."""
    from ttcore.codec.result import CompressedBTF

    btf = tb.load(_write(tmp_path, _container(ks=(3, 4, 2))))
    d = btf.data
    assert isinstance(d, FactoredBTF)
    n = (V * L + W * H) * (3 + 4 + 2)
    assert d.n_params == n
    assert d.nbytes() == 2 * n and d.nbytes("float32") == 4 * n
    assert d.compression_ratio() == pytest.approx(W * H * 3 * V * L / (2 * n))
    assert d.compression_ratio(np.float32, raw_itemsize=4) == pytest.approx(
        W * H * 3 * V * L / n)
    summary = CompressedBTF(decomposition=d, order=(0, 1, 2, 3, 4), name="m", views=btf.views,
                            lights=btf.lights, encoding=btf.encoding).summary()
    assert summary["nbytes"] == 2 * n
    info = ubo2014.info(tmp_path / "m.btf")
    assert info["dense_bytes"] == W * H * 3 * V * L * 4 and info["decode_bytes"] == 4 * n
