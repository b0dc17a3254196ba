"""Random access into a tensor train: cached prefix/suffix products, a cost-model planner,
grouped queries and slice decoding (the query half of :class:`~ttcore.TensorTrain`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..._validate import check_indices, check_memory
from ..base import Decomposition, distinct_rows

__all__ = ["CACHE_ELEMS", "AccessCost", "TrainAccess"]

#: Largest cache of a prefix/suffix product kept for random access (elements; float32: 64 MiB).
CACHE_ELEMS = 1 << 24
#: Queries per block of the split kernel (its gathered rows stay in the cache).
_SPLIT_CHUNK = 2048
#: Batch sizes whose built plan is remembered (:meth:`TrainAccess._plan`) before the memo resets.
_PLANS_KEPT = 64


@dataclass(frozen=True)
class AccessCost:
    """What one random-access call moves and computes (:meth:`TrainAccess.access_cost`).

    Attributes
    ----------
    plan
        How the call is answered, e.g. ``"split at bond 2: prefix (0, 1), fibre block
        (2, 3, 4)"``.
    flops
        Floating-point operations (multiplies and adds).
    bytes
        Bytes read from the caches and cores plus the bytes written (the output and
        the intermediate rows), the traffic a memory-bound call pays for.
    """

    plan: str
    flops: float
    bytes: float

    def seconds(self, gflops: float, gbs: float) -> float:
        """The time a machine with these rates needs at least (the slower of the two)."""
        return max(self.flops / (gflops * 1e9), self.bytes / (gbs * 1e9))


def _chain_plan(shapes: Sequence[tuple[int, int, int]]) -> list[list[int]]:
    """Optimal pairwise contraction order of a chain of 3-d blocks ``(r_in, P, r_out)``.

    Interval dynamic programming over the matrix-chain recurrence; returns the
    split table ``split[i][j]``.
    """
    k = len(shapes)
    cost = [[0.0] * k for _ in range(k)]
    split = [[0] * k for _ in range(k)]
    prod = [[1.0] * k for _ in range(k)]
    for i in range(k):
        prod[i][i] = float(shapes[i][1])
        for j in range(i + 1, k):
            prod[i][j] = prod[i][j - 1] * shapes[j][1]
    for length in range(1, k):
        for i in range(k - length):
            j = i + length
            best, arg = math.inf, i
            for s in range(i, j):
                c = (cost[i][s] + cost[s + 1][j]
                     + shapes[i][0] * prod[i][s] * shapes[s][2] * prod[s + 1][j] * shapes[j][2])
                if c < best:
                    best, arg = c, s
            cost[i][j], split[i][j] = best, arg
    return split


def _chain_peak(shapes: Sequence[tuple[int, int, int]], split: list[list[int]]) -> int:
    """Largest number of elements alive at one product of the chain plan ``split``: both
    operands and the result (the memory plan of :func:`_contract_chain`)."""

    def rec(i: int, j: int) -> tuple[int, int]:   # (elements of the block i..j, peak)
        if i == j:
            r0, p, r1 = shapes[i]
            return r0 * p * r1, 0
        s = split[i][j]
        (left, pl), (right, pr) = rec(i, s), rec(s + 1, j)
        out = shapes[i][0] * math.prod(sh[1] for sh in shapes[i:j + 1]) * shapes[j][2]
        return out, max(pl, pr, left + right + out)

    return rec(0, len(shapes) - 1)[1]


def _contract_chain(blocks: Sequence[np.ndarray]) -> np.ndarray:
    """Contract 3-d blocks ``(r_in, P, r_out)`` along their bonds in the cheapest order,
    after checking that the plan's largest product fits in memory."""
    shapes = [b.shape for b in blocks]
    split = _chain_plan(shapes)
    peak = _chain_peak(shapes, split)
    if peak:
        free = [sh[1] for sh in shapes if sh[1] > 1]
        check_memory(peak * max(b.dtype.itemsize for b in blocks),
                     f"decoding a {' x '.join(map(str, free)) or 'single'} block of a "
                     "tensor train")

    def rec(i: int, j: int) -> np.ndarray:
        if i == j:
            return blocks[i]
        s = split[i][j]
        left, right = rec(i, s), rec(s + 1, j)
        a, p1, b = left.shape
        _, p2, c = right.shape
        out = left.reshape(a * p1, b) @ right.reshape(b, p2 * c)
        return out.reshape(a, p1 * p2, c)

    return rec(0, len(blocks) - 1)


