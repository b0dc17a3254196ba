"""Synthetic BTF materials: shape, determinism, direction subsets, realism (parallax, shadows,
specular, colour), the camera model, the calibration bands and the on-disk cache."""

from __future__ import annotations

import dataclasses
import importlib
import os

import numpy as np
import pytest

from ttcore import Cancelled
from ttcore.btf import BTF, bonn81, cache, default, materials, synthetic

# the package itself (ttcore.btf exports the function of the same name)
synth = importlib.import_module("ttcore.btf.synthetic")
camera = importlib.import_module("ttcore.btf.synthetic._camera")
cal = importlib.import_module("ttcore.btf.synthetic.calibration")
MATS = importlib.import_module("ttcore.btf.synthetic._materials").MATERIALS

N = 32  # texels per side for the realism tests: every material has >= 1 texel of relief here
DIRS = bonn81()


def _index(theta: float, phi: float) -> int:
    hit = np.flatnonzero((DIRS.theta == theta) & (DIRS.phi == phi))
    assert hit.size == 1
    return int(hit[0])


V_NORMAL = L_FRONT = 0
GRAZING_X = _index(75, 0)  # 75 degrees from the normal, azimuth along +x
GRAZING_Y = _index(75, 90)  # ... along +y
RING60 = np.flatnonzero(DIRS.theta == 60)


def render(name: str, views, lights, size: int = N, **kwargs) -> np.ndarray:
    return synth._generate(name, size, 0, np.asarray(views), np.asarray(lights), **kwargs)


@pytest.fixture(scope="module")
def front() -> dict[str, np.ndarray]:
    """Views 0 and the two grazing ones under lights 0 and grazing-x, per material."""
    vl = [V_NORMAL, GRAZING_X, GRAZING_Y]
    return {name: render(name, vl, vl) for name in materials()}


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("TTBTF_CACHE_DIR", str(d))
    return d


def _luminance(img: np.ndarray) -> np.ndarray:
    return img.astype(np.float64).mean(axis=2)


# ----------------------------------------------------------------------------- basics

def test_six_named_materials_each_with_its_own_ubo2003_analogue():
    names = materials()
    assert len(names) == 6 and len(set(names)) == len(names)
    assert {"knitted_wool", "corduroy", "ribbed_pullover"} <= set(names)
    analogues = {synth.analogue(n).name for n in names}
    assert analogues == set(synth.PAPER_NSVD)  # CORDUROY, IMPALLA, ..., WOOL: one each
    row = synth.analogue("Embossed-Wallpaper")
    assert row.name == "WALLPAPER" and row.ranks == (74, 74, 3, 23, 23) and row.psnr == 28.0912
    with pytest.raises(ValueError, match="unknown synthetic material 'plaid'"):
        synth.analogue("plaid")


def test_shape_dtype_encoding_and_metadata(cache_dir):
    btf = synthetic("Glossy-Leather", size=16, seed=3, views=[0, 40], lights=slice(0, 81, 20))
    assert isinstance(btf, BTF)
    assert btf.shape == (16, 16, 3, 2, 5)
    assert btf.data.dtype == np.uint8 and btf.encoding == "srgb8"
    assert btf.views == DIRS.subset([0, 40]) and btf.lights == DIRS.subset([0, 20, 40, 60, 80])
    assert btf.name == "glossy_leather"
    prov = btf.provenance
    assert prov["material"] == "glossy_leather" and prov["seed"] == 3
    assert prov["analogue"] == "IMPALLA" and prov["version"] == synth.GENERATOR_VERSION
    assert prov["views"] == [0, 40] and prov["lights"] == [0, 20, 40, 60, 80]


def test_full_material_and_default(cache_dir):
    btf = default(size=8)
    assert btf.name == synth.DEFAULT_MATERIAL and btf.shape == (8, 8, 3, 81, 81)
    assert btf.views == DIRS and btf.lights == DIRS
    assert btf.provenance["views"] is None and btf.provenance["lights"] is None
    assert btf.data.min() < 40 and btf.data.max() > 150  # uses the 8-bit range


