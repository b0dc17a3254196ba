"""Issue 9 benchmark: frame time of the scene mode, TT against N-SVD (Tucker) at matched PSNR.

A 256 x 256 texture atlas on a sphere (the material once around, one atlas texel per
BTF texel) seen by an orbiting perspective camera with the aspect of an 800 x 600 view,
under a distant light. Each frame plans the visible texels' (x, y, v, l) queries once
(:func:`ttcore.render.plan`) and decodes them with each method
(:meth:`~ttcore.Decomposition.grouped_fibers`); the camera moves 17 degrees between
frames, so no frame reuses another's queries. Reported per method: texels decoded and
milliseconds per frame (median over the frames), the Tucker / TT ratio, and what
decoding whole (x, y) slices for every (view, light) pair the frame needs would cost
instead. With threadpoolctl installed the decoders run with 1 and with 2 BLAS threads.
The target of the issue: TT under 200 ms per frame on 2 cores.

The decoders: Tucker at the paper's N-SVD ranks (96, 96, 3, 30, 30) and TT-SVD at the
Tucker's relative error (so the PSNRs match: TT-SVD's error is exact and just under its
tolerance), both 16-bit, on the synthetic ``corduroy`` material at ``--size`` texels
(spatial Tucker ranks scaled for smaller crops); compressed once and cached in
``$TTBTF_CACHE_DIR/scene-bench/`` (see ``_scene_decoders.py``).

Run: ``TTBTF_CACHE_DIR=/work/cache PYTHONPATH=. python benchmarks/bench_scene.py``
(``--size 64`` for a quick run on a crop of the material, tiled 4 x 4 over the atlas).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _scene_decoders import decoders, tt_at  # noqa: E402

from ttcore import render  # noqa: E402

VIEW = (800, 600)


def cameras(n: int, distance: float = 2.1) -> list[render.Camera]:
    """An orbit around the sphere's equator, slightly from above, 17 degrees a step."""
    out = []
    for k in range(n):
        a = math.radians(-90 + 17 * k)
        pos = (distance * math.cos(a), distance * math.sin(a), 0.5)
        out.append(render.Camera(position=pos, up=(0, 0, 1), view_angle=30.0,
                                 aspect=VIEW[0] / VIEW[1]))
    return out


def blas_limits() -> list[tuple[str, contextlib.AbstractContextManager[object]]]:
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        env = os.environ.get("OPENBLAS_NUM_THREADS", "default")
        return [(f"BLAS threads {env}", contextlib.nullcontext())]
    return [("1 BLAS thread", threadpool_limits(1)), ("2 BLAS threads", threadpool_limits(2))]