def _grouped_apply(v: np.ndarray, core: np.ndarray, ix: np.ndarray) -> np.ndarray:
    """Row ``m`` of the result is ``v[m] @ core[:, ix[m], :]``: one GEMM per distinct index."""
    mrows = v.shape[0]
    s = core.shape[2]
    out = np.empty((mrows, s), dtype=np.result_type(v.dtype, core.dtype))
    if mrows == 0:
        return out
    perm = np.argsort(ix, kind="stable")
    sorted_ix = ix[perm]
    cuts = np.flatnonzero(np.diff(sorted_ix)) + 1
    starts = np.concatenate(([0], cuts))
    stops = np.concatenate((cuts, [mrows]))
    vs = v[perm]
    res = np.empty_like(out)
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        res[a:b] = vs[a:b] @ core[:, sorted_ix[a], :]
    out[perm] = res
    return out


def _block_step(core: np.ndarray, w: np.ndarray, ix: np.ndarray | None, fibre: bool,
                from_right: bool) -> np.ndarray:
    """One core more of a per-group block (:meth:`TensorTrain.grouped_fibers`).

    ``w`` is ``(G, R, F)``: per group, the product of the cores already taken (``R``
    the open bond, ``F`` the fibre entries, 1 before the fibre's core). The core is
    taken at the group's index ``ix`` (``(G,)``) or whole along the fibre.
    """
    c = core if from_right else core.transpose(2, 1, 0)  # (r_new, n, r_open)
    if ix is not None:
        m = np.ascontiguousarray(c[:, ix, :].transpose(1, 0, 2))  # (G, r_new, r_open)
        return np.matmul(m, w)
    r_new, n, r_open = c.shape
    # fibre: (G, r_open) x (r_new * n, r_open)^T -> (G, r_new, n), F was 1
    out = w[:, :, 0] @ c.reshape(r_new * n, r_open).T
    return out.reshape(w.shape[0], r_new, n)


