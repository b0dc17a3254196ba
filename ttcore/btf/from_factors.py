"""TT-SVD and Tucker of a factored BTF computed from its factors, never from the dense tensor.

A :class:`~ttcore.btf.factored.FactoredBTF` whose values are linear in its factors
(colour model 0, no dynamic range reduction) is the contraction of two small parts over
the ``K`` stored components (all channels' components side by side)::

    A[x, y, c, v, l] = sum_k  S[x, y, k] * T[k, c, v, l]

with ``S`` the texel factors (``W = S x V`` rows) and ``T`` the direction factors placed
in their channel. For a UBO2014 material (400 x 400 texels, 151 x 151 directions, 64
components a channel) ``S`` holds 3.1e7 values and ``T`` 1.3e7, the dense tensor
1.1e10.

- **TT** (:func:`tt_from_factors`): an exact tensor train of ``A`` is built from ``S``
  and ``T`` (identity core for the first texel axis, ``S`` for the second, an exact TT of
  ``T`` with ``K`` as its left rank), then :meth:`ttcore.TensorTrain.round` truncates it
  to ``eps`` - orthogonalise, then a truncated SVD per bond, exactly the sequence of
  truncations TT-SVD applies to the dense unfoldings. The rounding's discarded energy is
  the exact error against ``A``. The texel pair (x, y) must sit at one end of the mode
  order; other orders would carry every component through the texel cores.
- **Tucker** (:func:`tucker_from_factors`): HOSVD (sequentially truncated, largest mode
  first, the adaptive budget of :func:`ttcore.decompositions.tucker.tucker`) and HOOI,
  every Gram matrix of an unfolding computed from ``S``, ``T`` and the ``K x K`` Grams of
  the other part; the core is ``S'`` times ``T'`` of the projected parts. The error is
  ``sqrt(||A||^2 - ||core||^2) / ||A||`` (orthonormal factors), exact.

:func:`stored_error` measures a stored (e.g. float16) decomposition against ``A``
exactly from inner products; :func:`ttcore.codec.factored.compress_factored` wraps it all
as a :class:`ttcore.codec.CompressedBTF` (the codec sits above the btf layer).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import scipy.linalg

from .. import methods as registry
from .._validate import check_eps, check_memory, check_order
from ..decompositions.tt import TensorTrain
from ..decompositions.tucker import Tucker
from ..progress import ProgressCallback, report, scaled
from .factored import FactoredBTF

__all__ = ["factor_parts", "stored_error", "supported_order", "tt_from_factors",
           "tucker_from_factors"]

log = logging.getLogger(__name__)

#: Singular values below this fraction of the largest are dropped when the exact TT of the
#: direction part is built (their energy, < 1e-26 of the part's, is below float64 noise).
_EXACT_CUTOFF = 1e-13


def factor_parts(src: FactoredBTF) -> tuple[np.ndarray, np.ndarray]:
    """``S`` of shape ``(X, Y, K)`` and ``T`` of shape ``(K, C, V, L)``, float64, such that
    ``A = S . T`` (contracting ``K``).

    Raises
    ------
    NotLinearError
        If the values are not linear in the factors.
    """
    src.check_linear("compressing from the factors")
    xs, ys, cs, vs, ls = src.maps
    st = src._s
    X, Y, C, V, L = src.shape
    tex = (ys[None, :] * st.width + xs[:, None]).reshape(-1)
    dirs = (vs[:, None] * st.n_lights + ls[None, :]).reshape(-1)
    if st.shared:  # one set of components for all channels
        ks, used = [int(st.u[0].shape[1])], [0]
    else:  # each selected stored channel brings its own components
        used = sorted({int(c) for c in cs})
        ks = [int(st.u[c].shape[1]) for c in used]
    K = sum(ks)
    check_memory((X * Y + C * V * L) * K * 8 * 2, "the factor parts of the BTF (float64)")
    s = np.empty((X * Y, K))
    t = np.zeros((K, C, V * L))
    offs = np.cumsum([0, *ks])
    if st.shared:
        s[:] = st.factor("w", 0, tex)
        for j, c in enumerate(cs):
            t[:, j] = st.factor("u", int(c), dirs).T
    else:
        for i, c in enumerate(used):
            s[:, offs[i]:offs[i + 1]] = st.factor("w", c, tex)
            for col in np.flatnonzero(cs == c):
                t[offs[i]:offs[i + 1], col] = st.factor("u", c, dirs).T
    return s.reshape(X, Y, K), t.reshape(K, C, V, L)


def _sq_norm_parts(s: np.ndarray, t: np.ndarray) -> float:
    k = s.shape[-1]
    ps = s.reshape(-1, k).T @ s.reshape(-1, k)
    pt = t.reshape(k, -1) @ t.reshape(k, -1).T
    return float(np.sum(ps * pt))


# ---- TT --------------------------------------------------------------------------------


def supported_order(order: Sequence[int]) -> bool:
    """Whether the TT of this mode order can be built from the factors (x, y at one end)."""
    o = tuple(order)
    return set(o[:2]) == {0, 1} or set(o[3:]) == {0, 1}


def _exact_train(t: np.ndarray) -> list[np.ndarray]:
    """Cores of an exact TT of ``t`` (``K`` x modes) whose first core has left rank ``K``."""
    k, dims = t.shape[0], t.shape[1:]
    cores, cur, r = [], t, k
    for n in dims[:-1]:
        u, sv, vt = np.linalg.svd(cur.reshape(r * n, -1), full_matrices=False)
        keep = max(1, int(np.count_nonzero(sv > sv[0] * _EXACT_CUTOFF))) if sv.size else 1
        cores.append(u[:, :keep].reshape(r, n, keep))
        cur, r = sv[:keep, None] * vt[:keep], keep
    cores.append(cur.reshape(r, dims[-1], 1))
    return cores


def exact_tt(src: FactoredBTF, order: Sequence[int] | None = None) -> TensorTrain:
    """A tensor train equal to the factored BTF (float64, up to float rounding).

    Raises
    ------
    ValueError
        If the texel axes x, y are not the first two or last two of ``order``.
    NotLinearError
        If the values are not linear in the factors.
    """
    perm = check_order(order, 5)
    if not supported_order(perm):
        raise ValueError(
            f"the TT from the factors needs the texel axes x and y at one end of the mode "
            f"order, got {perm}: in between, every stored component would be carried "
            "through the texel cores (ranks of 3 x 400 and more); choose e.g. x,y,c,v,l or "
            "v,l,c,x,y, or decode the values densely")
    rev = set(perm[:2]) != {0, 1}
    seq = perm[::-1] if rev else perm
    s, t = factor_parts(src)
    norm = math.sqrt(_sq_norm_parts(s, t))
    s_ab = s if seq[0] == 0 else s.transpose(1, 0, 2)
    na = s_ab.shape[0]
    t_perm = t.transpose(0, *(m - 1 for m in seq[2:]))  # T's axes are (k, c, v, l)
    cores = [np.eye(na).reshape(1, na, na), np.ascontiguousarray(s_ab), *_exact_train(t_perm)]
    if rev:
        cores = [np.ascontiguousarray(c.transpose(2, 1, 0)) for c in cores[::-1]]
    return TensorTrain(cores, perm, error=0.0, norm=norm, eps=0.0, methods=("exact",))


def tt_from_factors(src: FactoredBTF, eps: float, order: Sequence[int] | None = None,
                    max_rank: int | None = None, progress: ProgressCallback | None = None,
                    *, budget: Literal["adaptive", "uniform"] = "adaptive") -> TensorTrain:
    """TT-SVD of a factored BTF at relative tolerance ``eps``, from its factors.

    Parameters
    ----------
    src
        A linear factored BTF.
    eps
        ``||A - TT|| <= eps ||A||`` unless ``max_rank`` binds.
    order
        Mode order with x, y first or last (default x, y, c, v, l).
    max_rank, budget, progress
        As for :func:`ttcore.tt_svd`.

    Returns
    -------
    TensorTrain
        Float64 cores; ``error`` is the exact relative error against the factored values
        (``error_exact`` True), ``norm`` their norm.
    """
    eps = check_eps(eps)
    report(progress, 0.0, "TT from the factors: exact train")
    exact = exact_tt(src, order)
    log.info("exact TT of %s from the factors: ranks %s", src.shape, exact.ranks)
    rounded = exact.round(eps, max_rank, budget=budget,
                          progress=scaled(progress, 0.2, 1.0))
    return TensorTrain(rounded.cores, exact.order, error=rounded.rounding_error,
                       error_exact=True, norm=exact.norm, rank_capped=rounded.rank_capped,
                       eps=eps, methods=("factors",))


# ---- Tucker ----------------------------------------------------------------------------


def _leading(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvectors and eigenvalues of a symmetric PSD matrix, largest first."""
    lam, vec = scipy.linalg.eigh(g)
    return vec[:, ::-1], np.maximum(lam[::-1], 0.0)


