"""The measuring camera: footprint blur, area sampling, exposure, sensor noise, gamma, JPEG.

One :class:`Camera` serves every material (UBO2003 measured all six with one
setup), so its parameters are calibrated once, against all materials together.
Each image is processed on its own, with arrays of the same shape whatever
other images are rendered, so a direction subset is bit-identical to the same
images of a full render.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
from numpy.typing import NDArray

_F32 = np.float32

#: IJG (libjpeg) base quantisation tables, quality 50, in natural (row-major) order.
_Q_LUMA = np.array([
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55,
    14, 13, 16, 24, 40, 57, 69, 56, 14, 17, 22, 29, 51, 87, 80, 62,
    18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99], float).reshape(8, 8)
_Q_CHROMA = np.array([
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99,
    24, 26, 56, 99, 99, 99, 99, 99, 47, 66, 99, 99, 99, 99, 99, 99,
    99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
    99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99], float).reshape(8, 8)
_RGB_TO_YCC = np.array([[0.299, 0.587, 0.114],
                        [-0.168736, -0.331264, 0.5],
                        [0.5, -0.418688, -0.081312]])
_YCC_TO_RGB = np.linalg.inv(_RGB_TO_YCC)


@dataclass(frozen=True)
class Camera:
    """How the camera turns the surface's radiance into an 8-bit rectified image.

    Attributes
    ----------
    footprint
        Standard deviation (output texels) of the Gaussian that stands for one
        camera sample's footprint on the surface seen head-on: lens blur, the
        sensor pixel's area and the bilinear resampling of the rectification,
        their variances added. 0 turns it off.
    foreshortening
        Stretch the footprint by ``1 / cos(theta_v)`` along the view azimuth: an
        oblique camera sees the sample compressed by ``cos(theta_v)``, so each
        of its pixels covers that much more surface along that direction.
    area_samples
        Radiance samples per texel and axis, box-averaged into the texel (the
        texel integrates light over its area instead of sampling one point;
        1 = point sampling, which aliases sub-texel detail).
    read_noise, shot_noise
        Sensor noise in 8-bit levels of the gamma-encoded image: standard
        deviation ``read_noise + shot_noise * sqrt(value)``, independent per
        texel, colour and image.
    gain_jitter
        Relative standard deviation of the exposure from image to image (lamp
        flicker, shutter timing).
    jpeg_quality
        IJG quality (1-100) of the baseline JPEG the images are stored as
        (YCbCr with 2 x 2 chroma subsampling, 8 x 8 DCT quantisation); ``None``
        stores the camera's 8-bit values as they are.
    registration
        Standard deviation, in texels of a 256-texel tile (scaled with the
        size), of each view's random offset from view 0 left by the
        rectification (the images of one view share it; view 0 is the
        reference and is never moved). 0 = perfectly registered views.
    """

    footprint: float = 0.0
    foreshortening: bool = False
    area_samples: int = 1
    read_noise: float = 0.45
    shot_noise: float = 0.1
    gain_jitter: float = 0.01
    jpeg_quality: int | None = None
    registration: float = 0.0

    def __post_init__(self) -> None:
        if self.footprint < 0 or self.area_samples < 1 or self.registration < 0:
            raise ValueError(f"bad camera {self}")
        if self.jpeg_quality is not None and not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100 or None, got {self.jpeg_quality}")


def registration_offset(camera: Camera, n: int, view_index: int, rng: np.random.Generator
                        ) -> tuple[float, float]:
    """View ``view_index``'s offset ``(dx, dy)`` in output texels of an ``n``-texel image."""
    if camera.registration <= 0 or view_index == 0:
        return 0.0, 0.0
    dx, dy = rng.standard_normal(2) * camera.registration * n / 256
    return float(dx), float(dy)


