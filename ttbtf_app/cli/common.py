"""What every ``ttbtf`` command shares: the usage error, the output check and signals'
bookkeeping, the option parsers, the progress bar, printing results, opening the input."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import ttcore
import ttcore.methods
from ttcore.progress import scaled

__all__ = ["scaled"]  # re-exported for the command modules

log = logging.getLogger("ttbtf")

EPILOG_INPUT = """\
INPUT is a BTF: a UBO2003 zip or folder, an image stack folder, a Bonn UBO2014 .btf file
(decoded lazily from its factors), or the name of a built-in
synthetic material (see 'ttbtf synth --list'). Without INPUT the built-in default material
is used. --size, --crop, --step, --views and --lights cut it down for quick runs."""


class UsageError(Exception):
    """Bad usage or bad input: exit code 2.

    ``headline`` and ``details``, when given: the cause in one short line and the lines
    after it, for a long message (as :class:`ttcore.btf.BTFFormatError` has them).
    """

    def __init__(self, message: str, *, headline: str | None = None,
                 details: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.headline = headline
        self.details = list(details)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived before the command's output was complete."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Run:
    """What the current :func:`main` call declared (its output) and saw (a late signal)."""

    output: Path | None = None
    since = 0          # outputs committed by this process before this run
    late: int | None = None

    @classmethod
    def reset(cls) -> None:
        from ttcore._atomic import committed

        cls.output, cls.since, cls.late = None, len(committed()), None

    @classmethod
    def done(cls) -> bool:
        """Whether the declared output has been written completely."""
        from ttcore._atomic import committed

        return cls.output is not None and cls.output in committed()[cls.since:]


def _on_signal(signum: int, frame: object) -> None:
    if _Run.done():
        _Run.late = signum  # nothing left to protect: let the command finish
        return
    raise Interrupted(signum)


def _output(path: str, protect: Sequence[str | os.PathLike[str]] = (),
            kind: str = "file") -> Path:
    """Check the command's output before any work (exit 2 if it cannot be written)."""
    from ttcore._atomic import check_writable

    _Run.output = check_writable(path, protect=protect, kind="folder" if kind == "folder"
                                 else "file")
    return Path(path)


def _inputs(*paths: str | None) -> list[str]:
    """The existing files and folders among ``paths`` (what an output must not replace).

    A manifest file stands for its folder too (the images beside it are inputs).
    """
    found: list[str] = []
    for p in paths:
        if p is None or not os.path.exists(p):
            continue
        found.append(p)
        if os.path.isfile(p) and Path(p).suffix.lower() in (".csv", ".json"):
            found.append(str(Path(p).parent))
    return found


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (raised, so main() picks the exit code)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see '{self.prog} --help')")


# ---- small parsers -----------------------------------------------------------------------

#: Largest integer a command-line index or size may be (numpy's intp on 64-bit machines).
MAX_INT = 2**62


