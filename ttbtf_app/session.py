"""What the desktop app works on, free of Qt: the open dataset, results and derived images.

Everything here uses ttcore's public API only and runs in worker threads or in tests
without a display. The GUI turns these arrays into textures, tables and charts.
"""

from __future__ import annotations

import itertools
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ttcore
from ttcore.btf import AXES, BTF
from ttcore.codec import Storage

__all__ = ["AXES", "Dataset", "JobSpec", "Result", "ViewState", "angular_error", "display_rgb",
           "open_path", "spatial_error"]

log = logging.getLogger(__name__)

COMPRESSED_SUFFIXES = (".ttbtf",)
_ids = itertools.count(1)
#: Colour of a method the registry does not know (a file written by another version).
OTHER_COLOUR = "#555555"


def method_record(name: str) -> Any:
    """The :class:`ttcore.methods.Method` called ``name``, or None if none is registered."""
    try:
        return ttcore.methods.get(name)
    except ValueError:
        return None


def method_label(name: str) -> str:
    """The display name of a method (legends, viewport titles, method lists)."""
    m = method_record(name)
    return m.label if m is not None else name


def method_short(name: str) -> str:
    """The short name of a method (table cells, job titles)."""
    m = method_record(name)
    return m.short if m is not None else name.upper()


def method_colour(name: str) -> str:
    """The colour of a method's series and viewport captions (matplotlib spelling)."""
    m = method_record(name)
    return m.colour if m is not None else OTHER_COLOUR


def listed_methods() -> tuple[Any, ...]:
    """The methods offered in the app (the registry's listed ones, in its order)."""
    return ttcore.methods.all_methods()


def order_note(order: tuple[str, ...] | list[str]) -> str:
    """What a mode order changes, said before anything runs.

    A TT's ranks, so its size and its random-access time (T_R), depend on the order, which
    only the run tells. Scene frames cost about the same in every order: they ask for the
    colour fibres of many texels at a few (view, light) pairs, and a tensor train answers
    them from the two cached sides of one bond (``Decomposition.prepare_grouped``, the split
    kernel; ``benchmarks/bench_scene.py`` times x,y,c,v,l against l,x,y,c,v).
    """
    text = ",".join(str(o) for o in order)
    paper = " (the paper's)" if tuple(str(o) for o in order) == AXES else ""
    return (f"Order {text}{paper}: the ranks, so size and T_R, depend on the order (the table "
            "shows them after the run); scene frames decode from two cached halves of the "
            "train in any order.")


def matchable(name: str) -> bool:
    """Whether results of ``name`` can get the paired comparison (the registry's baseline,
    the seed paper's N-SVD: other methods' results matched to its PSNR and size)."""
    m = method_record(name)
    return bool(m is not None and m.baseline and matchers(name))


def matchers(reference: str) -> list[Any]:
    """The methods that find results matched to a ``reference`` method's (``Method.match``)."""
    return [m for m in listed_methods() if m.match is not None and m.name != reference]