def footprint_filter(camera: Camera, n_render: int, view: NDArray[np.float64],
                     offset: tuple[float, float] = (0.0, 0.0)
                     ) -> NDArray[np.float32] | NDArray[np.complex64] | None:
    """The footprint's transfer function on the ``rfft2`` grid of an ``n_render`` image.

    ``offset`` (output texels) moves the image content by that much (a phase
    ramp, so the transfer becomes complex). ``None`` when the camera neither
    blurs nor moves the image.
    """
    if camera.footprint <= 0 and offset == (0.0, 0.0):
        return None
    sigma = camera.footprint * camera.area_samples  # in render texels
    fx = np.fft.fftfreq(n_render)[:, None]
    fy = np.fft.rfftfreq(n_render)[None, :]
    if offset != (0.0, 0.0):
        ox, oy = (o * camera.area_samples for o in offset)
        ramp = np.exp(-2j * np.pi * (fx * ox + fy * oy)).astype(np.complex64)
        base = footprint_filter(camera, n_render, view)
        return ramp if base is None else (ramp * base).astype(np.complex64)
    quad = fx**2 + fy**2
    horizontal = float(np.hypot(view[0], view[1]))
    if camera.foreshortening and horizontal > 1e-9:
        ux, uy = view[0] / horizontal, view[1] / horizontal
        stretch = 1.0 / max(float(view[2]), 0.05) ** 2 - 1.0
        quad = quad + stretch * (fx * ux + fy * uy) ** 2
    return np.exp(-2.0 * np.pi**2 * sigma**2 * quad).astype(_F32)


def expose(radiance: NDArray[np.float32],
           transfer: NDArray[np.float32] | NDArray[np.complex64] | None,
           camera: Camera, exposure: float, rng: np.random.Generator) -> NDArray[np.uint8]:
    """One 8-bit image ``(n, n, 3)`` from linear radiance ``(N, N, 3)`` at the render grid.

    Blur by the footprint, box-average ``area_samples``-square blocks into texels,
    scale by the exposure (with this image's gain jitter), clip at saturation,
    gamma-encode, add sensor noise, quantise to 8 bits and (if set) JPEG-encode.
    """
    img = radiance
    if transfer is not None:
        spec = scipy.fft.rfft2(img, axes=(0, 1)) * transfer[:, :, None]
        img = scipy.fft.irfft2(spec, s=img.shape[:2], axes=(0, 1))
    s = camera.area_samples
    if s > 1:
        n = img.shape[0] // s
        img = img.reshape(n, s, n, s, 3).mean(axis=(1, 3), dtype=_F32)
    gain = _F32(exposure * (1.0 + camera.gain_jitter * rng.standard_normal()))
    enc = np.multiply(img, gain, out=np.empty(img.shape, dtype=_F32))
    np.clip(enc, 0, 1, out=enc)
    np.power(enc, _F32(1 / 2.2), out=enc)
    enc *= _F32(255)
    noise = rng.standard_normal(enc.shape, dtype=_F32)
    noise *= np.sqrt(enc) * _F32(camera.shot_noise) + _F32(camera.read_noise)
    enc += noise
    np.rint(enc, out=enc)
    out = np.clip(enc, 0, 255, out=enc).astype(np.uint8)
    if camera.jpeg_quality is not None:
        out = jpeg_roundtrip(out, camera.jpeg_quality)
    return out


# ----------------------------------------------------------------------------- JPEG

