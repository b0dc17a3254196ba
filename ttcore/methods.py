"""The registry of compression methods: one record per method, read by everything else.

Each method (TT, Tucker, ...) registers a frozen :class:`Method` in its own
files: its name, labels, chart colour and marker, the parameters it takes
(a tolerance and/or ranks, options) with their defaults, its compress function
(dense array in, :class:`~ttcore.decompositions.base.Decomposition` out), the
decomposition class that is its file-format codec (``to_arrays`` /
``from_arrays``) and its cost model for random access. :func:`ttcore.codec.compress`,
the file format, the command line, the app and the benchmarks only read this
registry, so adding a method touches none of them::

    >>> from ttcore import methods
    >>> methods.names()
    ('tt', 'tucker', 'pca')
    >>> methods.get("tucker").label
    'N-SVD (Tucker)'

This module imports nothing from the rest of ttcore at run time, so every
layer (the decompositions included) may import it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol, TypeVar

if TYPE_CHECKING:  # annotations only: the decompositions import this module
    import numpy as np

    from .decompositions.base import Decomposition
    from .progress import ProgressCallback

__all__ = [
    "DEFAULT_EPS",
    "CompressFunction",
    "MatchFunction",
    "Matched",
    "SweepFunction",
    "Swept",
    "Method",
    "FromFactors",
    "Kernel",
    "Param",
    "Streamed",
    "all_methods",
    "baseline",
    "default",
    "from_factors",
    "from_factors_names",
    "get",
    "names",
    "register",
    "register_from_factors",
    "register_streamed",
    "streamed",
    "streamed_names",
    "unregister",
]

#: Tolerance used when neither ``eps`` nor ranks are given (about 30 dB on 8-bit BTFs).
DEFAULT_EPS = 0.05

Role = Literal["tolerance", "ranks", "option"]


@dataclass(frozen=True)
class Param:
    """One parameter a method takes.

    Attributes
    ----------
    name
        Keyword of :func:`ttcore.codec.compress` (``"eps"``, ``"ranks"``,
        ``"components"``, ``"iters"``, ...).
    role
        ``"tolerance"`` (a relative error in [0, 1)), ``"ranks"`` (sizes given
        instead of a tolerance) or ``"option"`` (anything else).
    default
        Value used when the parameter is not given.
    help
        A few words for option lists and ``--help`` (e.g. ``"one rank cap R"``).
    hint
        For ``"ranks"``: how to write them, shown when they are written wrong.
    counts
        For ``"ranks"``: how many integers may be given (e.g. ``(1, 5)``: one
        for every axis, or one per axis).
    choices
        For options: the allowed values (empty: any).
    flag
        Command-line flag when the generic ``--eps`` / ``--ranks`` do not fit
        (e.g. ``"--components"``).
    """

    name: str
    role: Role = "option"
    default: Any = None
    help: str = ""
    hint: str = ""
    counts: tuple[int, ...] = (1,)
    choices: tuple[Any, ...] = ()
    flag: str | None = None

    def parse(self, values: Sequence[int]) -> int | list[int]:
        """Ranks given as integers (e.g. from ``--ranks 8,8,3,20,20``) as the method takes them.

        One integer stays an int, several become a list.

        Raises
        ------
        ValueError
            If the count is not one of :attr:`counts` (the message is :attr:`hint`).
        """
        vals = [int(v) for v in values]
        if len(vals) not in self.counts:
            raise ValueError(self.hint or f"{self.name} takes {' or '.join(map(str, self.counts))}"
                             " integers")
        return vals[0] if len(vals) == 1 else vals


#: How a method compresses a dense array (the BTF's data, axes x, y, c, v, l):
#: ``compress(array, *, eps, ranks, order, progress, **options) -> (decomposition, settings)``.
#:
#: Called with the tolerance (``None`` when ranks were given instead), the
#: method's rank parameter (``None`` when not given), the mode order (a
#: permutation of the axes), a progress callback and the method's options
#: (defaults filled in, each method's own keywords: hence ``Callable[...]``, as
#: a protocol with ``**options: Any`` would demand that a method accept any
#: keyword). Returns the decomposition and the settings to record beside the
#: common ones (method, eps, storage, order), e.g. ``{"ranks": 64, "budget": "adaptive"}``.
CompressFunction = Callable[..., "tuple[Decomposition, dict[str, Any]]"]


@dataclass(frozen=True)
class Matched:
    """One of a method's two results matched to a reference (see :class:`MatchFunction`).

    Attributes
    ----------
    decomposition
        The decomposition (at the compute dtype; the caller stores it).
    t_decompose
        Seconds it took (Table 1's T_D).
    errors
        Its errors as the caller's ``measure`` returned them.
    settings, stats
        Recorded in the result's settings before and after the common ones (e.g. the
        tolerance used, and how many candidates the search tried).
    """

    decomposition: Decomposition
    t_decompose: float
    errors: Mapping[str, float]
    settings: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)


class MatchFunction(Protocol):
    """How a method finds its two results matched to a reference (the paper's Table 1).

    Given the dense array, the mode order, the reference's relative error and stored size
    (at ``storage``) and ``measure(decomposition) -> {"relative_error": ..., "psnr": ...}``
    (the exact measurement against the input), it returns (1) the smallest result whose
    measured error is at most ``target_error`` and (2) the most accurate one whose size at
    ``storage`` is at most ``target_nbytes``.
    """

    def __call__(self, array: np.ndarray, *, order: tuple[int, ...], target_error: float,
                 target_nbytes: int, storage: str,
                 measure: Callable[[Decomposition], Mapping[str, float]],
                 progress: ProgressCallback | None, steps: int) -> tuple[Matched, Matched]: ...


@dataclass(frozen=True)
class Swept:
    """One point of a method's speed/accuracy sweep (see :class:`SweepFunction`).

    Attributes
    ----------
    label
        The row's algorithm column, e.g. ``"TT eps=0.02"``, ``"N-SVD 1:25"``.
    decomposition, t_decompose
        The decomposition (the caller stores and measures it) and the seconds it took.
    settings, stats
        Recorded in the result's settings before and after the common ones.
    """

    label: str
    decomposition: Decomposition
    t_decompose: float
    settings: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)


class SweepFunction(Protocol):
    """A method's sweep over ``points`` (tolerances or compression ratios, see
    :attr:`Method.sweep_axis`): yields one :class:`Swept` per point it can make, in turn, so
    the caller measures each before the next is made."""

    def __call__(self, array: np.ndarray, *, points: Sequence[float],
                 progress: ProgressCallback | None) -> Iterator[Swept]: ...


def _no_fallbacks(decomposition: Decomposition) -> tuple[str, ...]:
    return ()


@dataclass(frozen=True)
class Kernel:
    """A method's kernel on a plain array of any number of modes, as the stability matrix
    (:mod:`ttcore.bench.stability`, ``docs/STABILITY.md``) runs it on hard inputs.

    Attributes
    ----------
    compress
        ``compress(array, eps, limit) -> Decomposition``: the kernel at tolerance ``eps``
        (in [0, 1)) with an optional rank limit ``limit`` (an int, ``None``: none), read as
        :attr:`limit` says. It raises ``ValueError`` (or
        :class:`~ttcore._validate.InsufficientMemoryError`) for input it refuses.
    limit
        What a rank limit means to it: ``"cap"`` - the ranks are capped at it and the
        tolerance still holds unless the cap binds (then a warning says it was not met);
        ``"fixed"`` - the ranks are the limit in every mode (clipped to the mode sizes with
        a warning) and no tolerance is promised: the error is only reported.
    fallbacks
        ``fallbacks(decomposition) -> tuple[str, ...]``: the numerically safer paths the
        result records having taken (e.g. an exact SVD instead of a float32 Gram), for the
        matrix's fallback column; default: none recorded.
    """

    compress: Callable[[np.ndarray, float, int | None], Decomposition]
    limit: Literal["cap", "fixed"]
    fallbacks: Callable[[Decomposition], tuple[str, ...]] = _no_fallbacks


def paper_cost(decomposition: Decomposition) -> int:
    """Operations (sums plus products) to decode one texel with all colours (axis 2), as the
    seed paper counts them: :meth:`Decomposition.ops_per_texel`."""
    return int(decomposition.ops_per_texel(2))


@dataclass(frozen=True)
class Method:
    """A registered compression method.

    Attributes
    ----------
    name
        Identifier used in files, settings and on the command line (``"tt"``).
    label
        Display name for legends, viewports and method lists (``"N-SVD (Tucker)"``).
    short
        Short name for table cells and job descriptions (``"Tucker"``).
    summary
        A few words for ``--help`` (``"tensor train"``).
    colour, marker
        Matplotlib colour and marker of the method's series and viewport frame.
    decomposition
        The :class:`~ttcore.decompositions.base.Decomposition` subclass it
        produces; its ``to_arrays`` / ``from_arrays`` are the file-format codec.
    compress
        See :data:`CompressFunction`.
    params
        The parameters it takes, tolerance and ranks first.
    order_sensitive
        Whether the mode order changes the result (TT: yes; Tucker: no, so an
        ``order="auto"`` request keeps the paper's order).
    cost
        Cost model of random access: operations to decode one texel with all
        colours (Table 1's "Operations" column).
    match
        How it finds its two results matched to a reference (:class:`MatchFunction`;
        ``None``: it has no row in Table 1 beside the reference).
    baseline
        Whether it is the reference the others are matched to (the seed paper's N-SVD).
    row_label
        The name of its rows in Table 1 (default :attr:`short`), e.g. ``"N-SVD"``.
    sweep, sweep_axis, sweep_points
        Its speed/accuracy sweep (:class:`SweepFunction`, ``None``: none), whether its points
        are tolerances (``"tolerance"``) or compression ratios against 8-bit data
        (``"ratio"``), and the default points.
    kernel
        Its kernel on plain arrays for the stability matrix (:class:`Kernel`; ``None``: the
        method is not in the matrix).
    listed
        Offered in method lists (command line, app); ``False`` for a method that
        is only read from files (a test's toy decomposition, a retired method).
    position
        Where it is listed: methods are listed by position, then in registration order (so
        the order packages happen to be imported in does not decide the default, the first).
    """

    name: str
    label: str
    short: str
    summary: str
    colour: str
    marker: str
    decomposition: type[Decomposition]
    compress: CompressFunction
    params: tuple[Param, ...] = ()
    order_sensitive: bool = False
    cost: Callable[[Decomposition], int] = paper_cost
    match: MatchFunction | None = None
    baseline: bool = False
    row_label: str = ""
    sweep: SweepFunction | None = None
    sweep_axis: Literal["tolerance", "ratio"] = "ratio"
    sweep_points: tuple[float, ...] = ()
    kernel: Kernel | None = None
    listed: bool = True
    position: int = 0

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("-", "").replace("_", "").isalnum():
            raise ValueError(f"a method name is a short identifier, got {self.name!r}")
        if len({p.name for p in self.params}) != len(self.params):
            raise ValueError(f"method {self.name!r} lists a parameter twice")
        if sum(p.role == "tolerance" for p in self.params) > 1 or \
                sum(p.role == "ranks" for p in self.params) > 1:
            raise ValueError(f"method {self.name!r}: at most one tolerance and one rank "
                             "parameter")

    def param(self, name: str) -> Param:
        """The parameter called ``name``.

        Raises
        ------
        ValueError
            If the method takes no such parameter (the message lists those it takes).
        """
        for p in self.params:
            if p.name == name:
                return p
        raise ValueError(f"method {self.name!r} takes no parameter {name!r}; it takes "
                         f"{', '.join(p.name for p in self.params) or 'none'}")

    @property
    def table_name(self) -> str:
        """The name of its rows in Table 1: :attr:`row_label`, else :attr:`short`."""
        return self.row_label or self.short

    def _role(self, role: Role) -> Param | None:
        return next((p for p in self.params if p.role == role), None)

    @property
    def tolerance(self) -> Param | None:
        """The tolerance parameter (``eps``), if the method takes one."""
        return self._role("tolerance")

    @property
    def ranks(self) -> Param | None:
        """The rank parameter (``ranks``, or e.g. ``components``), if the method takes one."""
        return self._role("ranks")

    @property
    def streamed(self) -> Streamed | None:
        """How it compresses a chunked store without loading it (:func:`streamed`)."""
        return streamed(self.name)

    @property
    def from_factors(self) -> FromFactors | None:
        """How it compresses a BTF held as factors without decoding it (:func:`from_factors`)."""
        return from_factors(self.name)

    @property
    def options(self) -> dict[str, Any]:
        """The options (neither tolerance nor ranks) and their defaults."""
        return {p.name: p.default for p in self.params if p.role == "option"}

    def check_options(self, given: Mapping[str, Any]) -> dict[str, Any]:
        """The method's options with ``given`` filled in.

        Raises
        ------
        ValueError
            For an option the method does not take, or a value outside its choices.
        """
        out = self.options
        for key, value in given.items():
            p = self.param(key)
            if p.role != "option":
                raise ValueError(f"{key!r} is the {p.role} of method {self.name!r}, not an "
                                 "option")
            if p.choices and value not in p.choices:
                raise ValueError(f"{key} must be one of {', '.join(map(repr, p.choices))} for "
                                 f"method {self.name!r}, got {value!r}")
            out[key] = value
        return out


@dataclass(frozen=True)
class Streamed:
    """How a method compresses a chunked BTF store (:mod:`ttcore.scale`) without loading it.

    Registered by the method's streamed implementation (in :mod:`ttcore.scale`, a layer
    above the decompositions) with :func:`register_streamed`; a method without one is not
    offered for stores, ``--memory``, ``--workers`` or ``--scheduler``.

    Attributes
    ----------
    plan
        ``plan(store, *, eps, ranks, order, memory, local_tasks) -> Plan``: the passes,
        bytes and peak memory of the job (a :class:`~ttcore.scale.Plan`, checked before any
        work) for a store or its :class:`~ttcore.btf.zarrstore.Layout`; ``eps`` ``None``
        means the default tolerance, ``ranks`` as the method's rank parameter parses them.
    compress
        ``compress(store, *, eps, ranks, order, progress, memory, engine, **options) ->
        (decomposition, settings)``: the streamed decomposition and the settings to record
        beside the common ones (as :data:`CompressFunction`).
    options
        The keywords of :func:`ttcore.scale.codec.compress_store` it takes (e.g.
        ``("iters",)``).
    """

    plan: Callable[..., Any]
    compress: Callable[..., tuple[Decomposition, dict[str, Any]]]
    options: tuple[str, ...] = ()


@dataclass(frozen=True)
class FromFactors:
    """How a method compresses a BTF held as linear factors (a ``.btf`` file's
    :class:`~ttcore.btf.factored.FactoredBTF`) from the factors, without decoding it.

    Registered by the method's factor-based algorithm (in :mod:`ttcore.btf.from_factors`,
    the btf layer, which the decompositions may not import) with
    :func:`register_from_factors`; :func:`ttcore.codec.compress` decodes the BTF densely
    for a method without one.

    Attributes
    ----------
    compress
        ``compress(src, *, eps, ranks, order, progress, **options) -> (decomposition,
        settings)`` for a linear :class:`~ttcore.btf.factored.FactoredBTF` ``src`` (as
        :data:`CompressFunction`).
    error
        ``error(src, decomposition) -> float``: the exact relative error of a (stored)
        result against the factors, without decoding them.
    options
        The keywords of :func:`ttcore.codec.factored.compress_factored` it takes.
    """

    compress: Callable[..., tuple[Decomposition, dict[str, Any]]]
    error: Callable[..., float]
    options: tuple[str, ...] = ()


_REGISTRY: dict[str, Method] = {}
_STREAMED: dict[str, Streamed] = {}
_FROM_FACTORS: dict[str, FromFactors] = {}


def register(method: Method, *, replace: bool = False) -> Method:
    """Add ``method`` to the registry (listed by :attr:`Method.position`, then in
    registration order).

    Raises
    ------
    ValueError
        If a method of that name is registered already and ``replace`` is false.
    """
    if not isinstance(method, Method):
        raise TypeError(f"register takes a ttcore.methods.Method, got {type(method).__name__}")
    if method.name in _REGISTRY and not replace:
        raise ValueError(f"a method called {method.name!r} is registered already")
    _REGISTRY[method.name] = method
    return method


def unregister(name: str) -> None:
    """Remove a method (for tests that register a temporary one); unknown names are ignored."""
    _REGISTRY.pop(name, None)


def get(name: str) -> Method:
    """The method called ``name``.

    Raises
    ------
    ValueError
        For an unknown name; the message lists the registered methods.
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}; the methods are "
                         f"{', '.join(repr(n) for n in names(listed_only=False))}") from None