@dataclass(eq=False)
class Result:
    """One compressed BTF in the session (a row of the results table)."""

    compressed: Any  # ttcore.codec.CompressedBTF
    label: str = ""
    source: str = "session"  # "session" or the file it was opened from
    id: int = field(default_factory=lambda: next(_ids))

    @property
    def method(self) -> str:
        return str(self.compressed.method)

    @property
    def ranks(self) -> tuple[int, ...]:
        return tuple(int(r) for r in self.compressed.decomposition.ranks)

    @property
    def order(self) -> tuple[str, ...]:
        return tuple(AXES[i] if isinstance(i, (int, np.integer)) else str(i)
                     for i in self.compressed.order)

    def layout(self) -> tuple[str, str]:
        """How the decomposition arranges the modes, short (table, legends) and in words.

        An order-sensitive method (the TT): ``("xycvl", "order xycvl")``; a matrix
        unfolding (the PCA): ``("xyc|vl", "SVD of (x,y,c) x (v,l)")``, one per colour channel
        ``("xyc|vl per c", ... + ", per c")``; another order-invariant method (Tucker, one
        factor per mode): ``("any", "order-invariant")``.
        """
        m = method_record(self.method)
        order = "".join(self.order)
        if m is None or m.order_sensitive:
            return order, f"order {order}"
        dec = self.compressed.decomposition
        split = getattr(dec, "split", None)  # a matrix unfolding: rows | columns
        if not isinstance(split, int):
            return "any", "order-invariant"
        names = self.order  # the decomposition's axes
        rows, cols = names[:split], names[split:]
        group = getattr(dec, "group_axis", None)
        per = f" per {names[group]}" if isinstance(group, int) else ""
        return (f"{''.join(rows)}|{''.join(cols)}{per}",
                f"SVD of ({','.join(rows)}) x ({','.join(cols)}){per.replace(' per', ', per')}")

    def settings_text(self) -> str:
        """How it was made: ``"eps 0.05, order xycvl"``, ``"ranks 12x5x3x20x16,
        order-invariant"``, ``"eps 0.05, SVD of (x,y,c) x (v,l)"`` (see :meth:`layout`)."""
        rec = self.record()
        if rec["eps"] is not None:
            what = f"eps {rec['eps']:.3g}"
        else:
            what = "ranks " + "x".join(str(r) for r in rec["ranks"])
        return f"{what}, {self.layout()[1]}"

    def summary_text(self) -> str:
        """What it achieved: ``"140 KB, 33.5 dB"``."""
        rec = self.record()
        kb = "-" if rec["nbytes"] is None else f"{rec['nbytes'] / 1024:,.0f} KB"
        db = "-" if rec["psnr"] is None else f"{rec['psnr']:.1f} dB"
        return f"{kb}, {db}"

    def describe(self) -> str:
        """One line naming it fully: label, settings, size and PSNR."""
        return f"{self.record()['label']} ({self.settings_text()}; {self.summary_text()})"

    def file_stem(self) -> str:
        """A file-name part naming the method and its settings: ``tt-eps0.05-xycvl``,
        ``pca-eps0.05-xyc-vl``, ``tucker-eps0.05`` (the :meth:`layout`, none for any order)."""
        rec = self.record()
        what = (f"eps{rec['eps']:.3g}" if rec["eps"] is not None
                else "r" + "x".join(str(r) for r in rec["ranks"]))
        label = "".join(ch for ch in rec["label"].lower() if ch.isalnum())
        layout = "" if rec["layout"] == "any" else "-" + "-".join(
            rec["layout"].replace("|", " ").split())
        return f"{label}-{what}{layout}"

    def record(self) -> dict[str, Any]:
        """The flat dict the table, the CSV export and the charts use."""
        m = dict(self.compressed.metrics)
        s = dict(self.compressed.settings or {})
        eps = s.get("eps")
        return {
            "id": self.id,
            "label": self.label or matched_label(self.compressed),
            "method": self.method,
            "order": "".join(self.order),
            "layout": self.layout()[0],
            "eps": None if eps is None else float(eps),
            "ranks": self.ranks,
            "nbytes": _num(m.get("nbytes")),
            "compression_ratio": _num(m.get("compression_ratio")),
            "psnr": _num(m.get("psnr")),
            "peak_kind": m.get("peak_kind"),
            "relative_error": _num(m.get("relative_error")),
            "t_decompose_s": _num(m.get("t_decompose_s")),
            "t_random_ms": _num(m.get("t_random_ms")),
            "ops_per_texel": _num(m.get("ops_per_texel")),
            "source": self.source,
        }


def _num(v: Any) -> float | None:
    try:
        return None if v is None else float(v)
    except (TypeError, ValueError):
        return None


@dataclass
class Dataset:
    """The dataset the window shows: an original BTF, or only a compressed file's metadata."""

    name: str
    shape: tuple[int, int, int, int, int]
    views: Any
    lights: Any
    encoding: str
    btf: BTF | None = None
    path: str | None = None

    @classmethod
    def from_btf(cls, btf: BTF, path: str | None = None) -> Dataset:
        return cls(btf.name, btf.shape, btf.views, btf.lights, btf.encoding, btf, path)

    @classmethod
    def from_compressed(cls, c: Any, path: str | None = None) -> Dataset:
        x, y, ch, v, lt = (int(s) for s in c.shape)
        return cls(str(c.name), (x, y, ch, v, lt), c.views, c.lights,
                   str(c.encoding), None, path)

    @property
    def peak(self) -> float:
        """Display scale (for data decoded on demand a quick estimate, not a full pass)."""
        return self.btf.display_peak if self.btf is not None else 255.0

    def facts(self) -> list[tuple[str, str]]:
        """(label, value) lines for the dataset panel."""
        X, Y, C, V, L = self.shape
        raw = X * Y * C * V * L
        dtype = str(self.btf.data.dtype) if self.btf is not None else "compressed only"
        if self.btf is not None and self.btf.lazy:
            dtype += ", decoded on demand from factors"
        return [
            ("Name", self.name),
            ("Shape", f"{X} x {Y} x {C} x {V} x {L} (x, y, c, v, l)"),
            ("Values", f"{raw:,}"),
            ("Size", _bytes(raw * (self.btf.data.itemsize if self.btf is not None else 1))),
            ("Storage", dtype),
            ("Encoding", self.encoding),
            ("Directions", f"{V} views, {L} lights, theta up to "
                           f"{max(self.views.theta.max(), self.lights.theta.max()):.0f} deg"),
            ("Source", self.path or "built-in"),
        ]


