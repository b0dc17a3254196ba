"""The stability matrix: the methods' kernels over inputs where tensor methods fail.

Every case builds a small tensor that stresses one failure mode (degenerate,
incompressible, ill-conditioned, out of float16 range, broken), runs the kernel of
every registered method that declares one (:class:`ttcore.methods.Kernel`, in the
method's own files: TT-SVD, Tucker and the PCA's truncated SVD) on it, and classifies
what happened:

``ok``
    A result came back, its reported error equals the true error (measured on
    the dense reconstruction) and respects the bound.
``warned``
    A result came back with a warning; the reported error equals the true
    error, which may exceed the requested tolerance (a rank cap bound).
``refused``
    A documented exception (``ValueError``, ``InsufficientMemoryError``) with
    a message was raised before anything was returned.
``WRONG``
    Anything else: an undocumented exception, a reported error that differs
    from the truth, or a bound violated without a warning. Never acceptable.

:func:`run_matrix` runs every case; :func:`to_markdown` renders the table that
``docs/STABILITY.md`` holds (``python -m ttcore.bench.stability`` writes it).
"""

from __future__ import annotations

import contextlib
import logging
import math
import platform
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal
from unittest import mock

import numpy as np
import scipy.linalg

from .. import methods as registry
from .._validate import InsufficientMemoryError
from ..decompositions import Decomposition

__all__ = ["CASES", "Case", "Outcome", "methods", "run_case", "run_matrix", "to_markdown"]

Kind = Literal["ok", "warned", "refused", "WRONG"]
#: What a rank limit means to a kernel (:attr:`ttcore.methods.Kernel.limit`).
Limit = Literal["cap", "fixed"]

#: float32 compute rounding allowed on top of the requested tolerance (relative).
F32_SLACK = 2e-5


@dataclass(frozen=True)
class Case:
    """One row of the matrix.

    Attributes
    ----------
    name
        Short identifier (used as the test id).
    description
        What the input is and why it is hard.
    make
        Builds the input from a seeded generator.
    eps
        Tolerance given to every kernel.
    expect
        Documented outcome: the same for every method, or one per meaning of the rank
        limit (``{"cap": ..., "fixed": ...}``, see :class:`ttcore.methods.Kernel`).
    limit
        A rank limit given with ``eps`` (``None``: none); each kernel reads it as its
        :attr:`~ttcore.methods.Kernel.limit` says (a cap on the ranks, or the ranks).
    storage
        Also check float16 storage (``astype``) of the result.
    patch
        Optional context-manager factory active while compressing (simulated
        LAPACK failures).
    """

    name: str
    description: str
    make: Callable[[np.random.Generator], np.ndarray]
    eps: float
    expect: Kind | Mapping[Limit, Kind]
    limit: int | None = None
    storage: bool = False
    patch: Callable[[], contextlib.AbstractContextManager[Any]] | None = None

    def expected(self, method: str) -> Kind:
        """The documented outcome for the registered method called ``method``."""
        if isinstance(self.expect, str):
            return self.expect
        return self.expect[_kernel(method).limit]


@dataclass
class Outcome:
    """What one method did on one case."""

    case: str
    method: str
    kind: Kind
    detail: str
    ranks: tuple[int, ...] | None = None
    reported_error: float | None = None
    true_error: float | None = None
    bound: float | None = None
    storage_error: float | None = None
    fallback: str = ""
    seconds: float = 0.0


# ---------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------


def _random_tt(rng: np.random.Generator, dims: Sequence[int], ranks: Sequence[int]) -> np.ndarray:
    r = [1, *ranks, 1]
    out = np.ones((1, 1))
    for k, n in enumerate(dims):
        core = rng.standard_normal((r[k], n * r[k + 1]))
        out = (out @ core).reshape(-1, r[k + 1])
    return out.reshape(dims)


def _random_tucker(rng: np.random.Generator, dims: Sequence[int],
                   ranks: Sequence[int], core: np.ndarray | None = None) -> np.ndarray:
    t = rng.standard_normal(tuple(ranks)) if core is None else core
    for mode, (n, r) in enumerate(zip(dims, ranks, strict=True)):
        q = np.linalg.qr(rng.standard_normal((n, r)))[0]
        t = np.moveaxis(np.tensordot(q, t, axes=(1, mode)), 0, mode)
    return t


