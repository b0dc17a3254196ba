"""A method's two results matched to a reference result, as the seed paper's Table 1 has them.

For a reference (the paper's N-SVD, a Tucker result) and a method with a ``match`` function in
the registry (the TT: TT(1) and TT(2)): result (1) is the smallest one whose PSNR is at least
the reference's, result (2) the one with the best PSNR whose size is at most the reference's
(both at the same storage dtype, PSNR measured against the BTF). The method finds them (its
``match`` function, given this module's exact error measurement as a callback); this module
checks the input, measures and wraps them as :class:`~ttcore.codec.CompressedBTF`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import methods
from ..btf.dataset import BTF
from ..decompositions.base import Decomposition
from ..progress import ProgressCallback, scaled
from .compression import check_btf, finish
from .measurement import measure
from .order import DEFAULT_ORDER, auto_order, order_names, parse_order
from .result import CompressedBTF, Storage, check_storage

__all__ = ["match", "match_tucker"]

log = logging.getLogger(__name__)


def _check_reference(btf: BTF, reference: Any, m: methods.Method) -> methods.Method:
    """The registry entry of ``reference``'s method, after checking it can be matched."""
    base = methods.baseline()
    if not isinstance(reference, CompressedBTF) or reference.method == m.name or \
            not methods.get(reference.method).baseline:
        raise ValueError(f"the reference must be the CompressedBTF of compress(btf, "
                         f"{base.name!r})")
    if reference.shape != btf.shape:
        raise ValueError(f"the {methods.get(reference.method).short} result has shape "
                         f"{reference.shape}, the BTF {btf.shape}")
    err = float(reference.metrics["relative_error"])
    if not (0 < err < 1):
        raise ValueError(f"the reference's relative error {err} leaves nothing to "
                         "match (it must be in (0, 1))")
    return methods.get(reference.method)


def match(btf: BTF, reference: CompressedBTF, method: str | None = None,
          progress: ProgressCallback | None = None, *,
          order: str | Sequence[int | str] | None = None, storage: Storage = "float16",
          steps: int = 10) -> tuple[CompressedBTF, CompressedBTF]:
    """``method``'s two results matched to ``reference`` (see the module notes).

    Parameters
    ----------
    btf
        The BTF the reference was made from.
    reference
        ``compress(btf, m)`` for a baseline method ``m`` (:func:`ttcore.methods.baseline`).
    method
        A registered method with a ``match`` function (default: the TT,
        :func:`ttcore.methods.default`).
    progress
        ``progress(fraction, message)``; may cancel.
    order
        Mode order of an order-sensitive method (default: the paper's; ``"auto"`` allowed).
    storage
        Coefficient dtype used for sizes and errors.
    steps
        Bisection steps per search.

    Returns
    -------
    (first, second)
        Two :class:`CompressedBTF`; ``settings`` record the match (``match``: e.g.
        ``"tt1"``, the reference's PSNR, error, size and ranks under its method's name, the
        rule, the method's own knobs) and ``metrics`` carry ``t_decompose_s`` and
        ``t_search_s``.

    Raises
    ------
    ValueError
        For a method without a match, a reference that is not a baseline result of the
        BTF's shape, or one that leaves nothing to match.
    """
    t_start = time.perf_counter()
    btf = check_btf(btf)
    storage = check_storage(storage)
    m = methods.default() if method is None else methods.get(method)
    if m.match is None:
        raise ValueError(f"method {m.name!r} has no way to match a reference result")
    ref = _check_reference(btf, reference, m)
    target_err = float(reference.metrics["relative_error"])
    budget_bytes = int(reference.decomposition.nbytes(storage))
    parsed = parse_order(order) if m.order_sensitive else DEFAULT_ORDER
    if parsed == "auto":
        parsed, _ = auto_order(btf, target_err, progress=scaled(progress, 0.0, 0.05),
                               method=m.name)
    cast = np.float16 if storage == "float16" else np.float32

    def errors(dec: Decomposition) -> Mapping[str, float]:
        return measure(btf, dec.astype(cast).astype(np.float32), parsed)

    picks = m.match(np.asarray(btf.data), order=parsed, target_error=target_err,
                    target_nbytes=budget_bytes, storage=storage, measure=errors,
                    progress=progress, steps=steps)
    t_search = time.perf_counter() - t_start
    target = {"psnr": float(reference.metrics["psnr"]), "relative_error": target_err,
              "nbytes": budget_bytes, "ranks": list(reference.ranks)}
    rules = (f"smallest {m.short} with PSNR >= {ref.short}'s",
             f"best-PSNR {m.short} with nbytes <= {ref.short}'s")
    out = []
    for k, (pick, rule, lo_hi) in enumerate(zip(picks, rules, ((0.8, 0.9), (0.9, 1.0)),
                                                strict=True)):
        settings = {"method": m.name, "match": f"{m.name}{k + 1}", **pick.settings,
                    "order": order_names(parsed), "order_mode": "matched", "storage": storage,
                    ref.name: target, "rule": rule, **pick.stats}
        out.append(finish(btf, pick.decomposition, parsed, storage, settings,
                          pick.t_decompose, time.perf_counter(), scaled(progress, *lo_hi),
                          extra={"t_search_s": t_search}, errors=pick.errors))
    log.info("%s(1) ranks %s, %s(2) ranks %s vs %s %s", m.short, out[0].ranks, m.short,
             out[1].ranks, ref.short, reference.ranks)
    return out[0], out[1]


def match_tucker(btf: BTF, tucker_result: CompressedBTF,
                 progress: ProgressCallback | None = None, *,
                 order: str | Sequence[int | str] | None = None,
                 storage: Storage = "float16", steps: int = 10,
                 ) -> tuple[CompressedBTF, CompressedBTF]:
    """The paper's TT(1) and TT(2) matched to a Tucker (N-SVD) result: :func:`match` with
    the default method (the TT). Kept for the paper's name of the comparison."""
    return match(btf, tucker_result, None, progress, order=order, storage=storage,
                 steps=steps)