def _bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GB"


def open_path(path: str | os.PathLike[str], progress: ttcore.ProgressCallback | None = None
              ) -> tuple[Dataset, list[Result]]:
    """Open a BTF (UBO2003 zip/folder, image stack, UBO2014 .btf) or a compressed ``.ttbtf`` file.

    Returns
    -------
    (Dataset, results)
        For a compressed file the dataset carries no original and ``results`` holds the file.

    Raises
    ------
    FileNotFoundError, ValueError
        With a message naming the file and what was wrong (ttcore's own errors).
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    if p.suffix.lower() in COMPRESSED_SUFFIXES:
        from ttcore import format as tformat

        c = tformat.load(p)
        return Dataset.from_compressed(c, str(p)), [Result(c, source=str(p))]
    from ttcore import btf as tbtf

    return Dataset.from_btf(tbtf.load(p, progress=progress), str(p)), []


def default_dataset(size: int, progress: ttcore.ProgressCallback | None = None) -> Dataset:
    """The built-in default material at ``size`` x ``size`` texels."""
    from ttcore import btf as tbtf

    try:
        return Dataset.from_btf(tbtf.default(size=size, progress=progress))
    except TypeError:  # a default() without progress reporting
        return Dataset.from_btf(tbtf.default(size=size))


def synthetic_dataset(name: str, size: int, progress: ttcore.ProgressCallback | None = None
                      ) -> Dataset:
    """A material of ttcore's synthetic library."""
    from ttcore import btf as tbtf

    return Dataset.from_btf(tbtf.synthetic(name, size=size, progress=progress))


def materials() -> list[str]:
    """Names of ttcore's synthetic materials."""
    from ttcore import btf as tbtf

    return list(tbtf.materials())


@dataclass(frozen=True)
class JobSpec:
    """A compression job as the user set it up."""

    method: str  # a name of ttcore.methods
    eps: float | None = ttcore.methods.DEFAULT_EPS
    ranks: tuple[int, ...] | int | None = None  # the method's rank parameter (then no eps)
    order: tuple[str, ...] | str | None = None  # axis names, "auto" or None (paper's default)
    storage: Storage = "float16"
    match: bool = False  # a baseline method only: also find the matched pairs

    @property
    def matched(self) -> bool:
        return self.match and matchable(self.method)

    def describe(self) -> str:
        if self.ranks is not None:
            r = self.ranks if isinstance(self.ranks, int) else "x".join(map(str, self.ranks))
            tol = f"ranks {r}"
        else:
            tol = f"eps {self.eps:g}"
        m = method_record(self.method)
        order = self.order if isinstance(self.order, str) else "".join(self.order or AXES)
        order = f", order {order}" if m is None or m.order_sensitive else ""
        extra = "".join(f" + {m.short}(1)/{m.short}(2)" for m in matchers(self.method)
                        ) if self.matched else ""
        return f"{method_short(self.method)} {tol}{order}{extra}"


def run_job(btf: BTF, spec: JobSpec, progress: ttcore.ProgressCallback) -> list[Result]:
    """Run ``spec`` on ``btf`` (in a worker thread); raises ``ttcore.Cancelled`` on request."""
    from ttcore import codec
    from ttcore.progress import scaled

    order: Any = spec.order
    if isinstance(order, tuple):
        order = list(order)
    others = matchers(spec.method) if spec.matched else []
    share = 1.0 / (1 + len(others))
    c = codec.compress(btf, method=spec.method, eps=spec.eps if spec.ranks is None else None,
                       ranks=spec.ranks, order=order, storage=spec.storage,
                       progress=scaled(progress, 0.0, share))
    out = [Result(c, label=method_short(spec.method))]
    for k, m in enumerate(others, start=1):
        pair = codec.match(btf, c, m.name, scaled(progress, k * share, (k + 1) * share),
                           storage=spec.storage)
        out += [Result(r, label=matched_label(r)) for r in pair]
    return out


def matched_label(c: Any) -> str:
    """``"<short>(1)"`` / ``"<short>(2)"`` for the paired comparison's results, else the short."""
    tag = str((c.settings or {}).get("match", ""))
    short = method_short(str(c.method))
    return f"{short}({tag[-1]})" if tag[-1:].isdigit() else short


