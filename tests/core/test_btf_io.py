"""Readers and writers of BTF sources: UBO2003 zips/folders, image stacks, the cache."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

import ttcore
from ttcore.btf import (
    BTF,
    BTFFormatError,
    Directions,
    _stack,
    bonn81,
    load,
    read_imagestack,
    save_imagestack,
    save_ubo2003,
)

W, H = 8, 6  # image columns (x) and rows (y): unequal so a transposition shows
RED = (5, 7)  # the (view, light) cell whose image is pure red


def _expected() -> np.ndarray:
    """Fixture data (X, Y, C, V, L): R encodes the view, G the light, B the texel."""
    x, y, _, v, l = np.ogrid[0:W, 0:H, 0:1, 0:81, 0:81]  # noqa: E741
    data = np.empty((W, H, 3, 81, 81), np.uint8)
    data[:, :, 0] = np.broadcast_to((3 * v)[..., 0, :, :], (W, H, 81, 81))
    data[:, :, 1] = np.broadcast_to((3 * l)[..., 0, :, :], (W, H, 81, 81))
    data[:, :, 2] = np.broadcast_to((30 * x + y)[..., 0, :, :], (W, H, 81, 81))
    data[:, :, :, RED[0], RED[1]] = (255, 0, 0)
    return data


def _write(path: Path, img: np.ndarray) -> None:
    """Write an image (rows, cols, channels) with OpenImageIO, independently of ttcore."""
    out = oiio.ImageOutput.create(str(path))
    fmt = "float" if img.dtype == np.float32 else "uint8"
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], img.shape[2], fmt)
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(img))
    out.close()


def _name(v: int, l: int, number: int, ext: str = "png") -> str:  # noqa: E741
    d = bonn81()
    tv, pv, tl, pl = (int(a) for a in (d.theta[v], d.phi[v], d.theta[l], d.phi[l]))
    return f"tv{tv:03d}_pv{pv:03d}/{number:05d} tl{tl:03d} pl{pl:03d} tv{tv:03d} pv{pv:03d}.{ext}"


@pytest.fixture(scope="session")
def ubo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An unpacked UBO2003 material: 6561 PNGs of 8 x 6 texels, in a top folder."""
    root = tmp_path_factory.mktemp("ubo") / "MAT"
    data = _expected()
    for v in range(81):
        for l in range(81):  # noqa: E741
            # the prefix is 81 x light + view, as on the real files; extensions vary in case
            ext = "PNG" if (v + l) % 7 == 0 else "png"
            p = root / _name(v, l, 81 * l + v, ext)
            p.parent.mkdir(parents=True, exist_ok=True)
            _write(p, data[:, :, :, v, l].transpose(1, 0, 2))
    return root


@pytest.fixture(scope="session")
def ubo_zip(ubo_dir: Path) -> Path:
    z = ubo_dir.parent / "UBO_MAT.zip"
    with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(ubo_dir.rglob("*")):
            if p.is_file():
                zf.write(p, "MAT/" + p.relative_to(ubo_dir).as_posix())
        zf.writestr("MAT/readme.txt", "not an image: skipped")
        zf.writestr("__MACOSX/MAT/._junk.png", b"resource fork junk")
    return z


@pytest.fixture(autouse=True)
def cache_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "cache"
    monkeypatch.setenv("TTBTF_CACHE_DIR", str(d))
    return d


def _cached_files(cache_home: Path) -> list[Path]:
    d = cache_home / "btf"
    return sorted(d.iterdir()) if d.exists() else []


