"""The built-in materials: procedural surfaces in tile units, each with its UBO2003 analogue."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ._fields import blur, full, grid, key, noise, palette, smooth, voronoi
from ._render import Surface


@dataclass(frozen=True)
class Tuning:
    """The knobs a material is calibrated with (docs/REALISM.md); 1 / 0 = as designed.

    Attributes
    ----------
    relief
        Multiplies the relief height (parallax, shadows, shading slopes).
    grain
        Multiplies the per-texel random variation: fibre fuzz, pile, paper grain.
    gloss
        Multiplies the specular weight.
    translucency, scatter
        Share of the diffuse irradiance scattered sideways inside the material,
        and the scattering's reach (Gaussian std, tile units).
    exposure
        Multiplies the camera exposure.
    drape
        Standard deviation (tile units) of the sample's large-scale undulation
        (wavelengths of a sixth of the tile and more): a sample that does not lie
        flat. Images are rectified to the base plane, so it shows as parallax
        ``h tan(theta_v)`` that varies across the sample, and as broad shading.
    registration
        Standard deviation (texels of a 256-texel tile) of each view's random offset
        from view 0 that this sample adds to the camera's own (a sample that lies
        less flat in its holder is rectified less well; view 0 is never moved).
    """

    relief: float = 1.0
    grain: float = 1.0
    gloss: float = 1.0
    translucency: float = 0.0
    scatter: float = 0.0
    exposure: float = 1.0
    drape: float = 0.0
    registration: float = 0.0

    def apply(self, surf: Surface) -> Surface:
        """``surf`` with these knobs applied."""
        return replace(surf, height=surf.height * self.relief, ks=surf.ks * self.gloss,
                       translucency=self.translucency, scatter_radius=self.scatter,
                       exposure=surf.exposure * self.exposure, registration=self.registration)


def _stitches(n: int, cols: int, rows: int, tilt_deg: float = 28.0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stockinette knit stitches (interlocking V loops) on a ``cols x rows`` cell grid.

    Returns ``(height, angle, twist, column, row)``: the yarn height (0..~1.1,
    with twisted-ply ridges), the yarn axis azimuth (radians, tile units), the
    ply phase (-1..1, which of two plies is on top) and each texel's cell indices.
    """
    u, v = grid(n)
    s, t = u * cols, v * rows
    ci, ri = np.floor(s), np.floor(t)
    a, b = s - ci - 0.5, t - ri - 0.5
    height = np.zeros((n, n))
    angle = np.zeros((n, n))
    twist = np.zeros((n, n))
    for dc in (-1, 0, 1):
        for dr in (-1, 0, 1):
            for side in (-1.0, 1.0):
                tilt = np.radians(tilt_deg) * side
                cx = 0.23 * side
                aa, bb = a - dc - cx, b - dr
                along = aa * np.sin(tilt) + bb * np.cos(tilt)
                across = aa * np.cos(tilt) - bb * np.sin(tilt)
                r2 = (across / 0.21) ** 2 + (along / 0.6) ** 2
                yarn = np.sqrt(np.clip(1.0 - r2, 0.0, None))
                # twisted plies: ridges slanting across the yarn
                phase = np.cos(2 * np.pi * (along * 6.0 + across * 2.2))
                yarn = yarn * (1.0 + 0.14 * phase) * (yarn > 0)
                top = yarn > height
                height = np.where(top, yarn, height)
                twist = np.where(top, phase, twist)
                # yarn axis in tile units (the cell is 1/cols wide, 1/rows tall)
                angle = np.where(top, np.arctan2(np.cos(tilt) / rows, np.sin(tilt) / cols), angle)
    return height, angle, twist, ci, ri


def _yarn(tune: Tuning, height: np.ndarray, albedo: np.ndarray, halo: np.ndarray, *,
          shade: tuple[float, float], sheen: tuple[float, float], alpha: tuple[float, float],
          tangent: np.ndarray, exposure: float) -> Surface:
    """The knits' yarn: ``halo`` (0 in the gaps, 1 on the loops) darkens the albedo
    (``shade[0] + shade[1] halo``) and sets the sheen (``sheen[0] + sheen[1] halo``); GGX
    roughness ``alpha`` along and across the fibres (azimuth ``tangent``), Fresnel 0.045."""
    n = height.shape[0]
    shaded = albedo * (shade[0] + shade[1] * halo)[..., None]
    return tune.apply(Surface(height=height, albedo=shaded, f0=full(n, 0.045),
                              ks=sheen[0] + sheen[1] * halo,
                              alpha_t=full(n, alpha[0]), alpha_b=full(n, alpha[1]),
                              tangent=tangent, ambient=0.08, exposure=exposure))


