"""Read (and write) a BTF stored as a folder of images plus a manifest.

Any image format OpenImageIO reads works (PNG, JPEG, TIFF, EXR, HDR, ...); the
directions are arbitrary (not only the Bonn 81). The manifest names each image
file and its view and light directions, as polar angles in degrees (theta from
the surface normal, phi counter-clockwise from x).

Manifest formats
----------------
``manifest.csv`` (or any ``*.csv`` passed explicitly): a header row and one row per
image. Column names are case-insensitive, in any order; other columns are
ignored; blank lines and lines starting with ``#`` are skipped::

    file,view_theta,view_phi,light_theta,light_phi
    img_000_000.exr,0,0,0,0
    img_000_001.exr,0,0,15,0

``manifest.json`` (or any ``*.json`` passed explicitly)::

    {
      "name": "wool",                                   (optional)
      "encoding": "linear",                              (optional: "srgb8" | "linear")
      "views":  {"theta": [0, 15], "phi": [0, 0]},       (optional direction tables)
      "lights": {"theta": [0, 15], "phi": [0, 0]},
      "images": [
        {"file": "img_000_000.exr", "view": [0, 0], "light": [0, 0]},
        {"file": "img_000_001.exr", "view": 0, "light": 1}
      ]
    }

``view`` and ``light`` are ``[theta, phi]`` pairs or, when the tables are given,
indices into them. With tables the BTF's direction order is the tables' order;
without, the distinct directions found, sorted by theta then phi (at theta = 0
every phi is the same direction).

File names are relative to the manifest's folder (sub-folders allowed); absolute
names, ``..``, links leading outside the folder or nowhere and anything that is
not a regular file (a FIFO, a device) are refused, the manifest included. A
manifest is at most :data:`MAX_MANIFEST_BYTES` long and describes at most
:data:`MAX_IMAGES` (view, light) pairs; angles must be finite numbers. Every
(view, light) pair must have exactly one image; all images must share size,
channel count (1 or 3; a 4th alpha channel is dropped) and kind of pixel.

Values: float images (EXR, HDR, float TIFF) give float32 data with encoding
``"linear"``; 8-bit images give uint8 ``"srgb8"``; other integer images give
float32 ``"srgb8"`` scaled to 0..255. The manifest's ``encoding`` overrides the
label (not the values).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np

from ..progress import ProgressCallback, report
from . import _stack
from .dataset import BTF
from .directions import Directions
from .errors import BTFFormatError

__all__ = ["MANIFEST_NAMES", "MAX_IMAGES", "MAX_MANIFEST_BYTES", "find_manifest",
           "read_imagestack", "save_imagestack"]

log = logging.getLogger(__name__)

#: Manifest file names looked for in a folder, in this order.
MANIFEST_NAMES = ("manifest.json", "manifest.csv")
READER = "imagestack"
_CSV_COLUMNS = ("file", "view_theta", "view_phi", "light_theta", "light_phi")
#: Largest angular distance (degrees) between a listed angle pair and a table entry.
TABLE_TOLERANCE = 1e-3
#: Largest manifest read (bytes): about 400,000 CSV rows.
MAX_MANIFEST_BYTES = 16 << 20
#: Most (view, light) pairs, i.e. images, a stack may have (UBO2014 has 22,801; Bonn 6561).
MAX_IMAGES = 1 << 18
#: Characters of a manifest entry quoted in an error message.
_QUOTE = 80


def find_manifest(folder: str | os.PathLike[str]) -> Path | None:
    """The manifest in ``folder`` (see :data:`MANIFEST_NAMES`), or ``None``.

    Any entry of that name counts (the reader then refuses one that is not a
    regular file inside the folder).
    """
    for name in MANIFEST_NAMES:
        p = Path(folder) / name
        if os.path.lexists(p):
            return p
    return None


def _read_text(manifest: Path, inside: Path | None) -> str:
    """The manifest's text: a regular file (inside ``inside`` if given), bounded in size."""
    why = _stack.file_problem(manifest, inside.resolve() if inside is not None else None)
    if why is not None:
        raise BTFFormatError(manifest, f"the manifest is {why}",
                             hint="a manifest must be a regular file in the stack's folder")
    try:
        with open(manifest, "rb") as fh:
            raw = fh.read(MAX_MANIFEST_BYTES + 1)
    except OSError as exc:
        raise BTFFormatError(manifest, f"the manifest cannot be read ({exc.strerror})") from None
    if len(raw) > MAX_MANIFEST_BYTES:
        raise BTFFormatError(manifest, f"the manifest is larger than {MAX_MANIFEST_BYTES} "
                                       "bytes, more than any image stack needs")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BTFFormatError(manifest, f"the manifest is not UTF-8 text ({exc.reason} at "
                                       f"byte {exc.start})") from None