def _rewrite(src: Path, dst: Path, drop: tuple[str, ...] = (),
             add: dict[str, bytes] | None = None) -> Path:
    """Copy a zip without the members ending in ``drop`` and with ``add`` appended."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            if not (drop and info.filename.endswith(drop)):
                zout.writestr(info, zin.read(info))
        for name, blob in (add or {}).items():
            zout.writestr(name, blob)
    return dst


def _member(zpath: Path, v: int, l: int) -> str:  # noqa: E741
    suffix = _name(v, l, 0).split("/")[1][5:-4]  # " tlTTT plPPP tvTTT pvPPP"
    with zipfile.ZipFile(zpath) as zf:
        (name,) = [n for n in zf.namelist() if n.lower().endswith(suffix + ".png")
                   and n.startswith("MAT/" + _name(v, l, 0).split("/")[0])]
    return name


def test_folder_angles_land_at_their_indices_in_rgb_order(ubo_dir: Path) -> None:
    btf = load(ubo_dir, cache=False)
    assert btf.shape == (W, H, 3, 81, 81) and btf.data.dtype == np.uint8
    assert btf.views == bonn81() and btf.lights == bonn81()
    assert btf.encoding == "srgb8" and btf.name == "MAT"
    np.testing.assert_array_equal(btf.data, _expected())
    assert btf.data[:, :, :, RED[0], RED[1]].reshape(-1, 3).tolist() == [[255, 0, 0]] * (W * H)
    assert btf.image(*RED)[0, 0].tolist() == [255, 0, 0]


def test_zip_equals_folder_and_second_open_uses_the_cache(
        ubo_zip: Path, tmp_path: Path, cache_home: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    z = Path(shutil.copy(ubo_zip, tmp_path / "m.zip"))
    steps: list[float] = []
    btf = load(z, progress=lambda f, m: steps.append(f))
    np.testing.assert_array_equal(btf.data, _expected())
    assert steps[-1] == 1.0 and steps == sorted(steps)
    assert [p.suffix for p in _cached_files(cache_home)] == [".json", ".npy"]

    def no_decoding(*args: object, **kw: object) -> None:
        raise AssertionError("decoded although a cache entry exists")

    monkeypatch.setattr(_stack, "decode_grid", no_decoding)
    again = load(z)
    np.testing.assert_array_equal(again.data, _expected())
    assert not again.data.flags.writeable  # a read-only memory map of the cache
    assert again.provenance == btf.provenance and again.views == bonn81()
    # a crop is served from the cached full conversion
    np.testing.assert_array_equal(load(z, crop=(1, 1, 3, 2)).data, _expected()[1:4, 1:3])

    # a changed source (modification time, then size) is converted again
    st = z.stat()
    os.utime(z, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    with pytest.raises(AssertionError, match="decoded"):
        load(z)
    monkeypatch.undo()
    monkeypatch.setenv("TTBTF_CACHE_DIR", str(cache_home))
    with zipfile.ZipFile(z, "a") as zf:
        zf.writestr("MAT/notes.txt", "grown")
    assert len(_cached_files(cache_home)) == 2
    load(z)
    assert len(_cached_files(cache_home)) == 4  # a new entry for the new fingerprint


def test_crop_and_step_equal_the_slice_of_the_full_load(ubo_dir: Path,
                                                        cache_home: Path) -> None:
    full = _expected()
    part = load(ubo_dir, crop=(1, 2, 5, 3), step=(2, 1), cache=False)
    np.testing.assert_array_equal(part.data, full[1:6:2, 2:5])
    assert part.data.base is None and part.data.nbytes == 3 * 3 * 3 * 81 * 81  # no more
    centred = load(ubo_dir, crop=4)
    np.testing.assert_array_equal(centred.data, full[2:6, 1:5])
    (entry,) = [p for p in _cached_files(cache_home) if p.suffix == ".npy"]
    assert np.load(entry, mmap_mode="r").shape == (4, 4, 3, 81, 81)  # only the crop cached
    sliced = load(ubo_dir, crop=(slice(None, None, 3), slice(1, None)), step=2)
    np.testing.assert_array_equal(sliced.data, full[::6, 1::2])
    with pytest.raises(ValueError, match="does not fit"):
        load(ubo_dir, crop=(6, 0, 4, 4), cache=False)


@pytest.mark.parametrize("problem", ["garbage", "truncated-jpeg", "wrong-size", "first"])
def test_unreadable_images_are_reported_and_leave_no_cache(
        problem: str, ubo_zip: Path, tmp_path: Path, cache_home: Path) -> None:
    victim = _member(ubo_zip, *((0, 0) if problem == "first" else (0, 1)))
    if problem == "first":  # the image whose header sets the size for all
        problem = "garbage"
    if problem == "garbage":
        name, blob = victim[:-4] + ".jpg", b"\xff\xd8 this is not JPEG data" * 20
    else:
        tmp = tmp_path / ("x.jpg" if problem == "truncated-jpeg" else "x.png")
        rows = np.random.default_rng(0).integers(0, 255, (H if problem != "wrong-size" else 9,
                                                          W, 3), dtype=np.uint8)
        _write(tmp, rows)
        blob = tmp.read_bytes()
        if problem == "truncated-jpeg":
            blob = blob[: len(blob) // 2]
        name = victim[:-4] + tmp.suffix
    z = _rewrite(ubo_zip, tmp_path / "bad.zip", drop=(victim,), add={name: blob})
    with pytest.raises(BTFFormatError, match="cannot be used") as err:
        load(z)
    assert len(err.value.corrupt) == 1 and name in err.value.corrupt[0]
    assert _cached_files(cache_home) == []


def test_damaged_zip_member_is_reported(ubo_zip: Path, tmp_path: Path,
                                        cache_home: Path) -> None:
    z = tmp_path / "damaged.zip"
    shutil.copy(ubo_zip, z)
    victim = _member(ubo_zip, 40, 2)
    with zipfile.ZipFile(z) as zf:
        info = zf.getinfo(victim)
    blob = bytearray(z.read_bytes())
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    blob[start + 10: start + 30] = bytes(20)  # inside the deflated data
    z.write_bytes(bytes(blob))
    with pytest.raises(BTFFormatError, match="cannot be extracted") as err:
        load(z)
    assert victim in err.value.corrupt[0]
    assert _cached_files(cache_home) == []


def test_truncated_zip_is_not_readable(ubo_zip: Path, tmp_path: Path,
                                       cache_home: Path) -> None:
    blob = ubo_zip.read_bytes()
    z = tmp_path / "cut.zip"
    z.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(BTFFormatError, match="not a readable zip"):
        load(z)
    assert _cached_files(cache_home) == []


def test_incomplete_duplicated_and_unparseable_are_all_listed(
        ubo_zip: Path, tmp_path: Path, cache_home: Path) -> None:
    gone = _member(ubo_zip, 3, 20)
    dup = "MAT/" + _name(10, 11, 81 * 11 + 10)
    renumbered = "MAT/tv000_pv000/00005 tl000 pl000 tv000 pv000.png"  # should be 00000
    add = {dup: b"x", "MAT/tv000_pv000/hello.png": b"x", renumbered: b"x",
           "MAT/tv015_pv000/00001 tl017 pl000 tv015 pv000.png": b"x",  # 17 deg: no sample
           "MAT/tv030_pv000/00002 tl000 pl000 tv015 pv000.jpg": b"x"}  # folder disagrees
    z = _rewrite(ubo_zip, tmp_path / "inc.zip", drop=(gone,), add=add)
    with pytest.raises(BTFFormatError) as err:
        load(z)
    e = err.value
    d = bonn81()
    assert d.theta[3] == 15 and d.phi[3] == 120 and d.theta[20] == 45 and d.phi[20] == 20
    assert e.missing == ["tv015_pv120/01623 tl045 pl020 tv015 pv120.*"]  # 81 x 20 + 3
    assert len(e.duplicated) == 1 and dup in e.duplicated[0]
    assert len(e.unparseable) == 4
    assert [u for u in e.unparseable if u.startswith(renumbered)] == [
        f"{renumbered} (its number should be 00000: 81 x light index + view index)"]
    assert "tv015_pv120/01623 tl045 pl020" in str(e) and "hello.png" in str(e)
    assert "1 missing" in str(e) and "1 duplicated" in str(e)
    assert _cached_files(cache_home) == []


@pytest.mark.parametrize("evil", ["../evil.jpg", "/abs/evil.jpg", "MAT/../../evil.png",
                                  "C:/evil.png"])
def test_hostile_names_refuse_the_archive(evil: str, ubo_zip: Path, tmp_path: Path,
                                          cache_home: Path) -> None:
    z = _rewrite(ubo_zip, tmp_path / "evil.zip", add={evil: b"x"})
    with pytest.raises(BTFFormatError, match="escape") as err:
        load(z)
    assert err.value.refused == [f"{evil} (a name that escapes the archive)"]
    assert _cached_files(cache_home) == []
    assert not (tmp_path / "evil.jpg").exists() and not (tmp_path.parent / "evil.jpg").exists()


def test_folder_link_leading_outside_is_refused(ubo_dir: Path, tmp_path: Path) -> None:
    folder = tmp_path / "linked"
    shutil.copytree(ubo_dir, folder)
    (tmp_path / "secret.png").write_bytes(b"x")
    (folder / "tv000_pv000" / "00000 tl000 pl000 tv000 pv999.png").symlink_to(
        tmp_path / "secret.png")
    with pytest.raises(BTFFormatError, match="escape"):
        load(folder, cache=False)


def test_not_a_material(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(BTFFormatError, match="no UBO2003 images"):
        load(tmp_path / "empty")
    (tmp_path / "x.bin").write_bytes(b"\0" * 10)
    with pytest.raises(BTFFormatError, match="unsupported"):
        load(tmp_path / "x.bin")
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "nothing.zip")
    (tmp_path / "c.ttbtf").write_bytes(b"\0")
    with pytest.raises(BTFFormatError, match="ttbtf"):
        load(tmp_path / "c.ttbtf")


def test_cancelled_load_leaves_nothing(ubo_zip: Path, tmp_path: Path, cache_home: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    calls = []

    def stop_midway(fraction: float, message: str) -> bool:
        calls.append(fraction)
        return fraction < 0.3

    with pytest.raises(ttcore.Cancelled):
        load(ubo_zip, progress=stop_midway)
    assert 0 < calls[-1] < 1
    assert _cached_files(cache_home) == [] and list(scratch.iterdir()) == []


def _small_stack(folder: Path) -> np.ndarray:
    """A 3-view x 2-light uint8 image stack with a CSV manifest; returns its data."""
    views, lights = _stack_dirs()
    data = np.random.default_rng(6).integers(0, 256, (W, H, 3, 3, 2), dtype=np.uint8)
    folder.mkdir()
    rows = ["file,view_theta,view_phi,light_theta,light_phi"]
    for v in range(3):
        for l in range(2):  # noqa: E741
            _write(folder / f"{v}{l}.png", data[:, :, :, v, l].transpose(1, 0, 2))
            rows.append(f"{v}{l}.png,{views.theta[v]},{views.phi[v]},{lights.theta[l]},"
                        f"{lights.phi[l]}")
    (folder / "manifest.csv").write_text("\n".join(rows))
    return data


def test_corrupt_or_foreign_cache_is_rebuilt(tmp_path: Path, cache_home: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    data = _small_stack(tmp_path / "stack")
    np.testing.assert_array_equal(load(tmp_path / "stack").data, data)
    npy, side = ([p for p in _cached_files(cache_home) if p.suffix == s][0]
                 for s in (".npy", ".json"))
    decoded = []
    real = _stack.decode_grid
    monkeypatch.setattr(_stack, "decode_grid", lambda *a, **k: decoded.append(1) or real(*a, **k))
    load(tmp_path / "stack")
    assert decoded == []  # the cache is used for image stacks too
    npy.write_bytes(b"garbage")
    np.testing.assert_array_equal(load(tmp_path / "stack").data, data)
    side.write_text('{"format": "something else"}')
    np.testing.assert_array_equal(load(tmp_path / "stack").data, data)
    np.save(npy, np.zeros((1, 2, 3), np.uint8))  # an array of the wrong shape
    np.testing.assert_array_equal(load(tmp_path / "stack").data, data)
    assert decoded == [1, 1, 1] and len(_cached_files(cache_home)) == 2


def test_unwritable_cache_falls_back_to_memory(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    data = _small_stack(tmp_path / "stack")
    blocker = tmp_path / "file-not-folder"
    blocker.write_text("x")
    monkeypatch.setenv("TTBTF_CACHE_DIR", str(blocker))
    btf = load(tmp_path / "stack")
    np.testing.assert_array_equal(btf.data, data)
    assert btf.data.flags.writeable


def test_png_zip_writer_round_trips_exactly(tmp_path: Path) -> None:
    data = np.random.default_rng(1).integers(0, 256, (5, 4, 3, 81, 81), dtype=np.uint8)
    btf = BTF(data, bonn81(), bonn81(), name="noise")
    out = save_ubo2003(btf, tmp_path / "noise.zip", format="png")
    with zipfile.ZipFile(out) as zf:
        names = zf.namelist()
    assert len(names) == 6561 and "noise/tv030_pv030/00008 tl000 pl000 tv030 pv030.png" in names
    np.testing.assert_array_equal(load(out, cache=False).data, data)
    assert [p.name for p in tmp_path.iterdir()] == ["noise.zip"]  # no temporary left


def test_jpeg_folder_writer_is_close(tmp_path: Path) -> None:
    x = np.linspace(0, 1, 8)
    data = np.empty((8, 8, 3, 81, 81), np.float32)
    data[...] = (60 + 120 * x[:, None, None, None, None] * np.linspace(0.5, 1, 81)
                 + 40 * x[None, :, None, None, None])
    btf = BTF(data, bonn81(), bonn81(), name="ramp")  # srgb8 values as floats
    out = save_ubo2003(btf, tmp_path / "ramp", quality=95)
    assert (out / "tv075_pv345" / "06560 tl075 pl345 tv075 pv345.jpg").is_file()
    back = load(out, cache=False)
    assert np.abs(back.data.astype(np.float32) - data).mean() < 1.5
    assert [p.name for p in tmp_path.iterdir()] == ["ramp"]


def test_writer_refuses_what_the_layout_cannot_hold(tmp_path: Path) -> None:
    d = np.zeros((2, 2, 3, 81, 81), np.uint8)
    sub = bonn81().subset(range(9))
    with pytest.raises(ValueError, match="81 Bonn"):
        save_ubo2003(BTF(d[..., :9, :], sub, bonn81()), tmp_path / "a.zip")
    with pytest.raises(ValueError, match="linear"):
        save_ubo2003(BTF(d.astype(np.float32), bonn81(), bonn81(), encoding="linear"),
                     tmp_path / "a.zip")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(ttcore.OutputError, match="not an empty folder"):
        save_ubo2003(BTF(d, bonn81(), bonn81()), tmp_path / "full")


def test_cancelled_write_leaves_nothing(tmp_path: Path) -> None:
    btf = BTF(np.zeros((2, 2, 3, 81, 81), np.uint8), bonn81(), bonn81())
    with pytest.raises(ttcore.Cancelled):
        save_ubo2003(btf, tmp_path / "x.zip", progress=lambda f, m: f < 0.05)
    assert list(tmp_path.iterdir()) == []


def _stack_dirs() -> tuple[Directions, Directions]:
    return Directions([0, 20, 40], [0, 90, 200]), Directions([10, 70], [45, 300])


@pytest.mark.parametrize("ext", ["exr", "hdr"])
def test_image_stack_linear_with_csv_manifest(ext: str, tmp_path: Path) -> None:
    tmp_path = tmp_path / "stack"  # beside, not around, the cache folder
    tmp_path.mkdir()
    views, lights = _stack_dirs()
    rng = np.random.default_rng(2)
    data = (rng.random((W, H, 3, 3, 2)) * 40).astype(np.float32)  # HDR: above 1
    rows = ["# a comment", "File,light_theta,light_phi,view_theta,view_phi,extra"]
    cells = [(v, l) for v in range(3) for l in range(2)][::-1]  # noqa: E741
    for v, l in cells:  # noqa: E741
        name = f"sub/v{v}l{l}.{ext}"
        (tmp_path / "sub").mkdir(exist_ok=True)
        _write(tmp_path / name, data[:, :, :, v, l].transpose(1, 0, 2))
        rows.append(f"{name},{lights.theta[l]},{lights.phi[l]},{views.theta[v]},"
                    f"{views.phi[v]},ignored")
    (tmp_path / "manifest.csv").write_text("\n".join(rows) + "\n")
    btf = load(tmp_path)
    assert btf.encoding == "linear" and btf.data.dtype == np.float32
    assert btf.views == views and btf.lights == lights  # sorted by theta, then phi
    # Radiance HDR (RGBE) keeps 8 bits per channel under the pixel's shared exponent
    err = np.abs(btf.data - data) / data.max(axis=2, keepdims=True)
    assert err.max() <= (0 if ext == "exr" else 1 / 128)
    np.testing.assert_array_equal(load(tmp_path / "manifest.csv", crop=(1, 1, 2, 3)).data,
                                  btf.data[1:3, 1:4])


def test_image_stack_json_tables_and_writer_round_trip(tmp_path: Path) -> None:
    views, lights = Directions([40, 0], [0, 0]), Directions([75, 15, 45], [10, 20, 30])
    data = np.random.default_rng(4).integers(0, 256, (3, 5, 1, 2, 3), dtype=np.uint8)
    btf = BTF(data, views, lights, name="grey")
    save_imagestack(btf, tmp_path / "s", manifest="json")
    back = read_imagestack(tmp_path / "s", cache=False)
    assert back.views == views and back.lights == lights and back.name == "grey"
    np.testing.assert_array_equal(back.data, data)
    lin = BTF(np.random.default_rng(5).random((4, 4, 3, 2, 3), np.float32) * 9, views, lights,
              encoding="linear")
    save_imagestack(lin, tmp_path / "lin")
    again = load(tmp_path / "lin", cache=False)
    assert again.encoding == "linear"
    # the CSV manifest orders directions by theta: permute before comparing
    vo, lo = np.lexsort((views.phi, views.theta)), np.lexsort((lights.phi, lights.theta))
    np.testing.assert_array_equal(again.data, lin.data[:, :, :, vo][..., lo])


def test_image_stack_errors(tmp_path: Path) -> None:
    views, lights = _stack_dirs()
    _write(tmp_path / "a.png", np.zeros((H, W, 3), np.uint8))
    header = "file,view_theta,view_phi,light_theta,light_phi\n"
    rows = [f"a.png,{views.theta[v]},{views.phi[v]},{lights.theta[l]},{lights.phi[l]}"
            for v in range(3) for l in range(2)]  # noqa: E741
    m = tmp_path / "manifest.csv"
    m.write_text(header + "\n".join(rows[:-1] + [rows[0], "b.png,x,0,0,0"]) + "\n")
    with pytest.raises(BTFFormatError) as err:
        load(tmp_path, cache=False)
    e = err.value
    assert e.missing == ["view 2 (40, 200) x light 1 (70, 300)"]
    assert len(e.duplicated) == 1 and len(e.unparseable) == 1 and "row 8" in e.unparseable[0]
    m.write_text(header + "../a.png,0,0,0,0\n")
    with pytest.raises(BTFFormatError, match="escape"):
        load(tmp_path, cache=False)
    m.write_text(header + "gone.png,0,0,0,0\n")
    with pytest.raises(BTFFormatError, match="file not found"):
        load(tmp_path, cache=False)
    m.write_text("file,view_theta\n")
    with pytest.raises(BTFFormatError, match="lacks columns"):
        load(tmp_path, cache=False)
    m.unlink()
    (tmp_path / "manifest.json").write_text('{"images": [{"file": "a.png", "view": 3, '
                                            '"light": [0, 0]}]}')
    with pytest.raises(BTFFormatError, match="needs a table"):
        load(tmp_path, cache=False)


# ---- the borders of the readers (issue 15) ------------------------------------------------


def test_the_unnumbered_naming_reads_and_round_trips(tmp_path: Path) -> None:
    """``tlTTT plPPP tvTTT pvPPP.jpg`` (btf-extractor's naming), any case of .jpg."""
    data = np.random.default_rng(2).integers(0, 256, (3, 2, 3, 81, 81), dtype=np.uint8)
    data[:] = data[:1, :1]                      # flat images: JPEG keeps them within 1-2
    out = save_ubo2003(BTF(data, bonn81(), bonn81(), name="m"), tmp_path / "plain",
                       numbered=False)
    first = out / "tv030_pv030" / "tl000 pl000 tv030 pv030.jpg"
    assert first.is_file() and len(list(out.rglob("*.jpg"))) == 6561
    first.rename(first.with_suffix(".JPG"))
    got = load(out, cache=False).data
    assert np.abs(got.astype(int) - data).max() <= 3


def _bomb(ubo_zip: Path, dst: Path, size: int = 8 << 20) -> Path:
    """``ubo_zip`` with image (0, 0) replaced by ``size`` bytes of zeros (deflated ~1000:1)."""
    victim = _member(ubo_zip, 0, 0)
    z = _rewrite(ubo_zip, dst, drop=(victim,))
    with zipfile.ZipFile(z, "a", zipfile.ZIP_DEFLATED) as zf, zf.open(victim, "w") as fh:
        zero = bytes(1 << 20)
        for _ in range(size >> 20):
            fh.write(zero)
    return z


def test_a_decompression_bomb_is_refused_before_decompressing(
        ubo_zip: Path, tmp_path: Path, cache_home: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    z = _bomb(ubo_zip, tmp_path / "bomb.zip")
    assert z.stat().st_size < 4 << 20
    opened: list[str] = []
    real_open = zipfile.ZipFile.open
    monkeypatch.setattr(zipfile.ZipFile, "open",
                        lambda self, name, *a, **k: opened.append(str(name)) or
                        real_open(self, name, *a, **k))
    with pytest.raises(BTFFormatError, match="decompression budget") as err:
        load(z)
    assert "expand" in str(err.value) and opened == []       # nothing was decompressed
    assert _cached_files(cache_home) == []


def test_zip_directory_entries_that_escape_are_refused(ubo_zip: Path, tmp_path: Path) -> None:
    z = _rewrite(ubo_zip, tmp_path / "dirs.zip")
    with zipfile.ZipFile(z, "a") as zf:
        zf.writestr(zipfile.ZipInfo("../"), b"")
    with pytest.raises(BTFFormatError, match="escape"):
        load(z, cache=False)


_LOAD = """
import sys
from ttcore.btf import load
try:
    load(sys.argv[1], cache=False)
except Exception as exc:
    print(type(exc).__name__, exc)
"""


def _load_in_subprocess(path: Path) -> str:
    """``load(path)`` in a child with a time limit (a FIFO must not hang the reader)."""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    r = subprocess.run([sys.executable, "-c", _LOAD, str(path)], capture_output=True,
                       text=True, timeout=120, env=env)
    return r.stdout + r.stderr


@pytest.mark.parametrize("kind", ["fifo", "loop"])
def test_a_fifo_or_link_loop_in_a_ubo_folder_is_refused(kind: str, tmp_path: Path) -> None:
    folder = tmp_path / "mat" / "tv000_pv000"
    folder.mkdir(parents=True)
    _write(folder / "00000 tl000 pl000 tv000 pv000.png", np.zeros((H, W, 3), np.uint8))
    victim = folder / "00081 tl015 pl000 tv000 pv000.png"
    if kind == "fifo":
        os.mkfifo(victim)
    else:
        victim.symlink_to(victim.name)
    out = _load_in_subprocess(folder.parent)
    assert out.startswith("BTFFormatError") and "unsafe to read" in out, out
    assert ("FIFO" if kind == "fifo" else "cannot be resolved") in out


def _stack_with(tmp_path: Path, manifest: str = "manifest.csv") -> Path:
    folder = tmp_path / "stack"
    _small_stack(folder)
    if manifest != "manifest.csv":
        (folder / "manifest.csv").rename(folder / manifest)
    return folder


def test_fifos_in_an_image_stack_are_refused_without_hanging(tmp_path: Path) -> None:
    folder = _stack_with(tmp_path)
    (folder / "01.png").unlink()
    os.mkfifo(folder / "01.png")
    out = _load_in_subprocess(folder)
    assert out.startswith("BTFFormatError") and "01.png (a FIFO" in out, out
    (folder / "01.png").unlink()
    _write(folder / "01.png", np.zeros((H, W, 3), np.uint8))
    text = (folder / "manifest.csv").read_text()
    (folder / "manifest.csv").unlink()
    os.mkfifo(folder / "manifest.csv")
    out = _load_in_subprocess(folder)
    assert out.startswith("BTFFormatError") and "manifest is a FIFO" in out, out
    (folder / "manifest.csv").unlink()
    (folder / "manifest.csv").write_text(text)
    (folder / "10.png").unlink()
    (folder / "10.png").symlink_to("10.png")           # a link loop named by the manifest
    with pytest.raises(BTFFormatError, match="cannot be resolved"):
        load(folder, cache=False)


def test_a_manifest_linked_outside_is_not_followed_or_echoed(tmp_path: Path) -> None:
    folder = _stack_with(tmp_path)
    secret = tmp_path / "secret.csv"
    secret.write_text("file,view_theta,view_phi,light_theta,light_phi\nTOPSECRET,x,y,z,w\n")
    (folder / "manifest.csv").unlink()
    (folder / "manifest.csv").symlink_to(secret)
    with pytest.raises(BTFFormatError, match="outside the folder") as err:
        load(folder, cache=False)
    assert "TOPSECRET" not in str(err.value)


@pytest.mark.parametrize("row,match", [
    ("00.png,nan,0,0,0", "row 2"), ("00.png,0,inf,0,0", "row 2"),
    ("00.png,30,nan,10,45", "row 2"), ("00.png,0," + "9" * (200 << 10) + ",0,0", "malformed")])
def test_bad_csv_angles_and_fields_give_the_format_error(row: str, match: str,
                                                         tmp_path: Path) -> None:
    folder = _stack_with(tmp_path)
    m = folder / "manifest.csv"
    m.write_text(m.read_text().splitlines()[0] + "\n" + row + "\n")
    with pytest.raises(BTFFormatError, match=match) as err:
        load(folder, cache=False)
    assert len(str(err.value)) < 2000                  # a huge field is not echoed


@pytest.mark.parametrize("doc,match", [
    ('{"images": [{"file": "00.png", "view": [NaN, 0], "light": [0, 0]}]}', "not valid JSON"),
    ('{"images": [{"file": "00.png", "view": [30, 1e999], "light": [0, 0]}]}', "images\\[0\\]"),
    ('{"views": {"theta": [NaN], "phi": [0]}, "images": []}', "not valid JSON"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply")])
def test_bad_json_manifests_give_the_format_error(doc: str, match: str, tmp_path: Path) -> None:
    folder = _stack_with(tmp_path, "manifest.json")
    (folder / "manifest.json").write_text(doc)
    with pytest.raises(BTFFormatError, match=match):
        load(folder, cache=False)


def test_huge_manifests_are_refused_up_front(tmp_path: Path) -> None:
    folder = _stack_with(tmp_path, "manifest.json")
    theta = np.repeat(np.linspace(1, 89, 40), 50).tolist()
    phi = np.tile(np.linspace(0, 350, 50), 40).tolist()       # 2000 distinct directions
    tables = {"theta": theta, "phi": phi}
    (folder / "manifest.json").write_text(json.dumps(
        {"views": tables, "lights": tables,
         "images": [{"file": "00.png", "view": 0, "light": 0}]}))
    with pytest.raises(BTFFormatError, match=r"4,000,000 \(view, light\) pairs"):
        load(folder, cache=False)
    csv_rows = "".join(f"00.png,{t},{p},{t},{p}\n" for t, p in zip(theta, phi, strict=True))
    (folder / "manifest.json").unlink()
    (folder / "manifest.csv").write_text("file,view_theta,view_phi,light_theta,light_phi\n"
                                         + csv_rows)
    with pytest.raises(BTFFormatError, match="2,000 views x 2,000 lights"):
        load(folder, cache=False)
    (folder / "manifest.csv").write_text("#" * (17 << 20))
    with pytest.raises(BTFFormatError, match="larger than"):
        load(folder, cache=False)


def test_the_cache_lives_in_the_platform_folder_as_documented(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ttcore.btf import cache

    monkeypatch.delenv("TTBTF_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if sys.platform.startswith("linux"):
        assert cache.cache_dir() == tmp_path / "xdg" / "ttbtf"
    import platformdirs

    assert cache.cache_dir() == Path(platformdirs.user_cache_dir("ttbtf", appauthor=False))
    monkeypatch.setenv("TTBTF_CACHE_DIR", str(tmp_path / "mine"))
    data = _small_stack(tmp_path / "stack")
    np.testing.assert_array_equal(load(tmp_path / "stack").data, data)
    assert {p.suffix for p in (tmp_path / "mine" / "btf").iterdir()} == {".npy", ".json"}
    doc = (Path(__file__).resolve().parents[2] / "docs" / "DATASETS.md").read_text()
    assert "$TTBTF_CACHE_DIR/btf/<key>.npy" in doc and "platformdirs" in doc


_KILLED_BUILD = """
import sys, time
from pathlib import Path
from ttcore.btf.cache import ArrayBuilder, cache_dir
b = ArrayBuilder("k" * 40, (1000,), "uint8")
print(*[p.name for p in (cache_dir() / "btf").iterdir()], flush=True)
time.sleep(120)
"""


def test_a_killed_cache_write_is_cleaned_up_by_the_next_one(tmp_path: Path,
                                                           cache_home: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    child = subprocess.Popen([sys.executable, "-c", _KILLED_BUILD], stdout=subprocess.PIPE,
                             text=True, env=env)
    assert child.stdout is not None
    left = child.stdout.readline().split()
    child.kill()
    child.wait(timeout=60)
    assert len(left) == 1 and left[0].startswith(".kkkk") and left[0].endswith(".tmp.npy")
    assert (cache_home / "btf" / left[0]).exists()
    data = _small_stack(tmp_path / "stack")
    np.testing.assert_array_equal(load(tmp_path / "stack").data, data)
    assert not (cache_home / "btf" / left[0]).exists()
    assert {p.suffix for p in _cached_files(cache_home)} == {".npy", ".json"}


def test_a_store_and_its_layout_agree_on_sizes_and_tiles(tmp_path):
    pytest.importorskip("zarr")
    from ttcore.btf import zarrstore

    btf = ttcore.btf.default(size=10)
    zarrstore.save_zarr(btf, tmp_path / "m.zarr", tile=4)
    store = zarrstore.open_store(tmp_path / "m.zarr")
    planned = zarrstore.Layout.of(btf, tile=4)    # the layout before the store is written
    assert (store.shape, store.dtype, store.tile_shape) == (planned.shape, planned.dtype,
                                                            planned.tile_shape)
    for geometry in (store, planned):
        assert geometry.nbytes == btf.data.nbytes
        assert geometry.tile_bytes == 4 * 4 * 3 * 81 * 81 * btf.data.itemsize
        tiles = geometry.tiles()
        assert len(tiles) == 9 and sum(t.texels for t in tiles) == 100
        assert (tiles[0].key, tiles[-1].key) == ((slice(0, 4), slice(0, 4)),
                                                 (slice(8, 10), slice(8, 10)))
