"""The binary layout of Bonn's factorised BTF container (``.btf``): parse and serialise.

Three signatures share one layout family (all little-endian)::

    "!DFMF08FC"  per-channel factors (UBO2014): a colour model, then for every channel
                 its own U (rows = views x lights) and S x V (rows = texels)
    "!FMF06FC"   one factorisation of all channels together (U rows = views x lights x
                 channels, S x V shared)
    "!FMF12FCE"  the same with an extended header: dynamic range reduction and a height map

Each signature may be followed by ``R`` (per-view rotation matrices follow the image
size). Then, for all three:

- the common header: ``u32 size`` (bytes of the common header, this field included),
  ``u32 version``, three 80-byte text fields (measurement setup, image sensor, light
  source), ``f32`` pixels per mm, ``3 x f32`` RGB; version >= 2 adds ``u32`` cosine flag,
  >= 3 a ``u32``-length XML text, >= 4 a ``u32`` channel count and the channel names
  (``u32`` length + bytes each);
- the directions: ``u32 V``, then per view ``2 x f32`` (theta, phi in radians), ``u32 L``
  and ``L x 2 x f32`` light angles (the light list is repeated after every view);
- ``u32 width``, ``u32 height``; with ``R``: ``u32 n`` and ``n x 9 x f32`` rotations;
- DFMF: ``u32`` components, ``u32`` colour model, ``3 x f32`` colour mean, ``9 x f32``
  colour transform, then per channel ``u8`` scalar size (2 half, 4 single, 8 double),
  ``u32 k``, ``u32 rows``, ``u32 columns``, ``k`` singular values, ``U`` (rows x k),
  ``S x V`` (columns x k);
- FMF1 only: ``u8`` extension version; >= 1 ``u32`` dynamic range reduction flag; >= 2
  ``u32 w, h`` and ``w x h x u16`` height map;
- FMF: ``u32 k0``, ``u8`` scalar size, ``u32 k1`` (k = min(k0, k1)), ``u32 rows``
  (views x lights x channels), ``u32 columns``, ``k`` singular values, ``U``, ``S x V``.

Nothing may follow the last factor. A value is ``sum_k U[row, k] * SxV[col, k]`` with
``row = view * L + light`` (DFMF; FMF: ``(view * L + light) * C + channel``) and
``col = y * width + x``, ``y`` counted from the bottom row of the image.

This module knows bytes only: :mod:`ttcore.btf.ubo2014` turns them into a BTF. Every
declared size is checked against the file's length before anything is read or
allocated, so a hostile header costs nothing.
"""

from __future__ import annotations

import logging
import math
import mmap
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np

from .errors import BTFFormatError

__all__ = ["SIGNATURES", "Container", "Header", "Kind", "read_container", "write_container"]

log = logging.getLogger(__name__)

Kind = Literal["DFMF", "FMF0", "FMF1"]

#: Signature of each container kind (before the optional ``R``).
SIGNATURES: dict[str, bytes] = {"DFMF": b"!DFMF08FC", "FMF0": b"!FMF06FC",
                                "FMF1": b"!FMF12FCE"}
#: Scalar size byte -> factor dtype.
SCALARS: dict[int, np.dtype] = {2: np.dtype("<f2"), 4: np.dtype("<f4"), 8: np.dtype("<f8")}
_TEXT = 80
_COMMON = 4 + 4 + 3 * _TEXT + 4 + 12
#: More channels than this is not a BTF (and would make the per-channel loops hostile).
MAX_CHANNELS = 64
#: Longest XML text or channel name accepted (bytes).
MAX_TEXT = 1 << 24


