"""Stand-ins for ttcore pieces that have not landed on this branch yet (tests only).

Installed by ``tests/app/conftest.py`` only when the real module is missing, so the GUI
tests exercise the app against the agreed ttcore API. Each stand-in is deliberately crude
(a truncated SVD of the (x y c, v l) unfolding); the real modules replace them as they land.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
import types
import zipfile
from dataclasses import dataclass, field

import numpy as np

import ttcore as _ttcore
from ttcore.btf import Directions, bonn81
from ttcore.progress import report


class FormatError(ValueError):
    pass


@dataclass(eq=False)
class _Decomp:
    method: str
    u: np.ndarray
    w: np.ndarray
    shape: tuple
    ranks: tuple

    @property
    def n_params(self) -> int:
        return self.u.size + self.w.size


@dataclass(eq=False)
class CompressedBTF:
    decomposition: _Decomp
    method: str
    order: tuple
    settings: dict
    metrics: dict
    name: str
    views: Directions
    lights: Directions
    encoding: str
    shape: tuple
    extra: dict = field(default_factory=dict)

    def image(self, v: int, l: int) -> np.ndarray:  # noqa: E741
        X, Y, C, V, L = self.shape
        col = self.decomposition.u @ self.decomposition.w[:, v * L + l]
        return col.reshape(X, Y, C).transpose(1, 0, 2).astype(np.float32)

    def texels(self, xyvl) -> np.ndarray:
        X, Y, C, V, L = self.shape
        q = np.asarray(xyvl)
        u = self.decomposition.u.reshape(X, Y, C, -1)[q[:, 0], q[:, 1]]
        w = self.decomposition.w[:, q[:, 2] * L + q[:, 3]]
        return np.einsum("mcr,rm->mc", u, w).astype(np.float32)


def _compress(btf, method="tt", eps=None, ranks=None, order=None, storage="float16",
              progress=None) -> CompressedBTF:
    t0 = time.perf_counter()
    X, Y, C, V, L = btf.shape
    a = btf.data.astype(np.float32).reshape(X * Y * C, V * L)
    report(progress, 0.1, "unfolding")
    lam, u = np.linalg.eigh(a @ a.T)
    order_ = np.argsort(lam)[::-1]
    s = np.sqrt(np.clip(lam[order_], 0, None))
    u = u[:, order_]
    wt = (u.T @ a) / np.maximum(s, 1e-12)[:, None]
    report(progress, 0.6, "svd")
    eps = 0.05 if eps is None and ranks is None else eps
    if ranks is not None:
        r = int(min(ranks))
    else:
        tail = np.sqrt(np.cumsum((s**2)[::-1])[::-1]) / np.linalg.norm(s)
        r = int(max(1, np.sum(tail > eps)))
    u, w = u[:, :r] * s[:r], wt[:r]
    approx = u @ w
    rel = float(np.linalg.norm(approx - a) / np.linalg.norm(a))
    rmse = float(np.sqrt(np.mean((approx - a) ** 2)))
    report(progress, 1.0, "done")
    dec = _Decomp(method, u, w, btf.shape, (1, r, 1) if method == "tt" else (r,) * 5)
    nbytes = 2 * dec.n_params
    m = {"psnr": 20 * np.log10(255 / max(rmse, 1e-9)), "relative_error": rel, "nbytes": nbytes,
         "compression_ratio": btf.data.size / nbytes, "ops_per_texel": 2 * r * C,
         "t_decompose_s": time.perf_counter() - t0, "t_random_ms": 0.01}
    return CompressedBTF(dec, method, tuple(order or (0, 1, 2, 3, 4)),
                         {"eps": eps, "ranks": ranks, "storage": storage}, m, btf.name,
                         btf.views, btf.lights, btf.encoding, btf.shape)


def _match_tucker(btf, tucker_result, progress=None):
    r = tucker_result.decomposition.ranks[0]
    a = _compress(btf, "tt", ranks=(r,), progress=progress)
    b = _compress(btf, "tt", ranks=(max(1, r - 1),), progress=progress)
    return a, b


def _save(path, compressed, progress=None) -> None:
    path = os.fspath(path)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".", suffix=".part")
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w") as z:
            meta = {k: getattr(compressed, k) for k in ("method", "settings", "metrics",
                                                        "name", "encoding")}
            meta["order"] = list(compressed.order)
            meta["shape"] = list(compressed.shape)
            meta["ranks"] = list(compressed.decomposition.ranks)
            z.writestr("meta.json", json.dumps(meta, default=float))
            for k in ("u", "w"):
                with z.open(k + ".npy", "w") as f:
                    np.save(f, getattr(compressed.decomposition, k))
            report(progress, 1.0, "saved")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _fload(path) -> CompressedBTF:
    try:
        with zipfile.ZipFile(path) as z:
            meta = json.loads(z.read("meta.json"))
            u = np.load(z.open("u.npy"))
            w = np.load(z.open("w.npy"))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise FormatError(f"{path}: not a ttbtf file ({exc})") from None
    shape = tuple(meta["shape"])
    d = bonn81()
    dec = _Decomp(meta["method"], u, w, shape, tuple(meta["ranks"]))
    return CompressedBTF(dec, meta["method"], tuple(meta["order"]), meta["settings"],
                         meta["metrics"], meta["name"], d, d, meta["encoding"], shape)


def install() -> list[str]:
    """Put stand-ins where the real ttcore pieces are missing; returns what was stood in."""
    done = []
    import importlib

    for name, attrs in (("codec", {"compress": _compress, "match_tucker": _match_tucker,
                                   "CompressedBTF": CompressedBTF}),
                        ("format", {"save": _save, "load": _fload, "FormatError": FormatError})):
        try:
            importlib.import_module(f"ttcore.{name}")
        except ImportError:
            mod = types.ModuleType(f"ttcore.{name}")
            for key, value in attrs.items():
                setattr(mod, key, value)
            sys.modules[f"ttcore.{name}"] = mod
            setattr(_ttcore, name, mod)
            done.append(f"ttcore.{name}")
    return done
