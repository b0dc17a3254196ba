"""The ``ttbtf`` commands for whole-BTF files: ``info M.btf``, ``convert`` and ``.btf`` decoding.

Kept apart from :mod:`ttbtf_app.cli` (which calls in here) so the container's options
stay in one place; ``convert`` picks the writer from the output suffix
(:data:`ttcore.btf.io.SUFFIX_WRITERS`), so a new output type needs a writer there and,
if it has options of its own, flags here.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import common
from .common import UsageError

#: Suffixes ``info`` and ``decode`` treat as whole-BTF files rather than .ttbtf results.
BTF_SUFFIXES = (".btf",)


def is_btf_file(path: Path) -> bool:
    return path.suffix.lower() in BTF_SUFFIXES


CONVERT_HELP = ("Write INPUT (any BTF source) as OUT; the suffix picks the format. .btf: "
                "Bonn's factorised container (UBO2014), COMPONENTS per colour channel by a "
                "truncated SVD; 8-bit inputs are linearised (gamma 2.2), the container "
                "holding linear radiance. .zarr: a chunked store (zarr v3, chunks of --tile x "
                "--tile texels with all colours and directions), written tile by tile; the "
                "input for streamed compression.")

#: Output suffix -> the convert options (argparse dests) its writer takes.
CONVERT_OPTIONS = {".btf": ("components", "kind", "scalar", "color_model"), ".zarr": ("tile",)}


def _size(n: float) -> str:
    """``n`` bytes in binary units, 3 significant digits (the app may not use ttcore._validate)."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if abs(n) >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def info_text(d: dict[str, Any]) -> str:
    X, Y, C, V, L = d["shape"]
    lines = [
        f"{d['name']}: {d['format']} {X} x {Y} x {C} x {V} x {L} (x, y, c, v, l), "
        f"signature {d['signature']}, header version {d['version']}",
        f"  directions  {V} views, {L} lights, theta up to {d['theta_max']:.1f} deg",
        f"  components  {', '.join(map(str, d['components']))} per channel, {d['dtype']}",
        f"  colour      model {d['color_model']} ({d['color_model_name']})"
        + (", dynamic range reduction" if d["drr"] else "")
        + ("" if d["linear"] else "; not linear in the factors"),
        f"  file        {_size(d['file_bytes'])} ({_size(d['factor_bytes'])} of factors)",
        f"  memory      {_size(d['decode_bytes'])} to decode slices and texels (float32 "
        f"factors); {_size(d['dense_bytes'])} for the whole tensor as float32",
    ]
    if d["heightmap"]:
        lines.append(f"  height map  {d['heightmap'][1]} x {d['heightmap'][0]}")
    if d["rotations"]:
        lines.append(f"  rotations   {d['rotations']}")
    return "\n".join(lines)


def cmd_info_btf(args: argparse.Namespace, emit: Any) -> int:
    """``ttbtf info M.btf``: the header's facts (nothing but the header is read)."""
    from ttcore.btf import ubo2014

    d = ubo2014.info(Path(args.file))
    emit(args, d, lambda: info_text(d))
    return 0


class BTFSlices:
    """What ``ttbtf decode`` needs of a source, for a ``.btf`` file (decoded from its factors)."""

    def __init__(self, path: Path) -> None:
        import ttcore.btf as tb

        self.btf = tb.load(path)
        self.shape = self.btf.shape
        self.encoding = self.btf.encoding

    @property
    def peak(self) -> float:
        """Scale for 8-bit output (a quick estimate; the exact maximum costs a full pass)."""
        return self.btf.display_peak

    def image(self, v: int, l: int) -> np.ndarray:  # noqa: E741
        return np.asarray(self.btf.image(v, l), dtype=np.float32)

    def texels(self, xyvl: np.ndarray) -> np.ndarray:
        q = np.zeros((xyvl.shape[0], 5), dtype=np.intp)
        q[:, [0, 1, 3, 4]] = xyvl
        data: Any = self.btf.data  # a FactoredBTF (a .btf file is decoded lazily)
        return np.asarray(data.fibers(q, axis=2))


def add_convert(sub: Any, common: argparse.ArgumentParser, add_input: Any,
                epilog: str) -> None:
    """The ``convert`` subcommand."""
    p = sub.add_parser("convert", parents=[common], description=CONVERT_HELP, epilog=epilog,
                       help="write a BTF in another file format")
    add_input(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output file (.btf) or store (.zarr)")
    g = p.add_argument_group(".btf output")
    g.add_argument("--components", type=int, metavar="K",
                   help="components per colour channel (default 64)")
    g.add_argument("--kind", choices=("DFMF", "FMF0", "FMF1"),
                   help="container: DFMF (UBO2014, per channel; default), FMF0/FMF1 (one "
                   "factorisation of all channels)")
    g.add_argument("--scalar", choices=("float16", "float32"),
                   help="factor precision (default float16, as UBO2014)")
    g.add_argument("--color-model", type=int, choices=(0, 11),
                   help="0: store the values (default); 11: log luminance + chrominance "
                   "(values in [0, 1])")
    z = p.add_argument_group(".zarr output")
    z.add_argument("--tile", type=int, metavar="N", help="texels a side of a chunk (default 16)")
    p.set_defaults(func=cmd_convert)


def cmd_convert(args: argparse.Namespace) -> int:
    from ttcore.btf import io

    out = Path(args.output)
    if out.suffix.lower() not in io.SUFFIX_WRITERS:
        raise UsageError(f"cannot write {out.name!r}: the output suffix picks the format, "
                             f"known: {', '.join(sorted(io.SUFFIX_WRITERS))}")
    for flag in ("components", "tile"):
        if getattr(args, flag) is not None and getattr(args, flag) < 1:
            raise UsageError(f"--{flag} must be >= 1, got {getattr(args, flag)}")
    takes = CONVERT_OPTIONS.get(out.suffix.lower(), ())
    given = [k for opts in CONVERT_OPTIONS.values() for k in opts
             if getattr(args, k) is not None]
    stray = ", ".join("--" + k.replace("_", "-") for k in given if k not in takes)
    if stray:
        raise UsageError(f"{stray} does not apply to a {out.suffix.lower()} output")
    options = {k: getattr(args, k) for k in takes if getattr(args, k) is not None}
    # before any work: writable, and not one of the inputs (a .btf input is memory-mapped)
    common._output(args.output, common._inputs(args.input),
                kind="folder" if out.suffix.lower() == ".zarr" else "file")
    t0 = time.perf_counter()
    with common._progress(args) as bar:
        btf = common.open_input(args, common.scaled(bar, 0.0, 0.1))
        facts = io.save(btf, out, progress=common.scaled(bar, 0.1, 1.0), **options)
    obj = {"output": str(out), "input": btf.name, "shape": list(btf.shape),
           "seconds": time.perf_counter() - t0, **(facts or {})}
    err = obj.get("truncation_error")
    tail = "" if not err else f", truncation error {max(err):.4g} (worst channel)"
    if "tiles" in obj:
        tail += f" ({obj['tiles']} tiles)"
    common._emit(args, obj, lambda: f"wrote {out}: {btf.name} {common._shape(btf.shape)}, "
                                 f"{obj.get('file_bytes', out.stat().st_size):,} bytes{tail}")
    return 0
