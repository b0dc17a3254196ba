"""Throwaway realistic synthetic BTF for the TT benchmark.

TEMPORARY: the lead will switch the benchmarks to ``ttcore.btf.synthetic`` once
the datasets issue lands on main; this module then goes away.

Follows the realism list of /work/shared/BTF.md: a periodic height field with
real relief, view parallax with occlusion (ray marching per view), ray-marched
self-shadowing per light, diffuse plus a GGX specular lobe, three independent
albedo colours, then gamma encoding, a little sensor noise and 8-bit
quantisation. Directions follow the UBO2003 81-sample layout.
"""

from __future__ import annotations

import numpy as np

RINGS = ((0.0, 1), (15.0, 6), (30.0, 12), (45.0, 18), (60.0, 20), (75.0, 24))


def bonn81() -> np.ndarray:
    """The 81 UBO2003 directions as unit vectors ``(81, 3)`` (theta ascending, then phi)."""
    vecs = []
    for theta, count in RINGS:
        t = np.radians(theta)
        for j in range(count):
            p = np.radians(360.0 * j / count)
            vecs.append((np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)))
    return np.asarray(vecs)


def _periodic_noise(rng: np.random.Generator, size: int, scale: float) -> np.ndarray:
    """Smooth periodic noise in [0, 1] (Gaussian-filtered white noise via FFT)."""
    f = np.fft.fftfreq(size)
    kx, ky = np.meshgrid(f, f, indexing="ij")
    filt = np.exp(-(kx ** 2 + ky ** 2) * (scale ** 2) * 2 * np.pi ** 2)
    field = np.real(np.fft.ifft2(np.fft.fft2(rng.standard_normal((size, size))) * filt))
    field -= field.min()
    return field / max(field.max(), 1e-12)


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Periodic bilinear lookup of ``img[..., X, Y]`` at float coordinates."""
    n = img.shape[-1]
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    x0 %= n
    y0 %= n
    x1, y1 = (x0 + 1) % n, (y0 + 1) % n
    return ((img[..., x0, y0] * (1 - fx) + img[..., x1, y0] * fx) * (1 - fy)
            + (img[..., x0, y1] * (1 - fx) + img[..., x1, y1] * fx) * fy)


def synthetic_btf(size: int = 64, seed: int = 7, relief: float = 4.0,
                  roughness: float = 0.2, noise: float = 1.0, steps: int = 32,
                  ambient: float = 0.03, exposure: float = 0.7) -> np.ndarray:
    """A realistic synthetic BTF as uint8 ``(X, Y, 3, 81, 81)`` (x, y, c, v, l).

    Parameters
    ----------
    size
        Texels along x and y.
    seed
        Random seed (deterministic output).
    relief
        Height-field amplitude in texels (parallax at 75 degrees is ~3.7x this).
    roughness
        GGX roughness of the specular lobe.
    noise
        Standard deviation of the sensor noise in 8-bit levels.
    steps
        Ray-marching steps for parallax and shadows.
    ambient
        Ambient term (fraction of the albedo) that lights shadowed texels.
    exposure
        Scale of the radiance before gamma encoding.
    """
    rng = np.random.default_rng(seed)
    # height field: a woven-looking base plus bumps, periodic
    g = np.arange(size) * 2 * np.pi / size
    gx, gy = np.meshgrid(g, g, indexing="ij")
    weave = 0.5 + 0.25 * (np.sin(4 * gx) * np.cos(4 * gy) + np.sin(2 * gx + 3 * gy))
    height = relief * (0.45 * weave / weave.max() + 0.35 * _periodic_noise(rng, size, 3.0)
                       + 0.2 * _periodic_noise(rng, size, 1.2))
    dhx = (np.roll(height, -1, 0) - np.roll(height, 1, 0)) / 2
    dhy = (np.roll(height, -1, 1) - np.roll(height, 1, 1)) / 2
    normal = np.stack([-dhx, -dhy, np.ones_like(height)])
    normal /= np.linalg.norm(normal, axis=0)
    # three independent albedo colours mixed by two noise fields, plus fine variation
    palette = np.array([[0.70, 0.25, 0.12], [0.15, 0.45, 0.65], [0.55, 0.60, 0.20]])
    m1 = _periodic_noise(rng, size, 6.0)
    m2 = _periodic_noise(rng, size, 2.5)
    w = np.stack([m1 * (1 - m2), (1 - m1) * (1 - m2), m2])
    albedo = np.einsum("kxy,kc->cxy", w / w.sum(0), palette)
    albedo *= 0.6 + 0.8 * np.stack([_periodic_noise(rng, size, 1.0) for _ in range(3)])
    spec_mask = 0.3 + 0.7 * _periodic_noise(rng, size, 4.0)

    dirs = bonn81()
    n_dir = dirs.shape[0]
    top = height.max() + 1e-3
    xs, ys = np.meshgrid(np.arange(size, dtype=float), np.arange(size, dtype=float),
                         indexing="ij")

    # shadows per light on the texel grid: march towards the light from the surface
    shadow = np.ones((n_dir, size, size))
    for li, d in enumerate(dirs):
        if d[2] > 0.999:
            continue
        horiz = d[:2] / d[2]  # texels moved per unit of height gained
        lit = np.ones((size, size))
        for t in np.linspace(0.25, top, steps):
            hx = xs + horiz[0] * t
            hy = ys + horiz[1] * t
            above = _bilinear(height, hx, hy) - (height + t)
            lit = np.minimum(lit, np.clip(1.0 - above * 2.0, 0.0, 1.0))
        shadow[li] = 0.05 + 0.95 * lit

    alpha2 = roughness ** 4
    out = np.empty((size, size, 3, n_dir, n_dir), dtype=np.uint8)
    for vi, d in enumerate(dirs):
        # parallax with occlusion: first intersection of the view ray with the height field
        horiz = d[:2] / max(d[2], 1e-6)
        px, py = xs.copy(), ys.copy()
        found = np.zeros((size, size), dtype=bool)
        for t in np.linspace(0.0, top, steps):
            h_ray = top - t
            qx = xs - horiz[0] * t
            qy = ys - horiz[1] * t
            hit = (~found) & (_bilinear(height, qx, qy) >= h_ray)
            px[hit], py[hit] = qx[hit], qy[hit]
            found |= hit
        px[~found] = (xs - horiz[0] * top)[~found]
        py[~found] = (ys - horiz[1] * top)[~found]
        nrm = _bilinear(normal, px, py)
        nrm /= np.linalg.norm(nrm, axis=0)
        alb = _bilinear(albedo, px, py)  # (3, X, Y)
        smask = _bilinear(spec_mask, px, py)
        sh = _bilinear(shadow, px, py)  # (L, X, Y)
        ndl = np.clip(np.einsum("lk,kxy->lxy", dirs, nrm), 0.0, None)
        ndv = max(float(np.clip(np.einsum("k,kxy->xy", d, nrm).mean(), 0.05, 1.0)), 0.05)
        half = dirs + d
        half /= np.linalg.norm(half, axis=1, keepdims=True)
        ndh = np.clip(np.einsum("lk,kxy->lxy", half, nrm), 0.0, 1.0)
        ggx = alpha2 / (np.pi * (ndh ** 2 * (alpha2 - 1) + 1) ** 2)
        fres = 0.04 + 0.96 * (1 - np.clip(half @ d, 0, 1)) ** 5
        spec = (ggx * fres[:, None, None] / (4 * ndv)) * smask * ndl * sh  # (L, X, Y)
        diff = ndl * sh
        radiance = (alb[:, None] * diff[None] + ambient * alb[:, None]
                    + 0.6 * spec[None]) * exposure  # (3, L, X, Y)
        img = np.clip(radiance, 0.0, None) ** (1 / 2.2) * 255.0
        img += rng.normal(0.0, noise, img.shape)
        out[:, :, :, vi, :] = np.clip(np.rint(img), 0, 255).astype(np.uint8).transpose(2, 3, 0, 1)
    return out
