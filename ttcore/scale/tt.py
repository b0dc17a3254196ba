"""Streamed TT-SVD of a chunked store under a memory budget.

The right-to-left TT-SVD (as :func:`ttcore.tt_svd` runs it on a BTF in order
x, y, c, v, l) touches the whole input only in its first two steps, and both
need whole chunks only when the last two modes of the order are not chunked
(c, v or l):

1. pass 1: the Gram of the last mode (``d_5 x d_5``) and ``||A||^2``;
   its eigenvectors give ``V_5`` (energies measured from the float64 Gram);
2. pass 2: the Gram of the second-to-last unfolding of ``A x_5 V_5``
   (``d_4 r_4`` square), accumulated from every chunk projected on the fly;
3. pass 3: ``C = (A x_5 V_5) V_4`` chunk by chunk, with the energy of every
   column measured (``||A V||^2 - ||C||^2`` is the discarded energy, exact
   for orthonormal ``V``); the rank grows (one more pass) if the measured tail
   misses the step's budget;
4. the rest of the train is an in-core TT-SVD of ``C`` (``d_1 x d_2 x d_3 r_3``),
   small, with the unused part of the error budget.

Every Gram is accumulated in float64 and the same rank rule as the in-core
TT-SVD applies (smallest rank whose measured tail fits the step's share of
``eps^2 ||A||^2``, unused budget carried forward), so on data that fits in
memory the ranks and the error equal :func:`ttcore.tt_svd`'s with
``dtype=float64``. The error reported is exact: the root of the summed
measured discarded energies over ``||A||``.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import DTypeLike

from .. import methods as registry
from .._validate import ToleranceWarning, check_eps, check_order, format_bytes
from ..btf.zarrstore import BTFStore, Layout, Tile
from ..decompositions.tt.rounding import step_allowance
from ..decompositions.tt.svd import tt_svd
from ..decompositions.tt.train import TensorTrain
from ..linalg import operands
from ..linalg.norms import sq_norm
from ..linalg.operands import orthonormalize
from ..linalg.eig import eigh_desc
from ..linalg.truncation import _ladder
from ..progress import ProgressCallback, report, scaled, with_eta
from . import kernels
from .budget import BASELINE_NOTE, Plan, default_budget, parse_size
from .engine import Engine, make_engine

__all__ = ["plan_tt", "tt_svd_store"]

log = logging.getLogger(__name__)

_GRAM_COPIES = 4  # accumulator, a partial arriving, eigh's copy and its vectors


def _split(tiles: Sequence[Tile], n: int) -> list[list[Tile]]:
    """``n`` contiguous groups of about equal size (x-major, so each is a band of texels)."""
    n = max(1, min(n, len(tiles)))
    k, rest = divmod(len(tiles), n)
    out, start = [], 0
    for i in range(n):
        stop = start + k + (1 if i < rest else 0)
        out.append(list(tiles[start:stop]))
        start = stop
    return out


def _dims(store: BTFStore | Layout, perm: Sequence[int]) -> list[int]:
    return [store.shape[p] for p in perm]


def _check_order(perm: Sequence[int]) -> None:
    if perm[-1] in (0, 1) or perm[-2] in (0, 1):
        raise ValueError("a streamed TT-SVD reads whole chunks, so the last two modes of the "
                         "order must be among c, v, l (chunks split x and y); got order "
                         f"{','.join('xycvl'[p] for p in perm)}")


def _tile_rows(store: BTFStore | Layout, perm: Sequence[int]) -> int:
    """Rows ``(i_1..i_3)`` of the largest chunk."""
    tx, ty = store.tile_shape
    ext = {0: tx, 1: ty}
    return math.prod(ext.get(p, store.shape[p]) for p in perm[:3])


def _memory(store: BTFStore | Layout, perm: Sequence[int], r4: int, r3: int, itemsize: int,
            local_tasks: int, budget: int) -> tuple[int, int, list[tuple[str, int]]]:
    """(driver peak, task peak, parts) for bond ranks ``r4`` (last) and ``r3``, with
    ``local_tasks`` tasks running in the driver's process at once (0: on dask workers)."""
    d = _dims(store, perm)
    n2 = d[3] * r4
    m2 = d[0] * d[1] * d[2]
    block = kernels.block_values(budget) * 8
    gram = n2 * n2 * 8
    task = (2 * store.tile_bytes + 3 * block + gram
            + _tile_rows(store, perm) * r3 * (8 + itemsize))
    c = m2 * r3 * itemsize
    # the in-core TT-SVD of C: one converted block of C, its first Gram (and eigh), the rest
    tail = (min(operands.BLOCK_ELEMS, m2 * r3) * 8 + 5 * (d[2] * r3) ** 2 * 8
            + 2 * d[0] * d[1] * r3 * 8)
    driver = _GRAM_COPIES * gram + c + tail
    parts = [(f"Gram of the {n2} x {n2} second unfolding (x{_GRAM_COPIES})", _GRAM_COPIES * gram),
             (f"C, {m2} x {r3}", c), ("in-core tail of the train", tail),
             (f"{max(1, local_tasks)} task(s) (chunk, blocks, partial Gram)",
              max(1, local_tasks) * task)]
    return driver + local_tasks * task, task, parts