def _quote(text: str) -> str:
    return text if len(text) <= _QUOTE else text[:_QUOTE] + "..."


def _too_many(manifest: Path, what: str, n: int) -> BTFFormatError:
    return BTFFormatError(manifest, f"the manifest describes {n:,} {what}, more than the "
                                    f"{MAX_IMAGES:,} an image stack may have")


Row = tuple[str, Any, Any]  # file, view (pair or index), light (pair or index)


def _parse_csv(text: str, manifest: Path) -> tuple[dict[str, Any], list[Row], list[str]]:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    try:
        return _csv_rows(csv.reader(io.StringIO("\n".join(lines))), lines, manifest)
    except csv.Error as exc:
        raise BTFFormatError(manifest, f"the CSV manifest is malformed ({exc})") from None


def _csv_rows(reader: Any, lines: list[str], manifest: Path
              ) -> tuple[dict[str, Any], list[Row], list[str]]:
    try:
        header = [h.strip().lower() for h in next(reader)]
    except StopIteration:
        raise BTFFormatError(manifest, "the manifest is empty") from None
    absent = [c for c in _CSV_COLUMNS if c not in header]
    if absent:
        raise BTFFormatError(manifest, f"the CSV header lacks columns {absent}",
                             hint=f"the header must name {', '.join(_CSV_COLUMNS)}")
    col = {c: header.index(c) for c in _CSV_COLUMNS}
    rows: list[Row] = []
    bad: list[str] = []
    for n, rec in enumerate(reader, start=2):
        if len(rows) + len(bad) >= MAX_IMAGES:
            raise _too_many(manifest, "images", len(lines) - 1)
        try:
            f = rec[col["file"]].strip()
            a = [float(rec[col[c]]) for c in _CSV_COLUMNS[1:]]
            if not all(math.isfinite(x) for x in a):
                raise ValueError
        except (IndexError, ValueError):
            bad.append(f"row {n}: {_quote(','.join(rec))}")
            continue
        rows.append((f, (a[0], a[1]), (a[2], a[3])))
    return {}, rows, bad