# ---- images ---------------------------------------------------------------------------

def display_rgb(image: np.ndarray, encoding: str, peak: float = 255.0) -> np.ndarray:
    """A (Y, X, C) slice as displayable uint8 RGB (sRGB data as is; linear data gamma 2.2)."""
    a = np.asarray(image, dtype=np.float32)
    if encoding == "linear":
        a = 255.0 * np.clip(a / max(peak, 1e-12), 0, 1) ** (1 / 2.2)
    a = np.clip(a + 0.5, 0, 255).astype(np.uint8)
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[:, :, :3])


def original_image(btf: BTF, v: int, l: int) -> np.ndarray:  # noqa: E741
    """The original (Y, X, C) slice as float32."""
    return np.asarray(btf.image(v, l), dtype=np.float32)


def spatial_error(reference: np.ndarray, approx: np.ndarray) -> np.ndarray:
    """Per-texel RMS error over colours of two (Y, X, C) slices, (Y, X) float32."""
    d = np.asarray(approx, np.float32) - np.asarray(reference, np.float32)
    return np.sqrt(np.mean(d * d, axis=2))


def angular_error(btf: BTF, compressed: Any, texels: np.ndarray,
                  progress: ttcore.ProgressCallback | None = None) -> np.ndarray:
    """RMS error over colours (and the given texels) for every (view, light): (V, L).

    Every texel's V x L (view, light) pairs are decoded together, grouped by the
    shared texel (:meth:`ttcore.Decomposition.grouped_fibers`), a few texels at a time.

    Parameters
    ----------
    texels
        ``(M, 2)`` (x, y) texel indices; the result is the RMS over all of them.
    progress
        ``progress(fraction, message)`` after each group of texels; may cancel
        (raises :class:`ttcore.Cancelled`).
    """
    from ttcore.progress import report

    X, Y, C, V, L = btf.shape
    t = np.asarray(texels, dtype=np.intp).reshape(-1, 2)
    vv, ll = np.meshgrid(np.arange(V), np.arange(L), indexing="ij")
    pairs = np.column_stack([np.zeros(V * L, np.intp), vv.ravel(), ll.ravel()])
    total = np.zeros((V, L), dtype=np.float64)
    decoder = compressed.decoder
    step = 4
    for k in range(0, len(t), step):
        group = t[k:k + step]
        idx = np.concatenate([np.column_stack([np.full((V * L, 2), xy), pairs])
                              for xy in group])
        dec = np.asarray(decoder.grouped_fibers(idx, axis=2, by=(0, 1)), dtype=np.float64)
        for j, (x, y) in enumerate(group):
            ref = np.asarray(btf.data[x, y], dtype=np.float64).transpose(1, 2, 0)  # (V, L, C)
            d = dec[j * V * L:(j + 1) * V * L].reshape(V, L, C) - ref
            total += np.mean(d * d, axis=2)
        done = min(k + step, len(t))
        report(progress, done / len(t), f"{done} of {len(t)} texels")
    return np.sqrt(total / len(t)).astype(np.float32)


def sample_texels(shape: tuple[int, ...], count: int, seed: int = 0) -> np.ndarray:
    """``count`` distinct random (x, y) texels (all of them if there are fewer)."""
    X, Y = shape[0], shape[1]
    n = min(count, X * Y)
    flat = np.random.default_rng(seed).choice(X * Y, size=n, replace=False)
    return np.column_stack([flat // Y, flat % Y])


NEWEST, SELECTED = "newest", "selected row"


class ViewState:
    """Which result each viewport slot shows and why, and which one is *current*
    (the one exports and the angular error map use).

    ``slot_of(result)`` names the slot a result belongs in. New results take their
    slots (the first of them is current); a selection of rows takes the slots of the
    rows chosen (the last one is current). ``why[slot]`` says which: :data:`NEWEST`
    or :data:`SELECTED`.
    """

    def __init__(self, slot_of: Any) -> None:
        self.slot_of = slot_of
        self.slots: dict[str, Result | None] = {}
        self.why: dict[str, str] = {}
        self.current: Result | None = None

    def clear(self, slots: Any) -> None:
        """Forget every result; ``slots`` are the slot names, all empty."""
        self.slots = dict.fromkeys(slots)
        self.why = {}
        self.current = None

    def show(self, results: list[Result], current: Result | None = None,
             why: str = NEWEST) -> None:
        """Put ``results`` in their slots; ``current`` (default: the first) is current."""
        for r in results:
            self.slots[self.slot_of(r)] = r
            self.why[self.slot_of(r)] = why
        if results:
            self.current = current or results[0]