def _knitted_wool(n: int, seed: int, tune: Tuning) -> Surface:
    """Stockinette stitches (interlocking V loops) in a four-colour Fair Isle motif."""
    name = "knitted_wool"
    cols, rows = 8, 11
    height, angle, _, ci, ri = _stitches(n, cols, rows)
    fuzz = noise(n, key(seed, name, 1), beta=1.0, kmin=24)
    halo = smooth(0.0, 0.35, height)
    height = height + 0.05 * tune.grain * fuzz * (0.3 + halo)
    # Fair Isle chart: cream ground, red diamonds, navy bands, mustard centres
    c8, r11 = ci % cols, ri % rows
    dist = np.abs(c8 - 3.5) + np.abs(r11 - 5.0)
    idx = np.zeros((n, n), dtype=int)
    idx[dist <= 3.5] = 1
    idx[(r11 == 0) | (r11 == 10)] = 2
    idx[dist <= 1.0] = 3
    chart = np.array([[0.72, 0.64, 0.48], [0.42, 0.045, 0.05], [0.04, 0.07, 0.22],
                      [0.62, 0.40, 0.05]])
    albedo = chart[idx]
    heather = noise(n, key(seed, name, 2), beta=0.8, kmin=16)
    hue = noise(n, key(seed, name, 3), beta=0.8, kmin=16)
    albedo = albedo * (1 + 0.18 * tune.grain * heather)[..., None] + 0.025 * tune.grain * hue[..., None] * np.array(
        [1.0, -0.4, -0.8])
    return _yarn(tune, 0.032 * height, albedo, halo, shade=(0.35, 0.65), sheen=(0.4, 0.4),
                 alpha=(0.3, 0.6), tangent=angle, exposure=1.15)


def _corduroy(n: int, seed: int, tune: Tuning) -> Surface:
    """Rounded cut-pile wales along y with deep grooves; worn, lighter tips."""
    name = "corduroy"
    wales = 9
    u, v = grid(n)
    wobble = 0.002 * noise(n, key(seed, name, 1), beta=2.0, kmax=6)
    s = (u * wales + wobble * wales) % 1.0
    across = (s - 0.5) / 0.43
    profile = np.sqrt(np.clip(1.0 - across**2, 0.0, None)) ** 0.7
    pile = noise(n, key(seed, name, 2), beta=0.9, kmin=20, stretch=(1.0, 0.35))
    lumps = noise(n, key(seed, name, 3), beta=1.8, kmax=24)
    height = profile * (1.0 + 0.06 * lumps) + 0.06 * tune.grain * pile * (profile > 0)
    wear = smooth(-0.4, 1.2, noise(n, key(seed, name, 4), beta=2.2, kmax=10))
    fade = smooth(-0.2, 1.5, noise(n, key(seed, name, 5), beta=2.0, kmax=12))
    tip = smooth(0.55, 1.0, profile) * wear
    groove = 1.0 - smooth(0.0, 0.45, profile)
    base = 1.0 - groove - tip * 0.7
    albedo = palette([base, tip * 0.7, groove, fade * 0.7],
                      [(0.36, 0.13, 0.045), (0.62, 0.48, 0.20), (0.05, 0.03, 0.02),
                       (-0.12, 0.04, 0.10)])
    albedo = albedo * (1 + 0.12 * tune.grain * pile)[..., None]
    return tune.apply(Surface(height=0.042 * height, albedo=np.clip(albedo, 0.01, 1),
                              f0=full(n, 0.04), ks=0.6 * profile, alpha_t=full(n, 0.3),
                              alpha_b=full(n, 0.6), tangent=full(n, np.pi / 2), ambient=0.06,
                              exposure=1.3))