def _parse_json(text: str, manifest: Path) -> tuple[dict[str, Any], list[Row], list[str]]:
    try:
        doc = json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, NaN, a 100,000-deep nest
        what = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise BTFFormatError(manifest, f"the manifest is not valid JSON ({what})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("images"), list):
        raise BTFFormatError(manifest, "the JSON manifest needs an 'images' list",
                             hint="see the manifest format in docs/DATASETS.md")
    if len(doc["images"]) > MAX_IMAGES:
        raise _too_many(manifest, "images", len(doc["images"]))
    rows: list[Row] = []
    bad: list[str] = []
    for n, item in enumerate(doc["images"]):
        try:
            f = item["file"]
            if not isinstance(f, str):
                raise TypeError
            rows.append((f, _direction_ref(item["view"]), _direction_ref(item["light"])))
        except (KeyError, TypeError, ValueError, OverflowError):
            bad.append(f"images[{n}]: {_quote(json.dumps(item, default=str))}")
    return doc, rows, bad


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number in strict JSON")


def _direction_ref(x: Any) -> Any:
    if isinstance(x, bool):
        raise TypeError
    if isinstance(x, int):
        return x
    t, p = (float(a) for a in x)
    if not (math.isfinite(t) and math.isfinite(p)):
        raise ValueError
    return (t, p)


def _resolve_directions(refs: list[Any], table: Directions | None, what: str,
                        bad: list[str], names: list[str]) -> tuple[Directions, list[int]]:
    """Turn per-image direction references into indices of a direction set."""
    idx: list[int] = []
    if table is not None:
        cos_tol = np.cos(np.radians(TABLE_TOLERANCE))
        for ref, name in zip(refs, names, strict=True):
            if isinstance(ref, int):
                ok = 0 <= ref < len(table)
                k = ref
            else:
                vec = Directions([ref[0]], [ref[1]]).vectors[0] if 0 <= ref[0] <= 90 else None
                k = int(table.nearest(vec)) if vec is not None else -1
                ok = vec is not None and float(vec @ table.vectors[k]) >= cos_tol
            if not ok:
                bad.append(f"{name} ({what} {ref} is not in the {what} table)")
            idx.append(k if ok else -1)
        return table, idx
    keys: list[tuple[float, float] | None] = []
    for ref, name in zip(refs, names, strict=True):
        if isinstance(ref, int) or not 0 <= ref[0] <= 90:
            bad.append(f"{name} ({what} {ref}: an index needs a table, theta needs 0..90)")
            keys.append(None)
            continue
        t, p = round(ref[0], 6), round(ref[1] % 360.0, 6) % 360.0
        keys.append((t, 0.0 if t == 0 else p))
    distinct = sorted({k for k in keys if k is not None})
    if not distinct:
        return Directions([0], [0]), [-1] * len(refs)
    pos = {k: i for i, k in enumerate(distinct)}
    dirs = Directions([k[0] for k in distinct], [k[1] for k in distinct])
    return dirs, [pos[k] if k is not None else -1 for k in keys]


def _table(doc: dict[str, Any], key: str, manifest: Path) -> Directions | None:
    if key not in doc:
        return None
    try:
        table = Directions.from_dict(doc[key])
    except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as exc:
        raise BTFFormatError(manifest, f"the '{key}' table is invalid "
                                       f"({_quote(str(exc))})") from None
    if len(table) > MAX_IMAGES:
        raise _too_many(manifest, key, len(table))
    return table


def _read_manifest(manifest: Path, available: set[str], refused_files: dict[str, str],
                   inside: Path | None
                   ) -> tuple[dict[str, Any], Directions, Directions, dict[tuple[int, int], str]]:
    text = _read_text(manifest, inside)
    if manifest.suffix.lower() == ".json":
        doc, rows, bad = _parse_json(text, manifest)
    else:
        doc, rows, bad = _parse_csv(text, manifest)
    refused = [f"{r[0]} (a name that escapes the folder)" if _stack.hostile(r[0])
               else f"{r[0]} ({refused_files[r[0]]})" for r in rows
               if _stack.hostile(r[0]) or r[0] in refused_files]
    if refused:
        raise BTFFormatError(manifest, "images that are unsafe to read (they escape the "
                                       "folder, or are not regular files) were refused",
                             refused=refused, hint="names must be relative, without '..', "
                                                   "and name regular files in the folder")
    names = [PurePosixPath(r[0]).as_posix() for r in rows]
    views, vi = _resolve_directions([r[1] for r in rows], _table(doc, "views", manifest),
                                    "view", bad, names)
    lights, li = _resolve_directions([r[2] for r in rows], _table(doc, "lights", manifest),
                                     "light", bad, names)
    if len(views) * len(lights) > MAX_IMAGES:
        raise _too_many(manifest, f"(view, light) pairs ({len(views):,} views x "
                                  f"{len(lights):,} lights)", len(views) * len(lights))
    missing: list[str] = [f"{n} (file not found)" for n in names if n not in available]
    duplicated: list[str] = []
    grid: dict[tuple[int, int], str] = {}
    for name, v, l in zip(names, vi, li, strict=True):  # noqa: E741
        if v < 0 or l < 0:
            continue
        if (v, l) in grid:
            duplicated.append(f"{name} (same view {v} and light {l} as {grid[(v, l)]})")
        else:
            grid[(v, l)] = name
    for v in range(len(views)):
        for l in range(len(lights)):  # noqa: E741
            if (v, l) not in grid:
                missing.append(f"view {v} ({views.theta[v]:g}, {views.phi[v]:g}) x light {l} "
                               f"({lights.theta[l]:g}, {lights.phi[l]:g})")
    if not rows and not bad:
        raise BTFFormatError(manifest, "the manifest lists no images")
    if missing or duplicated or bad:
        raise BTFFormatError(manifest, f"the image stack is not complete ({len(grid)} of "
                                       f"{len(views) * len(lights)} view/light pairs usable)",
                             missing=missing, duplicated=duplicated, unparseable=bad,
                             hint="every (view, light) pair needs exactly one existing image")
    return doc, views, lights, grid


def read_imagestack(path: str | os.PathLike[str], crop: _stack.Crop = None,
                    step: int | Sequence[int] | None = None,
                    progress: ProgressCallback | None = None, *, cache: bool = True) -> BTF:
    """Read a folder of images described by a manifest (format in the module docs).

    Parameters
    ----------
    path
        The manifest file (``.csv`` or ``.json``) or a folder holding
        ``manifest.json`` or ``manifest.csv``.
    crop, step, progress, cache
        As for :func:`ttcore.btf.ubo2003.read_ubo2003`.

    Returns
    -------
    BTF
        ``(X, Y, C, V, L)`` with the manifest's direction sets.

    Raises
    ------
    BTFFormatError
        For a malformed manifest, missing/duplicated pairs, refused names or bad images.
    """
    p = Path(path)
    if p.is_dir():
        found = find_manifest(p)
        if found is None:
            raise BTFFormatError(p, "no image-stack manifest in this folder",
                                 hint=f"add one of {', '.join(MANIFEST_NAMES)}")
        manifest = found
    elif os.path.lexists(p):
        manifest = p  # given by the user: may be a link, but must lead to a regular file
    else:
        raise FileNotFoundError(f"no image stack at {p}")
    folder = manifest.parent
    inside = folder if p.is_dir() else None

    def build(key: str | None) -> BTF:
        report(progress, 0.0, f"reading {manifest.name}")
        with _stack.Source(folder) as src:
            doc, views, lights, grid = _read_manifest(manifest, set(src.names),
                                                      src.reasons, inside)
            first = grid[(0, 0)]
            info = _stack.probe(src, first)
            if info.channels in (1, 3):
                channels = info.channels
            elif info.channels == 4:
                channels = 3
                log.warning("%s: images have 4 channels; using RGB and dropping alpha", folder)
            else:
                raise BTFFormatError(folder, f"{first!r} has {info.channels} channels; an "
                                             f"image stack needs 1 (grey) or 3 (RGB)")
            dtype: type[np.generic]
            if info.is_float:
                dtype, typedesc, scale, encoding = np.float32, "float", 1.0, "linear"
            elif info.basetype == "uint8":
                dtype, typedesc, scale, encoding = np.uint8, "uint8", 1.0, "srgb8"
            else:
                dtype, typedesc, scale, encoding = np.float32, "float", 255.0, "srgb8"
            encoding = doc.get("encoding", encoding)
            if encoding not in ("srgb8", "linear"):
                raise BTFFormatError(manifest, f"encoding must be 'srgb8' or 'linear', got "
                                               f"{encoding!r}")
            region = _stack.make_region(crop, step, info.width, info.height)
            btf = _stack.read_grid(
                src, grid, key, _stack.Decoding(region, info, channels, typedesc, scale), dtype,
                views=views, lights=lights, encoding=encoding,
                name=str(doc.get("name") or folder.name), reader=READER,
                kind="image stack", label=folder.name, progress=progress,
                provenance={"manifest": manifest.name, "image_size": [info.width, info.height],
                            "pixel_type": info.basetype})
        report(progress, 1.0, f"loaded {folder.name}")
        return btf

    # the folder's fingerprint covers the manifest and every image; the reader name
    # tells manifests in the same folder apart
    return _stack.open_cached(f"{READER}:{manifest.name}", folder, crop, step, progress, cache,
                              build)


def save_imagestack(btf: BTF, folder: str | os.PathLike[str],
                    format: Literal["exr", "png", "tif", "hdr", "jpg"] | None = None,
                    manifest: Literal["csv", "json"] = "csv", quality: int = 95,
                    progress: ProgressCallback | None = None) -> Path:
    """Write ``btf`` as an image stack with a manifest (readable by :func:`read_imagestack`).

    Parameters
    ----------
    btf
        Any BTF with 1 or 3 channels and any direction sets.
    folder
        New (or empty) folder; it appears complete or not at all.
    format
        Image file extension; default ``"exr"`` (float32) for linear data and
        ``"png"`` (lossless 8-bit) for srgb8 data.
    manifest
        ``"csv"`` or ``"json"`` (the JSON one also records name and encoding).
    quality
        JPEG quality.
    progress
        ``progress(fraction, message)``; return ``False`` to cancel.
    """
    if btf.shape[2] not in (1, 3):
        raise ValueError(f"an image stack stores 1 or 3 channels, this BTF has {btf.shape[2]}")
    fmt = format or ("exr" if btf.encoding == "linear" else "png")
    if fmt not in ("exr", "png", "tif", "hdr", "jpg"):
        raise ValueError(f"format must be exr, png, tif, hdr or jpg, got {fmt!r}")
    V, L = btf.shape[3], btf.shape[4]
    items = [(f"img_{v:03d}_{l:03d}.{fmt}", v, l) for v in range(V) for l in range(L)]  # noqa: E741
    vt, vp, lt, lp = btf.views.theta, btf.views.phi, btf.lights.theta, btf.lights.phi
    if manifest == "csv":
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(_CSV_COLUMNS)
        for name, v, l in items:  # noqa: E741
            w.writerow([name, repr(float(vt[v])), repr(float(vp[v])), repr(float(lt[l])),
                        repr(float(lp[l]))])
        extra = {"manifest.csv": out.getvalue().encode()}
    elif manifest == "json":
        doc = {"name": btf.name, "encoding": btf.encoding, "views": btf.views.to_dict(),
               "lights": btf.lights.to_dict(),
               "images": [{"file": n, "view": v, "light": li} for n, v, li in items]}
        extra = {"manifest.json": json.dumps(doc, indent=1).encode()}
    else:
        raise ValueError(f"manifest must be 'csv' or 'json', got {manifest!r}")
    return _stack.write_images(btf, items, Path(folder), quality=quality, extra=extra,
                               progress=progress)
