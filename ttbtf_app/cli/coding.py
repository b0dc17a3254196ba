"""``ttbtf compress`` (a BTF to a .ttbtf file, with any registered method) and ``ttbtf decode``
(a slice or texels of a .ttbtf or .btf file)."""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path
from typing import Any

import numpy as np

import ttcore
import ttcore.methods
from ttcore.images import write_image
from ttcore.methods import DEFAULT_EPS

from . import btf as cli_btf
from . import common
from . import scale as cli_scale
from .common import (
    EPILOG_INPUT,
    MAX_INT,
    UsageError,
    _add_input,
    _describe,
    _emit,
    _eps_ranks,
    _finite,
    _inputs,
    _ints,
    _output,
    _progress,
    _rank_flag,
    _rank_flags,
    shorts,
)

#: ``ttbtf compress --help``'s description.
COMPRESS_HELP = """\
Compress a BTF with one of the methods (--method) and write a .ttbtf file. PSNR and relative
error are measured against the input."""


#: ``ttbtf decode --help``'s description.
DECODE_HELP = """\
Decode part of a .ttbtf file: one (view, light) image (--slice, written as PNG/EXR/TIFF/JPEG by
suffix; EXR gets linear values) or texels listed in a CSV/NPY file of rows x,y,v,l (--texels,
written as CSV rows r,g,b or an (M, 3) .npy array)."""


def cmd_compress(args: argparse.Namespace) -> int:
    from ttcore import codec
    from ttcore import format as fmt

    if cli_scale.wants_streaming(args):
        return cli_scale.cmd_compress_store(args)
    if args.output is None:
        raise UsageError("compress needs -o OUT.ttbtf")
    inputs = _inputs(args.input)
    out = _output(args.output, inputs)
    eps, ranks = _eps_ranks(args)
    t0 = time.perf_counter()
    with _progress(args) as bar:
        btf = common.open_input(args, bar)
        t_load = time.perf_counter() - t0
        try:
            c = codec.compress(btf, method=args.method, eps=eps, ranks=ranks, order=args.order,
                               storage=args.storage, progress=bar)
        except ttcore.InsufficientMemoryError as exc:
            if not cli_scale.can_stream(args):
                raise
            c, too_big = None, str(exc)  # above the memory: streamed from a store (below)
        if c is not None:
            t1 = time.perf_counter()
            fmt.save(out, c, progress=bar, protect=inputs)
            t_save = time.perf_counter() - t1
    if c is None:
        return cli_scale.cmd_compress_store(args, btf=btf, reason=too_big)
    obj = c.summary()
    obj.update(output=str(out), file_bytes=out.stat().st_size, t_load_s=t_load,
               t_save_s=t_save)
    _emit(args, obj, lambda: _describe(c, {"wrote": f"{out} ({obj['file_bytes']:,} bytes)"}))
    return 0


def read_texel_indices(path: Path) -> np.ndarray:
    """``(M, 4)`` integers x, y, v, l from a CSV (optional header line) or an .npy file."""
    if path.suffix.lower() == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise UsageError(f"{path}: not a plain .npy array ({exc})") from None
        if a.ndim != 2 or a.shape[1] != 4 or not np.issubdtype(a.dtype, np.integer):
            raise UsageError(f"{path}: need an (M, 4) integer array of x, y, v, l; got "
                             f"{a.shape} {a.dtype}")
        return a.astype(np.intp)
    rows: list[list[int]] = []
    with open(path, newline="", encoding="utf-8") as fh:
        for n, row in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in row]
            if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
                continue
            try:
                vals = [int(c) for c in cells]
            except ValueError:
                if not rows and n == 1:
                    continue               # a header line
                raise UsageError(f"{path} line {n}: expected 4 integers x,y,v,l, got "
                                 f"{','.join(cells)!r}") from None
            if len(vals) != 4:
                raise UsageError(f"{path} line {n}: expected 4 values x,y,v,l, got {len(vals)}")
            if any(abs(v) > MAX_INT for v in vals):
                raise UsageError(f"{path} line {n}: index out of range in {','.join(cells)!r}")
            rows.append(vals)
    if not rows:
        raise UsageError(f"{path}: no texel rows (expected lines x,y,v,l)")
    return np.asarray(rows, dtype=np.intp)