def _with_spectrum(rng: np.random.Generator, rows: int, cols: int,
                   sv: np.ndarray, dims: Sequence[int]) -> np.ndarray:
    """A tensor whose first unfolding has exactly the singular values ``sv``."""
    k = sv.size
    u = np.linalg.qr(rng.standard_normal((rows, k)))[0]
    v = np.linalg.qr(rng.standard_normal((cols, k)))[0]
    return ((u * sv) @ v.T).reshape(dims)


def _ill_conditioned(rng: np.random.Generator) -> np.ndarray:
    return _with_spectrum(rng, 12, 300, np.logspace(0, -12, 12), (12, 10, 30))


def _repeated(rng: np.random.Generator) -> np.ndarray:
    return _with_spectrum(rng, 10, 120, np.array([1.0] * 5 + [0.5] * 5), (10, 12, 10))


def _clustered(rng: np.random.Generator) -> np.ndarray:
    sv = 1.0 - 1e-7 * np.arange(10)
    return _with_spectrum(rng, 10, 120, sv, (10, 12, 10))


@contextlib.contextmanager
def _lapack_fails_once() -> Iterator[None]:
    """The first eigh and the first SVD call raise LinAlgError, as a non-converging gesdd."""
    state = {"eigh": 0, "svd": 0}
    real_eigh, real_svd = scipy.linalg.eigh, scipy.linalg.svd
    real_np_svd, real_np_eigh = np.linalg.svd, np.linalg.eigh

    def failing(name: str, real: Callable[..., Any]) -> Callable[..., Any]:
        def f(*args: Any, **kwargs: Any) -> Any:
            state[name] += 1
            if state[name] == 1:
                raise np.linalg.LinAlgError(f"simulated: {name} did not converge")
            return real(*args, **kwargs)
        return f

    with mock.patch("scipy.linalg.eigh", failing("eigh", real_eigh)), \
            mock.patch("scipy.linalg.svd", failing("svd", real_svd)), \
            mock.patch("numpy.linalg.svd", failing("svd", real_np_svd)), \
            mock.patch("numpy.linalg.eigh", failing("eigh", real_np_eigh)):
        yield


@contextlib.contextmanager
def _small_memory() -> Iterator[None]:
    """Pretend only 100 kB may be used (the env override of :func:`check_memory`)."""
    with mock.patch.dict("os.environ", {"TTBTF_MAX_BYTES": "1e5"}):
        yield


def _nan(rng: np.random.Generator) -> np.ndarray:
    a = rng.random((6, 5, 4))
    a[2, 3, 1] = np.nan
    return a


def _inf(rng: np.random.Generator) -> np.ndarray:
    a = rng.random((6, 5, 4))
    a[0, 0, 0] = np.inf
    return a


_OK: Kind = "ok"
_REFUSED: Kind = "refused"

