"""Throwaway synthetic BTF for the Tucker benchmark until ``ttcore.btf.synthetic`` lands on main.

Follows BTF.md's realism list: a periodic height field with real relief,
parallax with occlusion per view (relief mapping by ray marching), ray-marched
shadows per light, Lambertian diffuse plus a GGX specular lobe with Schlick
Fresnel, four independent albedo colours, gamma 2.2, a little sensor noise and
8-bit quantisation. Directions are the Bonn 81-direction set.

Returns ``(X, Y, 3, 81, 81)`` uint8 in the paper's (x, y, c, v, l) order.
"""

from __future__ import annotations

import numpy as np

from ttcore.btf import bonn81


def _smooth_noise(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """Periodic band-limited noise in [0, 1] (random spectrum with a Gaussian falloff)."""
    k = np.fft.fftfreq(n) * n
    kk = np.hypot(k[:, None], k[None, :])
    spec = (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))) * np.exp(
        -((kk / scale) ** 2))
    f = np.fft.ifft2(spec).real
    return (f - f.min()) / (f.max() - f.min())


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Periodic bilinear lookup of ``img[..., y, x]`` at float coordinates."""
    n = img.shape[-1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    x0, y0 = x0 % n, y0 % n
    x1, y1 = (x0 + 1) % n, (y0 + 1) % n
    return (img[..., y0, x0] * (1 - fx) * (1 - fy) + img[..., y0, x1] * fx * (1 - fy)
            + img[..., y1, x0] * (1 - fx) * fy + img[..., y1, x1] * fx * fy)


def synthetic_btf(size: int = 64, seed: int = 7, relief: float = 3.0) -> np.ndarray:
    """A ``(size, size, 3, 81, 81)`` uint8 BTF with relief, shadows, specularity and colour."""
    rng = np.random.default_rng(seed)
    dirs = bonn81()
    vec = np.asarray(dirs.vectors, dtype=np.float64)  # (81, 3), z up
    h = relief * (0.7 * _smooth_noise(rng, size, 6.0) + 0.3 * _smooth_noise(rng, size, 14.0))
    gy, gx = np.gradient(h)
    nrm = np.stack([-gx, -gy, np.ones_like(h)], -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)

    palette = np.array([[0.75, 0.22, 0.12], [0.15, 0.45, 0.70], [0.85, 0.78, 0.30],
                        [0.20, 0.55, 0.25]])
    m = np.stack([_smooth_noise(rng, size, 5.0) for _ in range(4)], -1) ** 3
    albedo = (m / m.sum(-1, keepdims=True)) @ palette  # (Y, X, 3)
    rough = 0.15 + 0.35 * _smooth_noise(rng, size, 4.0)  # spatially varying roughness

    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    steps = np.linspace(0.0, 12.0, 25)[1:]
    # shadows per light: march towards the light over the periodic height field
    shadow = np.ones((81, size, size))
    for li, d in enumerate(vec):
        tan = np.hypot(d[0], d[1]) / max(d[2], 1e-6)
        if tan < 1e-6:
            continue
        ux, uy = d[0] / np.hypot(d[0], d[1]), d[1] / np.hypot(d[0], d[1])
        lit = np.ones((size, size))
        for t in steps:
            hh = _bilinear(h, xx + t * ux, yy + t * uy)
            lit *= np.clip(1.0 - (hh - (h + t * tan)) * 2.0, 0.0, 1.0)
        shadow[li] = lit
    out = np.empty((size, size, 3, 81, 81), dtype=np.uint8)
    ldir = vec  # (L, 3)
    for vi, vd in enumerate(vec):
        # relief mapping: the ray through texel (x, y) hits the surface at (sx, sy)
        tan = np.hypot(vd[0], vd[1]) / max(vd[2], 1e-6)
        sx, sy = xx.copy(), yy.copy()
        if tan > 1e-6:
            ux, uy = vd[0] / np.hypot(vd[0], vd[1]), vd[1] / np.hypot(vd[0], vd[1])
            top = relief
            hit = np.zeros((size, size), dtype=bool)
            for t in np.linspace(0.0, top * tan, 32):
                ray_h = top - t / tan
                px, py = xx + t * ux, yy + t * uy
                now = (~hit) & (_bilinear(h, px, py) >= ray_h)
                sx[now], sy[now] = px[now], py[now]
                hit |= now
            sx[~hit], sy[~hit] = xx[~hit] + top * tan * ux, yy[~hit] + top * tan * uy
        ix, iy = np.rint(sx).astype(int) % size, np.rint(sy).astype(int) % size
        n = nrm[iy, ix]  # (Y, X, 3)
        a = albedo[iy, ix]
        rgh = rough[iy, ix]
        sh = shadow[:, iy, ix]  # (L, Y, X)
        ndl = np.clip(np.einsum("yxk,lk->lyx", n, ldir), 0.0, None)
        half = ldir + vd
        half /= np.linalg.norm(half, axis=-1, keepdims=True)
        ndh = np.clip(np.einsum("yxk,lk->lyx", n, half), 0.0, 1.0)
        a2 = rgh[None] ** 2
        ggx = a2 / (np.pi * (ndh ** 2 * (a2 - 1.0) + 1.0) ** 2)
        vdh = np.clip(half @ vd, 0.0, 1.0)
        fres = 0.04 + 0.96 * (1.0 - vdh) ** 5
        ndv = max(vd[2], 0.2)
        spec = ggx * fres[:, None, None] * ndl / (4.0 * ndv)
        lin = sh[..., None] * (a[None] * ndl[..., None] / np.pi + 0.6 * spec[..., None])
        lin += 0.02 * a[None]  # ambient
        val = 255.0 * np.clip(2.2 * lin, 0.0, 1.0) ** (1 / 2.2)
        val += rng.normal(0.0, 1.0, val.shape)
        # (L, Y, X, 3) -> (X, Y, 3, L)
        out[:, :, :, vi, :] = np.clip(np.rint(val), 0, 255).astype(np.uint8).transpose(2, 1, 3, 0)
    return out