def _finite(text: str) -> float:
    """A float option's value: a finite number (``nan``/``inf`` are refused, exit 2)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def _int(text: str, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise UsageError(f"{what} must hold integers, got {text!r}") from None
    if abs(v) > MAX_INT:
        raise UsageError(f"{what}: {text} is out of range (at most {MAX_INT:.2e})")
    return v


def _ints(text: str, what: str, n: int | None = None) -> list[int]:
    try:
        out = [int(p) for p in text.replace(" ", "").split(",") if p != ""]
    except ValueError:
        raise UsageError(f"{what} must be comma-separated integers, got {text!r}") from None
    for v in out:
        if abs(v) > MAX_INT:
            raise UsageError(f"{what}: {v} is out of range (at most {MAX_INT:.2e})")
    if not out or (n is not None and len(out) != n):
        raise UsageError(f"{what} needs {n or 'at least one'} comma-separated integers, "
                         f"got {text!r}")
    return out


def _selection(text: str | None, what: str) -> slice | list[int] | None:
    """``a:b[:c]`` (a Python slice) or ``i,j,k`` (indices)."""
    if text is None:
        return None
    if ":" in text:
        parts = text.split(":")
        if len(parts) > 3:
            raise UsageError(f"{what} slice must be start:stop[:step], got {text!r}")
        try:
            nums = [_int(p, f"{what} slice") if p.strip() else None for p in parts]
        except ValueError:
            raise UsageError(f"{what} slice must hold integers, got {text!r}") from None
        if len(nums) == 3 and nums[2] is not None and nums[2] < 1:
            raise UsageError(f"{what} slice step must be >= 1, got {text!r}")
        return slice(*nums)
    return _ints(text, what)


def _crop(text: str | None) -> tuple[slice | None, slice | None]:
    if text is None:
        return None, None
    try:
        xs, ys = text.split(",")
        x = _selection(xs, "--crop x")
        y = _selection(ys, "--crop y")
    except ValueError:
        raise UsageError(f"--crop must be X0:X1,Y0:Y1, got {text!r}") from None
    if not isinstance(x, slice) or not isinstance(y, slice):
        raise UsageError(f"--crop must be X0:X1,Y0:Y1, got {text!r}")
    return x, y


# ---- progress and output -------------------------------------------------------------------


#: The " (ETA 1m05s)" that ttcore.progress.with_eta appends to a message.
_ETA = re.compile(r" \(ETA [^)]*\)$")


class Bar:
    """A tqdm progress bar on stderr behind ttcore's ``progress(fraction, message)`` callback."""

    def __init__(self, enabled: bool | None) -> None:
        from tqdm import tqdm

        # tqdm's disable=None: only when stderr is a terminal
        disable = False if enabled else (None if enabled is None else True)
        # tqdm's own remaining time over the whole command (smoothing 0: the average rate),
        # not the ETA that ttcore's messages carry for the current step only
        self._bar = tqdm(total=1000, file=sys.stderr, disable=disable, leave=False,
                         smoothing=0, mininterval=0.2,
                         bar_format="{desc:<32.32} {percentage:3.0f}%|{bar}| "
                                    "{elapsed}<{remaining}")

    def __call__(self, fraction: float, message: str) -> None:
        if self._bar.disable:
            return
        n = int(1000 * min(1.0, max(0.0, fraction)))
        self._bar.set_description_str(_ETA.sub("", message), refresh=False)
        if n > self._bar.n:
            self._bar.update(n - self._bar.n)   # update() is what feeds tqdm's rate
        else:
            self._bar.n = n
            self._bar.refresh()

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Bar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _progress(args: argparse.Namespace) -> Bar:
    return Bar(False if args.quiet else (True if args.progress else None))


def _emit(args: argparse.Namespace, obj: dict[str, Any], text: Callable[[], str]) -> None:
    """Print one JSON object (``--json``) or the human-readable text."""
    from ttcore.format import jsonable

    if getattr(args, "json", False):
        sys.stdout.write(json.dumps(jsonable(obj), allow_nan=False) + "\n")
    else:
        sys.stdout.write(text().rstrip("\n") + "\n")
    sys.stdout.flush()