CASES: tuple[Case, ...] = (
    Case("all-zero", "every value 0 (||A|| = 0: relative error defined as 0)",
         lambda rng: np.zeros((6, 5, 4, 3)), 0.1, _OK),
    Case("constant", "every value 7 (rank 1 in every sense)",
         lambda rng: np.full((6, 5, 4, 3), 7.0), 0.01, _OK),
    Case("rank-1", "outer product of four random vectors",
         lambda rng: np.einsum("i,j,k,l->ijkl", *(rng.standard_normal(n) for n in (6, 5, 4, 3))),
         0.01, _OK),
    Case("tt-rank-(2,3,2)", "exact TT ranks 2, 3, 2 (TT must find them)",
         lambda rng: _random_tt(rng, (6, 7, 8, 5), (2, 3, 2)), 1e-4, _OK),
    Case("tucker-rank-(2,3,2,2)", "exact multilinear ranks 2, 3, 2, 2",
         lambda rng: _random_tucker(rng, (6, 7, 8, 5), (2, 3, 2, 2)), 1e-4, _OK),
    Case("white-noise", "i.i.d. Gaussian noise: incompressible, ranks grow to the full bound",
         lambda rng: rng.standard_normal((8, 8, 8, 8)), 0.1, _OK),
    Case("eps=0", "random tensor at eps 0: lossless up to float32 rounding",
         lambda rng: rng.random((6, 5, 4, 3)), 0.0, _OK),
    Case("eps=0.999", "tolerance near 1: the smallest possible ranks",
         lambda rng: rng.random((6, 5, 4, 3)), 0.999, _OK),
    Case("size-1-modes", "modes of size 1 between real ones",
         lambda rng: rng.random((1, 5, 1, 4, 1)), 0.05, _OK),
    Case("2-modes", "a plain matrix", lambda rng: rng.random((40, 30)), 0.05, _OK),
    Case("7-modes", "seven modes of size 3 to 4",
         lambda rng: _random_tt(rng, (3, 4, 3, 4, 3, 4, 3), (2, 3, 3, 3, 3, 2)), 0.01, _OK),
    Case("hdr-1e6", "values up to 1e6, beyond float16's 65504 (float16 storage must rescale)",
         lambda rng: 1e6 * rng.random((8, 7, 6, 5)), 0.05, _OK, storage=True),
    Case("tiny-1e-9", "values around 1e-9, below float16's subnormals (storage must rescale)",
         lambda rng: 1e-9 * rng.random((8, 7, 6, 5)), 0.05, _OK, storage=True),
    Case("dynamic-range-1e12", "log-uniform values from 1e-6 to 1e6 (float16 storage)",
         lambda rng: np.exp(rng.uniform(np.log(1e-6), np.log(1e6), (8, 7, 6, 5))), 0.05, _OK,
         storage=True),
    Case("repeated-sv", "unfolding with five-fold repeated singular values (ties at the cut)",
         _repeated, 0.3, _OK),
    Case("clustered-sv", "ten singular values within 1e-6 of each other",
         _clustered, 0.2, _OK),
    Case("ill-conditioned", "unfolding spectrum from 1 down to 1e-12 at eps 1e-6 "
         "(float32 Gram squares the condition number: needs a fallback)",
         _ill_conditioned, 1e-6, _OK),
    Case("ranks-beyond-modes", "rank limit 10 > mode sizes 4..6: fixed ranks are clipped "
         "(a warning), a rank cap does not bind",
         lambda rng: rng.random((4, 5, 6)), 0.01, {"cap": "ok", "fixed": "warned"}, limit=10),
    Case("rank-cap-binds", "rank limit 2 on noise: a rank cap cannot meet the tolerance (a "
         "warning), fixed ranks promise none",
         lambda rng: rng.standard_normal((6, 6, 6)), 0.01, {"cap": "warned", "fixed": "ok"},
         limit=2),
    Case("nan", "one NaN value", _nan, 0.1, _REFUSED),
    Case("inf", "one Inf value", _inf, 0.1, _REFUSED),
    Case("too-big-for-memory", "a 40^3 tensor when only 100 kB may be used: refused with the "
         "estimate before allocating", lambda rng: rng.random((40, 40, 40)), 0.1, _REFUSED,
         patch=_small_memory),
    Case("lapack-fails", "the first eigh and SVD raise LinAlgError (gesdd not converging)",
         lambda rng: rng.random((10, 9, 8)), 1e-3, _OK, patch=_lapack_fails_once),
)


# ---------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------


def methods() -> tuple[str, ...]:
    """The listed methods with a :class:`~ttcore.methods.Kernel`: the matrix's columns."""
    return tuple(m.name for m in registry.all_methods() if m.kernel is not None)


def _kernel(method: str) -> registry.Kernel:
    kernel = registry.get(method).kernel
    if kernel is None:
        raise ValueError(f"method {method!r} declares no kernel for the stability matrix; "
                         f"those that do: {', '.join(methods())}")
    return kernel


def _compress(case: Case, method: str, a: np.ndarray) -> Decomposition:
    return _kernel(method).compress(a, case.eps, case.limit)


def _true_error(a: np.ndarray, approx: np.ndarray) -> float:
    a64 = a.astype(np.float64)
    num = float(np.linalg.norm(approx.astype(np.float64) - a64))
    den = float(np.linalg.norm(a64))
    return 0.0 if den == 0 and num == 0 else (math.inf if den == 0 else num / den)


def run_case(case: Case, method: str, seed: int = 0) -> Outcome:
    """Run one method on one case and classify the outcome (see the module docstring)."""
    a = case.make(np.random.default_rng(seed))
    ctx = case.patch() if case.patch is not None else contextlib.nullcontext()
    t0 = time.perf_counter()
    logged = _Recorder()
    logger = logging.getLogger("ttcore")
    logger.addHandler(logged)
    try:
        return _run(case, method, a, ctx, t0, logged)
    finally:
        logger.removeHandler(logged)


