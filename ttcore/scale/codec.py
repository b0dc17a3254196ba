"""Compress a BTF store to a :class:`~ttcore.codec.CompressedBTF` without loading it."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import methods
from ..btf.dataset import peak_kind
from ..btf.zarrstore import BTFStore
from ..codec import CompressedBTF, order_names, parse_order, time_random_access
from ..methods import DEFAULT_EPS
from ..progress import ProgressCallback, scaled
from .engine import Engine, make_engine

__all__ = ["compress_store"]


def compress_store(store: BTFStore | str, method: str | None = None, eps: float | None = None,
                   ranks: int | Sequence[int] | None = None,
                   order: str | Sequence[int | str] | None = None, storage: str = "float16",
                   progress: ProgressCallback | None = None, *, memory: int | str | None = None,
                   client: Any = None, engine: Engine | None = None, iters: int = 3,
                   budget: str = "adaptive") -> CompressedBTF:
    """Compress a store with a streamed TT-SVD or Tucker (see :mod:`ttcore.scale`).

    Parameters are those of :func:`ttcore.codec.compress` (a method with a streamed
    implementation, :func:`ttcore.methods.streamed_names`; the default method when
    ``None``), plus ``memory``
    (budget, default from the machine), ``client`` (a :class:`distributed.Client`)
    or ``engine``. The metrics come from the passes: ``relative_error`` and
    ``psnr`` are the decomposition's exact error before the cast to ``storage``
    (``storage_error`` is that cast's own relative error, so the stored result's
    error is at most their sum); ``error_source`` says so.
    """
    t_start = time.perf_counter()
    st = store if isinstance(store, BTFStore) else BTFStore(store)
    method = methods.default().name if method is None else method
    how = methods.streamed(method)
    if how is None:
        raise ValueError(f"a store is compressed streamed, with "
                         f"{' or '.join(methods.streamed_names())}; got method {method!r}")
    if storage not in ("float16", "float32"):
        raise ValueError(f"storage must be 'float16' or 'float32', got {storage!r}")
    if eps is None and ranks is None:
        eps = DEFAULT_EPS
    parsed = parse_order(order)
    if parsed == "auto":
        raise ValueError("order 'auto' is not available for a streamed compression; give "
                         "the order (default x,y,c,v,l)")
    own = engine is None
    eng = engine if engine is not None else make_engine(client)
    settings: dict[str, Any] = {"method": method, "eps": eps, "storage": storage,
                                "order": order_names(parsed), "streamed": True,
                                "engine": eng.describe(), "memory": memory}
    sub = scaled(progress, 0.0, 0.97)
    t0 = time.perf_counter()
    try:
        options = {k: v for k, v in (("iters", iters), ("budget", budget)) if k in how.options}
        dec: Any
        dec, own_settings = how.compress(st, eps=eps, ranks=ranks, order=parsed, progress=sub,
                                         memory=memory, engine=eng, **options)
        settings.update(own_settings)
    finally:
        if own:
            eng.close()
    t_dec = time.perf_counter() - t0
    stored = dec.astype(np.float16 if storage == "float16" else np.float32)
    result = CompressedBTF(decomposition=stored, order=tuple(parsed), name=st.name,
                           views=st.views, lights=st.lights, encoding=st.encoding,
                           settings=settings, provenance=dict(st.provenance),
                           source_dtype=str(st.dtype))
    error = float(dec.error)
    size = math.prod(st.shape)
    rmse = error * float(dec.norm) / math.sqrt(size)
    peak = st.peak
    nbytes = stored.nbytes(storage)
    m: dict[str, Any] = {
        "relative_error": error, "rmse": rmse, "peak": peak, "peak_kind": peak_kind(st.encoding),
        "norm": float(dec.norm),
        "psnr": math.inf if rmse == 0 else 20.0 * math.log10(peak / rmse),
        "error_source": "the streamed passes (exact, before the cast to storage)",
        "nbytes": int(nbytes), "n_params": int(stored.n_params),
        "compression_ratio": float(stored.size / max(1, nbytes)),
        "ops_per_texel": int(result.decoder.ops_per_texel(2)),
        "t_decompose_s": float(t_dec), "storage_error": getattr(stored, "storage_error", None),
        "algorithm_error": error,
    }
    m.update(time_random_access(result.decoder))
    m["seconds"] = time.perf_counter() - t_start
    result.metrics = m
    return result
