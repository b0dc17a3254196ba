"""``ttbtf synth`` (write a built-in material) and ``ttbtf info`` (describe a file or a BTF)."""

from __future__ import annotations

import argparse
import os
import stat
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import btf as cli_btf
from .common import (
    UsageError,
    _check_size,
    _describe,
    _emit,
    _output,
    _progress,
    _shape,
    scaled,
)

#: ``ttbtf synth --help``'s description.
SYNTH_HELP = """\
Generate a built-in synthetic material and write it in the UBO2003 layout: OUT.zip (a zip of
images) or a new folder. The result is an INPUT for the other commands."""


#: ``ttbtf info --help``'s description.
INFO_HELP = """\
Print what a .ttbtf file holds (method, shape, mode order, ranks, size, and the PSNR / error
measured when it was made), or the facts of a BTF dataset (a UBO2003 zip or folder, an image
stack, a built-in material name): shape, images, image size, directions, encoding, raw size. A
dataset is checked completely (every image is decoded once, at one texel) but not cached. A Bonn
.btf file (UBO2014) is described from its header: shape, directions, components, colour model,
factor dtype, the memory decoding needs."""


def cmd_synth(args: argparse.Namespace) -> int:
    import ttcore.btf as tb

    names = tb.materials()
    if args.list:
        _emit(args, {"materials": names}, lambda: "\n".join(names))
        return 0
    if args.name is None or args.output is None:
        raise UsageError("synth needs a material NAME and -o OUT (or --list)")
    if args.name not in names:
        raise UsageError(f"unknown material {args.name!r}; choose one of {', '.join(names)}")
    _check_size(args.size)
    kwargs = {} if args.size is None else {"size": args.size}
    out = _output(args.output, kind="file" if args.output.lower().endswith(".zip")
                  else "folder")
    t0 = time.perf_counter()
    with _progress(args) as bar:
        btf = tb.synthetic(args.name, progress=scaled(bar, 0.0, 0.5), **kwargs)
        tb.save_ubo2003(btf, out, format=args.format,
                        progress=scaled(bar, 0.5, 1.0))
    obj = {"output": str(out), "name": btf.name, "shape": list(btf.shape),
           "encoding": btf.encoding, "seconds": time.perf_counter() - t0}
    _emit(args, obj, lambda: f"wrote {out}: {btf.name} {_shape(btf.shape)}")
    return 0



def _is_ttbtf(path: Path) -> bool:
    from ttcore import format as fmt

    if path.suffix.lower() == ".ttbtf":
        return True
    try:
        with open(path, "rb") as fh:
            return fh.read(len(fmt.MAGIC)) == fmt.MAGIC
    except OSError:
        return False


def _bytes_under(path: Path) -> int:
    """Bytes of a file, or of the regular files in a folder (links not followed)."""
    if not path.is_dir():
        return path.stat().st_size
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            st = os.lstat(os.path.join(root, f))
            total += st.st_size if stat.S_ISREG(st.st_mode) else 0
    return total


def _dataset_info(args: argparse.Namespace, spec: str) -> dict[str, Any]:
    """The facts of a BTF source without keeping its texels: every image is decoded (so the
    source is checked as ``compress`` would), at one texel, and nothing is cached."""
    import inspect

    import ttcore.btf as tb

    path = Path(spec)
    if path.exists():
        with _progress(args) as bar:
            btf = tb.load(path, crop=(0, 0, 1, 1), cache=False, progress=bar)
        w, h = (int(v) for v in btf.provenance.get("image_size", btf.shape[:2]))
        name, (_, _, nc, nv, nl) = btf.name, btf.shape
        views, lights, dtype, encoding = btf.views, btf.lights, btf.data.dtype, btf.encoding
        kind = str(btf.provenance.get("reader", "?"))
        where: dict[str, Any] = {"file": str(path), "file_bytes": _bytes_under(path),
                                 "container": btf.provenance.get("container")}
    else:
        name = spec.split(":", 1)[1] if spec.startswith("synthetic:") else spec
        if name not in tb.materials():
            raise UsageError(f"no such file or folder: {spec} (nor a built-in material: "
                             f"{', '.join(tb.materials())})")
        w = h = int(inspect.signature(tb.synthetic).parameters["size"].default)
        views = lights = tb.bonn81()    # every built-in material: UBO2003's sampling, sRGB8
        nc, nv, nl, dtype, encoding = 3, len(views), len(lights), np.dtype(np.uint8), "srgb8"
        kind, where = "built-in synthetic material", {"generated": "on use (ttbtf synth)"}
    shape = [w, h, nc, nv, nl]
    return {"kind": "dataset", "reader": kind, "name": name, "shape": shape,
            "axes": list(tb.AXES), "dtype": str(dtype), "encoding": encoding,
            "images": nv * nl, "image_size": [w, h], "views": nv, "lights": nl,
            "view_theta_deg": [float(views.theta.min()), float(views.theta.max())],
            "light_theta_deg": [float(lights.theta.min()), float(lights.theta.max())],
            "raw_bytes": int(np.prod(shape)) * dtype.itemsize, **where}


