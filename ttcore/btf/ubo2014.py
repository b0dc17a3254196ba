"""Bonn's UBO2014 ``.btf`` files: read (lazily), describe, and write.

A UBO2014 material (400 x 400 texels, 151 views x 151 lights, HDR) comes as one
``.btf`` file holding the BTF already factorised per colour channel (the ``!DFMF08FC``
container, see :mod:`ttcore.btf._dfmf` for the bytes). :func:`read_ubo2014` maps the
file and returns a :class:`~ttcore.btf.BTF` whose data is a
:class:`~ttcore.btf.factored.FactoredBTF`: opening reads the header only, and values
are decoded from the factors when asked for. The relatives ``!FMF06FC`` and
``!FMF12FCE`` (one factorisation of all channels; the latter with dynamic range
reduction and a height map) are read and written too.

:func:`save_ubo2014` writes any BTF into the container with a chosen number of
components per channel (a truncated SVD computed block by block); :func:`write_factors`
writes given factors exactly (half floats round-trip bit for bit).

Conventions, as the reference reader (btf-extractor 1.7, ``btf.hh``) decodes: texel
``(x, y)`` with ``y`` the image row from the top is the stored column
``(height - 1 - y) * width + x``; the stored row of view ``v`` and light ``l`` is
``v * L + l``; the direction angles are stored in radians.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .._atomic import atomic_open
from ..decompositions.base import balance_powers_of_two
from ..progress import ProgressCallback, report, scaled
from ._dfmf import SCALARS, SIGNATURES, Container, Header, Kind, read_container, write_container
from ._stack import Crop, make_region
from .dataset import BTF
from .directions import Directions
from .errors import BTFFormatError
from .factored import _EPS, _YUV2RGB, COLOR_MODELS, FactoredBTF

__all__ = ["directions151", "factored", "info", "read_ubo2014", "save_ubo2014",
           "write_factors"]

log = logging.getLogger(__name__)

#: Components per channel :func:`save_ubo2014` keeps when none are given.
DEFAULT_COMPONENTS = 64
_SCALAR_OF = {"float16": 2, "float32": 4, "float64": 8}
_GAMMA = 2.2  # srgb8 sources are linearised as the synthetic camera and the app encode


# ---- reading -----------------------------------------------------------------------------


def _directions(angles: np.ndarray, path: Path, what: str) -> Directions:
    deg = np.degrees(angles.astype(np.float64))
    theta = deg[:, 0]
    # float32 radians of 0 or 90 degrees land a hair outside [0, 90]
    theta = np.where((theta < 0) & (theta > -1e-4), 0.0, theta)
    theta = np.where((theta > 90) & (theta < 90 + 1e-4), 90.0, theta)
    try:
        return Directions(theta, deg[:, 1])
    except ValueError as exc:
        raise BTFFormatError(path, f"bad {what} directions: {exc}") from None


def factored(container: Container) -> FactoredBTF:
    """The lazily decoded values of a container (factors not copied)."""
    h = container.header
    nv, nl, nc = h.n_views, h.n_lights, h.n_channels
    if h.kind == "DFMF":
        u, w = container.u, container.sxv
    else:  # one factorisation: row (view * L + light) * C + channel
        big = container.u[0]
        u = tuple(big.reshape(nv * nl, nc, -1)[:, c, :] for c in range(nc))
        w = container.sxv
    return FactoredBTF(u, w, width=h.width, height=h.height, n_views=nv, n_lights=nl,
                       color_model=h.color_model, drr=h.drr, shared=h.kind != "DFMF")


def _describe(h: Header, container: Container) -> dict[str, Any]:
    """JSON-able header facts (everything but arrays)."""
    return {"format": f"UBO2014 ({h.kind})", "signature": SIGNATURES[h.kind].decode()
            + ("R" if h.rotations is not None else ""), "version": h.version,
            "components": list(container.components) if h.kind == "DFMF"
            else [container.components[0]] * h.n_channels,
            "color_model": h.color_model,
            "color_model_name": COLOR_MODELS.get(h.color_model, "unknown"),
            "color_mean": [float(v) for v in h.color_mean],
            "color_transform": [[float(v) for v in row] for row in h.color_transform],
            "drr": h.drr, "heightmap": None if h.heightmap is None else list(h.heightmap.shape),
            "rotations": 0 if h.rotations is None else int(h.rotations.shape[0]),
            "cosine": h.cosine, "channels": list(h.channels), "dtype": str(h.dtype.name),
            "measurement_setup": h.measurement_setup, "image_sensor": h.image_sensor,
            "light_source": h.light_source, "ppmm": h.ppmm, "rgb": list(h.rgb),
            "xml_bytes": len(h.xml.encode())}


def read_ubo2014(path: str | os.PathLike[str], crop: Crop = None,
                 step: int | Sequence[int] | None = None,
                 progress: ProgressCallback | None = None) -> BTF:
    """Open a ``.btf`` file as a lazily decoded BTF (linear radiance, float32 values).

    Parameters
    ----------
    path
        The file.
    crop, step
        As for :func:`ttcore.btf.load`: a texel window and stride (a lazy view).
    progress
        Called once when the header is read.

    Raises
    ------
    BTFFormatError
        If the file is not a complete, consistent container (see
        :func:`ttcore.btf._dfmf.read_container`) or uses an unsupported colour model.
    """
    p = Path(path)
    container = read_container(p)
    h = container.header
    if h.color_model not in COLOR_MODELS:
        raise BTFFormatError(p, f"colour model {h.color_model} is not supported",
                             hint=f"known models: {COLOR_MODELS}")
    if h.cosine:
        log.warning("%s: the cosine flag is set; values are decoded as stored (the reference "
                    "reader does not apply it either)", p)
    if h.color_model != 0 and (np.any(h.color_mean != 0) or
                               np.any(h.color_transform != np.eye(3, dtype=np.float32))):
        log.info("%s: colour mean/transform are carried but not applied (as the reference "
                 "reader)", p)
    data = factored(container)
    prov = {"source": str(p), "ubo2014": _describe(h, container)}
    btf = BTF(data, _directions(h.view_angles, p, "view"),
              _directions(h.light_angles, p, "light"), encoding="linear", name=p.stem,
              provenance=prov)
    report(progress, 1.0, f"opened {p.name}")
    if crop is None and step is None:
        return btf
    r = make_region(crop, step, h.width, h.height)
    return btf.crop(x=slice(r.x0, r.x1), y=slice(r.y0, r.y1), step=(r.sx, r.sy))


def info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The facts of a ``.btf`` file (reads the header only).

    Returns
    -------
    dict
        ``shape`` (x, y, c, v, l), ``views``, ``lights`` (counts), ``components``
        (per channel), ``color_model`` (+ ``color_model_name``), ``dtype`` of the
        factors, ``linear``, ``theta_max``, sizes (``file_bytes``, ``factor_bytes``,
        ``dense_bytes`` as float32, ``decode_bytes`` for float32 factor copies), and
        the header's other fields.
    """
    p = Path(path)
    container = read_container(p)
    h = container.header
    data = factored(container)
    out = {"path": str(p), "name": p.stem, "shape": list(data.shape), "views": h.n_views,
           "lights": h.n_lights, **_describe(h, container), "linear": data.linear,
           "theta_max": float(np.degrees(max(h.view_angles[:, 0].max(),
                                             h.light_angles[:, 0].max()))),
           "file_bytes": p.stat().st_size, "factor_bytes": container.nbytes,
           "dense_bytes": data.size * data.itemsize, "decode_bytes": data.n_params * 4}
    return out