@dataclass(frozen=True, eq=False)
class Header:
    """Everything of a container but its factors.

    Attributes
    ----------
    kind
        ``"DFMF"``, ``"FMF0"`` or ``"FMF1"``.
    version
        Common header version, 1 to 4.
    view_angles, light_angles
        ``(V, 2)`` and ``(L, 2)`` float32 (theta, phi) in radians.
    width, height
        Image size in texels.
    rotations
        ``(n, 3, 3)`` float32 per-view rotations (tangent, binormal, normal rows), or
        ``None`` when the signature has no ``R``.
    channels
        Channel names (written only by version 4; three channels before that).
    color_model, color_mean, color_transform
        DFMF's colour model (0: the channels are the values; 11: log luminance and
        chrominance ratios, see :mod:`ttcore.btf.factored`), mean and 3 x 3 transform.
    components
        DFMF's global component count field.
    ext_version, drr, heightmap
        FMF1's extension version (0-2), dynamic range reduction flag and ``(h, w)``
        uint16 height map (``None`` when absent).
    scalar_size
        Bytes per factor value: 2 (half), 4 (single) or 8 (double).
    """

    kind: Kind
    view_angles: np.ndarray
    light_angles: np.ndarray
    width: int
    height: int
    version: int = 1
    measurement_setup: str = ""
    image_sensor: str = ""
    light_source: str = ""
    ppmm: float = 0.0
    rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cosine: bool = False
    xml: str = ""
    channels: tuple[str, ...] = ("R", "G", "B")
    rotations: np.ndarray | None = None
    color_model: int = 0
    color_mean: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    color_transform: np.ndarray = field(default_factory=lambda: np.eye(3, dtype=np.float32))
    components: int = 0
    ext_version: int = 0
    drr: bool = False
    heightmap: np.ndarray | None = None
    scalar_size: int = 2

    @property
    def n_views(self) -> int:
        return int(self.view_angles.shape[0])

    @property
    def n_lights(self) -> int:
        return int(self.light_angles.shape[0])

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    @property
    def dtype(self) -> np.dtype:
        """Dtype of the factors."""
        return SCALARS[self.scalar_size]


@dataclass(frozen=True, eq=False)
class Container:
    """A whole container: the header and, per factor block, ``s``, ``u`` and ``sxv``.

    DFMF has one block per channel (``u[c]`` of shape ``(V * L, k_c)``, ``sxv[c]`` of
    shape ``(width * height, k_c)``); FMF one block (``u[0]`` of shape
    ``(V * L * C, k)``). Arrays read from a file are read-only views of its memory map.
    """

    header: Header
    s: tuple[np.ndarray, ...]
    u: tuple[np.ndarray, ...]
    sxv: tuple[np.ndarray, ...]

    @property
    def components(self) -> tuple[int, ...]:
        """Components per block."""
        return tuple(int(a.shape[1]) for a in self.u)

    @property
    def nbytes(self) -> int:
        """Bytes of the factors."""
        return int(sum(a.nbytes for group in (self.s, self.u, self.sxv) for a in group))


# ---- reading ---------------------------------------------------------------------------


class _Cursor:
    """Bounds-checked little-endian reads from a buffer, with errors naming the file."""

    def __init__(self, buf: Any, path: Path) -> None:
        self.buf, self.path, self.pos, self.size = buf, path, 0, len(buf)

    def fail(self, summary: str, hint: str = "") -> BTFFormatError:
        return BTFFormatError(self.path, summary, hint=hint)

    def need(self, nbytes: int, what: str) -> None:
        if nbytes < 0 or self.pos + nbytes > self.size:
            raise self.fail(f"truncated or corrupt: {what} needs {nbytes:,} bytes at offset "
                            f"{self.pos:,} but the file has {self.size:,} bytes",
                            hint="the file is cut short or its header declares sizes it "
                                 "does not hold; re-download or re-export it")

    def take(self, fmt: str, what: str) -> tuple[Any, ...]:
        n = struct.calcsize("<" + fmt)
        self.need(n, what)
        out = struct.unpack_from("<" + fmt, self.buf, self.pos)
        self.pos += n
        return out

    def u8(self, what: str) -> int:
        return int(self.take("B", what)[0])

    def u32(self, what: str) -> int:
        return int(self.take("I", what)[0])

    def raw(self, n: int, what: str) -> bytes:
        self.need(n, what)
        out = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return out

    def array(self, dtype: np.dtype | str, shape: tuple[int, ...], what: str) -> np.ndarray:
        dt = np.dtype(dtype)
        count = math.prod(shape)
        self.need(count * dt.itemsize, what)
        out = np.frombuffer(self.buf, dtype=dt, count=count, offset=self.pos).reshape(shape)
        self.pos += count * dt.itemsize
        return out

    def text(self, what: str, limit: int = MAX_TEXT) -> str:
        n = self.u32(f"the length of {what}")
        if n > limit:
            raise self.fail(f"{what} declares {n:,} bytes (more than {limit:,})",
                            hint="the header is corrupt or hostile")
        return _decode(self.raw(n, what))


