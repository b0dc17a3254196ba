"""Writing decoded slices (ttcore.images): the one colour conversion the CLI and the app share."""

from __future__ import annotations

import numpy as np
import OpenImageIO as oiio
import pytest

from ttcore import images


def _read(path) -> np.ndarray:
    """The pixels as stored: uint8 for 8-bit files, float32 for EXR."""
    inp = oiio.ImageInput.open(str(path))
    try:
        return inp.read_image("uint8" if str(path).endswith(".png") else "float")
    finally:
        inp.close()


@pytest.fixture
def slice_srgb(rng) -> np.ndarray:
    img = rng.uniform(0, 255, size=(5, 7, 3)).astype(np.float32)
    img[0, 0] = [-3.0, 260.0, 127.5]   # out of range and a tie: clipped, rounded half to even
    return img


def test_png_of_srgb8_data_is_the_rounded_clipped_values(tmp_path, slice_srgb):
    images.write_image(tmp_path / "s.png", slice_srgb, "srgb8", 255.0)
    got = _read(tmp_path / "s.png")
    assert got.dtype == np.uint8 and got.shape == (5, 7, 3)
    np.testing.assert_array_equal(got, np.clip(np.rint(slice_srgb), 0, 255).astype(np.uint8))
    assert list(got[0, 0]) == [0, 255, 128]


def test_exr_of_srgb8_data_is_linear(tmp_path, slice_srgb):
    images.write_image(tmp_path / "s.exr", slice_srgb, "srgb8", 255.0)
    got = _read(tmp_path / "s.exr")
    want = images.srgb_decode(slice_srgb / 255.0)
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)   # half floats
    assert got.max() <= 1.0 and got.min() >= 0.0


def test_linear_data_is_srgb_encoded_in_png_and_kept_in_exr(tmp_path, rng):
    img = rng.uniform(0, 4.0, size=(4, 4, 3)).astype(np.float32)
    images.write_image(tmp_path / "l.png", img, "linear", 4.0)
    images.write_image(tmp_path / "l.exr", img, "linear", 4.0)
    png = _read(tmp_path / "l.png")
    np.testing.assert_array_equal(png, np.rint(255 * images.srgb_encode(img / 4.0)))
    np.testing.assert_allclose(_read(tmp_path / "l.exr"), img, rtol=1e-3)


def test_srgb_curves_are_inverse():
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(images.srgb_decode(images.srgb_encode(x)), x, atol=1e-12)


def test_unknown_suffix_is_refused_and_leaves_nothing(tmp_path, slice_srgb):
    with pytest.raises(ValueError, match="knows no writer for '.xyz'"):
        images.write_image(tmp_path / "s.xyz", slice_srgb, "srgb8", 255.0)
    assert list(tmp_path.iterdir()) == []


def test_the_cli_and_the_app_write_with_this_function():
    from ttbtf_app.cli import coding

    assert coding.write_image is images.write_image
    pytest.importorskip("qtpy")
    from ttbtf_app.gui import exports

    assert exports.write_image is images.write_image