def _project(s: np.ndarray, t: np.ndarray, factors: Sequence[np.ndarray | None],
             skip: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The parts with every mode but ``skip`` multiplied by its factor's transpose."""
    for n, u in enumerate(factors):
        if u is None or n == skip:
            continue
        if n < 2:
            s = np.moveaxis(np.tensordot(u.T, s, axes=(1, n)), 0, n)
        else:
            t = np.moveaxis(np.tensordot(u.T, t, axes=(1, n - 1)), 0, n - 1)
    return s, t


def _mode_gram(s: np.ndarray, t: np.ndarray, n: int) -> np.ndarray:
    """Gram matrix of the mode-``n`` unfolding of ``S . T``."""
    k = s.shape[-1]
    if n < 2:
        pt = t.reshape(k, -1) @ t.reshape(k, -1).T
        sn = np.moveaxis(s, n, 0)
        return sn.reshape(sn.shape[0], -1) @ (sn @ pt).reshape(sn.shape[0], -1).T
    ps = s.reshape(-1, k).T @ s.reshape(-1, k)
    tn = np.moveaxis(t, n - 1, 0)  # (n_n, ..., k, ...) with k moved to axis 1
    mt = np.moveaxis((ps @ t.reshape(k, -1)).reshape(t.shape), n - 1, 0)
    return tn.reshape(tn.shape[0], -1) @ mt.reshape(tn.shape[0], -1).T


def tucker_from_factors(src: FactoredBTF, ranks: int | Sequence[int] | None = None,
                        eps: float | None = None, iters: int = 3,
                        progress: ProgressCallback | None = None) -> Tucker:
    """Tucker (HOSVD + HOOI, the seed paper's N-SVD) of a factored BTF from its factors.

    Parameters
    ----------
    src
        A linear factored BTF.
    ranks, eps
        Exactly one: per-mode ranks (an int for all), or a relative tolerance for the
        sequentially truncated HOSVD (HOOI only lowers the error after it).
    iters
        HOOI iterations.
    progress
        ``progress(fraction, message)``; may cancel.

    Returns
    -------
    Tucker
        Float64 orthonormal factors and core; ``error`` exact against the factored values.
    """
    if (ranks is None) == (eps is None):
        raise ValueError(f"give exactly one of ranks and eps; got ranks={ranks!r}, eps={eps!r}")
    shape = src.shape
    if ranks is not None:
        rk = [int(ranks)] * 5 if isinstance(ranks, (int, np.integer)) else [int(r) for r in ranks]
        if len(rk) != 5 or min(rk) < 1:
            raise ValueError(f"ranks must be an int or 5 ints >= 1, got {ranks!r}")
        rk = [min(r, n) for r, n in zip(rk, shape, strict=True)]
    if eps is not None:
        eps = check_eps(eps)
    s0, t0 = factor_parts(src)
    norm2 = _sq_norm_parts(s0, t0)
    order = sorted(range(5), key=lambda n: (-shape[n], n))
    found: dict[int, np.ndarray] = {}
    budget = (eps or 0.0) ** 2 * norm2
    s, t = s0, t0
    for j, n in enumerate(order):
        report(progress, 0.4 * j / 5, f"HOSVD from the factors: mode {n}")
        vec, lam = _leading(_mode_gram(s, t, n))
        if ranks is None:
            tail = np.concatenate([np.cumsum(lam[::-1])[::-1], [0.0]])
            r = max(1, int(np.argmax(tail <= budget / (5 - j))))
            budget = max(0.0, budget - float(tail[r]))
        else:
            r = rk[n]
        found[n] = np.ascontiguousarray(vec[:, :r])
        s, t = _project(s, t, [found[n] if m == n else None for m in range(5)])
    factors = [found[n] for n in range(5)]
    errors = [_error(norm2, s, t)]
    for it in range(iters):
        new = list(factors)
        for j, n in enumerate(order):
            report(progress, 0.4 + 0.5 * (it + j / 5) / max(1, iters), f"HOOI {it + 1}: mode {n}")
            sp, tp = _project(s0, t0, new, skip=n)
            new[n] = np.ascontiguousarray(_leading(_mode_gram(sp, tp, n))[0][:, :new[n].shape[1]])
        s_new, t_new = _project(s0, t0, new)
        err = _error(norm2, s_new, t_new)
        if err <= errors[-1]:
            factors, s, t = new, s_new, t_new
        errors.append(min(err, errors[-1]))
    k = s.shape[-1]
    core_shape = (*s.shape[:2], *t.shape[1:])
    check_memory(math.prod(core_shape) * 8 * 2, f"the Tucker core {core_shape}")
    core = (s.reshape(-1, k) @ t.reshape(k, -1)).reshape(core_shape)
    report(progress, 1.0, "Tucker from the factors: done")
    return Tucker(core, factors, error=errors[-1],
                  errors_per_iteration=errors, norm=math.sqrt(norm2))


def _error(norm2: float, s: np.ndarray, t: np.ndarray) -> float:
    return math.sqrt(max(0.0, norm2 - _sq_norm_parts(s, t)) / norm2) if norm2 > 0 else 0.0


# ---- exact errors and the codec's result ---------------------------------------------------


def stored_error(src: FactoredBTF, dec: TensorTrain | Tucker,
                 exact: TensorTrain | None = None) -> float:
    """``||A - dec|| / ||A||`` exactly (float64 inner products), for any storage dtype.

    ``||A - B||^2 = ||A||^2 - 2 <A, B> + ||B||^2``: for a TT, ``<A, B>`` is the inner
    product of ``B`` with the exact TT of ``A``; for a Tucker, the factored parts are
    projected on ``B``'s factors and contracted with its core.
    """
    if isinstance(dec, TensorTrain):
        ex = exact if exact is not None else exact_tt(src, dec.order)
        b = dec.astype(np.float64)
        aa, ab, bb = ex.dot(ex), ex.dot(b), b.dot(b)
    elif isinstance(dec, Tucker):
        s, t = factor_parts(src)
        aa = _sq_norm_parts(s, t)
        fac = [np.asarray(f, np.float64) for f in dec.factors]
        core = np.asarray(dec.core, np.float64)
        sp, tp = _project(s, t, fac)
        k = sp.shape[-1]
        ab = float(np.sum(core.reshape(-1) * (sp.reshape(-1, k) @ tp.reshape(k, -1)).reshape(-1)))
        c2 = core
        for n, f in enumerate(fac):
            c2 = np.moveaxis(np.tensordot(f.T @ f, c2, axes=(1, n)), 0, n)
        bb = float(np.sum(core * c2))
    else:
        raise TypeError(f"stored_error takes a TensorTrain or Tucker, got {type(dec).__name__}")
    return math.sqrt(max(0.0, aa - 2 * ab + bb) / aa) if aa > 0 else 0.0


# ---- the TT's and the Tucker's algorithms from the factors, in the registry of methods ------


def _tt(src: FactoredBTF, *, eps: float | None, ranks: int | Sequence[int] | None,
        order: Sequence[int], progress: ProgressCallback | None,
        budget: Literal["adaptive", "uniform"] = "adaptive") -> tuple[TensorTrain, dict[str, Any]]:
    if ranks is not None and not isinstance(ranks, (int, np.integer)):
        raise ValueError(f"TT ranks are one rank cap (an int), got {ranks!r}")
    cap = None if ranks is None else int(ranks)
    dec = tt_from_factors(src, 0.0 if eps is None else eps, order, cap, progress, budget=budget)
    return dec, {"ranks": cap, "budget": budget}


def _tucker(src: FactoredBTF, *, eps: float | None, ranks: int | Sequence[int] | None,
            order: Sequence[int], progress: ProgressCallback | None,
            iters: int = 3) -> tuple[Tucker, dict[str, Any]]:
    """Its Tucker (the mode order does not matter)."""
    dec = tucker_from_factors(src, ranks=ranks, eps=None if ranks is not None else eps,
                              iters=iters, progress=progress)
    given = ranks if ranks is None or isinstance(ranks, (int, np.integer)) else [
        int(r) for r in ranks]
    return dec, {"ranks": given, "iters": int(iters)}


registry.register_from_factors(TensorTrain.method,
                               registry.FromFactors(_tt, stored_error, ("budget",)))
registry.register_from_factors(Tucker.method,
                               registry.FromFactors(_tucker, stored_error, ("iters",)))