@pytest.mark.parametrize("kwargs, match", [
    ({"name": "plaid"}, "unknown synthetic material 'plaid'; choose one of knitted_wool"),
    ({"name": "stone"}, "unknown synthetic material 'stone'"),
    ({"name": "corduroy", "size": 4}, "size must be an integer >= 8"),
    ({"name": "corduroy", "size": 16.0}, "size must be an integer"),
    ({"name": "corduroy", "size": 16, "seed": -1}, "seed must be a non-negative integer"),
    ({"name": "corduroy", "views": [0, 81]}, r"views must be indices in 0\.\.80"),
    ({"name": "corduroy", "lights": -1}, r"lights must be indices in 0\.\.80"),
    ({"name": "corduroy", "lights": []}, "lights selects no direction"),
    ({"name": "corduroy", "views": slice(5, 5)}, "views selects no direction"),
    ({"name": "corduroy", "views": [0.5]}, "views must be direction indices"),
    ({"name": "corduroy", "views": [True]}, "views must be direction indices"),
    ({"name": "corduroy", "lights": [[0, 1]]}, "lights must be direction indices"),
])
def test_bad_arguments(kwargs, match, cache_dir):
    with pytest.raises(ValueError, match=match):
        synthetic(**kwargs)
    assert not cache_dir.exists()  # nothing was rendered or stored


@pytest.mark.parametrize("name", materials())
def test_deterministic_and_seeded(name):
    views, lights = [0, 33, 70], [2, 50]
    a = render(name, views, lights, size=16)
    assert np.array_equal(a, render(name, views, lights, size=16))
    b = synth._generate(name, 16, 1, np.asarray(views), np.asarray(lights))
    assert np.abs(a.astype(int) - b).mean() > 1.0


def test_every_material_distinct(front):
    names = list(front)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            diff = np.abs(front[a].astype(np.int16) - front[b]).mean()
            assert diff > 15, f"{a} and {b} differ by only {diff:.1f} levels on average"


@pytest.mark.parametrize("name", materials())
def test_periodic_in_x_and_y(name, front):
    # the seam between the last and the first row/column must look like a neighbouring
    # pair inside the tile (for a tileable texture it is just another neighbour; a
    # material with hard edges, e.g. rib columns, has seams like its inner edges)
    surf = synth._materials.MATERIALS[name].surface(N, 0)
    for field in (surf.height, _luminance(front[name][:, :, :, 0, 0])):
        for axis in (0, 1):
            steps = np.abs(np.diff(field, axis=axis)).mean(axis=1 - axis)
            seam = np.abs(np.take(field, 0, axis) - np.take(field, -1, axis)).mean()
            assert seam < 1.5 * steps.max() + 1e-12, (name, axis, seam, steps.max())


# ----------------------------------------------------------------------------- subsets

@pytest.mark.parametrize("name", ["corduroy", "satin_weave"])
def test_a_direction_subset_is_bit_identical_to_the_full_render(name):
    full = synth._generate(name, 8, 0)
    views, lights = np.array([80, 0, 37, 37]), np.array([5, 79, 0])
    part = synth._generate(name, 8, 0, views, lights)
    assert np.array_equal(part, full[:, :, :, views][:, :, :, :, lights])
    one = synth._generate(name, 8, 0, np.array([37]), np.array([79]))
    assert np.array_equal(one[:, :, :, 0, 0], full[:, :, :, 37, 79])