def default() -> Method:
    """The method used when none is named: the first listed (the TT)."""
    return all_methods()[0]


def baseline() -> Method:
    """The reference of Table 1 that the other methods are matched to (the N-SVD).

    Raises
    ------
    LookupError
        If no listed method is a baseline.
    """
    for m in all_methods():
        if m.baseline:
            return m
    raise LookupError("no registered method is a baseline")


def names(listed_only: bool = True) -> tuple[str, ...]:
    """Names of the registered methods in listing order (``listed_only``: those offered in
    method lists)."""
    return tuple(m.name for m in all_methods(listed_only))


def all_methods(listed_only: bool = True) -> tuple[Method, ...]:
    """The registered :class:`Method` records by :attr:`Method.position`, then in
    registration order."""
    return tuple(sorted((m for m in _REGISTRY.values() if m.listed or not listed_only),
                        key=lambda m: m.position))


_Impl = TypeVar("_Impl", "Streamed", "FromFactors")


def _declare(table: dict[str, _Impl], name: str, how: _Impl, kind: type[_Impl],
             what: str) -> _Impl:
    if not isinstance(how, kind):
        raise TypeError(f"{what} takes a ttcore.methods.{kind.__name__}, got "
                        f"{type(how).__name__}")
    table[name] = how
    return how