def _fmt(v: Any, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return format(v, spec)


# ---- opening the input -----------------------------------------------------------------


def _add_input(p: argparse.ArgumentParser, optional: bool = True) -> None:
    p.add_argument("input", nargs="?" if optional else None, metavar="INPUT",
                   help="BTF source or built-in material name (default: the built-in material)")
    g = p.add_argument_group("input selection")
    g.add_argument("--size", type=int, metavar="N",
                   help="texels a side for a built-in material (default: its own default)")
    g.add_argument("--crop", metavar="X0:X1,Y0:Y1", help="keep only this texel window")
    g.add_argument("--step", type=int, default=1, metavar="S",
                   help="keep every S-th texel in x and y")
    g.add_argument("--views", metavar="SPEC",
                   help="view subset: start:stop[:step] or i,j,k (indices into the sampling)")
    g.add_argument("--lights", metavar="SPEC", help="light subset, as --views")


def _check_size(size: int | None) -> None:
    """``--size`` of a built-in material: at least 1, and its uint8 array fits in memory."""
    if size is None:
        return
    if size < 1:
        raise UsageError(f"--size must be >= 1, got {size}")
    nbytes = size * size * 3 * 81 * 81
    try:
        ttcore.check_memory(nbytes, f"a {size} x {size} x 3 x 81 x 81 material (--size {size})")
    except ttcore.InsufficientMemoryError as exc:
        raise UsageError(str(exc)) from None


def check_input(spec: str) -> str:
    """Refuse an input that is neither a path nor a built-in material, before any work.

    Returns the material name (``synthetic:`` prefix removed) or ``spec`` for a path.
    """
    import ttcore.btf as tb

    if os.path.exists(spec):
        return spec
    name = spec.removeprefix("synthetic:")
    names = tb.materials()
    if name not in names:
        raise UsageError(f"{spec!r} is neither an existing file or folder nor a built-in "
                         f"material ({', '.join(names)})")
    return name


def open_input(args: argparse.Namespace, progress: Any = None) -> ttcore.btf.BTF:
    """The BTF named by ``args.input`` (or the default material), cut down as asked."""
    import ttcore.btf as tb

    spec = args.input
    size = getattr(args, "size", None)
    _check_size(size)
    kwargs = {} if size is None else {"size": size}
    x, y = _crop(getattr(args, "crop", None))
    views = _selection(getattr(args, "views", None), "--views")
    lights = _selection(getattr(args, "lights", None), "--lights")
    step = getattr(args, "step", 1)
    if step < 1:
        raise UsageError(f"--step must be >= 1, got {step}")
    if spec is not None and os.path.exists(spec):
        if size is not None:
            raise UsageError("--size applies to built-in materials; use --crop or --step "
                             "for a file")
        # the reader reads only the cropped texels
        btf = tb.load(spec, crop=None if x is None else (x, y), step=step, progress=progress)
        x = y = None
        step = 1
    elif spec is None:
        btf = tb.default(progress=progress, **kwargs)
    else:
        btf = tb.synthetic(check_input(spec), progress=progress, **kwargs)
    if any(s is not None for s in (x, y, views, lights)) or step != 1:
        for sel, n, what in ((views, btf.shape[3], "--views"), (lights, btf.shape[4],
                                                                   "--lights")):
            if isinstance(sel, list) and (min(sel) < 0 or max(sel) >= n):
                raise UsageError(f"{what} indices must lie in 0..{n - 1}, got {sel}")
        btf = btf.crop(x=x, y=y, views=views, lights=lights, step=step)
    log.info("input %s: %s", btf.name, btf.shape)
    return btf




def _shape(shape: Sequence[int]) -> str:
    return " x ".join(str(s) for s in shape)


def _describe(c: Any, extra: dict[str, Any] | None = None) -> str:
    s = c.summary()
    lines = [
        f"{c.name}: {s['method']} {_shape(s['shape'])} ({','.join(s['axes'])}), "
        f"{c.encoding}",
        f"  order       {s['order']}",
        f"  ranks       {', '.join(str(r) for r in s['ranks'])}",
        f"  size        {s['nbytes']:,} bytes ({s['storage']}), ratio "
        f"{_fmt(s['compression_ratio'], '.1f')}:1 vs 8-bit",
        f"  PSNR        {_fmt(s['psnr'], '.2f')} dB (peak {_peak(c.metrics)}), relative "
        f"error {_fmt(s['relative_error'], '.4g')}",
        f"  decode      {_fmt(s['ops_per_texel'], ',')} ops/texel, "
        f"{_fmt(s['t_random_ms'], '.4g')} ms/texel (1000 random, batched)",
        f"  compressed  in {_fmt(s['t_decompose_s'], '.3g')} s",
    ]
    for k, v in (extra or {}).items():
        lines.append(f"  {k:<11} {v}")
    return "\n".join(lines)



def _peak(m: dict[str, Any]) -> str:
    """The PSNR's peak as stated (older files: 255 for 8-bit data, else the value)."""
    kind = m.get("peak_kind")
    value = m.get("peak")
    return f"{kind}, {_fmt(value, '.4g')}" if kind else _fmt(value, ".4g")


# ---- a method's tolerance and rank flags ------------------------------------------------


def shorts(keep: Callable[[ttcore.methods.Method], bool], sep: str = "/") -> str:
    """Short names of the listed methods ``keep`` picks, for help texts (e.g. the
    order-sensitive ones: ``"TT"``)."""
    return sep.join(m.short for m in ttcore.methods.all_methods() if keep(m))


def _rank_flag(p: ttcore.methods.Param) -> str:
    """The command-line flag of a method's rank parameter: ``--ranks`` unless it has its own."""
    return p.flag or "--ranks"


def _eps_ranks(args: argparse.Namespace) -> tuple[float | None, Any]:
    """The tolerance and the chosen method's rank parameter from the command line."""
    method = ttcore.methods.get(args.method)
    mine = _rank_flag(method.ranks) if method.ranks is not None else None
    ranks: Any = None
    for flag in _rank_flags():
        text = getattr(args, flag[2:].replace("-", "_"))
        if text is None:
            continue
        if flag != mine:
            takes = f"takes {mine}" if mine else "takes no ranks"
            raise UsageError(f"{flag} does not apply to --method {method.name} (it {takes})")
        assert method.ranks is not None
        try:
            ranks = method.ranks.parse(_ints(text, flag))
        except ValueError as exc:
            raise UsageError(f"for --method {method.name}, {flag} is {exc}") from None
    return args.eps, ranks


def _rank_flags() -> list[str]:
    """Every rank flag of the listed methods, ``--ranks`` first."""
    out = ["--ranks"]
    for m in ttcore.methods.all_methods():
        if m.ranks is not None and _rank_flag(m.ranks) not in out:
            out.append(_rank_flag(m.ranks))
    return out