class _Recorder(logging.Handler):
    """Collects the warnings ttcore logs (fallbacks it took) during one run."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def _run(case: Case, method: str, a: np.ndarray, ctx: Any, t0: float,
         logged: _Recorder) -> Outcome:
    kernel = _kernel(method)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with ctx:
                dec = _compress(case, method, a)
        except (ValueError, InsufficientMemoryError) as exc:
            return Outcome(case.name, method, "refused", f"{type(exc).__name__}: {exc}",
                           seconds=time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001 - anything else is the bug we look for
            return Outcome(case.name, method, "WRONG",
                           f"undocumented {type(exc).__name__}: {exc}",
                           seconds=time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    warned = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    true = _true_error(a, dec.full())
    reported = dec.error
    # fixed ranks promise no tolerance: the error is only reported
    fixed = kernel.limit == "fixed" and case.limit is not None
    bound = None if fixed else case.eps + F32_SLACK
    used = ", ".join(kernel.fallbacks(dec))
    out = Outcome(case.name, method, "ok", "", ranks=tuple(int(r) for r in dec.ranks),
                  reported_error=reported, true_error=true, bound=bound,
                  fallback="; ".join([f for f in [used, *logged.messages] if f]),
                  seconds=seconds)
    if reported is None or not math.isfinite(reported) or \
            abs(reported - true) > 1e-4 * max(1.0, true) + F32_SLACK:
        out.kind, out.detail = "WRONG", f"reported error {reported} but true error {true:.3g}"
        return out
    if case.storage:
        stored = dec.astype(np.float16)
        approx16 = stored.full()
        if not np.isfinite(approx16).all():
            out.kind, out.detail = "WRONG", "float16 storage produced Inf/NaN"
            return out
        out.storage_error = _true_error(a, approx16)
        if out.storage_error > true + 0.01:
            out.kind = "WRONG"
            out.detail = f"float16 storage lost too much: {out.storage_error:.3g}"
            return out
    if warned:
        out.kind, out.detail = "warned", warned[0]
    elif bound is not None and true > bound:
        out.kind, out.detail = "WRONG", f"error {true:.3g} > bound {bound:.3g} without a warning"
    return out


def run_matrix(cases: Sequence[Case] = CASES, seed: int = 0) -> list[Outcome]:
    """Run every case with every method of :func:`methods`."""
    return [run_case(c, m, seed) for c in cases for m in methods()]


def _fmt(x: float | None, spec: str = ".2e") -> str:
    return "" if x is None else format(x, spec)


def to_markdown(outcomes: Sequence[Outcome], cases: Sequence[Case] = CASES) -> str:
    """Render outcomes as the Markdown of ``docs/STABILITY.md``."""
    desc = {c.name: c.description for c in cases}
    lines = [
        "# Stability matrix",
        "",
        "Generated by `python -m ttcore.bench.stability` "
        f"(Python {platform.python_version()}, numpy {np.__version__}); do not edit by hand.",
        "Outcomes: **ok** - the reported error is the true error and within the bound "
        f"(eps + {F32_SLACK:g} float32 rounding); **warned** - a warning says the tolerance "
        "was not met and the reported error is still the true one; **refused** - a clear "
        "ValueError/InsufficientMemoryError before anything is returned; **WRONG** - never "
        "acceptable (the tests fail on it).",
        "",
        "| case | input | method | outcome | ranks | reported error | true error | bound | "
        "float16 storage error | fallback | time (s) | detail |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        ranks = "" if o.ranks is None else ",".join(map(str, o.ranks))
        detail = o.detail.replace("|", "/").replace("\n", " ")
        if len(detail) > 120:
            detail = detail[:117] + "..."
        lines.append(
            f"| {o.case} | {desc.get(o.case, '')} | {o.method} | {o.kind} | {ranks} | "
            f"{_fmt(o.reported_error)} | {_fmt(o.true_error)} | {_fmt(o.bound)} | "
            f"{_fmt(o.storage_error)} | {o.fallback} | {o.seconds:.3f} | {detail} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Write the matrix to ``docs/STABILITY.md`` (or the path given)."""
    args = list(sys.argv[1:] if argv is None else argv)
    path = args[0] if args else "docs/STABILITY.md"
    outcomes = run_matrix()
    text = to_markdown(outcomes)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    bad = [o for o in outcomes if o.kind == "WRONG"]
    sys.stdout.write(f"wrote {path}: {len(outcomes)} rows, {len(bad)} WRONG\n")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
