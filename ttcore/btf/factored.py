"""A BTF held as factors and decoded on demand: :class:`FactoredBTF`.

Bonn's ``.btf`` files store a BTF factorised per colour channel: channel ``c`` of texel
``p`` under the direction pair ``q`` is ``sum_k W_c[p, k] U_c[q, k]`` (``W = S x V``),
followed by an optional colour model and dynamic range reduction. A
:class:`FactoredBTF` keeps those factors (memory-mapped from the file) and decodes
what is asked for: single values, fibres, slices, or - memory permitting - the whole
array. It is both

- a :class:`~ttcore.Decomposition` (``evaluate``, ``fibers``, ``grouped_fibers``,
  ``slice``...), so renderers and timers treat it like a compressed BTF, and
- the ``data`` of a :class:`~ttcore.btf.BTF`: it has ``shape`` and ``dtype`` (float32),
  ``a[...]`` with integers decodes (``a[:, :, :, v, l]`` is an image, ``a[x, y]`` the
  colours of a texel over all directions), ``a[...]`` with slices or index arrays only
  returns another lazy view (a crop), and ``numpy.asarray(a)`` decodes everything
  after checking that it fits in memory.

Index conventions are ttcore's (x, y, c, v, l) with ``y`` the image row from the top;
the file counts rows from the bottom (as the reference reader, which flips them).

Colour models (the reference reader's, in float32): 0 - the channels are the values;
11 - the channels hold ``log Y``, ``U / Y`` and ``V / Y``: ``Y = exp(c0) - 1e-5``,
``U = c1 Y + 1e-5``, ``V = c2 Y + 1e-5``, then the YUV-to-RGB matrix and a clamp to
[0, 1]. Dynamic range reduction then applies ``exp(x) - 1e-5``. Values are linear in
the factors only with model 0 and no reduction (:attr:`FactoredBTF.linear`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from .._validate import check_indices, check_memory
from ..decompositions.base import Decomposition
from ..progress import ProgressCallback, report
from .dataset import LazyArray

__all__ = ["COLOR_MODELS", "FactoredBTF", "NotLinearError"]

log = logging.getLogger(__name__)

#: Colour models this decoder implements, with a one-line description.
COLOR_MODELS: dict[int, str] = {0: "channels are the values (linear)",
                                11: "log luminance with U/Y, V/Y chrominance (nonlinear)"}
_EPS = np.float32(1e-5)
_YUV2RGB = np.array([[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]],
                    dtype=np.float32)
#: Decodes needing more bytes than this are checked against the available memory first.
_CHECK_ABOVE = 1 << 26
#: Decoded values per block when streaming over a whole BTF.
_BLOCK_VALUES = 1 << 24


class NotLinearError(ValueError):
    """The stored values are not linear in the factors, so a factor-based algorithm would be
    wrong (the message says why and what to do instead)."""


@dataclass(eq=False)
class _Store:
    """The factors as held in the file, the float32 working copies and per-view statistics."""

    u: tuple[np.ndarray, ...]  # per file channel: (V * L, k_c), maybe a strided view
    w: tuple[np.ndarray, ...]  # per file channel: (width * height, k_c), maybe shared
    width: int
    height: int
    n_views: int
    n_lights: int
    color_model: int
    drr: bool
    shared: bool  # one factorisation for all channels (FMF): w[c] is one array
    u32: dict[int, np.ndarray] = field(default_factory=dict)
    w32: dict[int, np.ndarray] = field(default_factory=dict)
    stats: dict[Any, dict[str, float]] = field(default_factory=dict)

    @property
    def n_channels(self) -> int:
        return len(self.u)

    def factor(self, which: str, c: int, rows: np.ndarray | None) -> np.ndarray:
        """Rows of ``u``/``w`` of channel ``c`` as float32 (all rows when ``rows`` is None)."""
        cache = self.u32 if which == "u" else self.w32
        src = self.u[c] if which == "u" else self.w[c]
        full = cache.get(id(src) if which == "w" and self.shared else c)
        # np.take: a row gather several times faster than fancy indexing (measured)
        if full is None:
            if rows is not None and which == "w":  # W is large: gather only these rows
                return np.take(src, rows, axis=0).astype(np.float32)
            # U (direction pairs x k) is small: one float32 copy serves every later query
            full = self.warm(which, c)
        return full if rows is None else np.take(full, rows, axis=0)

    def warm(self, which: str, c: int) -> np.ndarray:
        cache = self.u32 if which == "u" else self.w32
        src = self.u[c] if which == "u" else self.w[c]
        key = id(src) if which == "w" and self.shared else c
        if key not in cache:
            check_memory(src.shape[0] * src.shape[1] * 4, "a float32 copy of the BTF factors")
            cache[key] = np.ascontiguousarray(src, dtype=np.float32)
        return cache[key]


def _post(vals: np.ndarray, model: int, drr: bool) -> np.ndarray:
    """Apply the colour model and dynamic range reduction to ``(C, ...)`` float32 values."""
    if model == 11:
        y = np.exp(vals[0]) - _EPS
        yuv = np.stack([y, vals[1] * y + _EPS, vals[2] * y + _EPS])
        vals = np.clip(np.tensordot(_YUV2RGB, yuv, axes=(1, 0)), 0.0, 1.0).astype(np.float32)
    elif model != 0:
        raise ValueError(f"colour model {model} is not supported (known: "
                         f"{', '.join(map(str, COLOR_MODELS))})")
    if drr:
        vals = np.exp(vals) - _EPS
    return vals


def _is_range(idx: np.ndarray, n: int) -> bool:
    """Whether ``idx`` is ``0, 1, ..., n - 1``."""
    return idx.size == n and bool(np.all(idx == np.arange(n)))


def _as_index(sel: Any, n: int, axis: str) -> np.ndarray | int:
    """An int (a fixed index) or an index array for one axis, validated."""
    if isinstance(sel, (int, np.integer)) and not isinstance(sel, bool):
        i = int(sel) + (n if sel < 0 else 0)
        if not 0 <= i < n:
            raise IndexError(f"index {sel} is out of range for axis {axis} of size {n}")
        return i
    if isinstance(sel, slice):
        return np.arange(n)[sel]
    a = np.asarray(sel)
    if a.dtype == np.bool_:
        if a.shape != (n,):
            raise IndexError(f"a boolean mask for axis {axis} needs {n} entries, got {a.shape}")
        return np.flatnonzero(a)
    if a.ndim != 1 or not np.issubdtype(a.dtype, np.integer):
        raise IndexError(f"axis {axis} takes an int, a slice or a 1-d integer array, got {sel!r}")
    a = np.where(a < 0, a + n, a)
    if a.size and (a.min() < 0 or a.max() >= n):
        raise IndexError(f"an index on axis {axis} is out of range for size {n}")
    return a.astype(np.intp)


class FactoredBTF(Decomposition, LazyArray):
    """A BTF decoded on demand from per-channel factors (see the module docstring).

    Parameters
    ----------
    u, w
        Per channel: ``U_c`` of shape ``(n_views * n_lights, k_c)`` (rows ``view *
        n_lights + light``) and ``W_c = S x V`` of shape ``(width * height, k_c)``
        (rows ``row_from_bottom * width + x``). Any float dtype; memory maps are fine.
        With ``shared``, ``w`` holds one array used by every channel.
    width, height, n_views, n_lights
        The stored sizes.
    color_model, drr
        How channel values become radiance (see the module docstring).
    maps
        ``(xs, ys, cs, vs, ls)``: for each axis of this view the stored index of each
        entry (``ys`` in stored rows, counted from the bottom); default: everything.

    Attributes
    ----------
    linear : bool
        Whether the values are linear in the factors (colour model 0, no reduction).
    """

    method = "factored"

    def __init__(self, u: Sequence[np.ndarray], w: Sequence[np.ndarray], *, width: int,
                 height: int, n_views: int, n_lights: int, color_model: int = 0,
                 drr: bool = False, shared: bool = False,
                 maps: Sequence[np.ndarray] | None = None, _store: _Store | None = None
                 ) -> None:
        if _store is None:
            u, w = tuple(u), tuple(w)
            if shared and len(w) == 1:
                w = w * len(u)
            if not u or len(u) != len(w):
                raise ValueError(f"one U and one W per channel are needed, got {len(u)} and "
                                 f"{len(w)}")
            for c, (uc, wc) in enumerate(zip(u, w, strict=True)):
                if (uc.ndim != 2 or wc.ndim != 2 or uc.shape[1] != wc.shape[1]
                        or uc.shape[0] != n_views * n_lights or wc.shape[0] != width * height
                        or uc.shape[1] < 1):
                    raise ValueError(
                        f"channel {c}: U must be ({n_views * n_lights}, k) and W "
                        f"({width * height}, k) with k >= 1, got {uc.shape} and {wc.shape}")
            if color_model not in COLOR_MODELS:
                raise ValueError(f"colour model {color_model} is not supported (known: "
                                 f"{', '.join(map(str, COLOR_MODELS))})")
            if color_model == 11 and len(u) != 3:
                raise ValueError(f"colour model 11 needs 3 channels, got {len(u)}")
            _store = _Store(u, w, int(width), int(height), int(n_views), int(n_lights),
                            int(color_model), bool(drr), bool(shared))
        self._s = _store
        s = _store
        if maps is None:
            maps = (np.arange(s.width), s.height - 1 - np.arange(s.height),
                    np.arange(s.n_channels), np.arange(s.n_views), np.arange(s.n_lights))
        self._maps = tuple(np.asarray(m, dtype=np.intp) for m in maps)
        self._grid: tuple[np.ndarray, np.ndarray] | None = None
        for m in self._maps:
            m.setflags(write=False)
        if any(m.size == 0 for m in self._maps):
            raise ValueError(f"a factored BTF view selects nothing: shape {self.shape}")

    # ---- description ----------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int, int, int]:
        return tuple(int(m.size) for m in self._maps)  # type: ignore[return-value]

    @property
    def dtype(self) -> np.dtype:
        """Dtype of decoded values (float32)."""
        return np.dtype(np.float32)

    @property
    def itemsize(self) -> int:
        """Bytes of one decoded value (``size * itemsize`` is the decoded size;
        :meth:`nbytes` counts the stored factors, as for every decomposition)."""
        return 4

    @property
    def ranks(self) -> tuple[int, ...]:
        """Components per stored channel."""
        return tuple(int(u.shape[1]) for u in self._s.u)

    @property
    def n_params(self) -> int:
        s = self._s
        w = sum(x.size for x in ({id(a): a for a in s.w}.values()))
        return int(sum(u.size for u in s.u) + w)

    @property
    def color_model(self) -> int:
        return self._s.color_model

    @property
    def drr(self) -> bool:
        return self._s.drr

    @property
    def linear(self) -> bool:
        return self._s.color_model == 0 and not self._s.drr

    @property
    def factor_dtype(self) -> np.dtype:
        """Dtype of the stored factors."""
        return np.dtype(self._s.u[0].dtype)

    @property
    def maps(self) -> tuple[np.ndarray, ...]:
        """Stored index of every entry of each axis (x, y from the bottom, c, v, l)."""
        return self._maps

    def check_linear(self, what: str = "this algorithm") -> None:
        """Raise :class:`NotLinearError` unless the values are linear in the factors."""
        reasons = []
        if self._s.color_model != 0:
            reasons.append(f"colour model {self._s.color_model} "
                           f"({COLOR_MODELS[self._s.color_model]})")
        if self._s.drr:
            reasons.append("dynamic range reduction (exp(x) - 1e-5)")
        if reasons:
            raise NotLinearError(
                f"{what} works on the stored factors, but the values are not linear in them: "
                f"{' and '.join(reasons)}; decode the values densely instead (in chunks for "
                "a full-size material)")

    def __repr__(self) -> str:
        return (f"FactoredBTF(shape={self.shape}, components={self.ranks}, "
                f"color_model={self.color_model}, drr={self.drr}, {self.factor_dtype})")

    # ---- views ------------------------------------------------------------------------
    def view(self, xs: Any = None, ys: Any = None, cs: Any = None, vs: Any = None,
             ls: Any = None) -> FactoredBTF:
        """A lazy sub-view: each argument selects entries of an axis (slice or index array)."""
        maps = []
        for m, sel, ax in zip(self._maps, (xs, ys, cs, vs, ls), "xycvl", strict=True):
            if sel is None:
                maps.append(m)
                continue
            idx = _as_index(sel, m.size, ax)
            maps.append(m[np.atleast_1d(idx)])
        return self._with_maps(maps)

    def __getitem__(self, key: Any) -> np.ndarray | FactoredBTF:
        if not isinstance(key, tuple):
            key = (key,)
        if any(k is Ellipsis for k in key):
            i = next(j for j, k in enumerate(key) if k is Ellipsis)
            key = key[:i] + (slice(None),) * (5 - len(key) + 1) + key[i + 1:]
        if len(key) > 5:
            raise IndexError(f"too many indices for a 5-axis BTF: {len(key)}")
        key = key + (slice(None),) * (5 - len(key))
        sel = [_as_index(k, n, ax) for k, n, ax in zip(key, self.shape, "xycvl", strict=True)]
        fixed = {a: i for a, i in enumerate(sel) if isinstance(i, int)}
        keep = [None if isinstance(i, int) or (isinstance(k, slice) and k == slice(None))
                else i for i, k in zip(sel, key, strict=True)]
        sub = self if all(k is None for k in keep) else self.view(*keep)
        return sub.slice(fixed) if fixed else sub

    def __array__(self, dtype: DTypeLike | None = None, copy: bool | None = None
                  ) -> np.ndarray:
        if copy is False:
            raise ValueError("a FactoredBTF is decoded on demand: an array needs a copy")
        out = self.full()
        return out if dtype is None else out.astype(dtype, copy=False)

    # ---- decoding ---------------------------------------------------------------------
    def _grids(self) -> tuple[np.ndarray, np.ndarray]:
        """Stored texel of every (x, y) and stored direction pair of every (v, l), cached."""
        if self._grid is None:
            xs, ys, _, vs, ls = self._maps
            self._grid = (ys[None, :] * self._s.width + xs[:, None],
                          vs[:, None] * self._s.n_lights + ls[None, :])
        return self._grid

    def _texels(self, xi: np.ndarray, yi: np.ndarray) -> np.ndarray:
        return self._maps[1][yi] * self._s.width + self._maps[0][xi]

    def _dirs(self, vi: np.ndarray, li: np.ndarray) -> np.ndarray:
        return self._maps[3][vi] * self._s.n_lights + self._maps[4][li]

    def _stored_channels(self, fixed_c: int | None) -> list[int]:
        if self._s.color_model != 0 or fixed_c is None:
            return list(range(self._s.n_channels))
        return [int(self._maps[2][fixed_c])]

    def _pointwise(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """All stored channels at ``M`` (texel, direction) pairs, post-processed: ``(C, M)``."""
        s = self._s
        out = np.empty((s.n_channels, p.size), dtype=np.float32)
        for c in range(s.n_channels):
            out[c] = np.einsum("mk,mk->m", s.factor("w", c, p), s.factor("u", c, q))
        return _post(out, s.color_model, s.drr)

    def _block(self, p: np.ndarray, q: np.ndarray, channels: Sequence[int]) -> np.ndarray:
        """``(len(channels), |p|, |q|)`` raw channel values (before the colour model)."""
        s = self._s
        out = np.empty((len(channels), p.size, q.size), dtype=np.float32)
        for i, c in enumerate(channels):
            # small selections: gather factor rows first; large ones: multiply all, then pick
            all_p, all_q = 4 * p.size >= s.w[c].shape[0], 4 * q.size >= s.u[c].shape[0]
            prod = s.factor("w", c, None if all_p else p) @ s.factor("u", c, None if all_q
                                                                       else q).T
            if all_p and not _is_range(p, s.w[c].shape[0]):
                prod = prod[p]
            if all_q and not _is_range(q, s.u[c].shape[0]):
                prod = prod[:, q]
            out[i] = prod
        return out

    def evaluate(self, indices: ArrayLike) -> np.ndarray:
        idx = check_indices(indices, self.shape)
        vals = self._pointwise(self._texels(idx[:, 0], idx[:, 1]), self._dirs(idx[:, 3], idx[:, 4]))
        return vals[self._maps[2][idx[:, 2]], np.arange(idx.shape[0])]

    def fibers(self, indices: ArrayLike, axis: int) -> np.ndarray:
        idx = self._fibre_indices(indices, axis)
        n = self.shape[axis]
        if axis == 2:
            vals = self._pointwise(self._texels(idx[:, 0], idx[:, 1]),
                                   self._dirs(idx[:, 3], idx[:, 4]))
            return np.ascontiguousarray(vals[self._maps[2]].T)
        rep = np.repeat(idx, n, axis=0)
        rep[:, axis] = np.tile(np.arange(n), idx.shape[0])
        return self.evaluate(rep).reshape(idx.shape[0], n)

    def slice(self, fixed: Mapping[int, int]) -> np.ndarray:
        fixed = {int(a): int(i) for a, i in fixed.items()}
        if any(a not in range(5) for a in fixed):
            raise ValueError(f"fixed axes must be 0..4, got {sorted(fixed)}")
        check_indices([[fixed.get(a, 0) for a in range(5)]], self.shape)
        sel = [slice(fixed[a], fixed[a] + 1) if a in fixed else slice(None) for a in range(5)]
        shape = [1 if a in fixed else n for a, n in enumerate(self.shape)]
        pg, qg = self._grids()
        p, q = pg[sel[0], sel[1]].reshape(-1), qg[sel[3], sel[4]].reshape(-1)
        fixed_c = fixed.get(2)
        chans = self._stored_channels(fixed_c)
        need = 3 * len(chans) * p.size * q.size * 4
        if need > _CHECK_ABOVE:  # small parts: not worth asking the OS each time
            check_memory(need, f"decoding a {tuple(shape)} part of a factored BTF")
        vals = _post(self._block(p, q, chans), self._s.color_model, self._s.drr)
        if len(chans) == 1:
            vals = vals[[0] if fixed_c is not None else self._maps[2]]
        else:
            vals = vals[self._maps[2][sel[2]]]
        out = vals.reshape(shape[2], shape[0], shape[1], shape[3], shape[4])
        out = out.transpose(1, 2, 0, 3, 4)
        keep = tuple(0 if a in fixed else slice(None) for a in range(5))
        return np.ascontiguousarray(out[keep])

    def full(self, max_bytes: int | None = None) -> np.ndarray:
        """Decode everything (refused when it would not fit; see :meth:`Decomposition.full`)."""
        need = self.size * self.itemsize
        if max_bytes is not None and need > max_bytes:
            from .._validate import InsufficientMemoryError

            raise InsufficientMemoryError(
                f"decoding the whole {self.shape} BTF needs {need / 2**30:.2f} GiB, more "
                f"than the {max_bytes / 2**30:.2f} GiB allowed; decode slices instead")
        check_memory(need, f"decoding the whole {self.shape} BTF")
        out = np.empty(self.shape, dtype=np.float32)
        for x0, x1, blk in self.blocks():
            out[x0:x1] = blk
        return out

    def blocks(self, progress: ProgressCallback | None = None, values: int = _BLOCK_VALUES):
        """Yield ``(x0, x1, block)``: the decoded ``(x1 - x0, Y, C, V, L)`` slabs in order."""
        nx, ny, nc, nv, nl = self.shape
        step = max(1, values // max(1, ny * nc * nv * nl))
        pg, qg = self._grids()
        q = qg.reshape(-1)
        chans = self._stored_channels(None)
        for x0 in range(0, nx, step):
            report(progress, x0 / nx, "decoding the factored BTF")
            x1 = min(nx, x0 + step)
            p = pg[x0:x1]
            vals = _post(self._block(p.reshape(-1), q, chans), self._s.color_model,
                         self._s.drr)[self._maps[2]]
            yield x0, x1, vals.reshape(nc, x1 - x0, ny, nv, nl).transpose(1, 2, 0, 3, 4)
        report(progress, 1.0, "decoded the factored BTF")

    def warm_up(self) -> None:
        """Build the float32 copies of the factors now (slices then run on BLAS at once)."""
        for c in range(self._s.n_channels):
            self._s.warm("u", c)
            self._s.warm("w", c)

    # ---- statistics -------------------------------------------------------------------
    def statistics(self, progress: ProgressCallback | None = None) -> dict[str, float]:
        """Maximum and minimum of the finite decoded values and the non-finite count.

        One streamed pass over everything (the cost of decoding the whole BTF, in blocks);
        cached per view.
        """
        key = tuple(m.tobytes() for m in self._maps)
        got = self._s.stats.get(key)
        if got is None:
            hi, lo, bad = -math.inf, math.inf, 0
            for _, _, blk in self.blocks(progress):
                b_hi, b_lo = float(blk.max()), float(blk.min())
                if not (math.isfinite(b_hi) and math.isfinite(b_lo)):  # NaN or inf inside
                    fin = np.isfinite(blk)
                    bad += int(blk.size - np.count_nonzero(fin))
                    b_hi = float(np.max(blk, where=fin, initial=-math.inf))
                    b_lo = float(np.min(blk, where=fin, initial=math.inf))
                hi, lo = max(hi, b_hi), min(lo, b_lo)
            got = {"max": hi, "min": lo, "nonfinite": bad}
            self._s.stats[key] = got
        return dict(got)

    @property
    def peak(self) -> float:
        """The data maximum (exact: one streamed decoding pass the first time, then cached)."""
        return float(self.statistics()["max"])

    def max(self, *args: Any, **kwargs: Any) -> float:
        """``numpy.max`` of the decoded values (no axis or out arguments)."""
        if any(v is not None for v in (*args, *kwargs.values())):
            raise TypeError("a FactoredBTF's max() takes no axis or out")
        return self.peak

    def display_peak(self, samples: int = 16) -> float:
        """A quick display scale: the largest value of ``samples`` images spread over the
        directions (not the data maximum; :attr:`peak` is)."""
        _, _, _, nv, nl = self.shape
        pairs = np.linspace(0, nv * nl - 1, min(samples, nv * nl)).round().astype(int)
        top = max(float(np.max(self.slice({3: int(i // nl), 4: int(i % nl)}))) for i in pairs)
        return top if top > 0 else 1.0

    def nonfinite_factors(self) -> int:
        """How many stored factor values are NaN or infinite (a cheap scan of the file)."""
        bad = 0
        seen = set()
        for a in (*self._s.u, *self._s.w):
            if id(a) in seen:
                continue
            seen.add(id(a))
            for r in range(0, a.shape[0], 1 << 16):
                bad += int(np.count_nonzero(~np.isfinite(a[r:r + (1 << 16)])))
        return bad

    # ---- Decomposition bookkeeping ----------------------------------------------------
    def ops_per_texel(self, colour_axis: int = 2) -> int:
        """Sums plus products of the dot products for one texel (colour model not counted)."""
        return int(sum(2 * k - 1 for k in self.ranks))

    def astype(self, dtype: DTypeLike) -> FactoredBTF:
        """The same view with the factors converted to ``dtype`` in memory."""
        dt = np.dtype(dtype)
        s = self._s
        check_memory(self.n_params * dt.itemsize, f"a {dt} copy of the factors")
        conv: dict[int, np.ndarray] = {}

        def cast(a: np.ndarray) -> np.ndarray:
            if id(a) not in conv:
                conv[id(a)] = np.ascontiguousarray(a, dtype=dt)
            return conv[id(a)]

        out = FactoredBTF([cast(u) for u in s.u], [cast(w) for w in s.w], width=s.width,
                          height=s.height, n_views=s.n_views, n_lights=s.n_lights,
                          color_model=s.color_model, drr=s.drr, shared=s.shared)
        return out._with_maps(self._maps)

    def _with_maps(self, maps: Sequence[np.ndarray]) -> FactoredBTF:
        return FactoredBTF((), (), width=0, height=0, n_views=0, n_lights=0, maps=maps,
                           _store=self._s)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        s = self._s
        meta = {"method": self.method, "shape": list(self.shape), "components": list(self.ranks),
                "width": s.width, "height": s.height, "n_views": s.n_views,
                "n_lights": s.n_lights, "color_model": s.color_model, "drr": s.drr}
        arrays = {f"map_{a}": m for a, m in zip("xycvl", self._maps, strict=True)}
        for c in range(s.n_channels):
            arrays[f"u{c}"] = np.asarray(s.u[c])
            arrays[f"w{c}"] = np.asarray(s.w[c])
        return meta, arrays

    @classmethod
    def from_arrays(cls, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
                    ) -> FactoredBTF:
        try:
            n = len(meta["components"])
            u = [arrays[f"u{c}"] for c in range(n)]
            w = [arrays[f"w{c}"] for c in range(n)]
            maps = [arrays[f"map_{a}"] for a in "xycvl"]
            out = cls(u, w, width=int(meta["width"]), height=int(meta["height"]),
                      n_views=int(meta["n_views"]), n_lights=int(meta["n_lights"]),
                      color_model=int(meta["color_model"]), drr=bool(meta["drr"]))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"a factored BTF record lacks {exc}") from None
        limits = (out._s.width, out._s.height, n, out._s.n_views, out._s.n_lights)
        for m, lim, ax in zip(maps, limits, "xycvl", strict=True):
            m = np.asarray(m)
            if m.ndim != 1 or m.size == 0 or m.min() < 0 or m.max() >= lim:
                raise ValueError(f"the index map of axis {ax} does not fit {lim} entries")
        view = out._with_maps(maps)
        if list(view.shape) != [int(v) for v in meta.get("shape", view.shape)]:
            raise ValueError(f"shape {meta.get('shape')} does not match the maps {view.shape}")
        return view