def _embossed_wallpaper(n: int, seed: int, tune: Tuning) -> Surface:
    """Embossed damask lattice with printed colours and a glossy gold ink."""
    name = "embossed_wallpaper"
    reps = 3
    u, v = grid(n)
    diamond = np.cos(2 * np.pi * reps * (u + v)) + np.cos(2 * np.pi * reps * (u - v))
    petals = np.cos(2 * np.pi * 2 * reps * u) * np.cos(2 * np.pi * 2 * reps * v)
    motif = diamond + 0.45 * petals
    plateau = smooth(0.35, 0.75, motif)
    cu, cv = (u * reps) % 1.0 - 0.5, (v * reps) % 1.0 - 0.5
    d = np.hypot(cu, cv)
    ring = smooth(0.045, 0.0, np.abs(d - 0.3) - 0.025)
    dot = smooth(0.1, 0.07, d)
    engraving = 0.5 + 0.5 * np.cos(2 * np.pi * 28 * (u + 0.35 * v))
    paper = noise(n, key(seed, name, 1), beta=1.1, kmin=8)
    raised = np.maximum(plateau * (0.8 + 0.2 * engraving), np.maximum(ring, 1.1 * dot))
    height = raised + 0.06 * tune.grain * paper
    gold = ring * (1 - dot)
    green = plateau * (1 - ring) * (1 - dot)
    ground = (1 - plateau) * (1 - ring) * (1 - dot)
    albedo = palette([ground, green, gold, dot],
                      [(0.74, 0.68, 0.55), (0.08, 0.27, 0.30), (0.20, 0.14, 0.05),
                       (0.34, 0.04, 0.09)])
    albedo = albedo * (1 + 0.07 * tune.grain * paper)[..., None]
    tint = palette([1 - gold, gold], [(1.0, 1.0, 1.0), (1.0, 0.72, 0.30)])
    alpha = 0.5 * ground + 0.32 * green + 0.16 * gold + 0.25 * dot
    return tune.apply(Surface(height=0.02 * height, albedo=albedo, f0=0.04 + 0.6 * gold,
                              ks=0.45 + 0.55 * gold, alpha_t=alpha, alpha_b=alpha,
                              tangent=full(n, 0.0), tint=tint, ambient=0.05, exposure=1.1))


def _ribbed_pullover(n: int, seed: int, tune: Tuning) -> Surface:
    """A 2 x 2 rib knit of marled yarn: raised knit columns of V stitches, recessed purl bumps."""
    name = "ribbed_pullover"
    cols, rows = 16, 20
    knit, angle, twist, ci, _ = _stitches(n, cols, rows, tilt_deg=24.0)
    u, v = grid(n)
    a = u * cols - ci - 0.5
    b = v * rows - np.floor(v * rows) - 0.5
    # purl side of a loop: a wavy horizontal bump per row
    purl = np.sqrt(np.clip(1 - ((b - 0.12 * np.cos(2 * np.pi * a)) / 0.3) ** 2, 0, None))
    knit_col = (ci % 4) < 2
    height = np.where(knit_col, 0.25 + knit, 0.55 * purl)
    angle = np.where(knit_col, angle, 0.0)
    fuzz = noise(n, key(seed, name, 1), beta=1.0, kmin=24)
    height = height + 0.04 * tune.grain * fuzz
    # marled yarn: a navy and a grey ply twisted together, flecked with rust fibres
    light = smooth(-0.5, 0.5, np.where(knit_col, twist, np.cos(2 * np.pi * (2 * b + a))))
    fleck = smooth(1.2, 1.8, noise(n, key(seed, name, 2), beta=1.0, kmin=8))
    albedo = palette([(1 - light) * (1 - fleck), light * (1 - fleck), fleck],
                     [(0.06, 0.08, 0.17), (0.38, 0.38, 0.40), (0.45, 0.12, 0.05)])
    return _yarn(tune, 0.028 * height, albedo, smooth(0.0, 0.5, height), shade=(0.45, 0.55),
                 sheen=(0.3, 0.3), alpha=(0.35, 0.7), tangent=angle, exposure=1.3)


def _glossy_leather(n: int, seed: int, tune: Tuning) -> Surface:
    """Pebble-grain leather with creases, dye pooled in the crevices, buffed tops."""
    name = "glossy_leather"
    f1, f2, cid, _, _ = voronoi(n, 12, key(seed, name, 1))
    rng = np.random.default_rng(key(seed, name, 2))
    lift = (0.8 + 0.2 * rng.random(12 * 12))[cid]
    edge = f2 - f1
    # rounded pebbles (a flat plateau would mirror the light over its whole top)
    e = np.clip(edge / 0.045, 0.0, 1.0)
    pebble = (1 - (1 - e) ** 2) * lift
    crease_field = np.abs(noise(n, key(seed, name, 3), beta=1.6, kmin=2, kmax=12))
    crease = smooth(0.25, 0.0, crease_field)
    fine = noise(n, key(seed, name, 4), beta=0.9, kmin=24)
    height = pebble - 0.6 * crease + 0.05 * tune.grain * fine
    patina = smooth(-0.5, 1.5, noise(n, key(seed, name, 5), beta=2.0, kmax=8))
    top = smooth(0.6, 1.0, pebble) * (1 - crease)
    crevice = 1 - smooth(0.0, 0.5, pebble * (1 - crease))
    base = np.clip(1 - top - crevice, 0, 1)
    albedo = palette([base, top, crevice, patina * (1 - crevice)],
                      [(0.20, 0.065, 0.03), (0.36, 0.15, 0.05), (0.025, 0.02, 0.03),
                       (-0.10, 0.04, 0.03)])
    albedo = albedo * (1 + 0.1 * tune.grain * fine)[..., None]
    alpha = 0.2 + 0.25 * crevice
    return tune.apply(Surface(height=0.02 * height, albedo=np.clip(albedo, 0.01, 1),
                              f0=full(n, 0.05), ks=1.0 - 0.5 * crevice, alpha_t=alpha,
                              alpha_b=alpha, tangent=full(n, 0.0), ambient=0.05, exposure=1.3))