def test_subsets_are_cached_and_cut_from_a_cached_whole(cache_dir, monkeypatch):
    part = synthetic("corduroy", size=8, views=[3, 1], lights=0)
    assert part.shape == (8, 8, 3, 2, 1) and part.provenance["cache"] is not None
    whole = synthetic("corduroy", size=8)
    assert np.array_equal(part.data, np.asarray(whole.data)[:, :, :, [3, 1]][:, :, :, :, [0]])

    def boom(*args, **kwargs):
        raise AssertionError("rendered although cached")

    monkeypatch.setattr(synth, "_generate", boom)
    again = synthetic("corduroy", size=8, views=[3, 1], lights=[0])  # its own entry
    assert np.array_equal(again.data, part.data)
    cut = synthetic("corduroy", size=8, views=slice(10, 20), lights=[4, 4])  # from the whole
    assert np.array_equal(cut.data, np.asarray(whole.data)[:, :, :, 10:20][:, :, :, :, [4, 4]])
    assert cut.provenance["cache"] is None  # not stored twice
    every = synthetic("corduroy", size=8, views=range(81), lights=None)  # = the whole
    assert every.provenance["views"] is None and isinstance(every.data, np.memmap)


def test_the_generator_version_is_part_of_the_cache_key(cache_dir, monkeypatch):
    first = synthetic("satin_weave", size=8, views=0, lights=0)
    monkeypatch.setattr(synth, "GENERATOR_VERSION", synth.GENERATOR_VERSION + 1)
    calls = []
    real = synth._generate
    monkeypatch.setattr(synth, "_generate", lambda *a, **k: calls.append(1) or real(*a, **k))
    second = synthetic("satin_weave", size=8, views=0, lights=0)
    assert calls == [1]  # an entry of another version is never taken for this one
    assert first.provenance["cache"] != second.provenance["cache"]
    assert len(list(cache_dir.glob("*.npy"))) == 2


def test_the_calibrated_tuning_is_part_of_the_cache_key(cache_dir, monkeypatch):
    first = synthetic("satin_weave", size=8, views=0, lights=0)
    mat = MATS["satin_weave"]
    monkeypatch.setitem(MATS, "satin_weave", dataclasses.replace(
        mat, tuning=dataclasses.replace(mat.tuning, drape=mat.tuning.drape + 0.01)))
    second = synthetic("satin_weave", size=8, views=0, lights=0)
    assert first.provenance["cache"] != second.provenance["cache"]
    assert len(list(cache_dir.glob("*.npy"))) == 2


# ----------------------------------------------------------------------------- realism

def _shift(moved: np.ndarray, ref: np.ndarray, reach: int) -> tuple[int, int]:
    """Circular displacement (at most ``reach`` texels per axis) maximising the
    cross-correlation of two images (a periodic pattern also correlates at its period)."""
    a, b = moved - moved.mean(), ref - ref.mean()
    corr = np.real(np.fft.ifft2(np.fft.fft2(a) * np.conj(np.fft.fft2(b))))
    corr = np.roll(corr, (reach, reach), axis=(0, 1))[:2 * reach + 1, :2 * reach + 1]
    i, j = np.unravel_index(np.argmax(corr), corr.shape)
    return int(i) - reach, int(j) - reach


@pytest.mark.parametrize("name", materials())
def test_parallax_shifts_features_against_the_view_azimuth(name):
    # images are rectified to the base plane: raised features seen from 75 degrees
    # appear displaced by height * tan(75) away from the viewer's azimuth (at 64 texels
    # the lowest relief, the wallpaper's, shifts by about 2.6 texels; at most
    # relief * 64 * tan(75) < 12 for any material)
    # (no specular lobe, whose highlights move with the view on their own; the sample
    # registered and lying flat, so only the relief's own parallax moves the features)
    flat = dataclasses.replace(MATS[name].tuning, drape=0.0, registration=0.0)
    a = render(name, [V_NORMAL, GRAZING_X, GRAZING_Y], [L_FRONT], size=64, specular=False,
               tuning=flat)
    ref = _luminance(a[:, :, :, 0, 0])
    dx, dy = _shift(_luminance(a[:, :, :, 1, 0]), ref, 12)
    assert dx <= -1 and abs(dy) <= 1, (dx, dy)
    dx, dy = _shift(_luminance(a[:, :, :, 2, 0]), ref, 12)
    assert dy <= -1 and abs(dx) <= 1, (dx, dy)


