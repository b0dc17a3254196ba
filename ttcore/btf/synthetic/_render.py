"""A height-field material seen by a gonioreflectometer whose images are rectified.

* **Parallax and occlusion per view.** Images are rectified to the base plane
  of the sample (as UBO2003 rectifies to its sample holder), so the texel
  ``(x, y)`` of view ``v`` shows the first point where the camera ray through
  ``(x, y, 0)`` hits the relief; raised features shift by ``height * tan(theta_v)``
  against the view azimuth and hidden faces disappear. Found by ray marching.
* **Self-shadowing per light.** A soft-edged shadow map per light, ray marched
  over the height field once and looked up at every view's visible points.
* **Shading** ``albedo * (E + ambient * cavity * cos(theta_l)) + GGX specular``
  with ``E`` the diffuse irradiance ``max(n.l, 0) * shadow``, of which the
  material's ``translucency`` share is spread sideways by scattering inside
  the material (a Gaussian of ``scatter_radius``), which also lights the edges
  of shadows; the ambient (interreflection) term scales with the light's
  cosine and a cavity (ambient-occlusion) factor.

Every image depends only on the surface, its view and its light: the per-light
maps are made once per light, the geometry once per view, and each image is
shaded from arrays of the same shape whatever else is rendered, so a subset of
directions is bit-identical to the same images of a full render.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._fields import blur

_F32 = np.float32
_MARCH_STEP = 0.5  # ray-march step in render texels


@dataclass
class Surface:
    """Per-texel surface description on an ``n x n`` grid (axes x, y), tile units."""

    height: NDArray[np.float64]  # tile units (1 = the texture's width)
    albedo: NDArray[np.float64]  # (n, n, 3) linear diffuse albedo
    f0: NDArray[np.float64]  # Fresnel reflectance at normal incidence
    ks: NDArray[np.float64]  # specular weight
    alpha_t: NDArray[np.float64]  # GGX roughness along the tangent
    alpha_b: NDArray[np.float64]  # GGX roughness across it
    tangent: NDArray[np.float64]  # tangent azimuth in radians (tile x-y plane)
    tint: NDArray[np.float64] | None = None  # (n, n, 3) specular colour (metals); None = white
    ambient: float = 0.06
    exposure: float = 1.0
    translucency: float = 0.0  # share of the diffuse irradiance scattered sideways
    scatter_radius: float = 0.0  # std of that scattering, tile units
    registration: float = 0.0  # the sample's view registration error (texels at 256), see Tuning


class Bilinear:
    """Periodic bilinear lookup at fractional texel positions (weights reusable)."""

    def __init__(self, n: int, px: NDArray[np.float32], py: NDArray[np.float32]) -> None:
        x0, y0 = np.floor(px), np.floor(py)
        fx, fy = (px - x0).astype(_F32), (py - y0).astype(_F32)
        ix, iy = x0.astype(np.intp) % n, y0.astype(np.intp) % n
        jx, jy = (ix + 1) % n, (iy + 1) % n
        self.index = (ix * n + iy, jx * n + iy, ix * n + jy, jx * n + jy)
        self.weight = ((1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy)

    def __call__(self, flat: np.ndarray) -> np.ndarray:
        """Interpolate ``flat`` (``(n*n,)`` or ``(n*n, K)``)."""
        out = None
        for i, w in zip(self.index, self.weight, strict=True):
            term = flat[i] * (w if flat.ndim == 1 else w[:, None])
            out = term if out is None else out + term
        assert out is not None
        return out


def _shifted(flat: NDArray[np.float32], n: int, ix: NDArray[np.intp], iy: NDArray[np.intp],
             dx: float, dy: float) -> NDArray[np.float32]:
    """``flat`` (an ``n x n`` field) bilinearly interpolated at ``(ix + dx, iy + dy)``.

    The texels ``ix, iy`` are integers and the offset is the same for all of them,
    so the four weights are scalars and the corners are whole-texel shifts.
    """
    fx, fy = np.floor(dx), np.floor(dy)
    wx, wy = dx - fx, dy - fy
    x0, y0 = (ix + int(fx)) % n, (iy + int(fy)) % n
    x1, y1 = (x0 + 1) % n, (y0 + 1) % n
    return (flat[x0 * n + y0] * _F32((1 - wx) * (1 - wy)) + flat[x1 * n + y0] * _F32(wx * (1 - wy))
            + flat[x0 * n + y1] * _F32((1 - wx) * wy) + flat[x1 * n + y1] * _F32(wx * wy))


def visible_points(height: NDArray[np.float32], view: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Surface positions (texel units) seen through each texel of a rectified view image.

    ``height`` is in texel units with its minimum (the base plane the images are
    rectified to) at 0. The ray through texel ``p0`` at height ``z`` is at
    ``p0 + z * view_xy / view_z``; the first crossing from above is found by
    marching down from the highest point and refined by linear interpolation.
    """
    n = height.shape[0]
    g = np.arange(n)
    px0 = np.repeat(g, n)
    py0 = np.tile(g, n)
    slope = view[:2] / view[2]
    tan = float(np.hypot(*slope))
    if tan < 1e-9:
        return px0.astype(_F32), py0.astype(_F32)
    flat = height.reshape(-1)
    top = float(flat.max())
    steps = max(2, int(np.ceil(top * tan / _MARCH_STEP)) + 1)
    dz = top / (steps - 1)
    zhit = np.zeros(n * n, dtype=_F32)
    active = np.arange(n * n)
    prev = None
    for k in range(steps):
        z = top - k * dz
        diff = _F32(z) - _shifted(flat, n, px0[active], py0[active], z * slope[0], z * slope[1])
        hit = diff <= 0
        if prev is None:
            zhit[active[hit]] = z
        else:
            d0 = prev[hit]
            frac = d0 / np.maximum(d0 - diff[hit], _F32(1e-12))
            zhit[active[hit]] = _F32(z) + _F32(dz) * (1 - frac)
        prev = diff[~hit]
        active = active[~hit]
        if active.size == 0:
            break
    return (px0 + zhit * _F32(slope[0])).astype(_F32), (py0 + zhit * _F32(slope[1])).astype(_F32)