# ---- writing ------------------------------------------------------------------------------


def directions151() -> Directions:
    """A 151-direction ring sampling of the hemisphere up to 75 degrees (tests, benchmarks).

    Rings at theta 0, 12.5, ..., 75 degrees with 1, 8, 16, 24, 30, 34, 38 samples, phi
    from 0 in equal steps: about as uniform as Bonn's 81 directions, with UBO2014's
    count. It is a stand-in, not the measured UBO2014 sampling (each file carries its
    own directions).
    """
    theta, phi = [], []
    for t, n in zip(np.arange(7) * 12.5, (1, 8, 16, 24, 30, 34, 38), strict=True):
        theta += [float(t)] * n
        phi += [360.0 * k / n for k in range(n)]
    return Directions(theta, phi)


def _angles(d: Directions) -> np.ndarray:
    return np.radians(np.stack([d.theta, d.phi], axis=1)).astype(np.float32)


def write_factors(path: str | os.PathLike[str], container: Container) -> int:
    """Write ``container`` atomically; returns the file's size in bytes.

    Raises
    ------
    ValueError
        If the header and the factors disagree (see :func:`ttcore.btf._dfmf.write_container`).
    """
    with atomic_open(path, "wb") as fh:
        return write_container(fh, container)


def _forward(rgb: np.ndarray, model: int, drr: bool) -> np.ndarray:
    """Stored channel values of linear ``(C, ...)`` values (the inverse of the decoder)."""
    vals = rgb.astype(np.float32, copy=False)
    if drr:
        vals = np.log(np.maximum(vals, 0.0) + _EPS)
    if model == 11:
        if float(vals.max(initial=0.0)) > 1.0:
            raise ValueError(f"colour model 11 decodes clamped to [0, 1] (as the reference "
                             f"reader) but the values reach {float(vals.max()):.4g}; scale "
                             "them or write colour model 0")
        yuv = np.tensordot(np.linalg.inv(_YUV2RGB).astype(np.float32), vals, axes=(1, 0))
        y = np.maximum(yuv[0], 1e-6)
        vals = np.stack([np.log(y + _EPS), (yuv[1] - _EPS) / y, (yuv[2] - _EPS) / y])
    return vals.astype(np.float32, copy=False)