def _decode(b: bytes) -> str:
    return b.split(b"\0", 1)[0].decode("utf-8", errors="replace")


def _open_buffer(path: Path) -> Any:
    size = path.stat().st_size
    if size == 0:
        raise BTFFormatError(path, "empty file", hint="a Bonn .btf starts with '!DFMF08FC'")
    with open(path, "rb") as fh:
        return mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)


def _signature(cur: _Cursor) -> tuple[Kind, bool]:
    head = bytes(cur.buf[:10])
    for kind, sig in SIGNATURES.items():
        if head.startswith(sig):
            cur.pos = len(sig)
            rot = head[len(sig):len(sig) + 1] == b"R"
            cur.pos += int(rot)
            return kind, rot  # type: ignore[return-value]
    raise cur.fail(f"not a Bonn factorised BTF: the file starts with {head[:9]!r}",
                   hint="expected the signature '!DFMF08FC' (UBO2014), '!FMF06FC' or "
                        "'!FMF12FCE'")


def _common(cur: _Cursor) -> dict[str, Any]:
    start = cur.pos
    size, version = cur.take("II", "the common header")
    if not 1 <= version <= 4:
        raise cur.fail(f"unsupported header version {version}",
                       hint="versions 1 to 4 of the common header are known")
    texts = [_decode(cur.raw(_TEXT, "the header's text fields")) for _ in range(3)]
    ppmm, r, g, b = cur.take("ffff", "the header's scale and RGB")
    out: dict[str, Any] = {"version": version, "measurement_setup": texts[0],
                           "image_sensor": texts[1], "light_source": texts[2],
                           "ppmm": float(ppmm), "rgb": (float(r), float(g), float(b))}
    if version > 1:
        out["cosine"] = bool(cur.u32("the cosine flag"))
    if version > 2:
        out["xml"] = cur.text("the XML metadata")
    if version > 3:
        n = cur.u32("the channel count")
        if not 1 <= n <= MAX_CHANNELS:
            raise cur.fail(f"the header declares {n:,} channels (1 to {MAX_CHANNELS} "
                           "accepted)", hint="the header is corrupt or hostile")
        cur.need(4 * n, "the channel names")
        out["channels"] = tuple(cur.text(f"channel name {i}", 1024) for i in range(n))
    if cur.pos - start != size:
        raise cur.fail(f"the common header declares {size:,} bytes but version {version} "
                       f"holds {cur.pos - start:,}", hint="the header is corrupt")
    return out