def cmd_decode(args: argparse.Namespace) -> int:
    from ttcore import format as fmt
    from ttcore._atomic import atomic_open

    path = Path(args.file)
    if not path.is_file():
        raise UsageError(f"no such file: {path}")
    if (args.slice is None) == (args.texels is None):
        raise UsageError("decode needs exactly one of --slice V,L and --texels IDX.csv")
    inputs = _inputs(args.file, args.texels)
    out = _output(args.output, inputs)
    c = cli_btf.BTFSlices(path) if cli_btf.is_btf_file(path) else fmt.load(path)
    t0 = time.perf_counter()
    if args.slice is not None:
        v, l = _ints(args.slice, "--slice", 2)  # noqa: E741
        nv, nl = c.shape[3], c.shape[4]
        if not (0 <= v < nv and 0 <= l < nl):
            raise UsageError(f"--slice {v},{l} is out of range: views 0..{nv - 1}, "
                             f"lights 0..{nl - 1}")
        img = c.image(v, l)
        write_image(out, img, c.encoding, c.peak, inputs)
        obj = {"output": str(out), "kind": "slice", "view": v, "light": l,
               "shape": list(img.shape), "seconds": time.perf_counter() - t0}
        text = f"wrote {out}: view {v}, light {l}, {img.shape[1]} x {img.shape[0]} pixels"
    else:
        suffix = out.suffix.lower()
        if suffix not in (".csv", ".npy"):
            raise UsageError(f"--texels writes .csv or .npy, not {out.name!r}")
        idx = read_texel_indices(Path(args.texels))
        x, y, _, nv, nl = c.shape
        for k, (name, n) in enumerate((("x", x), ("y", y), ("v", nv), ("l", nl))):
            bad = (idx[:, k] < 0) | (idx[:, k] >= n)
            if bad.any():
                row = int(np.argmax(bad))
                raise UsageError(f"texel row {row + 1}: {name} = {int(idx[row, k])} is out of "
                                 f"range 0..{n - 1}")
        vals = c.texels(idx)
        if suffix == ".npy":
            with atomic_open(out, "wb", protect=inputs) as fh:
                np.save(fh, vals.astype(np.float32), allow_pickle=False)
        else:
            names = ["r", "g", "b"] if vals.shape[1] == 3 else [f"c{k}" for k in
                                                                 range(vals.shape[1])]
            with atomic_open(out, "w", protect=inputs) as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(names)
                w.writerows([[f"{v:.6g}" for v in row] for row in vals.tolist()])
        obj = {"output": str(out), "kind": "texels", "count": int(vals.shape[0]),
               "seconds": time.perf_counter() - t0}
        text = f"wrote {out}: {vals.shape[0]} texels x {vals.shape[1]} colours"
    _emit(args, obj, lambda: text)
    return 0



def _add_method(p: argparse.ArgumentParser) -> None:
    """``--method`` and its tolerance and rank flags, from the registry of methods."""
    listed = ttcore.methods.all_methods()
    texts = [f"{m.name} ({m.summary}{', default' if k == 0 else ''})"
             for k, m in enumerate(listed)]
    p.add_argument("--method", choices=[m.name for m in listed], default=listed[0].name,
                   help=" or ".join([", ".join(texts[:-1]), texts[-1]] if len(texts) > 1
                                    else texts))
    g = p.add_mutually_exclusive_group()
    g.add_argument("--eps", type=_finite, metavar="E",
                   help=f"relative error tolerance in [0, 1) (default {DEFAULT_EPS:g})")
    for flag in _rank_flags():
        users = [m for m in listed if m.ranks is not None and _rank_flag(m.ranks) == flag]
        what = "; ".join(f"{m.name}: {m.ranks.help}" for m in users if m.ranks is not None)
        g.add_argument(flag, metavar="R,..." if flag == "--ranks" else "K",
                       help=f"{flag[2:]} instead of eps: {what}")


def add_compress(sub: Any, common: argparse.ArgumentParser) -> None:
    """The ``compress`` subcommand."""
    p = sub.add_parser("compress", parents=[common], help="compress a BTF to a .ttbtf file",
                       description=COMPRESS_HELP, epilog=EPILOG_INPUT)
    _add_input(p)
    p.add_argument("-o", "--output", metavar="OUT.ttbtf", help="output file (required)")
    _add_method(p)
    p.add_argument("--order", metavar="x,y,c,v,l|auto",
                   help=f"{shorts(lambda m: m.order_sensitive)} mode order as axis names "
                   "(default x,y,c,v,l, the paper's) or "
                   "'auto' (try orders on a down-sampled copy, keep the smallest)")
    p.add_argument("--storage", choices=("float16", "float32"), default="float16",
                   help="coefficient dtype in the file (default float16, as the paper)")
    cli_scale.add_scale_options(p)
    p.set_defaults(func=cmd_compress)


def add_decode(sub: Any, common: argparse.ArgumentParser) -> None:
    """The ``decode`` subcommand."""
    p = sub.add_parser("decode", parents=[common], help="decode a slice or texels",
                       description=DECODE_HELP)
    p.add_argument("file", metavar="FILE", help="a .ttbtf file (or a .btf, decoded from its "
                   "factors)")
    p.add_argument("--slice", metavar="V,L", help="view and light index of the image")
    p.add_argument("--texels", metavar="IDX.csv", help="CSV (or .npy) of rows x,y,v,l")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output file")
    p.set_defaults(func=cmd_decode)