def shadow_map(height: NDArray[np.float32], light: NDArray[np.float64],
               width: float = 0.3, spread: float = 0.03) -> NDArray[np.float32]:
    """Visibility (0..1) of ``light`` from every texel centre, ray marched over ``height``.

    The edge is soft: a ray passing ``width + spread * distance`` texels below
    the relief is fully blocked, one above it is fully lit (a small light source).
    """
    n = height.shape[0]
    flat = height.reshape(-1)
    vis = np.ones(n * n, dtype=_F32)
    horizontal = float(np.hypot(light[0], light[1]))
    if horizontal < 1e-9:
        return vis
    cot = light[2] / horizontal  # height gained per texel travelled
    direction = light[:2] / horizontal
    g = np.arange(n)
    px0, py0 = np.repeat(g, n), np.tile(g, n)
    top = float(flat.max())
    active = np.arange(n * n)
    d = 0.0
    while active.size:
        d += _MARCH_STEP
        z = flat[active] + _F32(d * cot)
        relief = _shifted(flat, n, px0[active], py0[active], d * direction[0], d * direction[1])
        lit = np.clip(1 + (z - relief) * _F32(1 / (width + spread * d)), 0, 1)
        vis[active] = np.minimum(vis[active], lit)
        active = active[(z < top) & (vis[active] > 0)]
    return vis


