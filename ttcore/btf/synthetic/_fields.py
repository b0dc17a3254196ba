"""Procedural fields on the periodic tile: band-limited noise, Voronoi cells, blurs, ramps.

Coordinates are in tile units (the texture is the unit square and repeats), so a
field sampled at ``n`` texels is the same continuous field at any ``n`` (up to
what that grid can hold).
"""

from __future__ import annotations

import zlib

import numpy as np
from numpy.typing import NDArray

_BASE_SPECTRUM = 256  # noise fields are band-limited to 128 cycles per tile at every size



def key(seed: int, name: str, purpose: int) -> list[int]:
    return [int(seed), zlib.crc32(name.encode()), int(purpose)]


def grid(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Texel-centre coordinates in tile units, indexed ``[x, y]``."""
    u = (np.arange(n) + 0.5) / n
    return np.meshgrid(u, u, indexing="ij")


def noise(n: int, rng_key: list[int], beta: float = 1.5, kmin: float = 1.0, kmax: float = 128.0,
           stretch: tuple[float, float] = (1.0, 1.0)) -> NDArray[np.float64]:
    """Periodic band-limited noise with a ``|k|^-beta`` amplitude spectrum, unit std.

    The random spectrum is drawn on a fixed 256 x 256 frequency grid, so the same
    key gives the same continuous field at any resolution (band-limited to what
    the grid can hold). ``stretch`` scales the frequency axes (anisotropic noise).
    """
    rng = np.random.default_rng(rng_key)
    k = _BASE_SPECTRUM
    coef = rng.standard_normal((k, k)) + 1j * rng.standard_normal((k, k))
    f = np.fft.fftfreq(k, 1.0 / k)
    fx, fy = np.meshgrid(f, f, indexing="ij")
    r = np.hypot(fx * stretch[0], fy * stretch[1])
    amp = np.where((r >= kmin) & (r <= kmax), np.maximum(r, 1e-9) ** -beta, 0.0)
    norm = np.sqrt((amp**2).sum())
    lo, hi = -(n // 2), (n - 1) // 2
    keep = (fx >= lo) & (fx <= hi) & (fy >= lo) & (fy <= hi) & (amp > 0)
    spec = np.zeros((n, n), dtype=np.complex128)
    kx, ky = fx[keep].astype(int), fy[keep].astype(int)
    # phase shift so samples sit at texel centres (j + 0.5) / n
    spec[kx % n, ky % n] = coef[keep] * amp[keep] * np.exp(1j * np.pi * (kx + ky) / n)
    return np.real(np.fft.ifft2(spec)) * (n * n) / norm


def blur(field: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Periodic Gaussian blur with ``sigma`` in tile units."""
    n = field.shape[0]
    f = np.fft.fftfreq(n, 1.0 / n)
    g = np.exp(-2 * np.pi**2 * sigma**2 * (f[:, None] ** 2 + f[None, :] ** 2))
    return np.real(np.fft.ifft2(np.fft.fft2(field) * g))


def smooth(e0: float, e1: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def voronoi(n: int, cells: int, rng_key: list[int], jitter: float = 0.8
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp],
                        NDArray[np.float64], NDArray[np.float64]]:
    """Periodic Voronoi cells of a jittered ``cells x cells`` grid of sites.

    Returns ``(f1, f2, cell_id, dx, dy)``: distances (tile units) to the nearest
    and second-nearest site, the nearest site's index and the offset to it.
    """
    rng = np.random.default_rng(rng_key)
    g = np.stack(np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij"), -1)
    sites = ((g.reshape(-1, 2) + 0.5 + jitter * (rng.random((cells * cells, 2)) - 0.5))
             / cells) % 1.0
    u = (np.arange(n) + 0.5) / n
    f1 = np.full((n, n), np.inf)
    f2 = np.full((n, n), np.inf)
    cid = np.zeros((n, n), dtype=np.intp)
    ox = np.zeros((n, n))
    oy = np.zeros((n, n))
    for i, (sx, sy) in enumerate(sites):
        dx = (u - sx + 0.5) % 1.0 - 0.5
        dy = (u - sy + 0.5) % 1.0 - 0.5
        d = np.sqrt(dx[:, None] ** 2 + dy[None, :] ** 2)
        closer = d < f1
        f2 = np.where(closer, f1, np.minimum(f2, d))
        f1 = np.where(closer, d, f1)
        cid[closer] = i
        ox = np.where(closer, dx[:, None], ox)
        oy = np.where(closer, dy[None, :], oy)
    return f1, f2, cid, ox, oy


def palette(weights: list[NDArray[np.float64]], colours: list[tuple[float, float, float]]
             ) -> NDArray[np.float64]:
    """Sum of ``weight * colour`` (linear RGB) -> ``(n, n, 3)``."""
    return sum((w[..., None] * np.asarray(c) for w, c in zip(weights, colours, strict=True)),
               np.zeros(()))


def full(n: int, value: float) -> NDArray[np.float64]:
    return np.full((n, n), value)