class TrainAccess(Decomposition):
    """The queries of a tensor train (the base of :class:`~ttcore.TensorTrain`).

    Needs the train's ``_cores`` (TT order), ``_order``, ``_pos`` (TT position of each
    axis), ``_shape`` and the caches ``_work``, ``_left_cache``, ``_right_cache`` and
    ``_regret`` its constructor sets up.
    """

    _cores: tuple[np.ndarray, ...]
    _order: tuple[int, ...]
    _pos: tuple[int, ...]
    _shape: tuple[int, ...]
    _work: tuple[np.ndarray, ...] | None
    _left_cache: dict[int, np.ndarray]
    _right_cache: dict[int, np.ndarray]
    _fibre_cache: dict[tuple[int, int], np.ndarray]
    _regret: dict[int, float]
    _plans: dict[tuple[int, int], tuple[int, tuple[int, int, bool]]]

    # ---- compute cores and caches --------------------------------------

    @property
    def _fcores(self) -> tuple[np.ndarray, ...]:
        """Cores for computing: float16 storage is upcast to float32 once."""
        if self._work is None:
            if self._cores[0].dtype == np.float16:
                self._work = tuple(c.astype(np.float32) for c in self._cores)
            else:
                self._work = self._cores
        return self._work

    def _left(self, a: int) -> np.ndarray:
        """Prefix product of cores ``0..a-1`` as ``(I_0 ... I_{a-1}, R_a)``."""
        if a == 1:
            return self._fcores[0][0]
        got = self._left_cache.get(a)
        if got is None:
            prev = self._left(a - 1)
            core = self._fcores[a - 1]
            r, n, s = core.shape
            got = (prev @ core.reshape(r, n * s)).reshape(-1, s)
            self._left_cache[a] = got
        return got

    def _right(self, b: int) -> np.ndarray:
        """Suffix product of cores ``b..N-1``, transposed: ``(I_b ... I_{N-1}, R_b)``.

        Stored with the multi-index as rows so a batch of queries gathers rows.
        """
        n_cores = len(self._cores)
        if b == n_cores - 1:
            got = self._right_cache.get(b)
            if got is None:
                got = np.ascontiguousarray(self._fcores[b][:, :, 0].T)
                self._right_cache[b] = got
            return got
        got = self._right_cache.get(b)
        if got is None:
            nxt = self._right(b + 1)  # (P', R_{b+1})
            core = self._fcores[b]
            r, n, s = core.shape
            prod = nxt @ core.reshape(r * n, s).T  # (P', r * n)
            got = np.ascontiguousarray(
                prod.reshape(-1, r, n).transpose(2, 0, 1)).reshape(-1, r)  # (n * P', r)
            self._right_cache[b] = got
        return got

    #: Largest prefix/suffix product cached for random access, in elements (float32: 16 MiB).
    cache_limit: int = CACHE_ELEMS
    #: Cost of one extra GEMM call in multiply-adds (Python and BLAS call overhead).
    _CALL_COST = 25_000

    def _plan(self, fibre: int | None, mrows: int, force: bool = False
              ) -> tuple[int, int, bool]:
        """Cheapest ``(a, b, expand)`` for ``mrows`` queries.

        Cores ``0..a-1`` are answered by a cached prefix product, cores
        ``b..N-1`` by a cached suffix product, the cores between by one GEMM
        per distinct index. A fibre is either carried through the middle cores
        (``expand=False``) or expanded into one query per fibre entry so it can
        come from a cache too (``expand=True``). Caches are built once and kept.

        Missing caches are bought rent-or-buy: while the best plan needs caches
        not built yet, calls use the best plan over the existing caches and add
        what they lose to a regret; once the regret reaches the build cost the
        caches are built (at most twice the optimal total cost, a one-off query
        never pays for a large cache). :meth:`warm_up` builds them at once.

        The best plan depends only on the shapes, ``fibre``, ``mrows`` and
        :attr:`cache_limit`: once its caches are built (never dropped) it is remembered.
        """
        memo = (-1 if fibre is None else fibre, int(mrows))
        known = self._plans.get(memo)
        if known is not None and known[0] == self.cache_limit:
            return known[1]
        dims = [c.shape[1] for c in self._cores]
        ranks = [c.shape[0] for c in self._cores] + [1]
        n_cores = len(dims)
        limit = self.cache_limit
        left_ok = [True, True]
        left_build = [0.0, 0.0]  # multiply-adds to build the prefix cache of length a
        size = dims[0]
        for a in range(2, n_cores + 1):
            step = 0.0 if a in self._left_cache else size * ranks[a - 1] * dims[a - 1] * ranks[a]
            left_build.append(left_build[a - 1] + step)
            size *= dims[a - 1]
            left_ok.append(size * ranks[a] <= limit)
        right_ok = [False] * (n_cores + 1)
        right_ok[n_cores] = right_ok[n_cores - 1] = True
        right_build = [0.0] * (n_cores + 1)
        size = dims[n_cores - 1]
        for b in range(n_cores - 2, -1, -1):
            step = 0.0 if b in self._right_cache else size * ranks[b + 1] * dims[b] * ranks[b]
            right_build[b] = right_build[b + 1] + step
            size *= dims[b]
            right_ok[b] = size * ranks[b] <= limit

        def cost(a: int, b: int, rows: int, fib: int | None) -> float:
            total = float(rows) * ranks[a]  # gathering the prefix rows
            rep = 1
            for k in range(a, b):
                if k == fib:
                    total += rows * ranks[k] * dims[k] * ranks[k + 1] + self._CALL_COST
                    rep = dims[k]
                else:
                    total += rows * rep * ranks[k] * ranks[k + 1]
                    total += min(rows * rep, dims[k]) * self._CALL_COST
            return total + rows * rep * ranks[b]  # the final dot with the suffix

        warm: tuple[float, float, int, int, bool] = (math.inf, 0.0, 1, n_cores, False)
        have: tuple[float, int, int, bool] = (math.inf, 1, n_cores, False)
        options = [(False, fibre)] if fibre is None else [(False, fibre), (True, None)]
        for expand, fib in options:
            rows = mrows * (dims[fibre] if expand and fibre is not None else 1)
            for a in range(0, n_cores + 1):
                if not left_ok[a] or (fib is not None and a > fib):
                    continue
                for b in range(a, n_cores + 1):
                    if not right_ok[b] or (fib is not None and b <= fib):
                        continue
                    if expand and a == b:  # the split kernel: one prefix row, one block
                        c = mrows * ranks[a] * (1.0 + 2.0 * rows / mrows)
                    else:
                        c = cost(a, b, rows, fib)
                    build = left_build[a] + right_build[b]
                    if c < warm[0]:
                        warm = (c, build, a, b, expand)
                    if build == 0.0 and c < have[0]:
                        have = (c, a, b, expand)
        if warm[1] == 0.0:
            if len(self._plans) >= _PLANS_KEPT:
                self._plans.clear()
            self._plans[memo] = (self.cache_limit, (warm[2], warm[3], warm[4]))
        if force or warm[1] == 0.0:
            return warm[2], warm[3], warm[4]
        key = -1 if fibre is None else fibre
        regret = self._regret.get(key, 0.0) + have[0] - warm[0]
        if regret >= warm[1]:
            self._regret[key] = 0.0
            return warm[2], warm[3], warm[4]
        self._regret[key] = regret
        return have[1], have[2], have[3]

    def prepare_grouped(self, axis: int, by: Sequence[int], max_bytes: int) -> None:
        """Build the caches frames (fibres along ``axis`` grouped by ``by``) answer from.

        The two sides of one bond, cached once (:meth:`access_cost` names the plan): for a
        BTF in order x, y, c, v, l the ``(x, y)`` prefix and the ``(c, v, l)`` suffix, in
        order l, x, y, c, v the ``(l, x)`` prefix and the ``(y, c, v)`` suffix - so a
        query is a gather of two rows and one small product (the split kernel), in any
        mode order. :attr:`cache_limit` is raised so each side may take up to half of
        ``max_bytes`` (float32; the fibre's contiguous copy of one side comes on top), then
        the caches of a 20,000-query batch's plan are built.
        """
        self._check_axis(axis)
        for a in by:
            self._check_axis(a)
        self.cache_limit = max(self.cache_limit, int(max_bytes) // 8)
        self.warm_up(axis=axis, queries=20_000)

    def warm_up(self, axis: int | None = 2, queries: int = 1000) -> None:
        """Build the caches random access of ``queries`` points (fibres along ``axis``) wants.

        Optional: queries build them by themselves after a few calls. Call it
        once before interactive use (a renderer, a texel probe) so the first
        queries are fast too. ``axis=None`` prepares :meth:`evaluate`.
        """
        fibre = None if axis is None else self._pos[self._check_axis(axis)]
        a, b, expand = self._plan(fibre, queries, force=True)
        if expand and fibre is not None and a == b:
            self._fibre_block(a, fibre)
            self._other_rows(a, fibre)
            return
        if a > 1:
            self._left(a)
        if b < len(self._cores):
            self._right(b)

    def access_cost(self, queries: int, axis: int | None = 2) -> AccessCost:
        """Flops and bytes of one :meth:`fibers` call of ``queries`` texels (``axis=None``:
        :meth:`evaluate`), for the plan such a call uses once its caches are built.

        A cost model, not a measurement: the gathered cache rows, the core slices a
        grouped GEMM reads (at most the whole core) and the rows each step writes and
        the next reads, at the cores' compute itemsize. ``AccessCost.seconds`` turns it
        into the least time a machine with given GFLOP/s and GB/s needs.
        """
        fibre = None if axis is None else self._pos[self._check_axis(axis)]
        m = int(queries)
        a, b, expand = self._plan(fibre, m, force=True)
        cores = self._fcores
        dims = [c.shape[1] for c in cores]
        ranks = [c.shape[0] for c in cores] + [1]
        isz = cores[0].dtype.itemsize
        n_f = dims[fibre] if fibre is not None else 1
        if expand and fibre is not None and a == b:
            r = ranks[a]
            side = (f"({', '.join(map(str, range(a)))})" if fibre >= a
                    else f"({', '.join(map(str, range(a, len(dims))))})")
            return AccessCost(f"split at bond {a}: rows of {side} and fibre blocks",
                              2.0 * m * n_f * r, isz * m * (r + n_f * r + n_f))
        rows = m * (n_f if expand else 1)
        flops = 0.0
        traffic = float(rows) * ranks[a] * isz  # the prefix rows gathered (or ones)
        rep = 1
        for k in range(a, b):
            if k == (None if expand else fibre):
                flops += 2.0 * rows * ranks[k] * dims[k] * ranks[k + 1]
                traffic += isz * (ranks[k] * dims[k] * ranks[k + 1]
                                  + 2.0 * rows * dims[k] * ranks[k + 1])
                rep = dims[k]
            else:
                flops += 2.0 * rows * rep * ranks[k] * ranks[k + 1]
                traffic += isz * (min(rows * rep, dims[k]) * ranks[k] * ranks[k + 1]
                                  + 2.0 * rows * rep * ranks[k + 1])
        flops += 2.0 * rows * rep * ranks[b]
        traffic += isz * (rows * ranks[b] + rows * rep)
        return AccessCost(f"prefix cores 0..{a - 1}, GEMMs on cores {a}..{b - 1}, suffix "
                          f"cores {b}..{len(dims) - 1}" + (", fibre expanded" if expand else ""),
                          flops, traffic)

    def _fibre_block(self, b: int, fibre: int) -> np.ndarray:
        """The cached product on the fibre's side of bond ``b``, fibre index innermost.

        ``(P, I_fibre, R_b)`` with ``P`` the side's other indices (row-major): a query's
        whole fibre is one contiguous block.
        """
        key = (b, fibre)
        got = self._fibre_cache.get(key)
        if got is None:
            dims = [c.shape[1] for c in self._cores]
            if fibre >= b:
                base, side, j = self._right(b), dims[b:], fibre - b
            else:
                base, side, j = self._left(b), dims[:b], fibre
            arr = base.reshape(*side, base.shape[-1])
            got = np.ascontiguousarray(np.moveaxis(arr, j, -2)).reshape(-1, side[j],
                                                                        base.shape[-1])
            self._fibre_cache[key] = got
        return got

    def _other_rows(self, b: int, fibre: int) -> np.ndarray:
        """The cached product on the other side of bond ``b`` (rows, ``R_b``)."""
        n_cores = len(self._cores)
        if fibre >= b:
            return self._left(b) if b > 0 else np.ones((1, 1), self._fcores[0].dtype)
        return self._right(b) if b < n_cores else np.ones((1, 1), self._fcores[0].dtype)

    def _split(self, idx: np.ndarray, b: int, fibre: int) -> np.ndarray:
        """Fibres at ``idx`` (the tensor's axis order) from the two products meeting at bond ``b``.

        Per query: one row of the product on the other side (``R_b``) and the fibre's
        contiguous ``(I_fibre, R_b)`` block, multiplied - ``I_fibre R_b`` multiply-adds
        and ``(1 + I_fibre) R_b`` values read. In blocks of queries, so the gathered
        rows stay in the processor's cache. The rows are found straight from the query's
        columns (no reordered copy of ``idx``); the fibre's column is not read.
        """
        dims = [c.shape[1] for c in self._cores]
        n_cores = len(dims)
        block = self._fibre_block(b, fibre)
        other = self._other_rows(b, fibre)
        if fibre >= b:
            o_cols, s_cols = list(range(b)), [k for k in range(b, n_cores) if k != fibre]
        else:
            o_cols, s_cols = list(range(b, n_cores)), [k for k in range(b) if k != fibre]

        def lin(cols: list[int]) -> np.ndarray:  # row-major index of TT positions, Horner
            if not cols:
                return np.zeros(idx.shape[0], np.intp)
            out = idx[:, self._order[cols[0]]].astype(np.intp)  # a contiguous copy
            for k in cols[1:]:
                out *= dims[k]
                out += idx[:, self._order[k]]
            return out

        lo, ls = lin(o_cols), lin(s_cols)
        m = idx.shape[0]
        out = np.empty((m, dims[fibre]), dtype=block.dtype)
        for s0 in range(0, m, _SPLIT_CHUNK):
            s1 = min(m, s0 + _SPLIT_CHUNK)
            out[s0:s1] = np.einsum("mr,mfr->mf", np.take(other, lo[s0:s1], axis=0),
                                   np.take(block, ls[s0:s1], axis=0))
        return out

    def _eval(self, idx: np.ndarray, fibre: int | None = None) -> np.ndarray:
        """Values (or fibres along TT position ``fibre``) at indices ``idx`` given in the
        tensor's axis order."""
        cores = self._fcores
        dims = [c.shape[1] for c in cores]
        mrows = idx.shape[0]
        if mrows == 0:
            return np.empty((0, dims[fibre]) if fibre is not None else (0,), cores[0].dtype)
        a, b, expand = self._plan(fibre, mrows)
        if expand and fibre is not None and a == b:
            return self._split(idx, a, fibre)
        t = idx[:, list(self._order)]
        if expand and fibre is not None:
            n = dims[fibre]
            t = np.repeat(t, n, axis=0)
            t[:, fibre] = np.tile(np.arange(n), mrows)
            return self._chain(t, a, b, None).reshape(mrows, n)
        return self._chain(t, a, b, fibre)

    def _chain(self, t: np.ndarray, a: int, b: int, fibre: int | None) -> np.ndarray:
        cores = self._fcores
        n_cores = len(cores)
        dims = [c.shape[1] for c in cores]
        mrows = t.shape[0]
        if a > 0:
            lin = np.ravel_multi_index(tuple(t[:, :a].T), dims[:a]) if a > 1 else t[:, 0]
            v = self._left(a)[lin]
        else:
            v = np.ones((mrows, 1), dtype=cores[0].dtype)
        rep = 1
        for k in range(a, b):
            core = cores[k]
            if k == fibre:
                r, n, s = core.shape
                v = (v @ core.reshape(r, n * s)).reshape(mrows * n, s)
                rep = n
            else:
                ix = t[:, k] if rep == 1 else np.repeat(t[:, k], rep)
                v = _grouped_apply(v, core, ix)
        if b < n_cores:
            lin = np.ravel_multi_index(tuple(t[:, b:].T), dims[b:]) if b < n_cores - 1 \
                else t[:, b]
            w = self._right(b)[lin]  # (M, R_b)
        else:
            w = None
        if fibre is not None:
            v = v.reshape(mrows, rep, -1)
            return v[:, :, 0] if w is None else np.einsum("mnr,mr->mn", v, w)
        return v[:, 0] if w is None else np.einsum("mr,mr->m", v, w)

    # ---- queries -------------------------------------------------------

    def evaluate(self, indices: ArrayLike) -> np.ndarray:
        """Values at ``M`` multi-indices given in the tensor's own axis order.

        Queries are answered with cached prefix/suffix products (for a BTF in
        order x, y, c, v, l: the (x, y) and (v, l) halves) and one GEMM per
        distinct index of each remaining core.

        Parameters
        ----------
        indices
            ``(M, N)`` non-negative integers.

        Returns
        -------
        numpy.ndarray
            ``(M,)`` float32 (float64 for float64 cores).
        """
        idx = check_indices(indices, self.shape)
        return self._eval(idx)

    def fibers(self, indices: ArrayLike, axis: int) -> np.ndarray:
        """Whole fibres along ``axis`` (e.g. the 3 colours of ``M`` texels) in one call.

        Parameters
        ----------
        indices
            ``(M, N)`` integers in the tensor's axis order; column ``axis`` is ignored.
        axis
            Tensor axis kept whole.

        Returns
        -------
        numpy.ndarray
            ``(M, shape[axis])``.
        """
        axis = self._check_axis(axis)
        idx = self._fibre_indices(indices, axis)
        return self._eval(idx, fibre=self._pos[axis])

    def grouped_fibers(self, indices: ArrayLike, axis: int, by: Sequence[int]) -> np.ndarray:
        """:meth:`fibers` for queries sharing the indices of the axes ``by`` (a rendered frame).

        When ``by`` and ``axis`` occupy the cores at one end of the train (for a BTF
        in order x, y, c, v, l: c, v and l), that end is contracted once per distinct
        ``by`` combination into an ``(R, I_axis)`` block, and each query only
        multiplies its row of the other end (a cached prefix product, or one GEMM per
        distinct index) with its group's block: ``R * I_axis`` multiply-adds a query
        instead of the middle core's ``R * I_axis * R'``. Otherwise, or when the
        queries hardly share indices, this is :meth:`fibers`. Once the split kernel's
        caches are built (:meth:`warm_up`, :meth:`prepare_grouped`) it answers instead,
        in any mode order: a 64 x 64 scene frame decoded in 40 ms that way against 129 ms
        by the per-group blocks (measured under load).
        """
        axis = self._check_axis(axis)
        groups = [self._check_axis(a) for a in by]
        if len(set(groups)) != len(groups) or axis in groups:
            raise ValueError(f"by must name distinct axes other than {axis}, got {list(by)}")
        idx = self._fibre_indices(indices, axis)
        f = self._pos[axis]
        a, b, expand = self._plan(f, idx.shape[0], force=True)
        if expand and a == b and (a, f) in self._fibre_cache:
            # the split kernel's caches are built (render.prepare): a gather and a small
            # product per query beat the per-group loop below in every mode order
            return self._split(idx, a, f)
        n_cores = len(self._cores)
        block = sorted({self._pos[a] for a in groups} | {self._pos[axis]})
        if block == list(range(n_cores - len(block), n_cores)):
            at_end = True
        elif block == list(range(len(block))):
            at_end = False
        else:
            return self.fibers(idx, axis)
        t = idx[:, list(self._order)]
        gpos = sorted(self._pos[a] for a in groups)
        keys, inverse = distinct_rows(t[:, gpos], [self._fcores[p].shape[1] for p in gpos])
        if len(keys) * 4 > t.shape[0]:
            return self.fibers(idx, axis)
        gcol = {p: keys[:, j] for j, p in enumerate(gpos)}
        cores = self._fcores
        if at_end:
            k = block[0]
            w = np.ones((len(keys), 1, 1), dtype=cores[0].dtype)  # (G, R_right, F)
            for p in range(n_cores - 1, k - 1, -1):
                w = _block_step(cores[p], w, gcol.get(p), p == f, from_right=True)
            rows_of = self._prefix_rows
        else:
            k = block[-1] + 1
            w = np.ones((len(keys), 1, 1), dtype=cores[0].dtype)  # (G, R_left, F)
            for p in range(k):
                w = _block_step(cores[p], w, gcol.get(p), p == f, from_right=False)
            rows_of = self._suffix_rows
        blocks = w  # (G, R_k, F)
        out = np.empty((t.shape[0], blocks.shape[2]), dtype=blocks.dtype)
        perm = np.argsort(inverse, kind="stable")
        # in chunks of queries (group-sorted) so the (chunk, R_k) rows stay in cache
        step = max(256, CACHE_ELEMS // 8 // max(1, blocks.shape[1]))
        for s0 in range(0, perm.size, step):
            part = perm[s0:s0 + step]
            rows = rows_of(t[part], k)  # (m, R_k)
            g = inverse[part]
            cuts = np.flatnonzero(np.diff(g)) + 1
            for a, b in zip(np.concatenate(([0], cuts)).tolist(),
                            np.concatenate((cuts, [part.size])).tolist(), strict=True):
                out[part[a:b]] = rows[a:b] @ blocks[g[a]]
        return out

    def _prefix_rows(self, t: np.ndarray, k: int) -> np.ndarray:
        """Rows ``G_0[t_0] ... G_{k-1}[t_{k-1}]`` (M, R_k) of TT-ordered queries ``t``."""
        cores = self._fcores
        dims = [c.shape[1] for c in cores]
        a, size = 1, dims[0]
        for b in range(2, k + 1):
            size *= dims[b - 1]
            if b in self._left_cache or size * cores[b - 1].shape[2] <= self.cache_limit:
                a = b
        lin = np.ravel_multi_index(tuple(t[:, :a].T), dims[:a]) if a > 1 else t[:, 0]
        v = self._left(a)[lin]
        for p in range(a, k):
            v = _grouped_apply(v, cores[p], t[:, p])
        return v

    def _suffix_rows(self, t: np.ndarray, k: int) -> np.ndarray:
        """Rows ``(G_k[t_k] ... G_{N-1}[t_{N-1}])^T`` (M, R_k) of TT-ordered queries ``t``."""
        cores = self._fcores
        n_cores = len(cores)
        dims = [c.shape[1] for c in cores]
        b, size = n_cores - 1, dims[-1]
        for c in range(n_cores - 2, k - 1, -1):
            size *= dims[c]
            if c in self._right_cache or size * cores[c].shape[0] <= self.cache_limit:
                b = c
        lin = np.ravel_multi_index(tuple(t[:, b:].T), dims[b:]) if b < n_cores - 1 \
            else t[:, b]
        w = self._right(b)[lin]
        for p in range(b - 1, k - 1, -1):
            w = _grouped_apply(w, np.ascontiguousarray(cores[p].transpose(2, 1, 0)), t[:, p])
        return w

    def slice(self, fixed: Mapping[int, int]) -> np.ndarray:
        """Decode the sub-tensor with the axes in ``fixed`` held at given indices.

        Parameters
        ----------
        fixed
            ``{axis: index}`` in the tensor's own axes; ``{}`` decodes everything.

        Returns
        -------
        numpy.ndarray
            The free axes in the tensor's own axis order (a 0-d array if all are fixed).
        """
        fixed = self._check_fixed(fixed)
        blocks = []
        for k, core in enumerate(self._fcores):
            ax = self._order[k]
            blocks.append(core[:, fixed[ax]:fixed[ax] + 1, :] if ax in fixed else core)
        out = _contract_chain(blocks)
        free_tt = [ax for ax in self._order if ax not in fixed]
        out = out.reshape([self._shape[ax] for ax in free_tt])
        perm = sorted(range(len(free_tt)), key=lambda i: free_tt[i])
        if perm != list(range(len(perm))):
            check_memory(out.nbytes, f"reordering a decoded {out.shape} block")
            out = np.ascontiguousarray(out.transpose(perm))
        return out

    def _check_axis(self, axis: int) -> int:
        try:
            ax = int(axis)
        except (TypeError, ValueError):
            raise ValueError(f"axis must be an integer, got {axis!r}") from None
        if not 0 <= ax < self.ndim:
            raise ValueError(f"axis {axis} out of range for a {self.ndim}-mode tensor")
        return ax

    def _check_fixed(self, fixed: Mapping[int, int]) -> dict[int, int]:
        if not isinstance(fixed, Mapping):
            raise ValueError(f"fixed must be a mapping {{axis: index}}, got {fixed!r}")
        out: dict[int, int] = {}
        for ax, ix in fixed.items():
            ax = self._check_axis(ax)
            if int(ix) != ix:
                raise ValueError(f"index for axis {ax} must be an integer, got {ix!r}")
            ix = int(ix)
            if not 0 <= ix < self._shape[ax]:
                raise IndexError(
                    f"index {ix} out of range for axis {ax} of size {self._shape[ax]}")
            out[ax] = ix
        return out