class _Source:
    """The matrices to factorise, ``M_b`` (rows: view-major (view, light), times the channel
    for FMF; columns: stored texels), from any BTF."""

    def __init__(self, btf: BTF, kind: Kind, model: int, drr: bool) -> None:
        X, Y, C, V, L = btf.shape
        self.btf, self.kind, self.model, self.drr = btf, kind, model, drr
        self.X, self.Y, self.C, self.VL = X, Y, C, V * L
        self.n_blocks = C if kind == "DFMF" else 1
        self.rows = self.VL if kind == "DFMF" else self.VL * C
        self.cols = X * Y
        xx, yy = np.meshgrid(np.arange(X), np.arange(Y), indexing="ij")
        self.col_of = ((Y - 1 - yy) * X + xx).reshape(-1)  # stored column of texel (x, y)
        src = btf.data
        # a linear factored source written linearly: its factors give M exactly
        self.fast = (isinstance(src, FactoredBTF) and src.linear and model == 0 and not drr
                     and btf.encoding == "linear")

    def factor_pairs(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(A_b, B_b)`` with ``M_b = A_b B_b^T`` (fast path), float64."""
        fb: FactoredBTF = self.btf.data  # type: ignore[assignment]
        xs, ys, cs, vs, ls = fb.maps
        tex = np.empty(self.cols, np.intp)
        xx, yy = np.meshgrid(np.arange(self.X), np.arange(self.Y), indexing="ij")
        tex[self.col_of] = (ys[yy] * fb._s.width + xs[xx]).reshape(-1)
        dirs = (vs[:, None] * fb._s.n_lights + ls[None, :]).reshape(-1)
        st = fb._s
        u = [st.factor("u", int(c), dirs).astype(np.float64) for c in cs]
        w = [st.factor("w", int(c), tex).astype(np.float64) for c in cs]
        if self.kind == "DFMF":
            return list(zip(u, w, strict=True))
        k = [a.shape[1] for a in u]
        a = np.zeros((self.VL, self.C, sum(k)))
        for c, (uc, off) in enumerate(zip(u, np.cumsum([0, *k[:-1]]), strict=True)):
            a[:, c, off:off + k[c]] = uc
        return [(a.reshape(self.rows, -1), np.concatenate(w, axis=1))]

    def blocks(self) -> Iterator[tuple[np.ndarray, list[np.ndarray]]]:
        """``(columns, [block_b])``: ``block_b`` is ``(len(columns), rows)`` stored values."""
        data, X, Y = self.btf.data, self.X, self.Y
        it = (data.blocks() if isinstance(data, FactoredBTF) else
              ((x0, min(X, x0 + 8), data[x0:x0 + 8]) for x0 in range(0, X, 8)))
        for x0, x1, blk in it:
            vals = np.asarray(blk, dtype=np.float32)  # (nx, Y, C, V, L)
            if self.btf.encoding == "srgb8":
                vals = (vals / np.float32(255.0)) ** np.float32(_GAMMA)
            nx = x1 - x0
            chans = _forward(np.moveaxis(vals, 2, 0).reshape(self.C, nx * Y, self.VL),
                             self.model, self.drr)
            cols = self.col_of.reshape(X, Y)[x0:x1].reshape(-1)
            if self.kind == "DFMF":
                yield cols, [chans[c] for c in range(self.C)]
            else:
                yield cols, [np.ascontiguousarray(chans.transpose(1, 2, 0)).reshape(
                    nx * Y, self.rows)]


def _orth(a: np.ndarray) -> np.ndarray:
    return np.linalg.qr(a)[0]


def _svd_pairs(pairs: list[tuple[np.ndarray, np.ndarray]], ks: Sequence[int]
               ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Exact truncated SVDs of ``A B^T``: ``(U, S x V, ||A B^T||^2)`` per pair."""
    out = []
    for (a, b), k in zip(pairs, ks, strict=True):
        qa, ra = np.linalg.qr(a)
        qb, rb = np.linalg.qr(b)
        x, s, yt = np.linalg.svd(ra @ rb.T)
        out.append((qa @ x[:, :k], (qb @ yt[:k].T) * s[:k], float(np.sum(s * s))))
    return out


def _svd_streamed(src: _Source, ks: Sequence[int], progress: ProgressCallback | None,
                  seed: int, power: int = 1) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Randomized truncated SVDs of the streamed matrices (Halko et al.; ``2 + 2 power`` passes
    over the data, all blocks at once)."""
    rng = np.random.default_rng(seed)
    sizes = [min(k + 10, src.rows, src.cols) for k in ks]
    omega = [rng.standard_normal((src.cols, s)).astype(np.float32) for s in sizes]
    n_pass, done = 2 + 2 * power, [0]
    norms = [0.0] * src.n_blocks

    def left(mats: list[np.ndarray], count: bool = False) -> list[np.ndarray]:
        out = [np.zeros((src.rows, m.shape[1])) for m in mats]
        for cols, blks in src.blocks():
            for b, blk in enumerate(blks):
                out[b] += blk.T.astype(np.float64) @ mats[b][cols]
                if count:
                    f = blk.reshape(-1).astype(np.float64)
                    norms[b] += float(f @ f)
        done[0] += 1
        report(progress, done[0] / n_pass, "factorising (randomized SVD)")
        return out

    def right(mats: list[np.ndarray]) -> list[np.ndarray]:
        out = [np.zeros((src.cols, m.shape[1])) for m in mats]
        for cols, blks in src.blocks():
            for b, blk in enumerate(blks):
                out[b][cols] = blk.astype(np.float64) @ mats[b]
        done[0] += 1
        report(progress, done[0] / n_pass, "factorising (randomized SVD)")
        return out

    y = left(omega, count=True)
    for _ in range(power):
        z = right([_orth(m) for m in y])
        y = left([_orth(m) for m in z])
    q = [_orth(m) for m in y]
    bt = right(q)
    out = []
    for b, k in enumerate(ks):
        ev, a = np.linalg.eigh(bt[b].T @ bt[b])
        a = a[:, ::-1][:, :k]
        out.append((q[b] @ a, bt[b] @ a, norms[b]))
        del ev
    return out


def save_ubo2014(source: BTF, path: str | os.PathLike[str],
                 components: int | Sequence[int] | None = None, *, kind: Kind = "DFMF",
                 scalar: Literal["float16", "float32"] = "float16", color_model: int = 0,
                 drr: bool = False, version: int = 3, progress: ProgressCallback | None = None,
                 seed: int = 0, **header: Any) -> dict[str, Any]:
    """Write any BTF as a Bonn ``.btf`` with ``components`` per channel (truncated SVD).

    Parameters
    ----------
    source
        Any BTF; 8-bit ("srgb8") values are linearised (``(v / 255) ** 2.2``), since the
        container holds linear radiance.
    path
        The output file (written atomically).
    components
        Components per channel (one int or one per channel), default 64, at most the
        smaller side of the factorised matrix.
    kind
        ``"DFMF"`` (UBO2014, per channel), ``"FMF0"`` or ``"FMF1"`` (one factorisation).
    scalar
        Factor precision (half floats as UBO2014).
    color_model
        0 (store the values) or 11 (log luminance + chrominance ratios; DFMF only,
        values must lie in [0, 1]).
    drr
        Store ``log(x + 1e-5)`` (dynamic range reduction; FMF1 only).
    version
        Common header version (1-4); 3 carries an XML note on the provenance.
    progress
        ``progress(fraction, message)``; may cancel (nothing is written then).
    seed
        Seed of the randomized SVD.
    header
        Other :class:`~ttcore.btf._dfmf.Header` fields (``rotations``, ``heightmap``,
        ``measurement_setup``, ...).

    Returns
    -------
    dict
        ``path``, ``file_bytes``, ``components`` and the factorisation's exact relative
        error per block (``truncation_error``, before the cast to ``scalar``).

    Raises
    ------
    ValueError
        Bad options, or values the chosen colour model or precision cannot hold.
    """
    if not isinstance(source, BTF):
        raise TypeError(f"save_ubo2014 needs a BTF, got {type(source).__name__}")
    if kind not in SIGNATURES:
        raise ValueError(f"kind must be one of {sorted(SIGNATURES)}, got {kind!r}")
    if scalar not in _SCALAR_OF:
        raise ValueError(f"scalar must be 'float16' or 'float32', got {scalar!r}")
    if color_model not in COLOR_MODELS or (color_model and kind != "DFMF"):
        raise ValueError(f"colour model {color_model} cannot be written as {kind} (DFMF "
                         f"takes {sorted(COLOR_MODELS)}, FMF only 0)")
    if drr and kind != "FMF1":
        raise ValueError("dynamic range reduction is stored only by kind 'FMF1'")
    X, Y, C, V, L = source.shape
    if C != 3 and version < 4:
        log.info("%d channels need header version 4 (1-3 imply R, G, B): writing version 4", C)
        version = 4
    if color_model == 11 and C != 3:
        raise ValueError(f"colour model 11 needs 3 channels, the BTF has {C}")
    src = _Source(source, kind, color_model, drr)
    limit = min(src.rows, src.cols)
    ks = [DEFAULT_COMPONENTS] * src.n_blocks if components is None else (
        [int(components)] * src.n_blocks if isinstance(components, (int, np.integer))
        else [int(k) for k in components])
    if len(ks) != src.n_blocks or any(k < 1 for k in ks):
        raise ValueError(f"components must be one int >= 1 or {src.n_blocks} of them, got "
                         f"{components!r}")
    ks = [min(k, limit) for k in ks]
    report(progress, 0.0, f"factorising {source.name} ({ks} components)")
    fact = (_svd_pairs(src.factor_pairs(), ks) if src.fast
            else _svd_streamed(src, ks, scaled(progress, 0.0, 0.9), seed))
    dt = SCALARS[_SCALAR_OF[scalar]]
    us, ws, ss, errs = [], [], [], []
    for u, sxv, norm2 in fact:
        kept = float(np.sum(sxv * sxv))
        errs.append(math.sqrt(max(0.0, norm2 - kept) / norm2) if norm2 > 0 else 0.0)
        u, sxv = balance_powers_of_two([u, sxv], dt)
        us.append(u)
        ws.append(sxv)
        ss.append(np.linalg.norm(sxv, axis=0))
    if version >= 3 and "xml" not in header:
        header["xml"] = (f'<ttbtf source="{source.name}" encoding="{source.encoding}"'
                         f' linearised="{source.encoding == "srgb8"}"/>')
    h = Header(kind=kind, view_angles=_angles(source.views), light_angles=_angles(source.lights),
               width=X, height=Y, version=version, color_model=color_model, drr=drr,
               ext_version=header.pop("ext_version", 2 if kind == "FMF1" else 0),
               scalar_size=_SCALAR_OF[scalar],
               channels=header.pop("channels", ("R", "G", "B") if C == 3 else
                                   tuple(f"C{c}" for c in range(C))), **header)
    report(progress, 0.95, f"writing {Path(path).name}")
    size = write_factors(path, Container(h, tuple(ss), tuple(us), tuple(ws)))
    report(progress, 1.0, f"wrote {Path(path).name}")
    log.info("wrote %s: %s, components %s, truncation errors %s", path, kind, ks, errs)
    return {"path": str(path), "file_bytes": int(size), "components": ks,
            "truncation_error": errs}
