"""Matrices read in blocks converted to a compute dtype on the fly, and small BLAS helpers.

:class:`Matrix` is the mode-0 unfolding of a tensor of any dtype and strides (or a float array
an algorithm owns), :class:`Rows` the unfolding with the leading axes as rows (optionally
contracted with a right factor on the fly), :class:`Transposed` the transpose of a
:class:`Rows`. A block is converted in a reused buffer, so a uint8 input never gets a
full-size float copy and a mode order is applied by a strided view.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import scipy.linalg
import scipy.linalg.blas as blas

from .norms import sq_norm

__all__ = ["BLOCK_ELEMS", "BYTE_CHUNK", "Matrix", "Rows", "Transposed", "block_elems",
           "byte_gram_add", "compact_columns", "is_bytes", "orthonormalize", "residual_energy",
           "symmetrize_upper", "syrk_add"]

#: Elements of one converted input block (float32: 32 MiB).
BLOCK_ELEMS = 1 << 23


def block_elems(size: int) -> int:
    """Elements of one converted block of a ``size``-element matrix, for memory plans: a
    block never holds more than the whole matrix (so a small job plans small blocks)."""
    return min(BLOCK_ELEMS, int(size))


def _blockwise(blocks: Iterator[tuple[int, int, np.ndarray]], out: np.ndarray, x: np.ndarray,
               *, transpose: bool, accumulate: bool,
               tick: Callable[[], None] | None) -> np.ndarray:
    """Multiply a matrix given as ``(a, b, block)`` pieces (column or row blocks) by ``x``.

    ``accumulate``: each block's product is added to ``out`` (the blocks split
    the contracted index, so ``x[a:b]`` is used); otherwise each block fills
    ``out[a:b]``. ``transpose`` multiplies by the transposed blocks.
    """
    for a, b, blk in blocks:
        op = blk.T if transpose else blk
        if accumulate:
            out += op @ x[a:b]
        else:
            out[a:b] = op @ x
        if tick is not None:
            tick()
    return out


class _Blocked:
    """``M @ x`` and ``M.T @ y`` for a matrix read in blocks (the range finder's interface).

    A subclass reads column blocks (``by_columns``: the blocks split the contracted index
    of ``M @ x``, so their products are summed) or row blocks (each fills rows of ``M @ x``).
    """

    m: int
    n: int
    by_columns: bool = True

    def _product_blocks(self, dtype: np.dtype) -> Iterator[tuple[int, int, np.ndarray]]:
        raise NotImplementedError

    def matmul(self, x: np.ndarray, tick: Callable[[], None] | None = None) -> np.ndarray:
        """``M @ x`` for ``x`` of shape ``(n, b)``, block by block in ``x``'s dtype."""
        cols = self.by_columns
        out = (np.zeros if cols else np.empty)((self.m, x.shape[1]), x.dtype)
        return _blockwise(self._product_blocks(x.dtype), out, x, transpose=False,
                          accumulate=cols, tick=tick)

    def rmatmul(self, y: np.ndarray, tick: Callable[[], None] | None = None) -> np.ndarray:
        """``M.T @ y`` for ``y`` of shape ``(m, b)``, block by block in ``y``'s dtype."""
        cols = self.by_columns
        out = (np.empty if cols else np.zeros)((self.n, y.shape[1]), y.dtype)
        return _blockwise(self._product_blocks(y.dtype), out, y, transpose=True,
                          accumulate=not cols, tick=tick)


class Matrix(_Blocked):
    """An ``(m, n)`` matrix whose blocks are produced in a compute dtype.

    Wraps either the (strided, any-dtype) mode-0 unfolding of the input tensor
    or a float array owned by the algorithm, so the first step never needs a
    converted copy of the whole input.
    """

    def __init__(self, tensor: np.ndarray) -> None:
        self.tensor = tensor  # N-d, axis 0 = rows, the rest flattened = columns
        self.m = int(tensor.shape[0])
        self.n = int(np.prod(tensor.shape[1:], dtype=np.int64))

    @property
    def shape(self) -> tuple[int, int]:
        return self.m, self.n

    def _product_blocks(self, dtype: np.dtype) -> Iterator[tuple[int, int, np.ndarray]]:
        return self.col_blocks(dtype)

    def dense(self, dtype: np.dtype) -> np.ndarray:
        """The whole matrix in ``dtype`` (a view when possible)."""
        return np.ascontiguousarray(self.tensor, dtype=dtype).reshape(self.m, self.n)

    def col_blocks(self, dtype: np.dtype, max_elems: int | None = None
                   ) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield ``(c0, c1, block)`` with ``block = M[:, c0:c1]`` in ``dtype``.

        A block is a view when no conversion is needed; a converted block lives
        in a buffer that is reused for the next block, so consume each block
        before advancing the iterator.
        """
        t, m = self.tensor, self.m
        max_elems = BLOCK_ELEMS if max_elems is None else max_elems
        if t.ndim > 2 and t.flags.c_contiguous:
            t = t.reshape(m, self.n)  # a view: long contiguous rows convert fastest
        buf: np.ndarray | None = None
        if t.ndim == 2:
            step = max(1, max_elems // max(1, m))
            for c0 in range(0, self.n, step):
                c1 = min(self.n, c0 + step)
                view = t[:, c0:c1]
                if view.dtype == dtype:
                    yield c0, c1, view
                    continue
                if buf is None or buf.shape[1] != c1 - c0:
                    buf = np.empty((m, c1 - c0), dtype=dtype)
                buf[...] = view
                yield c0, c1, buf
            return
        dims = t.shape[1:]
        # smallest j such that one index range along dims[j] keeps blocks small
        inner = 1
        j = len(dims)
        while j > 0 and m * inner * dims[j - 1] <= max_elems:
            j -= 1
            inner *= dims[j]
        if j == 0:
            yield 0, self.n, self.dense(dtype)
            return
        j -= 1  # axis whose index range is split; axes after it are whole
        step = max(1, max_elems // max(1, m * inner))
        outer_dims = dims[:j]
        for outer in np.ndindex(*outer_dims):
            base = (int(np.ravel_multi_index(outer, outer_dims)) if outer_dims else 0) * dims[j]
            for a in range(0, dims[j], step):
                b = min(dims[j], a + step)
                blk = t[(slice(None),) + outer + (slice(a, b),)]
                if buf is None or buf.shape != blk.shape:
                    buf = np.empty(blk.shape, dtype=dtype)
                buf[...] = blk  # strided gather + cast in one pass, into a reused buffer
                yield (base + a) * inner, (base + b) * inner, buf.reshape(m, -1)

    def row_blocks(self, dtype: np.dtype, max_elems: int | None = None
                   ) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield ``(r0, r1, block)`` with ``block = M[r0:r1]`` as C-contiguous ``dtype``."""
        max_elems = BLOCK_ELEMS if max_elems is None else max_elems
        step = max(1, max_elems // max(1, self.n))
        for r0 in range(0, self.m, step):
            r1 = min(self.m, r0 + step)
            blk = np.ascontiguousarray(self.tensor[r0:r1], dtype=dtype)
            yield r0, r1, blk.reshape(r1 - r0, self.n)


class Rows(_Blocked):
    """An ``(m, n)`` matrix whose rows are the leading axes of a tensor.

    ``M[(i_0 .. i_{p-1}), (i_p .. i_{N-1})]`` for a tensor of any dtype and
    strides, read in row blocks converted to a compute dtype. With ``right``
    (``I_{N-1} x r``) the last axis is contracted with it on the fly, so the
    columns are ``(i_p .. i_{N-2}, r)``: the projection of the previous
    right-to-left step is never stored.
    """

    by_columns = False

    def __init__(self, tensor: np.ndarray, n_lead: int, right: np.ndarray | None = None) -> None:
        self.tensor, self.n_lead, self.right = tensor, n_lead, right
        self.m = int(np.prod(tensor.shape[:n_lead], dtype=np.int64))
        self.row_size = int(np.prod(tensor.shape[n_lead:], dtype=np.int64))
        last = int(tensor.shape[-1])
        self.n = self.row_size if right is None else self.row_size // last * right.shape[1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.m, self.n

    def row_blocks(self, dtype: np.dtype, max_elems: int | None = None
                   ) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield ``(r0, r1, M[r0:r1])`` as C-contiguous ``dtype`` blocks.

        Each block is a reused buffer: consume it before advancing.
        """
        max_elems = BLOCK_ELEMS if max_elems is None else max_elems
        t, lead = self.tensor, self.tensor.shape[:self.n_lead]
        inner, j = 1, len(lead)
        while j > 0 and inner * lead[j - 1] * self.row_size <= max_elems:
            j -= 1
            inner *= lead[j]
        if j == 0:
            yield 0, self.m, self._finish(np.ascontiguousarray(t, dtype=dtype))
            return
        j -= 1  # leading axis whose index range is split; the leading axes after it are whole
        step = max(1, max_elems // (inner * self.row_size))
        outer_dims = lead[:j]
        buf: np.ndarray | None = None
        for outer in np.ndindex(*outer_dims):
            base = (int(np.ravel_multi_index(outer, outer_dims)) if outer_dims else 0) * lead[j]
            for a in range(0, lead[j], step):
                b = min(lead[j], a + step)
                blk = t[outer + (slice(a, b),)]
                if buf is None or buf.shape != blk.shape:
                    buf = np.empty(blk.shape, dtype=dtype)
                buf[...] = blk  # gather + cast in one pass into a reused buffer
                yield (base + a) * inner, (base + b) * inner, self._finish(buf)

    def _finish(self, blk: np.ndarray) -> np.ndarray:
        rows = blk.size // self.row_size
        if self.right is None:
            return blk.reshape(rows, self.row_size)
        last = self.tensor.shape[-1]
        return (blk.reshape(-1, last) @ self.right.astype(blk.dtype, copy=False)).reshape(
            rows, self.n)

    def _product_blocks(self, dtype: np.dtype) -> Iterator[tuple[int, int, np.ndarray]]:
        return self.row_blocks(dtype)

    def dense(self, dtype: np.dtype) -> np.ndarray:
        out = np.empty((self.m, self.n), dtype=dtype)
        for a, b, blk in self.row_blocks(dtype):
            out[a:b] = blk
        return out


class Transposed:
    """``M^T`` of a :class:`Rows` for the randomized range finder (``matmul``, ``rmatmul``)."""

    def __init__(self, op: Rows) -> None:
        self.op = op
        self.m, self.n = op.n, op.m

    @property
    def shape(self) -> tuple[int, int]:
        return self.m, self.n

    def matmul(self, x: np.ndarray, tick: Callable[[], None] | None = None) -> np.ndarray:
        return self.op.rmatmul(x, tick)

    def rmatmul(self, y: np.ndarray, tick: Callable[[], None] | None = None) -> np.ndarray:
        return self.op.matmul(y, tick)


def orthonormalize(u: np.ndarray) -> np.ndarray:
    """Re-orthonormalise nearly orthonormal columns (Cholesky QR in float64)."""
    u64 = u.astype(np.float64)
    s = u64.T @ u64
    try:
        lower = np.linalg.cholesky(s)
    except np.linalg.LinAlgError:
        q, _ = np.linalg.qr(u64)
        return q.astype(u.dtype)
    q = scipy.linalg.solve_triangular(lower, u64.T, lower=True).T
    return np.ascontiguousarray(q, dtype=u.dtype)


def compact_columns(c: np.ndarray, r: int) -> np.ndarray:
    """The first ``r`` columns of a C-contiguous matrix, compacted in place (no second copy).

    Rows move towards the start of the buffer in chunks; numpy buffers any
    overlap of a chunk with its source. Returns a contiguous view of the buffer.
    """
    m, big = c.shape
    flat = c.reshape(-1)
    step = max(1, (1 << 20) // max(1, big))
    for a in range(0, m, step):
        b = min(m, a + step)
        flat[a * r:b * r].reshape(b - a, r)[...] = c[a:b, :r]
    return flat[:m * r].reshape(m, r)


#: Float32 Grams at least this wide are summed with GEMM (1024-row blocks of a 3078-wide
#: Gram, one thread: sgemm 67 GFLOP/s of syrk's flop count, ssyrk 60).
_GEMM_GRAM_MIN = 1024


def syrk_add(g: np.ndarray, m: np.ndarray) -> None:
    """``g += m @ m.T`` (upper triangle only) with BLAS syrk, without copying ``m``.

    For a C-contiguous tall block ``b`` pass ``m = b.T`` (F-contiguous) to add
    ``b.T @ b``: measured several times faster than numpy's ``b.T @ b`` for
    tall, narrow float32 blocks. Complete the lower triangle with
    :func:`symmetrize_upper` once the sum is done.
    """
    if m.dtype == np.float32 and m.shape[0] >= _GEMM_GRAM_MIN:
        if g.dtype == np.float32 and g.flags.c_contiguous and m.flags.f_contiguous:
            # accumulated in place: the upper triangle of a C-ordered g is the lower one of
            # g.T (F-ordered). A 2673-wide Gram of 11 blocks (the corduroy's second step):
            # 1.29 s against 1.55 s for a float64 sum of numpy's products (a fresh 28 MB
            # temporary, page faults and a float64 add per block)
            out = blas.ssyrk(1.0, m, beta=1.0, c=g.T, trans=0, lower=1, overwrite_c=1)
            if not np.shares_memory(out, g):  # scipy copied c after all
                g.T[...] = out
            return
        g += m @ m.T  # numpy's sgemm-based product of the whole block, added
        return
    f = blas.dsyrk if m.dtype == np.float64 else blas.ssyrk
    if m.flags.c_contiguous:
        g += f(1.0, m.T, trans=1)
    elif m.flags.f_contiguous:
        g += f(1.0, m, trans=0)
    else:
        g += f(1.0, np.ascontiguousarray(m).T, trans=1)


#: Products of 1-byte integers summed in float32 are exact over this many terms: every partial
#: sum is an integer of magnitude at most ``256 * 255**2 < 2**24``, whatever the order.
BYTE_CHUNK = 256


def is_bytes(dtype: np.dtype) -> bool:
    """Whether ``dtype`` is a 1-byte integer (uint8, int8; bool arrays are viewed as uint8)."""
    d = np.dtype(dtype)
    return d.kind in "iu" and d.itemsize == 1


def byte_gram_add(g: np.ndarray, m: np.ndarray) -> None:
    """``g += m @ m.T`` *exactly*, for a float32 ``m`` holding 1-byte integers, ``g`` float64.

    The contracted index is cut into chunks of :data:`BYTE_CHUNK`: each chunk's float32
    product is exact (integers below ``2**24``), and their float64 sum is exact below
    ``2**53`` (``2**37`` chunks). Batched float32 GEMMs instead of a float64 ``syrk``: on an
    81-wide Gram (the 64 x 64 corduroy's first right-to-left step, 995328 rows) 0.22 s
    against 0.58 s of CPU, the conversion included. ``g`` comes out full (both triangles).
    """
    s, k = m.shape
    full = k // BYTE_CHUNK * BYTE_CHUNK
    if full:
        chunks = m[:, :full].reshape(s, -1, BYTE_CHUNK).transpose(1, 0, 2)  # (c, s, chunk)
        step = max(1, (1 << 22) // max(1, s * s))  # temporaries of at most 16 MiB
        for c in range(0, chunks.shape[0], step):
            part = chunks[c:c + step]
            g += np.matmul(part, part.transpose(0, 2, 1)).sum(axis=0, dtype=np.float64)
    if full < k:
        rest = m[:, full:]
        g += rest @ rest.T


def symmetrize_upper(g: np.ndarray) -> np.ndarray:
    """Copy the upper triangle of a square matrix into its lower one, in place.

    In bands of 256 rows (a transposed block copy each, index arrays only for the diagonal
    blocks): on a 2673-wide float32 Gram 0.01 s against 0.07 s for one ``tril_indices``
    gather of the whole triangle (its two index arrays alone are 57 MB).
    """
    s = g.shape[0]
    for a in range(0, s, _BAND):
        b = min(s, a + _BAND)
        g[a:b, :a] = g[:a, a:b].T
        diag = g[a:b, a:b]
        low = np.tril_indices(b - a, -1)
        diag[low] = diag.T[low]
    return g


_BAND = 256


def residual_energy(mat: Any, u: np.ndarray, c: np.ndarray, gdtype: np.dtype,
                    wide: bool) -> float | None:
    """``||M - U C||_F^2`` block by block, accumulated in float64 (no cancellation).

    Only for a :class:`~ttcore.linalg.operands.Matrix` (``M ~ U C``); ``None`` for the
    other operators, whose callers keep the norm-difference measurement.
    """
    if type(mat) is not Matrix:
        return None
    total = 0.0
    if wide:
        for a, b, blk in mat.col_blocks(gdtype):
            total += sq_norm(blk - u @ c[:, a:b])
    else:
        for a, b, blk in mat.row_blocks(gdtype):
            total += sq_norm(blk - u[a:b] @ c)
    return total