def _dataset_text(o: dict[str, Any]) -> str:
    lines = [f"{o['name']}: {o['reader']} {_shape(o['shape'])} ({','.join(o['axes'])}), "
             f"{o['dtype']} {o['encoding']}",
             f"  images      {o['images']:,} of {o['image_size'][0]} x {o['image_size'][1]} "
             f"({o['views']} views x {o['lights']} lights)",
             f"  directions  view theta {o['view_theta_deg'][0]:g}..{o['view_theta_deg'][1]:g}"
             f" deg, light theta {o['light_theta_deg'][0]:g}..{o['light_theta_deg'][1]:g} deg",
             f"  raw size    {o['raw_bytes']:,} bytes"]
    if "file" in o:
        lines.append(f"  source      {o['file']} ({o['container'] or 'file'}, "
                     f"{o['file_bytes']:,} bytes)")
    else:
        lines.append(f"  source      generated {o['generated']}")
    return "\n".join(lines)



def cmd_info(args: argparse.Namespace) -> int:
    from ttcore import format as fmt

    path = Path(args.file)
    if path.is_file() and cli_btf.is_btf_file(path):
        return cli_btf.cmd_info_btf(args, _emit)
    if not path.is_file() or not _is_ttbtf(path):
        obj = _dataset_info(args, args.file)
        _emit(args, obj, lambda: _dataset_text(obj))
        return 0
    c = fmt.load(path)
    header = fmt.read_header(path, verify=False)
    obj = c.summary()
    obj.update(file=str(path), file_bytes=path.stat().st_size,
               format_version=header["format_version"], created_utc=header.get("created_utc"),
               software=header.get("software"), views=len(c.views), lights=len(c.lights),
               metrics=c.metrics)
    _emit(args, obj, lambda: _describe(c, {"file": f"{path} ({obj['file_bytes']:,} bytes, "
                                                   f"format {obj['format_version']})"}))
    return 0



def add_synth(sub: Any, common: argparse.ArgumentParser) -> None:
    """The ``synth`` subcommand."""
    p = sub.add_parser("synth", parents=[common], help="write a built-in synthetic material",
                       description=SYNTH_HELP)
    p.add_argument("name", nargs="?", metavar="NAME", help="material name (see --list)")
    p.add_argument("-o", "--output", metavar="OUT.zip", help="where to write it (.zip or a "
                   "folder)")
    p.add_argument("--size", type=int, metavar="N", help="texels a side (default 256)")
    p.add_argument("--format", choices=("jpg", "png"), default="jpg",
                   help="image format in the archive: jpg (default: as UBO2003 ships, and "
                   "what other UBO2003 readers expect) or png (lossless)")
    p.add_argument("--list", action="store_true", help="list the material names and exit")
    p.set_defaults(func=cmd_synth)


def add_info(sub: Any, common: argparse.ArgumentParser) -> None:
    """The ``info`` subcommand."""
    p = sub.add_parser("info", parents=[common], help="describe a .ttbtf file or a BTF",
                       description=INFO_HELP)
    p.add_argument("file", metavar="FILE", help="a .ttbtf file or a BTF source")
    p.set_defaults(func=cmd_info)