def _frame(height: NDArray[np.float32], tangent: NDArray[np.float64]
           ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Unit normals and tangents ``(n*n, 3)`` of a height field in texel units."""
    hx = (np.roll(height, -1, 0) - np.roll(height, 1, 0)) / 2
    hy = (np.roll(height, -1, 1) - np.roll(height, 1, 1)) / 2
    nrm = np.stack([-hx, -hy, np.ones_like(hx)], -1).reshape(-1, 3)
    t0 = np.stack([np.cos(tangent), np.sin(tangent), np.zeros_like(tangent)], -1).reshape(-1, 3)
    return _orthonormal(nrm.astype(_F32), t0.astype(_F32))


def _orthonormal(nrm: NDArray[np.float32], tan: NDArray[np.float32]
                 ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    tan = tan - np.sum(tan * nrm, axis=1, keepdims=True) * nrm
    tan = tan / np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
    return nrm, tan


def _dot(cols: tuple[np.ndarray, np.ndarray, np.ndarray], v: NDArray[np.float32]) -> np.ndarray:
    """Per-texel dot products with one vector ``(3,)`` or ``K`` vectors ``(K, 3)``.

    Element by element (no BLAS, whose kernels may round differently with the
    matrix shape): ``(m,)`` for one vector, ``(m, K)`` for ``K``.
    """
    if v.ndim == 1:
        return cols[0] * v[0] + cols[1] * v[1] + cols[2] * v[2]
    return (cols[0][:, None] * v[:, 0] + cols[1][:, None] * v[:, 1]
            + cols[2][:, None] * v[:, 2])


def _smith_lambda(a_t: np.ndarray, a_b: np.ndarray, wt: np.ndarray, wb: np.ndarray,
                  wn: np.ndarray) -> np.ndarray:
    """Smith's anisotropic GGX Lambda."""
    wn2 = np.maximum(wn * wn, _F32(1e-6))
    return (np.sqrt(1 + ((a_t * wt) ** 2 + (a_b * wb) ** 2) / wn2) - 1) * _F32(0.5)


@dataclass
class _View:
    """One view's geometry: what every texel of its rectified image sees."""

    vec: NDArray[np.float32]
    look: Bilinear
    n: tuple[np.ndarray, np.ndarray, np.ndarray]
    t: tuple[np.ndarray, np.ndarray, np.ndarray]
    b: tuple[np.ndarray, np.ndarray, np.ndarray]
    albedo: np.ndarray  # (m, 3)
    tint: np.ndarray  # (m, 3)
    f0: np.ndarray
    ks: np.ndarray
    a_t: np.ndarray
    a_b: np.ndarray
    cavity: np.ndarray
    n_v: np.ndarray
    lam_v: np.ndarray


class Scene:
    """A surface prepared for rendering on its own ``n x n`` grid.

    Parameters
    ----------
    surf
        The material.
    shadows, specular
        Switches for tests (controls without self-shadowing or without the
        specular lobe).
    """

    def __init__(self, surf: Surface, *, shadows: bool = True, specular: bool = True) -> None:
        n = surf.height.shape[0]
        self.n = n
        self.surf = surf
        self.shadows = shadows
        h = surf.height - surf.height.min()
        self.height = (h * n).astype(_F32)  # texel units
        nrm, tan = _frame(self.height, surf.tangent)
        self.normal = nrm
        cavity = np.clip(1 - 2.0 * np.maximum(blur(h, 0.02) - h, 0) / max(float(h.max()), 1e-12),
                         0.2, 1)
        tint = np.ones((n, n, 3)) if surf.tint is None else surf.tint
        m = n * n
        self.features = np.concatenate(
            [nrm, tan, surf.albedo.reshape(m, 3), tint.reshape(m, 3),
             np.stack([surf.f0, surf.ks * specular, surf.alpha_t, surf.alpha_b, cavity],
                      -1).reshape(m, 5)], axis=1).astype(_F32)
        self._maps: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def light_maps(self, index: int, light: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Visibility and diffuse irradiance ``(n*n,)`` of light ``index`` (made once)."""
        if index not in self._maps:
            vis = (shadow_map(self.height, light) if self.shadows
                   else np.ones(self.n * self.n, dtype=_F32))
            lv = light.astype(_F32)
            irr = np.maximum(_dot((self.normal[:, 0], self.normal[:, 1], self.normal[:, 2]), lv),
                             0) * vis
            t = self.surf.translucency
            if t > 0:
                spread = blur(irr.reshape(self.n, self.n).astype(np.float64),
                              self.surf.scatter_radius).reshape(-1)
                irr = ((1 - t) * irr + t * spread).astype(_F32)
            self._maps[index] = (vis, irr)
        return self._maps[index]

    def view(self, vec: NDArray[np.float64], parallax: bool = True) -> _View:
        """The geometry of one view (``parallax=False`` looks straight down instead)."""
        seen = vec if parallax else np.array([0.0, 0.0, 1.0])
        look = Bilinear(self.n, *visible_points(self.height, seen))
        f = look(self.features)
        fn, ft = _orthonormal(f[:, 0:3], f[:, 3:6])
        fb = np.cross(fn, ft)
        cols = [np.ascontiguousarray(a) for a in (*fn.T, *ft.T, *fb.T)]
        v = vec.astype(_F32)
        n_c, t_c, b_c = (cols[0], cols[1], cols[2]), (cols[3], cols[4], cols[5]), \
            (cols[6], cols[7], cols[8])
        a_t, a_b = np.ascontiguousarray(f[:, 14]), np.ascontiguousarray(f[:, 15])
        n_v = np.maximum(_dot(n_c, v), _F32(0.05))
        lam_v = _smith_lambda(a_t, a_b, _dot(t_c, v), _dot(b_c, v), n_v)
        return _View(vec=v, look=look, n=n_c, t=t_c, b=b_c,
                     albedo=np.ascontiguousarray(f[:, 6:9]),
                     tint=np.ascontiguousarray(f[:, 9:12]),
                     f0=np.ascontiguousarray(f[:, 12]), ks=np.ascontiguousarray(f[:, 13]),
                     a_t=a_t, a_b=a_b, cavity=np.ascontiguousarray(f[:, 16]), n_v=n_v,
                     lam_v=lam_v)

    def radiance(self, view: _View, indices: Sequence[int] | NDArray[np.integer], lights: NDArray[np.float64]
                 ) -> NDArray[np.float32]:
        """Linear radiance ``(n, n, 3, K)`` of the surface in ``view`` under ``K`` lights.

        ``indices`` name the lights (for their cached maps), ``lights`` are their
        ``(K, 3)`` unit vectors. Only correctly rounded operations (``+ - * /``,
        ``sqrt``, ``max``) act on arrays here, so each light's image is the same
        bit for bit whichever other lights share the batch.
        """
        maps = [self.light_maps(int(i), lv) for i, lv in zip(indices, lights, strict=True)]
        vis = np.stack([m[0] for m in maps], axis=1)
        irr = np.stack([m[1] for m in maps], axis=1)
        lv = lights.astype(_F32)
        v64 = view.vec.astype(np.float64)
        half64 = lights + v64
        norms = np.sqrt(np.sum(half64 * half64, axis=1))
        half = (half64 / norms[:, None]).astype(_F32)
        v_h = np.clip((half64 @ v64) / norms, 0, 1)
        schlick = np.array([(1 - float(x)) ** 5 for x in v_h], dtype=_F32)
        n_l = _dot(view.n, lv)
        a_t, a_b = view.a_t[:, None], view.a_b[:, None]
        lam_l = _smith_lambda(a_t, a_b, _dot(view.t, lv), _dot(view.b, lv), n_l)
        n_h, t_h, b_h = _dot(view.n, half), _dot(view.t, half), _dot(view.b, half)
        ggx = (t_h / a_t) ** 2 + (b_h / a_b) ** 2 + n_h**2
        dist = 1 / (_F32(np.pi) * a_t * a_b * ggx * ggx)
        f0 = view.f0[:, None]
        fresnel = f0 + (1 - f0) * schlick
        spec = (view.ks[:, None] * fresnel * dist
                / ((1 + view.lam_v[:, None] + lam_l) * 4 * view.n_v[:, None]) * (n_l > 0))
        ambient = (_F32(self.surf.ambient) * lights[:, 2]).astype(_F32)
        diffuse = view.look(irr) + view.cavity[:, None] * ambient
        rad = view.albedo[:, :, None] * diffuse[:, None, :]
        rad += view.tint[:, :, None] * (_F32(np.pi) * spec * view.look(vis))[:, None, :]
        return rad.reshape(self.n, self.n, 3, len(maps))