def _largest_r3(store: BTFStore | Layout, perm: Sequence[int], r4: int, r3_top: int,
                itemsize: int, local_tasks: int, budget: int) -> int:
    """The largest ``r_3 <= r3_top`` that fits the budget with last bond rank ``r4`` (at least 1)."""
    lo, hi = 1, r3_top
    while lo < hi:
        mid = (lo + hi + 1) // 2
        drv, task, _ = _memory(store, perm, r4, mid, itemsize, local_tasks, budget)
        lo, hi = (mid, hi) if drv <= budget and task <= budget else (lo, mid - 1)
    return lo


def plan_tt(store: BTFStore | Layout, eps: float, order: Sequence[int] | None = None,
            max_rank: int | None = None, memory: int | str | None = None,
            local_tasks: int = 1, dtype: DTypeLike = np.float32) -> Plan:
    """The plan of :func:`tt_svd_store`: passes, bytes read, peak memory and rank caps.

    The two ranks that size the largest allocations (the last bond ``r_4``,
    whose Gram is ``(d_4 r_4)^2``, and ``r_3``, the width of ``C``) are capped
    so the job fits: the Gram gets at most half the budget, ``C`` the rest. A
    rank that would need more is capped (the error is still exact and a
    :class:`~ttcore.ToleranceWarning` says so); the plan does not fit when
    even rank 1 does not. The job re-plans ``r_3``'s cap once pass 1 has fixed
    ``r_4``: a smaller Gram leaves ``C`` more room.
    """
    perm = check_order(order, 5)
    _check_order(perm)
    budget = default_budget() if memory is None else parse_size(memory)
    itemsize = np.dtype(dtype).itemsize
    d = _dims(store, perm)
    m2 = d[0] * d[1] * d[2]
    r4_top = min(d[4], max_rank or d[4], d[0] * d[1] * d[2] * d[3])
    r4 = r4_top
    while r4 > 1:
        drv, task, _ = _memory(store, perm, r4, 1, itemsize, local_tasks, budget)
        gram = _GRAM_COPIES * (d[3] * r4) ** 2 * 8
        if drv <= budget and task <= budget and gram <= budget / 2:
            break
        r4 -= 1
    r3_top = min(d[3] * r4, m2, max_rank or m2)
    r3 = _largest_r3(store, perm, r4, r3_top, itemsize, local_tasks, budget)
    drv, task, parts = _memory(store, perm, r4, r3, itemsize, local_tasks, budget)
    names = "xycvl"
    plan = Plan(f"streamed TT-SVD of {store.label} ({' x '.join(map(str, store.shape))} "
                f"{store.dtype}, order {','.join(names[p] for p in perm)}, eps {eps:g})",
                budget, 3, 3 * store.nbytes, drv, task, parts,
                {f"{names[perm[3]]}-{names[perm[4]]}": r4,
                 f"{names[perm[2]]}-{names[perm[3]]}": r3})
    if r4 < r4_top or r3 < r3_top:
        plan.notes.append(f"the budget caps ranks below the worst case ({r4_top}, {r3_top})")
    plan.notes.append("one more pass each time a measured tail misses its budget (rare)")
    plan.notes.append(BASELINE_NOTE)
    return plan