@pytest.mark.parametrize("name", materials())
def test_self_shadowing_under_grazing_light(name):
    # at 128 texels: the calibrated reliefs are low (the leather's is under a texel at 64,
    # where the camera's footprint blurs its shadows away)
    shadowed = render(name, [V_NORMAL], [L_FRONT, GRAZING_X], size=128)
    unshadowed = render(name, [V_NORMAL], [L_FRONT, GRAZING_X], size=128, shadows=False)
    lit = _luminance(shadowed[:, :, :, 0, 1])
    free = _luminance(unshadowed[:, :, :, 0, 1])
    darker = np.mean(lit < 0.8 * free - 2)
    assert darker > 0.02, f"only {darker:.1%} of texels are in shadow at 75 degrees"
    # a light at the normal casts no shadow on a height field: same image up to noise
    diff = np.abs(_luminance(shadowed[:, :, :, 0, 0]) - _luminance(unshadowed[:, :, :, 0, 0]))
    assert diff.mean() < 1.5


@pytest.mark.parametrize("name", materials())
def test_specular_mirror_configuration_is_brighter(name):
    # over the 60-degree ring: light at the mirror direction (phi + 180) against the
    # lights 90 degrees to either side (the same incidence, so the same diffuse light and,
    # averaged over the ring, the same shadows)
    a = render(name, RING60, RING60, size=16)
    pos = {int(d): k for k, d in enumerate(RING60)}
    mirror, side = [], []
    for k, v in enumerate(RING60):
        mirror.append(a[:, :, :, k, pos[int(DIRS.mirror(v))]].mean())
        for rot in (90, -90):
            side.append(a[:, :, :, k, pos[_index(60, (DIRS.phi[v] + rot) % 360)]].mean())
    ratio = np.mean(mirror) / np.mean(side)
    assert ratio > 1.03, ratio


def _colour_spectrum(a: np.ndarray) -> np.ndarray:
    c = np.moveaxis(a, 2, 0).reshape(3, -1).astype(np.float64)
    s = np.sqrt(np.clip(np.linalg.eigvalsh(c @ c.T)[::-1], 0, None))
    return s / s[0]


@pytest.mark.parametrize("name", materials())
def test_colour_mode_has_rank_three(name, front):
    # the material has three independent albedo colours ...
    albedo = synth._materials.MATERIALS[name].surface(N, 0).albedo
    assert _colour_spectrum(albedo[..., None])[2] > 0.02
    # ... and they survive the camera: the rendered images' third colour component stands
    # well above what the camera (noise, 8 bits, JPEG) puts into a grey image of the same
    # mean on its own
    img = front[name]
    rng = np.random.default_rng(5)
    grey = np.full((N, N, 3), (img.mean() / 255) ** 2.2, dtype=np.float32)
    floor = np.stack([camera.expose(grey, None, synth.CAMERA, 1.0, rng) for _ in range(9)], -1)
    assert _colour_spectrum(img)[2] > 2 * _colour_spectrum(floor)[2], (
        _colour_spectrum(img), _colour_spectrum(floor))


# ----------------------------------------------------------------------------- camera

