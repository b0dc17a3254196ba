"""Load time of a full-size (256 x 256 x 3 x 81 x 81) material in the UBO2003 layout.

Makes a material (6561 JPEGs written by :func:`ttcore.btf.save_ubo2003` from a
noisy gradient that changes with view and light), then times in one run:

* ``first open``: :func:`ttcore.btf.load` of the zip with an empty cache
  (parallel OpenImageIO decoding into the memory-mapped cache file);
* ``cached open``: the same call again (maps the cached ``.npy``);
* ``folder open``: the unpacked folder with an empty cache;
* ``crop``: a centred 64 x 64 crop without the cache (allocates only the crop);
* ``peer``: a plain serial reader in the same run (``zipfile`` + Pillow decoding
  every member into a preallocated array, no cache), as the reference ratio.

Usage::

    PYTHONPATH=. python benchmarks/bench_load.py [--size 256] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import io
import os
import resource
import shutil
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np


def make_material(size: int) -> np.ndarray:
    """A (size, size, 3, 81, 81) uint8 array: gradients, a relief-like pattern and noise."""
    rng = np.random.default_rng(0)
    x = np.linspace(0, 1, size, dtype=np.float32)
    pattern = (np.sin(40 * x)[:, None] * np.cos(23 * x)[None, :] * 40).astype(np.float32)
    noise = rng.normal(0, 6, (size, size, 81)).astype(np.float32)
    data = np.empty((size, size, 3, 81, 81), np.uint8)
    for v in range(81):
        shade = np.linspace(0.4, 1.0, 81, dtype=np.float32)[None, None, :] * (1 - v / 200)
        for c, base in enumerate((90.0, 120.0, 150.0)):
            img = base + 60 * x[:, None, None] * shade + pattern[:, :, None] * (c + 1) / 3
            img += np.roll(noise, 7 * v + 31 * c, axis=0)  # fresh-looking noise per image
            data[:, :, c, v, :] = np.clip(img, 0, 255).astype(np.uint8)
    return data


def peer_load(path: Path, size: int) -> np.ndarray:
    """Reference reader: serial zipfile + Pillow, angles parsed by the project's own parser."""
    from PIL import Image

    from ttcore.btf.ubo2003 import index_names

    with zipfile.ZipFile(path) as zf:
        grid = index_names(zf.namelist(), path)
        out = np.empty((size, size, 3, 81, 81), np.uint8)
        for (v, l), name in grid.items():  # noqa: E741
            img = np.asarray(Image.open(io.BytesIO(zf.read(name))).convert("RGB"))
            out[:, :, :, v, l] = img.transpose(1, 0, 2)
    return out


def timed(label: str, f, *args, **kw):  # noqa: ANN001, ANN202
    t, cpu = time.perf_counter(), time.process_time()
    out = f(*args, **kw)
    dt, dcpu = time.perf_counter() - t, time.process_time() - cpu
    print(f"{label:<28s} {dt:8.3f} s wall {dcpu:8.3f} s CPU  (load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return out, dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--workdir", type=Path, default=None,
                    help="where to put the material and the cache (default: a temp folder)")
    args = ap.parse_args()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="ttbtf-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    os.environ["TTBTF_CACHE_DIR"] = str(work / "cache")

    from ttcore.btf import BTF, bonn81, load, save_ubo2003
    from ttcore.btf.cache import clear_cache

    print(f"cores: {os.cpu_count()}, material {args.size} x {args.size} x 3 x 81 x 81")
    src = work / f"BENCH{args.size}.zip"
    if not src.exists():
        data, _ = timed("generate array", make_material, args.size)
        btf = BTF(data, bonn81(), bonn81(), name="bench")
        timed("write 6561 JPEGs (zip)", save_ubo2003, btf, src, 90)
        del btf, data
    print(f"zip size: {src.stat().st_size / 2**20:.0f} MiB")

    clear_cache()
    crop, _ = timed("centred 64 x 64 crop (zip)", load, src, crop=64, cache=False)
    print(f"{'':<28s} result {crop.data.nbytes / 2**20:.0f} MiB, shape {crop.shape}")
    del crop
    first, t_first = timed("first open (zip)", load, src)
    ref = np.array(first.data[:, :, :, :9])  # a sample to compare peers with
    del first
    cached, t_cached = timed("cached open (zip)", load, src)
    assert np.array_equal(cached.data[:, :, :, :9], ref)
    t = time.perf_counter()
    total = int(cached.data[:, :, :, ::10].sum(dtype=np.int64))
    print(f"{'touch 1/10 of cached data':<28s} {time.perf_counter() - t:8.2f} s  (sum {total})")
    del cached

    folder = work / "unpacked"
    if not folder.exists():
        with zipfile.ZipFile(src) as zf:
            zf.extractall(folder)
    clear_cache()
    from_folder, t_folder = timed("first open (folder)", load, folder)
    assert np.array_equal(from_folder.data[:, :, :, :9], ref)
    del from_folder
    clear_cache()

    peer, t_peer = timed("peer: serial zipfile+Pillow", peer_load, src, args.size)
    assert np.array_equal(peer[:, :, :, :9], ref), "peer decodes differently"
    del peer
    print(f"ratios: first open / peer = {t_first / t_peer:.2f}, "
          f"cached open / first open = {t_cached / t_first:.4f}")
    print(f"peak RSS (incl. mapped cache pages): "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB")
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