def _basis(gram: np.ndarray, norm2: float, allowance: float, cap: int | None, label: str,
           energies: Callable[[np.ndarray], tuple[Any, np.ndarray]]
           ) -> tuple[np.ndarray, Any, float, bool, bool]:
    """The smallest orthonormal basis whose *measured* discarded energy fits ``allowance``.

    The linear-algebra layer's truncation ladder (:func:`ttcore.linalg.truncation._ladder`:
    the in-core rank rule, 2% margin, trimmed or grown on measured energies) on the
    float64 Gram of a whole pass; ``energies(v)`` measures what each column of the
    orthonormalised candidate ``v`` keeps (from the Gram, or by one more pass) and returns
    it with whatever it computed. Returns ``(V, computed, kept, capped, partial)``.
    """
    s = gram.shape[0]
    eig = eigh_desc(gram.copy(), norm2, allowance, cap)

    def project(vec: np.ndarray, r: int) -> tuple[Any, np.ndarray]:
        v = orthonormalize(np.ascontiguousarray(vec[:, :r]))
        extra, e = energies(v)
        return (v, extra), e

    def trim(state: Any, r: int) -> Any:
        v, extra = state
        return v[:, :r], None if extra is None else extra[..., :r]

    def settle(state: Any, r: int, kept: float) -> tuple[Any, float]:
        return state, norm2 if r >= s else kept

    (v, extra), _r, kept, capped, partial = _ladder(gram, eig, s, norm2, allowance, cap, label,
                                                    project, trim, settle)
    return v, extra, kept, capped, partial


def _local_tasks(eng: Engine) -> int:
    """Tasks the engine runs in this process at once (0 when they run on dask workers)."""
    return 0 if eng.distributed else eng.workers


def _cap(*caps: int | None) -> int | None:
    given = [c for c in caps if c is not None]
    return min(given) if given else None


def tt_svd_store(store: BTFStore | str, eps: float, order: Sequence[int] | None = None,
                 max_rank: int | None = None, progress: ProgressCallback | None = None, *,
                 memory: int | str | None = None, client: Any = None,
                 engine: Engine | None = None, budget: str = "adaptive",
                 dtype: DTypeLike = np.float32) -> TensorTrain:
    """TT-SVD of a BTF store, read chunk by chunk, within a memory budget.

    Parameters
    ----------
    store
        A :class:`~ttcore.btf.zarrstore.BTFStore` or the path of one.
    eps, order, max_rank, budget, dtype
        As :func:`ttcore.tt_svd` (the order's last two modes must be among c, v, l).
    progress
        ``progress(fraction, message)``; may cancel.
    memory
        Budget in bytes or as text (``"6GB"``); default half the available memory.
    client
        A :class:`distributed.Client`: the passes run as its tasks.
    engine
        An :class:`~ttcore.scale.engine.Engine` instead of ``client``.

    Returns
    -------
    TensorTrain
        With the exact ``error``; ``rank_capped`` when ``max_rank`` or the budget bound.

    Raises
    ------
    BudgetError
        Before any work, when the budget cannot be met (the message has the numbers).
    """
    st = store if isinstance(store, BTFStore) else BTFStore(store)
    eps = check_eps(eps)
    perm = check_order(order, 5)
    cdtype = np.dtype(dtype)
    if cdtype not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {cdtype}")
    if budget not in ("adaptive", "uniform"):
        raise ValueError(f"budget must be 'adaptive' or 'uniform', got {budget!r}")
    own = engine is None
    eng = engine if engine is not None else make_engine(client)
    try:
        plan = plan_tt(st, eps, perm, max_rank, memory, _local_tasks(eng), cdtype).check()
        log.info("%s", plan.describe())
        return _run(st, eps, perm, max_rank, with_eta(progress), eng, budget, cdtype, plan)
    finally:
        if own:
            eng.close()