def test_jpeg_model_reproduces_libjpeg(tmp_path):
    oiio = pytest.importorskip("OpenImageIO")
    img = np.ascontiguousarray(render("knitted_wool", [0], [7], size=64)[:, :, :, 0, 0])
    for quality in (75, 90):
        path = str(tmp_path / f"q{quality}.jpg")
        spec = oiio.ImageSpec(64, 64, 3, "uint8")
        spec.attribute("Compression", f"jpeg:{quality}")
        spec.attribute("jpeg:subsampling", "4:2:0")
        out = oiio.ImageOutput.create(path)
        assert out.open(path, spec) and out.write_image(img)
        out.close()
        inp = oiio.ImageInput.open(path)
        real = inp.read_image("uint8")
        inp.close()
        mine = camera.jpeg_roundtrip(img, quality)
        e_real = np.sqrt(np.mean((real.astype(float) - img) ** 2))
        e_mine = np.sqrt(np.mean((mine.astype(float) - img) ** 2))
        assert e_real > 1.0  # the comparison means something: JPEG did change the image
        # the same error to within 5 % or, where the error itself is small (q 90: under
        # two levels), a fifth of a level
        assert abs(e_mine - e_real) < max(0.05 * e_real, 0.2), (quality, e_mine, e_real)
        assert np.abs(real.astype(int) - mine).mean() < 1.5


def test_jpeg_pads_odd_sizes_and_keeps_flat_images():
    flat = np.full((20, 12, 3), (200, 90, 30), dtype=np.uint8)
    out = camera.jpeg_roundtrip(flat, 90)
    assert out.shape == flat.shape and np.abs(out.astype(int) - flat).max() <= 2


def test_foreshortening_blurs_along_the_view_azimuth_only():
    cam = camera.Camera(footprint=0.6, foreshortening=True)
    along_x = camera.footprint_filter(cam, 64, DIRS.vectors[GRAZING_X])
    head_on = camera.footprint_filter(cam, 64, DIRS.vectors[V_NORMAL])
    assert camera.footprint_filter(camera.Camera(), 64, DIRS.vectors[0]) is None
    # the footprint seen from 75 degrees is 1 / cos(75) = 3.9 times as long along x: at 8
    # cycles along x the transfer is the head-on one times exp(-2 pi^2 s^2 f^2 (1/cos^2 - 1))
    # (about a fifth); along y it is the same
    stretch = 1 / np.cos(np.radians(75)) ** 2 - 1
    want = head_on[8, 0] * np.exp(-2 * np.pi**2 * 0.6**2 * (8 / 64) ** 2 * stretch)
    assert along_x[8, 0] == pytest.approx(want, rel=1e-4) and along_x[8, 0] < 0.25 * head_on[8, 0]
    assert along_x[0, 8] == pytest.approx(head_on[0, 8], rel=1e-6)


# ----------------------------------------------------------------------------- statistics

def test_mode_errors_match_the_svd(rng):
    a = rng.standard_normal((6, 5, 4)) + 3.0
    for axis in range(3):
        s = np.linalg.svd(np.moveaxis(a, axis, 0).reshape(a.shape[axis], -1), compute_uv=False)
        want = np.sqrt(1 - np.cumsum(s**2) / np.sum(s**2))
        got = cal.mode_errors(a, axis, max_rank=10)
        assert got.shape == (a.shape[axis],)
        np.testing.assert_allclose(got[:-1], want[:-1], rtol=1e-9)
        assert got[-1] < 1e-6


def test_tt_ratio_counts_uint8_against_float16_bytes(rng):
    a = rng.integers(0, 256, (8, 8, 3, 5), dtype=np.uint8)
    ratio, ranks = cal.tt_ratio(a, 60.0)  # an exact train: full ranks
    assert ranks == (8, 15, 5)
    assert ratio == pytest.approx(a.size / (2.0 * (8 * 8 + 8 * 8 * 15 + 15 * 3 * 5 + 5 * 5)))
    const = np.full((8, 8, 3, 5), 100, dtype=np.uint8)
    assert cal.tt_ratio(const, 30.0)[1] == (1, 1, 1)
    with pytest.raises(ValueError, match=r"\(x, y, c, l\) sub-tensor"):
        cal.view_statistics(a[..., 0])


# ----------------------------------------------------------------------------- calibration