def _directions(cur: _Cursor) -> tuple[np.ndarray, np.ndarray]:
    nv = cur.u32("the view count")
    if nv == 0:
        raise cur.fail("the file declares no views")
    cur.need(nv * 12, f"{nv:,} view records")
    save = cur.pos
    cur.pos += 8
    nl = cur.u32("the light count of view 0")
    cur.pos = save
    if nl == 0:
        raise cur.fail("the file declares no lights")
    cur.need(nv * (12 + 8 * nl), f"{nv:,} views with {nl:,} lights each")
    rec = np.dtype([("view", "<f4", (2,)), ("n", "<u4"), ("lights", "<f4", (nl, 2))])
    table = np.frombuffer(cur.buf, dtype=rec, count=nv, offset=cur.pos)
    odd = np.flatnonzero(table["n"] != nl)
    if odd.size:
        raise cur.fail(f"view {int(odd[0])} lists {int(table['n'][odd[0]]):,} lights, view 0 "
                       f"{nl:,}", hint="every view must list the same lights")
    cur.pos += nv * rec.itemsize
    lights = np.array(table["lights"][0], dtype=np.float32)
    if nv > 1 and not np.array_equal(table["lights"][1:], np.broadcast_to(
            lights, (nv - 1, nl, 2))):
        # the reference reader keeps view 0's list; so do we (and say so)
        log.warning(
            "%s: the light lists differ between views; using view 0's, as the reference "
            "reader does", cur.path)
    return np.array(table["view"], dtype=np.float32), lights