def slice_ms(dec: object, pairs: np.ndarray, n: int = 5) -> float:
    """Best-of-``n`` ms to decode one whole (x, y, c) slice (at a few of the frame's pairs;
    the best, as single slices are short enough for other processes to swamp)."""
    times = []
    for v, l in pairs[:n]:  # noqa: E741
        t0 = time.perf_counter()
        dec.slice({3: int(v), 4: int(l)})  # type: ignore[attr-defined]
        times.append(1e3 * (time.perf_counter() - t0))
    return min(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256, help="material texels per side")
    ap.add_argument("--texture", type=int, default=256, help="atlas texels per side")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--mode", choices=("nearest", "interpolated"), default="nearest")
    ap.add_argument("--mesh", choices=("sphere", "cloth"), default="sphere",
                    help="the cloth's folds hide parts of it: the depth test's case")
    ap.add_argument("--extra-eps", type=float, default=None,
                    help="also time a finer TT at this tolerance (no Tucker beside it)")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    tt_c, tk_c, built = decoders(a.size)
    tt = tt_c.decoder
    compressed = [("TT", tt_c), ("N-SVD", tk_c)]
    if a.extra_eps is not None:
        compressed.append((f"TT {a.extra_eps:g}", tt_at(a.size, a.extra_eps)))
    print(f"material: synthetic corduroy {a.size} x {a.size} x 3 x 81 x 81 "
          f"({'built' if built else 'cached'} decoders, {time.perf_counter() - t0:.1f} s)")
    for name, c in compressed:
        m = c.metrics
        print(f"  {name:9s} ranks {c.ranks}  PSNR {m['psnr']:.2f} dB  "
              f"{m['nbytes'] / 2**20:.2f} MiB  ops/texel {m.get('ops_per_texel', 0):,.0f}")
    views, lights = tt_c.views, tt_c.lights
    mesh = render.builtin_mesh(a.mesh)
    tiles = a.texture / a.size
    t0 = time.perf_counter()
    surf = render.bake_mesh(mesh, (a.texture, a.texture), (a.size, a.size),
                            repeat=(tiles, tiles))
    print(f"atlas {a.texture} x {a.texture} on a {a.mesh} ({len(surf):,} texels, material "
          f"tiled {tiles:g} x {tiles:g}), baked in {1e3 * (time.perf_counter() - t0):.0f} ms; "
          f"view {VIEW[0]} x {VIEW[1]}, mode {a.mode}")
    light = render.Light.from_angles(225.0, 40.0)
    cams = cameras(a.frames + 1)
    plans = [render.plan(surf, c, light, views, lights, mode=a.mode) for c in cams]
    plan_med = statistics.median(p.stats["plan_ms"] for p in plans[1:])
    for name, c in compressed:  # caches, upcasts, layouts: once
        dec = c.decoder
        s = render.prepare(dec)
        render.decode(plans[0], dec)
        cached = getattr(dec, "_left_cache", {})
        extra = sum(a.nbytes for a in cached.values()) / 2**20 if cached else 0.0
        print(f"  {name}: prepared in {s:.1f} s" + (f" (prefix cache {extra:.0f} MiB)"
                                                   if extra else ""))
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores); per frame: "
          f"{statistics.median(p.stats['texels_visible'] for p in plans[1:]):,.0f} visible "
          f"texels (and "
          f"{statistics.median(p.stats['texels_occluded'] for p in plans[1:]):,.0f} facing the "
          f"camera but hidden by the depth test), "
          f"{statistics.median(p.stats['queries'] for p in plans[1:]):,.0f} queries "
          f"in {statistics.median(p.stats['pairs'] for p in plans[1:]):,.0f} (view, light) "
          f"pairs; plan {plan_med:.0f} ms (numpy, shared by the methods)")
    ok = True
    pairs = np.unique(plans[1].queries[:, 3:5], axis=0)
    for label, limit in blas_limits():
        res: dict[str, list[float]] = {name: [] for name, _ in compressed}
        with limit:
            for cam, p in zip(cams[1:], plans[1:], strict=True):
                for name, c in compressed:
                    f = render.render(surf, c.decoder, cam, light, views, lights, frame_plan=p)
                    res[name].append(f.decode_ms + f.compose_ms)
            full = {name: slice_ms(c.decoder, pairs) * len(pairs) for name, c in compressed}
        med = {name: statistics.median(v) for name, v in res.items()}
        print(f"[{label}] decode + compose per frame (median of {a.frames}, "
              f"load {os.getloadavg()[0]:.2f}):")
        for name, _ in compressed:
            print(f"  {name:9s} {med[name]:8.1f} ms   frame with plan "
                  f"{med[name] + plan_med:8.1f} ms   (whole slices for frame 1's "
                  f"{len(pairs)} pairs instead: {full[name]:7.0f} ms)")
        t_tt, t_tk = med["TT"], med["N-SVD"]
        print(f"  N-SVD / TT: {t_tk / t_tt:.2f}x decode, "
              f"{(t_tk + plan_med) / (t_tt + plan_med):.2f}x frame; "
              f"TT frame target < 200 ms: {'met' if t_tt + plan_med < 200 else 'MISSED'}")
        ok &= t_tt + plan_med < 200
    upload = upload_ms(render.render(surf, tt, cams[1], light, views, lights,
                                     frame_plan=plans[1]).image)
    if upload is not None:
        print(f"GUI thread: texture upload + VTK render at {VIEW[0]} x {VIEW[1]} (off-screen): "
              f"{upload:.1f} ms a frame")
    return 0 if ok else 1


def upload_ms(image: np.ndarray, repeats: int = 5) -> float | None:
    """What the GUI thread does per frame: hand the atlas to VTK and render (if available)."""
    try:
        import pyvista as pv

        from ttbtf_app.gui.scene import make_mesh
        from ttbtf_app.session import display_rgb
    except ImportError:
        return None
    rgb = display_rgb(image, "srgb8")
    p = pv.Plotter(off_screen=True, window_size=VIEW)
    try:
        actor = p.add_mesh(make_mesh("sphere", repeat=(1, 1)), texture=pv.Texture(rgb),
                           lighting=False)
        p.camera.position, p.camera.focal_point, p.camera.up = (0, -2.1, 0.5), (0, 0, 0), \
            (0, 0, 1)
        p.render()
        times = []
        for k in range(repeats):
            t0 = time.perf_counter()
            actor.texture = pv.Texture(np.ascontiguousarray(np.roll(rgb, k, axis=1)))
            p.render()
            times.append(1e3 * (time.perf_counter() - t0))
        return statistics.median(times)
    finally:
        p.close()


if __name__ == "__main__":
    sys.exit(main())