#: Each material's calibrated view-0 statistics at 64 texels (the (x, y, c, l) sub-tensor of
#: view 0, all 81 lights; docs/REALISM.md has them at 256): light-mode rank-1 and rank-16
#: relative errors, x-mode rank-16 error (a quarter of the size, as rank 64 of 256) and the
#: TT-SVD float16 ratio at 27 dB. The bands (+-3 % for the errors, +-25 % for the ratio, whose
#: ranks are integers) hold far more than any rounding difference between BLAS kernels (the
#: errors come from float64 Gram eigenvalues) and far less than undoing one calibration step
#: moves them (see the test after this one).
CALIBRATED = {
    "knitted_wool": (0.1765, 0.02450, 0.02719, 148.1),
    "corduroy": (0.2207, 0.01992, 0.03647, 223.4),
    "embossed_wallpaper": (0.1301, 0.02646, 0.02943, 112.4),
    "ribbed_pullover": (0.1461, 0.03093, 0.02801, 275.6),
    "glossy_leather": (0.1463, 0.03134, 0.09793, 88.14),
    "satin_weave": (0.1762, 0.03921, 0.06018, 57.87),
}
BAND = 0.03
RATIO_BAND = 0.25


def _view0_statistics(sub: np.ndarray) -> tuple[float, float, float, float]:
    light = cal.mode_errors(sub, 3, max_rank=16)
    x = cal.mode_errors(sub, 0, max_rank=16)
    return float(light[0]), float(light[15]), float(x[15]), cal.tt_ratio(sub, 27.0)[0]


def _in_band(got: tuple[float, ...], want: tuple[float, ...]) -> list[bool]:
    bands = (BAND, BAND, BAND, RATIO_BAND)
    return [abs(g - w) <= b * w for g, w, b in zip(got, want, bands, strict=True)]


def test_every_material_has_a_calibrated_band():
    assert set(CALIBRATED) == set(materials())


@pytest.mark.parametrize("name", materials())
def test_view0_statistics_stay_in_the_calibrated_band(name):
    sub = render(name, [0], np.arange(81), size=64)[:, :, :, 0]
    got = _view0_statistics(sub)
    assert all(_in_band(got, CALIBRATED[name])), (name, got, CALIBRATED[name])


def test_the_bands_catch_an_undone_calibration():
    # the same material with the uncalibrated camera (point samples, no blur, no JPEG) or
    # without its tuning falls outside its band
    name = "corduroy"
    for kwargs in ({"camera": camera.UNCALIBRATED}, {"tuning": synth.Tuning()}):
        sub = render(name, [0], np.arange(81), size=64, **kwargs)[:, :, :, 0]
        assert not all(_in_band(_view0_statistics(sub), CALIBRATED[name])), kwargs


# ----------------------------------------------------------------------------- cache

def test_cache_hit_is_memory_mapped_and_skips_generation(cache_dir, monkeypatch):
    first = synthetic("corduroy", size=16)
    files = list(cache_dir.glob("*.npy"))
    assert len(files) == 1 and first.provenance["cache"] == str(files[0])

    def boom(*args, **kwargs):
        raise AssertionError("regenerated although cached")

    monkeypatch.setattr(synth, "_generate", boom)
    second = synthetic("corduroy", size=16)
    assert isinstance(second.data, np.memmap)
    assert np.array_equal(second.data, first.data)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong_shape"])
