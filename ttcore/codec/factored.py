"""Compression of BTFs decoded on demand (a ``.btf`` file's factors): the codec's side.

The algorithms live with the data they read (:mod:`ttcore.btf.from_factors`: TT-SVD and
Tucker from the factors, the exact error of a stored result); this module wraps them as a
:class:`~ttcore.codec.CompressedBTF` with the codec's metrics, and tells
:func:`ttcore.codec.compress` what to do with a lazily decoded BTF (:func:`lazy_plan`).
It sits in the codec because the btf layer may not import the codec.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from .. import methods as registry
from .._validate import InsufficientMemoryError
from ..btf.dataset import BTF
from ..btf.factored import FactoredBTF, NotLinearError
from ..btf.from_factors import supported_order
from ..methods import DEFAULT_EPS
from ..progress import ProgressCallback, report, scaled
from .measurement import time_random_access
from .order import auto_order, candidate_orders, parse_order
from .result import CompressedBTF

__all__ = ["DecodeTooLargeError", "compress_factored", "lazy_plan"]

log = logging.getLogger(__name__)


class DecodeTooLargeError(NotLinearError, InsufficientMemoryError):
    """A lazily decoded BTF that can be compressed neither from its factors nor densely in
    memory. Still an :class:`~ttcore.InsufficientMemoryError`, so a caller with a streamed
    path (the CLI: :mod:`ttcore.scale` through a chunked store) takes that instead."""


def _check(btf: BTF, method: str, storage: str) -> FactoredBTF:
    src = btf.data
    if not isinstance(src, FactoredBTF):
        raise TypeError(f"compress_factored needs a BTF held as factors, got "
                        f"{type(src).__name__} data")
    src.check_linear(f"{method.upper()} from the factors")
    if storage not in ("float16", "float32"):
        raise ValueError(f"storage must be 'float16' or 'float32', got {storage!r}")
    if registry.from_factors(method) is None:
        raise ValueError(f"method must be "
                         f"{' or '.join(map(repr, registry.from_factors_names()))}, got "
                         f"{method!r}")
    bad = src.nonfinite_factors()
    if bad:
        raise ValueError(f"BTF {btf.name!r} has {bad} NaN or infinite factor values; nothing "
                         "was compressed")
    return src


def _order(btf: BTF, method: str, eps: float | None, order: Any,
           progress: ProgressCallback | None, settings: dict[str, Any]) -> tuple[int, ...]:
    perm: Any = parse_order(order)
    if perm == "auto":
        if not registry.get(method).order_sensitive:
            perm = (0, 1, 2, 3, 4)
        else:
            if eps is None:
                raise ValueError("order='auto' compares orders at the same eps; give eps")
            cands = [c for c in candidate_orders() if supported_order(c)]
            perm, trials = auto_order(btf, eps, cands, progress=scaled(progress, 0.0, 0.05))
            settings["auto_order"] = trials
    settings["order"] = ",".join("xycvl"[k] for k in perm)
    return tuple(perm)


def _decompose(src: FactoredBTF, method: str, eps: float | None, ranks: Any,
               perm: tuple[int, ...], iters: int, budget: Literal["adaptive", "uniform"],
               progress: ProgressCallback | None, settings: dict[str, Any]) -> Any:
    how = registry.from_factors(method)
    assert how is not None  # _check refused the others
    options = {k: v for k, v in (("iters", iters), ("budget", budget)) if k in how.options}
    dec, own = how.compress(src, eps=eps, ranks=ranks, order=perm, progress=progress, **options)
    settings.update(own)
    return dec


def _peak(btf: BTF, src: FactoredBTF, peak: float | None) -> tuple[float, str]:
    if peak is not None:
        return float(peak), "given"
    pk, kind = btf.peak, btf.peak_kind
    if src.statistics()["nonfinite"]:
        raise ValueError(f"BTF {btf.name!r} decodes to NaN or infinite values")
    return pk, kind


def compress_factored(btf: BTF, method: str | None = None,
                      eps: float | None = None, ranks: int | Sequence[int] | None = None,
                      order: str | Sequence[int | str] | None = None,
                      storage: Literal["float16", "float32"] = "float16",
                      progress: ProgressCallback | None = None, *, iters: int = 3,
                      budget: Literal["adaptive", "uniform"] = "adaptive",
                      peak: float | None = None) -> CompressedBTF:
    """Compress a factored BTF from its factors and measure the result exactly.

    Parameters
    ----------
    btf
        A BTF whose data is a linear :class:`~ttcore.btf.factored.FactoredBTF` (e.g. a
        ``.btf`` file).
    method, eps, ranks, order, storage, iters, budget
        As for :func:`ttcore.codec.compress` (TT orders must keep x, y at one end;
        ``"auto"`` tries only those).
    progress
        ``progress(fraction, message)``; may cancel.
    peak
        The PSNR peak; default the data maximum (one streamed decoding pass, cached).

    Returns
    -------
    CompressedBTF
        Metrics as :func:`ttcore.codec.compress` gives them, the relative error exact for
        the stored coefficients, ``peak_kind`` saying what the PSNR peak is,
        ``from_factors`` True and ``factor_ratio`` (the file's factor bytes over ours).

    Raises
    ------
    NotLinearError
        If the values are not linear in the factors (the message says why).
    ValueError
        Bad options, an unsupported order, or non-finite factors.
    """
    t_start = time.perf_counter()
    method = registry.default().name if method is None else method
    src = _check(btf, method, storage)
    if eps is None and ranks is None:
        eps = DEFAULT_EPS
    settings: dict[str, Any] = {"method": method, "eps": eps, "storage": storage,
                                "from_factors": True}
    perm = _order(btf, method, eps, order, progress, settings)
    t0 = time.perf_counter()
    dec = _decompose(src, method, eps, ranks, perm, iters, budget,
                     scaled(progress, 0.05, 0.7), settings)
    t_dec = time.perf_counter() - t0
    stored = dec.astype(np.float16 if storage == "float16" else np.float32)
    report(progress, 0.7, "measuring the stored result exactly")
    how = registry.from_factors(method)
    assert how is not None  # _check refused the others
    rel = how.error(src, stored)
    report(progress, 0.75, "the data maximum (PSNR peak)")
    pk, kind = _peak(btf, src, peak)
    norm = float(dec.norm or 0.0)
    rmse = rel * norm / math.sqrt(math.prod(src.shape))
    result = CompressedBTF(decomposition=stored, order=perm, name=btf.name,
                           views=btf.views, lights=btf.lights, encoding=btf.encoding,
                           settings=settings, provenance=dict(btf.provenance),
                           source_dtype="float32")
    report(progress, 0.95, "timing random access")
    m: dict[str, Any] = {"relative_error": rel, "rmse": rmse, "norm": norm, "peak": pk,
                         "peak_kind": kind,
                         "psnr": math.inf if rmse == 0 else 20 * math.log10(pk / rmse)}
    m.update(time_random_access(result.decoder))
    nbytes = stored.nbytes(storage)
    m.update({"nbytes": int(nbytes), "n_params": int(stored.n_params),
              "compression_ratio": float(stored.size / max(1, nbytes)),
              "factor_ratio": float(src.n_params * src.factor_dtype.itemsize / max(1, nbytes)),
              "ops_per_texel": int(result.decoder.ops_per_texel(2)),
              "t_decompose_s": t_dec, "storage_error": getattr(stored, "storage_error", None),
              "algorithm_error": dec.error, "from_factors": True,
              "seconds": time.perf_counter() - t_start})
    result.metrics = m
    report(progress, 1.0, f"{method} from the factors: done")
    log.info("%s of %s from the factors: ranks %s, error %.5g, %.1f s", method, src.shape,
             stored.ranks, rel, m["seconds"])
    return result


def lazy_plan(btf: BTF, method: str) -> BTF | None:
    """What :func:`ttcore.codec.compress` does with a lazily decoded BTF.

    Returns None when :func:`compress_factored` applies (linear factors, TT or Tucker:
    nothing dense is formed); otherwise the values decoded into memory as a dense BTF, to
    be compressed as any other, when they fit.

    Raises
    ------
    DecodeTooLargeError
        When they do not fit: why neither way works (a :class:`NotLinearError` and an
        :class:`~ttcore.InsufficientMemoryError`).
    """
    src = btf.data
    if isinstance(src, FactoredBTF) and src.linear and registry.from_factors(method) is not None:
        return None
    try:
        dense = np.asarray(src)
    except InsufficientMemoryError as exc:
        why = ("its values are not linear in the factors" if isinstance(src, FactoredBTF)
               and not src.linear else f"method {method!r} has no factor-based algorithm")
        raise DecodeTooLargeError(f"{btf.name!r} cannot be compressed from its factors "
                                  f"({why}) and decoding it densely does not fit: {exc}; crop "
                                  "it (--crop/--step/--views/--lights) or compress it streamed "
                                  "(ttbtf compress --memory SIZE, or ttbtf convert it to a "
                                  ".zarr store first)") from None
    return BTF(dense, btf.views, btf.lights, btf.encoding, btf.name, dict(btf.provenance))