def quant_tables(quality: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Luma and chroma quantisation tables at IJG ``quality`` (libjpeg's scaling)."""
    scale = 5000.0 / quality if quality < 50 else 200.0 - 2.0 * quality
    luma, chroma = (np.clip(np.floor((t * scale + 50.0) / 100.0), 1, 255)
                    for t in (_Q_LUMA, _Q_CHROMA))
    return luma, chroma


def _blocks_roundtrip(plane: NDArray[np.float32], table: NDArray[np.float64]) -> NDArray[np.float32]:
    """Quantise a plane (sides multiples of 8) in the 8 x 8 DCT domain and transform back.

    The orthonormal 2-D DCT-II of every block at once (:func:`scipy.fft.dctn` over the
    two within-block axes), in float64: no BLAS is involved, so the rounding of the
    quantisation does not depend on the CPU's kernels.
    """
    h, w = plane.shape
    x = (plane.astype(np.float64) - 128.0).reshape(h // 8, 8, w // 8, 8)
    x = scipy.fft.dctn(x, type=2, axes=(1, 3), norm="ortho")
    q = table[None, :, None, :]  # [row frequency, column frequency] as the table
    x = np.rint(x / q) * q
    x = scipy.fft.idctn(x, type=2, axes=(1, 3), norm="ortho")
    return (x.reshape(h, w) + 128.0).astype(_F32)


def _upsample2(plane: NDArray[np.float32]) -> NDArray[np.float32]:
    """2x chroma upsampling with libjpeg's "fancy" triangle filter (3/4, 1/4), edges replicated."""
    out = plane
    for axis in (0, 1):
        x = np.moveaxis(out, axis, 0)
        near = _F32(0.75) * x
        up = np.empty((2 * x.shape[0],) + x.shape[1:], dtype=_F32)
        up[0::2] = near
        up[0::2][1:] += _F32(0.25) * x[:-1]
        up[0] += _F32(0.25) * x[0]
        up[1::2] = near
        up[1::2][:-1] += _F32(0.25) * x[1:]
        up[-1] += _F32(0.25) * x[-1]
        out = np.moveaxis(up, 0, axis)
    return out


def jpeg_roundtrip(image: NDArray[np.uint8], quality: int) -> NDArray[np.uint8]:
    """Encode ``image`` ``(H, W, 3)`` as baseline JPEG at ``quality`` and decode it again.

    A model of libjpeg's default path (JFIF YCbCr, 2 x 2 chroma subsampling by
    averaging, IJG tables scaled to ``quality``, triangle chroma upsampling),
    in floating point; it reproduces libjpeg's error to within a few tenths of
    a level (docs/REALISM.md). Sizes that are not whole 16 x 16 macroblocks are
    padded by edge replication and cropped back, as an encoder does.
    """
    h, w = image.shape[:2]
    ph, pw = -h % 16, -w % 16
    if ph or pw:
        image = np.pad(image, ((0, ph), (0, pw), (0, 0)), mode="edge")
    rgb = [image[:, :, k].astype(_F32) for k in range(3)]
    luma_q, chroma_q = quant_tables(quality)
    planes = []
    for k, row in enumerate(_RGB_TO_YCC.astype(_F32)):
        plane = row[0] * rgb[0] + row[1] * rgb[1] + row[2] * rgb[2]
        if k == 0:
            plane = np.clip(np.rint(plane), 0, 255)
            planes.append(np.clip(np.rint(_blocks_roundtrip(plane, luma_q)), 0, 255))
            continue
        plane = np.clip(np.rint(plane + _F32(128)), 0, 255)
        hh, ww = plane.shape
        sub = plane.reshape(hh // 2, 2, ww // 2, 2).mean(axis=(1, 3), dtype=_F32)
        sub = np.clip(np.rint(_blocks_roundtrip(sub, chroma_q)), 0, 255) - _F32(128)
        planes.append(_upsample2(sub))
    out = np.empty((h, w, 3), dtype=np.uint8)
    for k, row in enumerate(_YCC_TO_RGB.astype(_F32)):
        val = row[0] * planes[0][:h, :w] + row[1] * planes[1][:h, :w] + row[2] * planes[2][:h, :w]
        out[:, :, k] = np.clip(np.rint(val), 0, 255)
    return out


#: The camera the materials are rendered with (calibrated, see docs/REALISM.md).
CAMERA = Camera(footprint=0.55, foreshortening=True, jpeg_quality=90)

#: The generator's camera before the calibration (version 2): point samples, no blur, no JPEG.
UNCALIBRATED = Camera()
