"""Streamed Tucker (HOSVD + HOOI, the paper's N-SVD) of a chunked store under a memory budget.

Passes (each reads every chunk once; chunks are x-y tiles with all of c, v, l):

- HOSVD, 2 passes: the Gram of x from stripes of tiles that cover x whole (one
  y range each), together with the Grams of c, v, l (whole in every chunk) and
  ``||A||^2``; then the Gram of y from stripes along y. Leading eigenvectors
  give the factors; with ``eps`` the ranks are the smallest whose predicted
  tails fit the budget (unused budget carried to the next mode, largest mode
  first), which bounds the HOSVD error by ``eps``.
- HOOI, one pass per mode and iteration (Gauss-Seidel, the in-core order):
  every chunk projected on all other factors (x and y through the tile's rows
  of their factors), summed into ``Y`` (the mode at full size, the others at
  their ranks), whose Gram gives the mode's new factor.
- The core is the last projection times the last factor (no extra pass unless
  the last sweep was not the best); the error is measured exactly, in float64,
  as ``sqrt(||A||^2 - ||G||^2) / ||A||``.

The streamed passes follow :mod:`ttcore.decompositions.tucker`'s streamed HOOI
(HOSVD from one Gram per mode, best factors kept, core from the last
projection). Every Gram is float64.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import methods as registry
from .._validate import check_eps
from ..btf.zarrstore import BTFStore, Layout, Tile
from ..decompositions.tucker.hooi import _clip_ranks
from ..decompositions.tucker.plan import _reduction_order
from ..decompositions.tucker.streamed import TRACE_NOISE
from ..decompositions.tucker.value import Tucker
from ..linalg.unfoldings import leading
from ..progress import ProgressCallback, report, scaled, with_eta
from . import kernels
from .budget import BASELINE_NOTE, Plan, default_budget, parse_size
from .engine import Engine, make_engine
from .tt import _local_tasks, _split

__all__ = ["plan_tucker", "tucker_store"]

log = logging.getLogger(__name__)


def _stripes(store: BTFStore, mode: int) -> list[list[Tile]]:
    """Tiles grouped so each group covers ``mode`` (0: x, 1: y) whole."""
    key = (lambda t: t.y0) if mode == 0 else (lambda t: t.x0)
    groups: dict[int, list[Tile]] = {}
    for t in store.tiles():
        groups.setdefault(key(t), []).append(t)
    return list(groups.values())


def _y_bytes(shape: Sequence[int], ranks: Sequence[int]) -> int:
    """Largest projection ``Y`` (one mode full, the others at their ranks), float64."""
    return max(shape[n] * math.prod(r for m, r in enumerate(ranks) if m != n) * 8
               for n in range(len(shape)))


def plan_tucker(store: BTFStore | Layout, ranks: Sequence[int] | None, iters: int = 3,
                memory: int | str | None = None, local_tasks: int = 1) -> Plan:
    """The plan of :func:`tucker_store`. Without ranks (``eps``) the HOOI part is planned
    at the worst case the HOSVD can choose within the budget, and checked again once the
    ranks are known (still before any HOOI pass)."""
    budget = default_budget() if memory is None else parse_size(memory)
    shape = store.shape
    rk = list(shape) if ranks is None else list(ranks)
    tx, ty = store.tile_shape
    rest = math.prod(shape[2:]) * store.dtype.itemsize
    stripe = max(shape[0] * ty, shape[1] * tx) * rest
    chunk64 = store.tile_bytes // store.dtype.itemsize * 8
    grams = sum(s * s for s in shape) * 8
    y = _y_bytes(shape, rk) if ranks is not None else 0  # eps: the HOSVD passes only
    # a stripe, one reordered chunk and two float64 blocks (HOSVD); a chunk in float64 and
    # its first contraction (HOOI), the partial Y and the Grams
    task = (stripe + store.tile_bytes + 2 * kernels.block_values(budget) * 8 + 2 * chunk64 + y
            + grams)
    driver = 2 * y + 3 * max(s * s for s in shape) * 8 + grams + (
        math.prod(rk) * 8 if ranks is not None else 0)
    parts = [("HOSVD Gram matrices", grams), (f"projection Y at ranks {tuple(rk)} (x2)", 2 * y),
             (f"{max(1, local_tasks)} task(s) (a stripe of chunks, float64 chunk copies, "
              "partial Y)", max(1, local_tasks) * task)]
    order = _reduction_order(shape, rk)
    passes = (2 if ranks is None else max(1, sum(1 for n in (0, 1) if rk[n] < shape[n])))
    passes += iters * len(order) + (1 if iters == 0 else 0)
    peak, task_peak = driver + local_tasks * task, task
    what = (f"streamed Tucker of {store.label} ({' x '.join(map(str, shape))} {store.dtype}, "
            + (f"ranks {tuple(rk)}" if ranks is not None else "ranks from eps") + f", {iters} "
            "HOOI iterations)")
    plan = Plan(what, budget, passes, passes * store.nbytes, peak, task_peak, parts)
    if ranks is None:
        plan.notes.append("HOOI planned again once the HOSVD has chosen the ranks")
        plan.peak = max(1, local_tasks) * task  # the HOSVD part only
    plan.notes.append("one more pass for the core if the last sweep was not the best")
    plan.notes.append(BASELINE_NOTE)
    return plan


def _eps_ranks(grams: dict[int, np.ndarray], shape: Sequence[int], eps: float,
               norm2: float) -> list[int]:
    """Smallest ranks whose predicted HOSVD tails fit ``eps^2 ||A||^2`` (largest mode first)."""
    left = eps * eps * norm2
    order = sorted(range(len(shape)), key=lambda n: (-shape[n], n))
    total = math.prod(shape)
    ranks = list(shape)
    for k, n in enumerate(order):
        lam = np.clip(np.linalg.eigvalsh(grams[n])[::-1], 0.0, None)
        tail = np.concatenate([np.cumsum(lam[::-1])[::-1], [0.0]])  # tail[r] = sum lam[r:]
        allowed = left / (len(order) - k)
        r = max(1, min(int(np.argmax(tail <= allowed)), total // shape[n]))
        ranks[n] = r
        left = max(0.0, left - float(tail[r]))
    return ranks


def tucker_store(store: BTFStore | str, ranks: int | Sequence[int] | None = None,
                 eps: float | None = None, iters: int = 3,
                 progress: ProgressCallback | None = None, *, memory: int | str | None = None,
                 client: Any = None, engine: Engine | None = None) -> Tucker:
    """Tucker (HOSVD + HOOI) of a BTF store, read chunk by chunk, within a memory budget.

    Parameters
    ----------
    store
        A :class:`~ttcore.btf.zarrstore.BTFStore` or its path.
    ranks, eps
        Exactly one: per-mode ranks (an int for all), or a relative tolerance.
    iters
        HOOI iterations (the paper uses 3).
    progress
        ``progress(fraction, message)``; may cancel.
    memory, client, engine
        As :func:`ttcore.scale.tt_svd_store`.

    Returns
    -------
    Tucker
        Orthonormal float32 factors, the core, the exact ``error`` and
        ``errors_per_iteration`` (never increasing).

    Raises
    ------
    BudgetError
        When the budget cannot be met (before any work for given ranks; before
        the first HOOI pass for ``eps``).
    """
    st = store if isinstance(store, BTFStore) else BTFStore(store)
    if (ranks is None) == (eps is None):
        raise ValueError("give exactly one of ranks and eps")
    if isinstance(iters, bool) or not isinstance(iters, (int, np.integer)) or iters < 0:
        raise ValueError(f"iters must be an int >= 0, got {iters!r}")
    shape = st.shape
    fixed = None if ranks is None else list(_clip_ranks(ranks, shape))
    eps = None if eps is None else check_eps(eps)
    own = engine is None
    eng = engine if engine is not None else make_engine(client)
    try:
        plan = plan_tucker(st, fixed, iters, memory, _local_tasks(eng)).check()
        log.info("%s", plan.describe())
        return _run(st, fixed, eps, iters, with_eta(progress), eng, memory, plan)
    finally:
        if own:
            eng.close()


def _hosvd_grams(st: BTFStore, need: Sequence[int], eng: Engine, block: int,
                 next_pass: Any) -> tuple[dict[int, np.ndarray], float]:
    """The HOSVD passes: Grams of x (with c, v, l and the norm), then of y; the modes ``need``."""
    path = str(st.path)
    grams: dict[int, np.ndarray] = {}
    norm2 = 0.0
    local = [n for n in need if n >= 2]
    chunked = [n for n in (0, 1) if n in need] or [-1]
    for k, mode in enumerate(chunked):
        stripes = _stripes(st, mode if mode >= 0 else 0)
        args = [(path, grp, mode, local if k == 0 else [], block)
                for grp in _split(stripes, eng.groups(len(stripes)))]  # type: ignore[arg-type]

        def add(_i: int, res: tuple[np.ndarray | None, dict[int, np.ndarray], float],
                mode: int = mode, first: bool = k == 0) -> None:
            nonlocal norm2
            g, loc, n2 = res
            if g is not None:
                grams[mode] = grams[mode] + g if mode in grams else g
            for m, gm in loc.items():
                grams[m] = grams[m] + gm if m in grams else gm
            if first:
                norm2 += n2

        eng.run(kernels.tucker_hosvd, args, add, next_pass(),
                f"HOSVD pass {k + 1}/{len(chunked)}")
    return grams, norm2


def _run(st: BTFStore, fixed: list[int] | None, eps: float | None, iters: int,
         progress: ProgressCallback | None, eng: Engine, memory: int | str | None,
         plan: Plan) -> Tucker:
    shape = st.shape
    path = str(st.path)
    ndim = len(shape)
    report(progress, 0.0, f"streamed Tucker: {plan.describe()}")
    n_pass = plan.passes
    done = [0]

    def next_pass() -> ProgressCallback | None:
        lo = done[0] / n_pass
        done[0] += 1
        return scaled(progress, lo, min(1.0, done[0] / n_pass))

    need = [n for n in range(ndim) if fixed is None or fixed[n] < shape[n]]
    block = kernels.block_values(plan.budget)
    grams, norm2 = _hosvd_grams(st, need, eng, block, next_pass)
    if norm2 == 0.0:
        raise ValueError(f"{st.path}: the BTF is all zeros; nothing to compress")
    ranks = fixed if fixed is not None else _eps_ranks(grams, shape, eps or 0.0, norm2)
    if fixed is None:
        hooi = plan_tucker(st, ranks, iters, memory, _local_tasks(eng))
        hooi.what = f"HOOI of the streamed Tucker at ranks {tuple(ranks)}"
        hooi.check()
        n_pass = done[0] + iters * len(_reduction_order(shape, ranks)) + 1
    factors: list[np.ndarray | None] = [None] * ndim
    for n in range(ndim):
        if ranks[n] < shape[n]:
            factors[n] = leading(grams[n], ranks[n])[0]
    order = _reduction_order(shape, ranks)
    groups = _split(st.tiles(), eng.groups(len(st.tiles())))

    def projection(mode: int | None, fs: Sequence[np.ndarray | None], label: str) -> np.ndarray:
        acc: list[np.ndarray] = []

        def add(_i: int, y: np.ndarray) -> None:
            if acc:
                acc[0] += y
            else:
                acc.append(y)

        eng.run(kernels.tucker_projection, [(path, g, mode, block) for g in groups], add,
                next_pass(), label, shared={"factors": list(fs)})
        return acc[0]

    # ---- HOOI (Gauss-Seidel), the best factors kept
    errors: list[float] = []
    grams.clear()
    best = list(factors)
    last_y: np.ndarray | None = None
    for it in range(iters if order else 0):
        lam = np.zeros(1)
        for n in order:
            y = projection(n, factors, f"HOOI {it + 1}: mode {'xycvl'[n]}")
            m = np.moveaxis(y, n, 0).reshape(shape[n], -1)
            g = m @ m.T
            if not errors:  # the HOSVD error: the first mode's Gram with the HOSVD factors
                u0 = factors[n]
                assert u0 is not None
                errors.append(math.sqrt(max(0.0, norm2 - float(np.einsum(
                    "ij,ij->", u0, g @ u0))) / norm2))
            u, lam = leading(g, ranks[n])
            factors[n] = u
            last_y = y if n == order[-1] else None
        err = math.sqrt(max(0.0, norm2 - float(np.sum(lam[:ranks[order[-1]]]))) / norm2)
        if err * err <= errors[-1] ** 2 + TRACE_NOISE:
            best = list(factors)
        errors.append(min(err, errors[-1]))
    if last_y is not None and all(b is f for b, f in zip(best, factors, strict=True)):
        n = order[-1]
        u_last = best[n]
        assert u_last is not None
        core = np.moveaxis(np.tensordot(last_y, u_last, axes=([n], [0])), -1, n)
    else:
        core = projection(None, best, "the core")
    core2 = float(np.dot(core.reshape(-1), core.reshape(-1)))
    error = math.sqrt(max(0.0, norm2 - core2) / norm2)
    if not errors:
        errors = [error]
    report(progress, 1.0, "streamed Tucker: done")
    full = [np.eye(shape[n], dtype=np.float32) if f is None else f.astype(np.float32)
            for n, f in enumerate(best)]
    log.info("streamed Tucker: ranks %s, error %.6g (per iteration %s)", ranks, error, errors)
    return Tucker(core.astype(np.float32), full, error=error, errors_per_iteration=errors,
                  norm=math.sqrt(norm2))


# ---- the Tucker's streamed implementation in the registry of methods ------------------------


def _plan(store: BTFStore | Layout, *, eps: float | None, ranks: int | Sequence[int] | None,
          order: Sequence[int], memory: int | str | None, local_tasks: int = 1) -> Plan:
    """Its plan (the mode order and, with ranks given, the tolerance do not matter)."""
    per_mode = None if ranks is None else (
        [int(ranks)] * 5 if isinstance(ranks, (int, np.integer)) else list(ranks))
    return plan_tucker(store, per_mode, memory=memory, local_tasks=local_tasks)


def _compress(store: BTFStore, *, eps: float | None, ranks: int | Sequence[int] | None,
              order: Sequence[int], progress: ProgressCallback | None,
              memory: int | str | None, engine: Engine,
              iters: int = 3) -> tuple[Tucker, dict[str, Any]]:
    dec = tucker_store(store, ranks=ranks, eps=None if ranks is not None else eps, iters=iters,
                       progress=progress, memory=memory, engine=engine)
    return dec, {"ranks": ranks, "iters": int(iters)}


registry.register_streamed(Tucker.method, registry.Streamed(_plan, _compress, options=("iters",)))