def _tail(c3: np.ndarray, total: float, spent: float, max_rank: int | None,
          progress: ProgressCallback | None, budget: str, cdtype: np.dtype
          ) -> tuple[TensorTrain, float]:
    """The rest of the train in memory: a right-to-left TT-SVD of ``C`` (``d_1 x d_2 x d_3 r_3``)
    with what is left of the budget ``total`` (``eps^2 ||A||^2``); its discarded energy."""
    c_norm2 = sq_norm(c3)
    if budget == "adaptive":
        left = max(0.0, total - spent)
    else:
        left = 2 * total / 4  # the tail's two steps at the uniform share (of 4) each
    eps_t = min(math.sqrt(left / c_norm2), 1 - 1e-12) if c_norm2 > 0 else 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToleranceWarning)
        tail = tt_svd(c3, eps_t, max_rank=max_rank, progress=progress, budget=budget,  # type: ignore[arg-type]
                      dtype=cdtype, sweep="right")
    assert tail.error is not None and tail.norm is not None
    return tail, (tail.error * tail.norm) ** 2


def _run(st: BTFStore, eps: float, perm: tuple[int, ...], max_rank: int | None,
         progress: ProgressCallback | None, eng: Engine, budget: str, cdtype: np.dtype,
         plan: Plan) -> TensorTrain:
    d = _dims(st, perm)
    path = str(st.path)
    groups = _split(st.tiles(), eng.groups(len(st.tiles())))
    block = kernels.block_values(plan.budget)
    cap4, cap3 = plan.rank_caps.values()
    n_steps = 4
    report(progress, 0.0, f"streamed TT-SVD: {plan.describe()}")

    # pass 1: Gram of the last mode
    g1 = np.zeros((d[4], d[4]))
    norm2 = 0.0

    def add1(_i: int, res: tuple[np.ndarray, float]) -> None:
        nonlocal norm2
        g1[...] += res[0]
        norm2 += res[1]

    eng.run(kernels.tt_gram_last, [(path, g, perm, block) for g in groups], add1,
            scaled(progress, 0.0, 0.3), "pass 1/3: Gram of the last mode")
    if norm2 == 0.0:
        raise ValueError(f"{st.path}: the BTF is all zeros; nothing to compress")
    total = eps * eps * norm2
    a1 = total / n_steps
    v4, _, kept1, capped1, part1 = _basis(
        g1, norm2, a1, _cap(max_rank, cap4), "streamed TT-SVD step 1",
        lambda v: (None, np.einsum("ij,ij->j", v, g1 @ v)))
    spent = max(0.0, norm2 - kept1)
    r4 = v4.shape[1]
    log.info("streamed TT-SVD step 1: rank %d, discarded %.4g of %.4g", r4, spent, a1)

    # the planned cap of r3 assumed the largest r4 the budget allows; with the r4 found,
    # the Gram is smaller and C may be wider
    m2 = d[0] * d[1] * d[2]
    cap3 = max(cap3, _largest_r3(st, perm, r4, min(d[3] * r4, m2, max_rank or m2),
                                 cdtype.itemsize, _local_tasks(eng), plan.budget))

    # pass 2: Gram of the second-to-last unfolding of A x V4
    n2 = d[3] * r4
    g2 = np.zeros((n2, n2))

    def add2(_i: int, res: np.ndarray) -> None:
        g2[...] += res

    eng.run(kernels.tt_gram_pair, [(path, g, perm, block) for g in groups], add2,
            scaled(progress, 0.3, 0.65), "pass 2/3: Gram of the projected unfolding",
            shared={"v_last": v4})
    norm2_2 = float(np.trace(g2))
    a2 = step_allowance(total, spent, 1, n_steps, budget)  # type: ignore[arg-type]

    def project(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pass 3: C = (A V4) V for the candidate basis; the column energies."""
        c4 = np.empty((d[0], d[1], d[2], v.shape[1]), dtype=cdtype)
        energy = np.zeros(v.shape[1])
        tiles_of = dict(enumerate(groups))

        def put(i: int, res: tuple[list[np.ndarray], np.ndarray]) -> None:
            blocks, e = res
            energy[...] += e
            for t, blk in zip(tiles_of[i], blocks, strict=True):
                ext = {0: slice(t.x0, t.x1), 1: slice(t.y0, t.y1)}
                key = tuple(ext.get(p, slice(None)) for p in perm[:3])
                c4[key] = blk.reshape(c4[key].shape)

        eng.run(kernels.tt_project, [(path, g, perm, block) for g in groups], put,
                scaled(progress, 0.65, 0.9), f"pass 3/3: projecting onto rank {v.shape[1]}",
                shared={"v_last": v4, "v_pair": v, "dtype": cdtype.str})
        return c4, energy

    v3, c, kept2, capped2, part2 = _basis(g2, norm2_2, a2, _cap(max_rank, cap3),
                                          "streamed TT-SVD step 2", project)
    r3 = v3.shape[1]
    c = np.ascontiguousarray(c)
    spent += max(0.0, norm2_2 - kept2)
    log.info("streamed TT-SVD step 2: rank %d (Gram %d x %d)", r3, n2, n2)

    tail, tail_spent = _tail(c.reshape(d[0], d[1], d[2] * r3), total, spent, max_rank,
                             scaled(progress, 0.9, 1.0), budget, cdtype)
    spent += tail_spent
    t0, t1, t2 = tail.cores
    cores = [t0, t1, t2.reshape(t2.shape[0], d[2], r3),
             np.ascontiguousarray(v3.T, dtype=cdtype).reshape(r3, d[3], r4),
             np.ascontiguousarray(v4.T, dtype=cdtype).reshape(r4, d[4], 1)]
    error = math.sqrt(spent / norm2)
    capped = capped1 or capped2 or tail.rank_capped
    if error > eps:
        why = ("the memory budget or max_rank capped a rank" if capped
               else "float rounding")
        warnings.warn(f"the relative error {error:.6g} exceeds eps={eps:g} ({why}); "
                      f"raise --memory (planned caps {cap4}, {cap3}) or max_rank",
                      ToleranceWarning, stacklevel=3)
    methods = (*tail.methods, "gram64-streamed" + ("r" if part2 else ""),
               "gram64-streamed" + ("r" if part1 else ""))
    report(progress, 1.0, "streamed TT-SVD: done")
    log.info("streamed TT-SVD: ranks %s, error %.6g, %s", [cc.shape[2] for cc in cores[:-1]],
             error, format_bytes(sum(cc.nbytes for cc in cores)))
    return TensorTrain(cores, perm, error=error, norm=math.sqrt(norm2), rank_capped=capped,
                       eps=eps, methods=methods)


# ---- the TT's streamed implementation in the registry of methods ----------------------------


def _plan(store: BTFStore | Layout, *, eps: float | None, ranks: int | None,
          order: Sequence[int], memory: int | str | None, local_tasks: int = 1) -> Plan:
    return plan_tt(store, eps if eps is not None else registry.DEFAULT_EPS, order, ranks, memory,
                   local_tasks)


def _compress(store: BTFStore, *, eps: float | None, ranks: Any, order: Sequence[int],
              progress: ProgressCallback | None, memory: int | str | None, engine: Engine,
              budget: str = "adaptive") -> tuple[TensorTrain, dict[str, Any]]:
    if ranks is not None and not isinstance(ranks, (int, np.integer)):
        raise ValueError(f"TT ranks are one rank cap (an int), got {ranks!r}")
    cap = None if ranks is None else int(ranks)
    dec = tt_svd_store(store, 0.0 if eps is None else eps, order, cap, progress, memory=memory,
                       engine=engine, budget=budget)
    return dec, {"ranks": cap, "budget": budget}


registry.register_streamed(TensorTrain.method,
                           registry.Streamed(_plan, _compress, options=("budget",)))