def _listed_in(table: Mapping[str, Any]) -> tuple[str, ...]:
    return tuple(m.name for m in all_methods() if m.name in table)


def register_streamed(name: str, how: Streamed) -> Streamed:
    """Declare that method ``name`` can compress a chunked store, and how (see
    :class:`Streamed`); called when its streamed implementation is imported."""
    return _declare(_STREAMED, name, how, Streamed, "register_streamed")


def streamed(name: str) -> Streamed | None:
    """The streamed implementation of method ``name`` (``None``: it has none, or no such
    method). Registered when :mod:`ttcore.scale` is imported."""
    return _STREAMED.get(name)


def streamed_names() -> tuple[str, ...]:
    """Names of the listed methods that can compress a chunked store, in listing order."""
    return _listed_in(_STREAMED)


def register_from_factors(name: str, how: FromFactors) -> FromFactors:
    """Declare that method ``name`` can compress a BTF from its factors, and how (see
    :class:`FromFactors`); called when its factor-based algorithm is imported."""
    return _declare(_FROM_FACTORS, name, how, FromFactors, "register_from_factors")


def from_factors(name: str) -> FromFactors | None:
    """The factor-based algorithm of method ``name`` (``None``: it has none, or no such
    method). Registered when :mod:`ttcore.btf.from_factors` is imported (by the codec)."""
    return _FROM_FACTORS.get(name)


def from_factors_names() -> tuple[str, ...]:
    """Names of the listed methods that compress a BTF from its factors, in listing order."""
    return _listed_in(_FROM_FACTORS)