def test_corrupt_cache_is_regenerated(cache_dir, damage):
    good = synthetic("glossy_leather", size=16).data.copy()
    path = next(cache_dir.glob("*.npy"))
    if damage == "truncate":
        with open(path, "r+b") as fh:
            fh.truncate(os.path.getsize(path) // 2)
    elif damage == "garbage":
        path.write_bytes(b"not a numpy file at all")
    else:
        np.save(path, np.zeros((2, 2), np.uint8))
    again = synthetic("glossy_leather", size=16)
    assert np.array_equal(again.data, good)
    assert np.array_equal(np.load(path), good)  # the entry was rewritten


def test_unwritable_cache_still_returns_the_material(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder should be")
    monkeypatch.setenv("TTBTF_CACHE_DIR", str(blocker / "sub"))
    btf = synthetic("glossy_leather", size=16)
    assert btf.shape[0] == 16 and btf.provenance["cache"] is None


def test_cancellation_leaves_no_cache(cache_dir):
    calls = []

    def progress(fraction, message):
        calls.append((fraction, message))
        return len(calls) < 5

    with pytest.raises(Cancelled):
        synthetic("satin_weave", size=16, progress=progress)
    assert len(calls) == 5 and all(0 <= f <= 1 for f, _ in calls)
    assert not cache_dir.exists() or not any(cache_dir.iterdir())


def test_progress_is_monotonic_and_finishes(cache_dir):
    seen = []
    synthetic("knitted_wool", size=8, progress=lambda f, m: seen.append(f))
    assert seen[-1] == 1.0 and all(b >= a for a, b in zip(seen[:-1], seen[1:], strict=True))


def test_cache_helpers(tmp_path):
    path = cache.save_npy(tmp_path / "a" / "x.npy", np.arange(5))
    assert np.array_equal(cache.load_npy(path), np.arange(5))
    with pytest.raises(ValueError):  # object arrays are refused; nothing is left behind
        cache.save_npy(tmp_path / "a" / "y.npy", np.array([object()]))
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["x.npy"]
    assert cache.load_npy(tmp_path / "missing.npy") is None


def test_registration_moves_each_view_but_view_0():
    # a camera whose rectification leaves each view off by a random offset: view 0 (the
    # reference) is the same image bit for bit, the grazing view is the unregistered one
    # moved by its own offset (recovered by cross-correlation to the nearest texel)
    cam = camera.CAMERA
    moved_cam = camera.Camera(**{**cam.__dict__, "registration": 16.0})  # 4 texels at 64
    flat = dataclasses.replace(MATS["embossed_wallpaper"].tuning, registration=0.0)
    views = [V_NORMAL, GRAZING_X]
    still = render("embossed_wallpaper", views, [L_FRONT], size=64, camera=cam, tuning=flat)
    moved = render("embossed_wallpaper", views, [L_FRONT], size=64, camera=moved_cam,
                   tuning=flat)
    assert np.array_equal(still[:, :, :, 0], moved[:, :, :, 0])
    rng = np.random.default_rng([*synth._fields.key(0, "embossed_wallpaper", 3001), GRAZING_X])
    dx, dy = camera.registration_offset(moved_cam, 64, GRAZING_X, rng)
    assert max(abs(dx), abs(dy)) > 1.5   # the seed gives a visible offset
    got = _shift(_luminance(moved[:, :, :, 1, 0]), _luminance(still[:, :, :, 1, 0]), 12)
    assert got == (round(dx), round(dy)), (got, dx, dy)
    assert camera.registration_offset(cam, 64, GRAZING_X, rng) == (0.0, 0.0)
    # the sample's own registration error adds to the camera's: with the camera's at 0 it is
    # the same offset, and both together are their root sum of squares (independent offsets)
    own = dataclasses.replace(flat, registration=16.0)
    assert np.array_equal(render("embossed_wallpaper", views, [L_FRONT], size=64, tuning=own),
                          moved)
    both = camera.Camera(**{**cam.__dict__, "registration": 12.0})
    twelve = dataclasses.replace(flat, registration=np.sqrt(16.0**2 - 12.0**2))
    assert np.array_equal(render("embossed_wallpaper", views, [L_FRONT], size=64, camera=both,
                                 tuning=twelve), moved)


def test_several_registrations_in_one_render_are_the_single_renders():
    # the calibration sweeps the registration by rendering once and exposing per value: each
    # result must be bit-identical to a render with that registration in the tuning (None =
    # the tuning's own, here the wallpaper's calibrated one)
    name = "embossed_wallpaper"
    views, lights = np.array([V_NORMAL, GRAZING_X, GRAZING_Y]), np.array([L_FRONT, GRAZING_X])
    values = [0.0, None, 24.0]
    got = synth._generate_registrations(name, 16, 0, values, views, lights)
    for value, image in zip(values, got, strict=True):
        tune = MATS[name].tuning if value is None else dataclasses.replace(
            MATS[name].tuning, registration=value)
        assert np.array_equal(image, synth._generate(name, 16, 0, views, lights, tuning=tune))
    assert not np.array_equal(got[0], got[2])  # 24 texels at 256 = 1.5 at 16: it moved
    with pytest.raises(ValueError, match="registration"):
        synth._generate_registrations(name, 16, 0, [-1.0], views, lights)


def test_drape_is_parallax_that_varies_across_the_sample():
    # a sample that does not lie flat: seen head-on its texture stays in place, seen from 75
    # degrees it moves by h tan(theta) with h the undulation's local height, so different
    # parts of the image move by different amounts (no single shift registers the view);
    # the leather's pebbles are irregular, so a shift is not ambiguous up to a period
    name = "glossy_leather"
    flat = dataclasses.replace(MATS[name].tuning, drape=0.0, registration=0.0)
    wavy = dataclasses.replace(flat, drape=0.01)
    a = render(name, [V_NORMAL, GRAZING_X], [L_FRONT], size=64, tuning=flat)
    b = render(name, [V_NORMAL, GRAZING_X], [L_FRONT], size=64, tuning=wavy)
    shifts = set()
    for q in range(4):  # four bands along y; the view looks along x
        band = slice(16 * q, 16 * q + 16)
        dx, dy = _shift(_luminance(b[:, band, :, 1, 0]), _luminance(a[:, band, :, 1, 0]), 12)
        assert dx < 0 and dy == 0, (q, dx, dy)  # raised: moved against the view azimuth
        shifts.add(dx)
        assert _shift(_luminance(b[:, band, :, 0, 0]), _luminance(a[:, band, :, 0, 0]), 12) \
            == (0, 0)
    assert len(shifts) >= 3, shifts


#: Each material's calibrated whole-tensor statistic at 32 texels, what view 0 cannot see:
#: the view mode's best rank-8 relative error of the (x, y, c, v) sub-tensor under light 0
#: (all 81 views), which the drape and the registration set where a material has them (the
#: full-size calibration of 2026-12-22 removed the drape of the wool, the pullover and the
#: satin, docs/REALISM.md). The band (+-4 %) holds far more than any rounding difference and
#: far less than undoing either.
CALIBRATED_VIEWS = {
    "knitted_wool": 0.03333,
    "corduroy": 0.04932,
    "embossed_wallpaper": 0.02536,
    "ribbed_pullover": 0.02808,
    "glossy_leather": 0.03584,
    "satin_weave": 0.05393,
}
VIEW_BAND = 0.04


def _views_statistic(name: str, **kwargs) -> float:
    sub = render(name, np.arange(81), [L_FRONT], **kwargs)[:, :, :, :, 0]
    return float(cal.mode_errors(sub, 3, max_rank=8)[7])


@pytest.mark.parametrize("name", materials())
def test_view_mode_statistic_stays_in_the_calibrated_band(name):
    got = _views_statistic(name)
    assert abs(got - CALIBRATED_VIEWS[name]) <= VIEW_BAND * CALIBRATED_VIEWS[name], (name, got)


@pytest.mark.parametrize("name", ["corduroy", "embossed_wallpaper", "glossy_leather"])
def test_the_view_band_catches_an_undone_drape_or_registration(name):
    flat = dataclasses.replace(MATS[name].tuning, drape=0.0, registration=0.0)
    got = _views_statistic(name, tuning=flat)
    assert abs(got - CALIBRATED_VIEWS[name]) > VIEW_BAND * CALIBRATED_VIEWS[name], (name, got)