def _satin_weave(n: int, seed: int, tune: Tuning) -> Surface:
    """Warp-faced five-harness satin: long glossy floats with anisotropic highlights."""
    name = "satin_weave"
    threads = 15  # a multiple of the 5-thread repeat keeps the weave periodic
    u, v = grid(n)
    s, t = u * threads, v * threads
    i, j = np.floor(s), np.floor(t)
    fs, ft = s - i, t - j
    tie = (j - 2 * i) % 5 == 0  # the weft passes over the warp here
    cross_w = np.sqrt(np.clip(1 - ((fs - 0.5) / 0.5) ** 2, 0, None)) ** 0.6
    # position along the float, 0..5 cells between two tie points of this warp
    start = (2 * i) % 5
    pos = (t - start - 1.0) % 5.0
    warp = cross_w * np.sin(np.pi * np.clip(pos / 4.0, 0, 1)) ** 0.4
    cross_f = np.sqrt(np.clip(1 - ((ft - 0.5) / 0.5) ** 2, 0, None)) ** 0.6
    weft = 0.85 * cross_f * np.sin(np.pi * fs) ** 0.5
    drape = noise(n, key(seed, name, 1), beta=2.2, kmax=6)
    slub = noise(n, key(seed, name, 2), beta=1.0, kmin=20, stretch=(1.0, 0.25))
    height = np.where(tie, weft, warp) + 0.04 * tune.grain * slub + 0.3 * drape
    stripe = ((i // 2) % 3 == 0).astype(float)
    warp_col = palette([1 - stripe, stripe], [(0.035, 0.05, 0.26), (0.02, 0.24, 0.22)])
    weft_col = np.array([0.55, 0.37, 0.05])
    albedo = np.where(tie[..., None], weft_col, warp_col) * (1 + 0.12 * tune.grain * slub)[..., None]
    tangent = np.where(tie, 0.0, np.pi / 2)
    return tune.apply(Surface(height=0.02 * height, albedo=albedo, f0=full(n, 0.05),
                              ks=full(n, 1.0), alpha_t=full(n, 0.07), alpha_b=full(n, 0.4),
                              tangent=tangent, ambient=0.05, exposure=1.3))


@dataclass(frozen=True)
class Material:
    """A built-in material: how to build it, its calibrated tuning, its UBO2003 analogue."""

    build: Callable[[int, int, Tuning], Surface]
    tuning: Tuning
    analogue: str

    def surface(self, n: int, seed: int, tuning: Tuning | None = None) -> Surface:
        """The surface at ``n x n`` texels (``tuning`` replaces the calibrated one)."""
        tune = self.tuning if tuning is None else tuning
        surf = self.build(n, seed, tune)
        if tune.drape > 0:
            lift = noise(n, key(seed, self.analogue, 977), beta=2.2, kmax=6)
            surf = replace(surf, height=surf.height + tune.drape * lift)
        return surf


MATERIALS: dict[str, Material] = {
    "knitted_wool": Material(_knitted_wool, Tuning(relief=0.9, grain=0.6, gloss=0.6,
                                                   translucency=0.6, scatter=0.01), "WOOL"),
    "corduroy": Material(_corduroy, Tuning(translucency=0.5, scatter=0.008, drape=0.02),
                         "CORDUROY"),
    "embossed_wallpaper": Material(_embossed_wallpaper, Tuning(relief=0.5, grain=0.5,
                                                               registration=2.0), "WALLPAPER"),
    "ribbed_pullover": Material(_ribbed_pullover, Tuning(translucency=0.5, scatter=0.008),
                                "PULLI"),
    "glossy_leather": Material(_glossy_leather, Tuning(relief=0.7, gloss=0.5, drape=0.012),
                               "IMPALLA"),
    "satin_weave": Material(_satin_weave, Tuning(translucency=0.4, scatter=0.008),
                            "PROPOSTE"),
}