def _factor_block(cur: _Cursor, k: int, rows: int, cols: int, dtype: np.dtype, what: str
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cur.need((k + rows * k + cols * k) * dtype.itemsize,
             f"{what}: {k:,} components of {rows:,} + {cols:,} rows")
    s = cur.array(dtype, (k,), f"{what} singular values")
    u = cur.array(dtype, (rows, k), f"{what} U")
    sxv = cur.array(dtype, (cols, k), f"{what} S x V")
    return s, u, sxv


def _scalar(cur: _Cursor, what: str) -> int:
    size = cur.u8(what)
    if size not in SCALARS:
        raise cur.fail(f"{what} is {size} bytes (2, 4 or 8 expected)",
                       hint="the file is corrupt")
    return size


def read_container(path: str | os.PathLike[str]) -> Container:
    """Parse a container; the factors are read-only views of the file's memory map.

    Only the header bytes are touched: the factors are mapped, not read.

    Raises
    ------
    BTFFormatError
        Wrong signature, unsupported version, inconsistent or truncated sizes, trailing
        bytes: anything the reference reader would refuse, plus a few it would not.
    """
    p = Path(path)
    buf = _open_buffer(p)
    cur = _Cursor(buf, p)
    kind, has_rot = _signature(cur)
    info = _common(cur)
    views, lights = _directions(cur)
    width, height = cur.take("II", "the image size")
    if width == 0 or height == 0:
        raise cur.fail(f"the image size is {width} x {height}")
    rotations = None
    if has_rot:
        n = cur.u32("the rotation count")
        rotations = np.array(cur.array("<f4", (n, 3, 3), f"{n:,} rotations"))
    nv, nl = views.shape[0], lights.shape[0]
    channels = info.get("channels", ("R", "G", "B"))
    nc = len(channels)
    ntex = width * height
    extra: dict[str, Any] = {}
    if kind == "DFMF":
        k_all, model = cur.take("II", "the component count and colour model")
        mean = np.array(cur.array("<f4", (3,), "the colour mean"))
        transform = np.array(cur.array("<f4", (3, 3), "the colour transform"))
        extra.update(components=k_all, color_model=model, color_mean=mean,
                     color_transform=transform)
        blocks, size = [], 0  # nc >= 1 (the channel count is checked): size gets set
        for c in range(nc):
            what = f"channel {c}"
            sc = _scalar(cur, f"{what}'s scalar size")
            if c and sc != size:
                raise cur.fail(f"{what} stores {sc}-byte scalars, channel 0 {size}-byte",
                               hint="all channels must share one precision")
            size = sc
            k, rows, cols = cur.take("III", f"{what}'s matrix sizes")
            _check_block(cur, what, k, rows, cols, nv * nl, ntex, "views x lights")
            blocks.append(_factor_block(cur, k, rows, cols, SCALARS[sc], what))
    else:
        if kind == "FMF1":
            ext = cur.u8("the extension version")
            if ext >= 3:
                raise cur.fail(f"unsupported extension version {ext} (0 to 2 are known)")
            extra["ext_version"] = ext
            if ext >= 1:
                extra["drr"] = bool(cur.u32("the dynamic range reduction flag"))
            if ext >= 2:
                hw, hh = cur.take("II", "the height map size")
                if hw and hh:
                    extra["heightmap"] = cur.array("<u2", (hh, hw), "the height map")
        k0 = cur.u32("the component count")
        size = _scalar(cur, "the scalar size")
        k1, rows, cols = cur.take("III", "the matrix sizes")
        k = min(k0, k1)
        _check_block(cur, "the factors", k, rows, cols, nv * nl * nc, ntex,
                     "views x lights x channels")
        blocks = [_factor_block(cur, k, rows, cols, SCALARS[size], "the factors")]
    if cur.pos != cur.size:
        raise cur.fail(f"{cur.size - cur.pos:,} unexpected bytes after the last factor "
                       f"(offset {cur.pos:,})", hint="the file is corrupt or not a .btf")
    if kind == "DFMF" and extra["color_model"] == 11 and nc != 3:
        raise cur.fail(f"colour model 11 needs 3 channels, the file has {nc}")
    header = Header(kind=kind, view_angles=views, light_angles=lights, width=width,
                    height=height, rotations=rotations, scalar_size=size, **info, **extra)
    s, u, sxv = zip(*blocks, strict=True)
    return Container(header, tuple(s), tuple(u), tuple(sxv))


def _check_block(cur: _Cursor, what: str, k: int, rows: int, cols: int, want_rows: int,
                 want_cols: int, rows_are: str) -> None:
    if k == 0:
        raise cur.fail(f"{what} declares 0 components")
    if rows != want_rows:
        raise cur.fail(f"{what} has {rows:,} rows; {rows_are} make {want_rows:,}")
    if cols != want_cols:
        raise cur.fail(f"{what} has {cols:,} columns; the image has {want_cols:,} texels")


# ---- writing ---------------------------------------------------------------------------


def _text_field(s: str, what: str) -> bytes:
    b = s.encode("utf-8")
    if len(b) > _TEXT:
        raise ValueError(f"{what} is {len(b)} bytes long; the format holds {_TEXT}")
    return b.ljust(_TEXT, b"\0")


def _lp(s: str) -> bytes:
    b = s.encode("utf-8")
    return struct.pack("<I", len(b)) + b


def _header_bytes(h: Header) -> bytes:
    if not 1 <= h.version <= 4:
        raise ValueError(f"header version must be 1 to 4, got {h.version}")
    if h.version < 4 and h.n_channels != 3:
        raise ValueError(f"{h.n_channels} channels need header version 4 (versions 1-3 "
                         "imply R, G, B)")
    body = [_text_field(h.measurement_setup, "measurement_setup"),
            _text_field(h.image_sensor, "image_sensor"),
            _text_field(h.light_source, "light_source"),
            struct.pack("<4f", h.ppmm, *h.rgb)]
    if h.version > 1:
        body.append(struct.pack("<I", int(h.cosine)))
    if h.version > 2:
        body.append(_lp(h.xml))
    if h.version > 3:
        body.append(struct.pack("<I", h.n_channels) + b"".join(_lp(c) for c in h.channels))
    common = b"".join(body)
    out = [SIGNATURES[h.kind], b"R" if h.rotations is not None else b"",
           struct.pack("<II", 8 + len(common), h.version), common]
    lights = np.ascontiguousarray(h.light_angles, "<f4").reshape(-1, 2)
    views = np.ascontiguousarray(h.view_angles, "<f4").reshape(-1, 2)
    out.append(struct.pack("<I", views.shape[0]))
    per_view = struct.pack("<I", lights.shape[0]) + lights.tobytes()
    out.extend(v.tobytes() + per_view for v in views)
    out.append(struct.pack("<II", h.width, h.height))
    if h.rotations is not None:
        rot = np.ascontiguousarray(h.rotations, "<f4").reshape(-1, 3, 3)
        out.append(struct.pack("<I", rot.shape[0]) + rot.tobytes())
    return b"".join(out)


def _check_factors(c: Container) -> None:
    h = c.header
    nb = h.n_channels if h.kind == "DFMF" else 1
    rows = h.n_views * h.n_lights * (1 if h.kind == "DFMF" else h.n_channels)
    if not (len(c.s) == len(c.u) == len(c.sxv) == nb):
        raise ValueError(f"a {h.kind} container holds {nb} factor block(s), got "
                         f"{len(c.s)}, {len(c.u)}, {len(c.sxv)}")
    for i, (s, u, v) in enumerate(zip(c.s, c.u, c.sxv, strict=True)):
        k = u.shape[1] if u.ndim == 2 else -1
        if k < 1 or u.shape != (rows, k) or v.shape != (h.width * h.height, k) or \
                s.shape != (k,):
            raise ValueError(f"factor block {i}: expected U ({rows}, k), S x V "
                             f"({h.width * h.height}, k), S (k,) with k >= 1; got "
                             f"{u.shape}, {v.shape}, {s.shape}")
    if h.heightmap is not None and (h.kind != "FMF1" or h.ext_version < 2):
        raise ValueError("a height map is stored only by '!FMF12FCE' with ext_version 2")
    if h.drr and (h.kind != "FMF1" or h.ext_version < 1):
        raise ValueError("dynamic range reduction is stored only by '!FMF12FCE' with "
                         "ext_version >= 1")


def _write_array(fh: IO[bytes], a: np.ndarray, dtype: np.dtype, rows: int = 1 << 16) -> None:
    """Write ``a`` as ``dtype`` in row blocks (no full-size converted copy)."""
    flat = a.reshape(a.shape[0], -1) if a.ndim > 1 else a.reshape(-1, 1)
    for r in range(0, flat.shape[0], rows):
        blk = np.asarray(flat[r:r + rows])
        conv = blk.astype(dtype)
        if not np.isfinite(conv).all():
            raise ValueError(f"factor values do not fit {dtype} (overflow or NaN); store "
                             "single floats")
        fh.write(np.ascontiguousarray(conv).tobytes())


def write_container(fh: IO[bytes], container: Container) -> int:
    """Serialise ``container`` to an open binary file; returns the bytes written.

    The factors are cast to the header's scalar type (a half-float input round-trips
    bit for bit).

    Raises
    ------
    ValueError
        If the header and the factor shapes disagree, a text field is too long, a value
        does not fit the scalar type, or a field is not stored by the container kind.
    """
    h = container.header
    _check_factors(container)
    dt = SCALARS[h.scalar_size]
    head = _header_bytes(h)
    n = fh.write(head)
    if h.kind == "DFMF":
        mean = np.ascontiguousarray(h.color_mean, "<f4").reshape(3)
        tr = np.ascontiguousarray(h.color_transform, "<f4").reshape(3, 3)
        n += fh.write(struct.pack("<II", h.components or max(container.components),
                                  h.color_model) + mean.tobytes() + tr.tobytes())
    elif h.kind == "FMF1":
        n += fh.write(struct.pack("<B", h.ext_version))
        if h.ext_version >= 1:
            n += fh.write(struct.pack("<I", int(h.drr)))
        if h.ext_version >= 2:
            hm = (np.zeros((0, 0), "<u2") if h.heightmap is None
                  else np.ascontiguousarray(h.heightmap, "<u2"))
            n += fh.write(struct.pack("<II", hm.shape[1], hm.shape[0]) + hm.tobytes())
    for s, u, v in zip(container.s, container.u, container.sxv, strict=True):
        k = u.shape[1]
        if h.kind == "DFMF":
            n += fh.write(struct.pack("<BIII", h.scalar_size, k, u.shape[0], v.shape[0]))
        else:
            n += fh.write(struct.pack("<IBIII", k, h.scalar_size, k, u.shape[0], v.shape[0]))
        for a in (s, u, v):
            _write_array(fh, a, dt)
            n += a.size * dt.itemsize
    return n
