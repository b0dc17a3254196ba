"""Calibration report of the synthetic materials: docs/REALISM.md and its spectra plot.

Three steps, each storing what it measured under ``--data`` (default docs/realism/,
one JSON per step, merged material by material so a step can be run in parts):

``view0``
    Per material, the ``(x, y, c, l)`` sub-tensor of view 0 at ``--size`` (256 as
    UBO2003): best rank-1..64 relative errors of the light and x modes and the
    TT-SVD float16 ratio at 24/27/30 dB (:mod:`ttcore.btf.synthetic.calibration`).
    A single view renders in about half a minute per material.
``nsvd``
    Per material, the whole material at full size (256 x 256 x 3 x 81 x 81, generated
    once and cached) compressed by N-SVD (Tucker, HOSVD + 3 HOOI) at its UBO2003
    analogue's Table-1 ranks; the PSNR beside the paper's. Heavy (minutes to tens of
    minutes per material): run it under ``flock /work/heavy.lock``.
``report``
    Writes docs/REALISM.md and docs/realism.png from the stored measurements
    (nothing typed in by hand except the explanations and the published reference
    numbers, which are quoted from docs/BTF facts).

Usage::

    PYTHONPATH=. python benchmarks/realism.py view0
    flock /work/heavy.lock env PYTHONPATH=. python benchmarks/realism.py nsvd --materials corduroy
    PYTHONPATH=. python benchmarks/realism.py report
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ttcore import codec
from ttcore.btf import materials, synthetic

synth = importlib.import_module("ttcore.btf.synthetic")
cal = importlib.import_module("ttcore.btf.synthetic.calibration")

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "realism"
PSNRS = (24.0, 27.0, 30.0)

#: One view (theta 0, all 81 lights, 256 x 256 JPEG) of a real UBO2003 material (wallpaper-like),
#: as measured and recorded in the project's BTF facts (shared/BTF.md, "Realistic synthetic BTFs").
REAL_VIEW0 = {
    "light": {1: 0.127, 2: 0.111, 4: 0.091, 8: 0.065, 16: 0.049},
    "x": {8: 0.106, 16: 0.083, 32: 0.064, 64: 0.047, 96: 0.037, 128: 0.029},
    "tt": {24.0: (643.0, (12, 3, 1)), 27.0: (125.0, (31, 7, 3)), 30.0: (32.0, (65, 14, 6))},
}

#: The issue's must-show thresholds at view 0.
MIN_TT27 = 15.0
MAX_LIGHT1 = 0.25
MAX_X64 = 0.12
MIN_LIGHT16 = 0.02
WALLPAPER = "embossed_wallpaper"
NSVD_TOLERANCE_DB = 1.5


def _tuning(name: str) -> dict[str, float]:
    mats = importlib.import_module("ttcore.btf.synthetic._materials").MATERIALS
    return dataclasses.asdict(mats[name].tuning)


def _current(name: str, entry: dict[str, Any]) -> bool:
    """Whether a stored measurement was made with today's generator for ``name``."""
    # a camera field added since (absent from the entry) counts at its default, which
    # renders as before the field existed
    default = dataclasses.asdict(synth.Camera())
    stored = {**default, **entry.get("camera", {})}
    return (entry.get("generator_version") == synth.GENERATOR_VERSION
            and entry.get("tuning") == _tuning(name)
            and stored == dataclasses.asdict(synth.CAMERA))


def _load(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text()) if path.exists() else {}


def _merge(path: Path, name: str, entry: dict[str, Any]) -> None:
    """Store ``entry`` under ``name`` in the JSON file ``path`` (safe for parallel runs)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        data = _load(path)
        data[name] = entry
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, path)


def _context(name: str) -> dict[str, Any]:
    """What the measurement depends on (generator version, tuning, camera) and where it ran."""
    return {"generator_version": synth.GENERATOR_VERSION, "tuning": _tuning(name),
            "camera": dataclasses.asdict(synth.CAMERA), "load": list(os.getloadavg()),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
            "numpy": np.__version__, "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}


def view0(names: list[str], size: int, data: Path) -> None:
    for name in names:
        t0 = time.perf_counter()
        sub = np.asarray(synthetic(name, size, views=[0]).data)[:, :, :, 0, :]
        t_gen = time.perf_counter() - t0
        st = cal.view_statistics(sub, PSNRS)
        entry = {"size": size, "t_generate_s": t_gen, "mean": float(sub.mean()),
                 "light_errors": st.light_errors.tolist(), "x_errors": st.x_errors.tolist(),
                 "tt": {f"{p:g}": {"ratio": r, "ranks": list(k)} for p, (r, k) in st.tt.items()},
                 **_context(name)}
        _merge(data / "view0.json", name, entry)
        print(f"{name:20s} light r1 {st.light_errors[0]:.3f} r16 {st.light_errors[15]:.3f} "
              f"x r64 {st.x_errors[63]:.3f} TT " + ", ".join(
                  f"{p:g} dB {r:.1f}:1 {k}" for p, (r, k) in st.tt.items())
              + f" ({t_gen:.0f} s to render)", flush=True)


#: The calibration's steps undone one at a time, at view 0 (``ablation`` step): what each
#: cause the issue names contributes. Each is (label, camera changes, calibrated tuning?).
ABLATIONS = (
    ("as calibrated", {}, True),
    ("no JPEG", {"jpeg_quality": None}, True),
    ("no footprint blur", {"footprint": 0.0}, True),
    ("material as designed (tuning undone)", {}, False),
    ("uncalibrated (point samples, no blur, no JPEG, as designed)",
     {"footprint": 0.0, "foreshortening": False, "jpeg_quality": None}, False),
)


def ablation(names: list[str], size: int, data: Path) -> None:
    for name in names:
        runs = {}
        for label, cam, tuned in ABLATIONS:
            camera = dataclasses.replace(synth.CAMERA, **cam)
            sub = synth._generate(name, size, 0, np.array([0]), None, camera=camera,
                                  tuning=None if tuned else synth.Tuning())[:, :, :, 0, :]
            st = cal.view_statistics(sub, (27.0,))
            ratio, ranks = st.tt[27.0]
            runs[label] = {"light_r1": float(st.light_errors[0]),
                           "light_r16": float(st.light_errors[15]),
                           "x_r64": float(st.x_errors[63]), "tt27": ratio, "ranks": list(ranks)}
            print(f"{name:20s} {label:60s} light r1 {st.light_errors[0]:.3f} r16 "
                  f"{st.light_errors[15]:.3f} x r64 {st.x_errors[63]:.3f} TT 27 dB "
                  f"{ratio:.1f}:1 {ranks}", flush=True)
        _merge(data / "ablation.json", name, {"size": size, "runs": runs, **_context(name)})


def _paper_ranks(name: str, size: int) -> tuple[int, ...]:
    row = synth.analogue(name)
    return tuple(row.ranks) if size == 256 else tuple(
        max(1, round(r * size / 256)) if k < 2 else r for k, r in enumerate(row.ranks))


def explore(names: list[str], size: int, data: Path, knob: str, values: list[float]) -> None:
    """N-SVD at the paper's ranks with one of a material's whole-tensor knobs (``drape`` or
    ``registration``, see :class:`ttcore.btf.synthetic.Tuning`) set to each value, the rest
    of its calibrated tuning kept: how the calibration chose them."""
    from ttcore.btf import BTF, bonn81

    mats = importlib.import_module("ttcore.btf.synthetic._materials").MATERIALS
    for name in names:
        t0 = time.perf_counter()
        if knob == "registration":  # a camera-stage knob: one render, exposed per value
            arrays = synth._generate_registrations(name, size, 0, values)
        else:
            arrays = [synth._generate(name, size, 0, tuning=dataclasses.replace(
                mats[name].tuning, **{knob: value})) for value in values]
        t_gen = time.perf_counter() - t0
        for value, array in zip(values, arrays, strict=True):
            btf = BTF(data=array, views=bonn81(), lights=bonn81(), encoding="srgb8", name=name)
            ranks = _paper_ranks(name, size)
            t0 = time.perf_counter()
            m = codec.compress(btf, "tucker", ranks=ranks).metrics
            _merge(data / "explore.json", f"{name}@{size}@{knob}{value:g}",
                   {"size": size, "knob": knob, "value": value, "ranks": list(ranks),
                    "psnr": m["psnr"], "paper": synth.analogue(name).psnr,
                    "t_generate_s": t_gen, "values_rendered_together": len(values),
                    "t_nsvd_s": time.perf_counter() - t0, **_context(name)})
            print(f"{name:20s} size {size} {knob} {value:g}: N-SVD {ranks} {m['psnr']:.2f} dB "
                  f"(paper {synth.analogue(name).psnr:.2f})", flush=True)


def nsvd(names: list[str], size: int, data: Path) -> None:
    for name in names:
        row = synth.analogue(name)
        t0 = time.perf_counter()
        btf = synthetic(name, size)
        t_gen = time.perf_counter() - t0
        ranks = _paper_ranks(name, size)
        t0 = time.perf_counter()
        res = codec.compress(btf, "tucker", ranks=ranks)
        t_dec = time.perf_counter() - t0
        m = res.metrics
        entry = {"size": size, "ranks": list(ranks), "psnr": m["psnr"],
                 "relative_error": m["relative_error"], "ratio": m["compression_ratio"],
                 "paper": row.psnr, "analogue": row.name, "t_generate_s": t_gen,
                 "t_nsvd_s": t_dec, **_context(name)}
        _merge(data / "nsvd.json", name if size == 256 else f"{name}@{size}", entry)
        print(f"{name:20s} {row.name:10s} N-SVD {ranks}: {m['psnr']:.2f} dB (paper "
              f"{row.psnr:.2f}), {m['compression_ratio']:.1f}:1, generated in {t_gen:.0f} s, "
              f"compressed in {t_dec:.0f} s, load {os.getloadavg()[0]:.1f}", flush=True)
        del btf, res


def _plot(v0: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, mode, title in ((axes[0], "light", "light mode"), (axes[1], "x", "x mode")):
        for name, e in v0.items():
            err = e[f"{mode}_errors"]
            ax.plot(range(1, len(err) + 1), err, label=f"{name} ({synth.analogue(name).name})")
        ref = REAL_VIEW0[mode]
        ax.plot(list(ref), list(ref.values()), "ko--", label="real UBO2003 (wallpaper-like)")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("rank k")
        ax.set_title(f"view 0, {title}: best rank-k relative error")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].axhline(MAX_LIGHT1, color="grey", lw=0.8)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110, metadata={"Software": None})
    plt.close(fig)


def _ok(flag: bool) -> str:
    return "yes" if flag else "**no**"


def _tt_cell(tt: dict[str, Any], p: float) -> str:
    t = tt[f"{p:g}"]
    return f"{t['ratio']:.1f}:1 ({', '.join(map(str, t['ranks']))})"


def report(data: Path, out_md: Path, out_png: Path) -> None:
    # measurements of an older generator, tuning or camera are left out (shown as not run)
    v0 = {n: e for n, e in _load(data / "view0.json").items() if _current(n, e)}
    ns: dict[str, list[dict[str, Any]]] = {}   # per material, full size first
    for k, e in sorted(_load(data / "nsvd.json").items(), key=lambda kv: -kv[1]["size"]):
        if _current(k.split("@")[0], e):
            ns.setdefault(k.split("@")[0], []).append(e)
    names = [n for n in materials() if n in v0]
    lines = ["# Realism: how the synthetic materials compress against real measured BTFs", "",
             "Generated by `benchmarks/realism.py` (`view0`, `nsvd`, `report`); the numbers below "
             "are its stored measurements (docs/realism/*.json), nothing is typed in by hand "
             "except the published references.", "",
             f"Generator version {synth.GENERATOR_VERSION}; camera "
             f"`{dataclasses.asdict(synth.CAMERA)}`.", ""]
    lines += ["## The stand-ins and their UBO2003 analogues", "",
              "| stand-in | UBO2003 analogue | paper N-SVD ranks | paper PSNR (dB) | tuning |",
              "|---|---|---|---|---|"]
    mats = importlib.import_module("ttcore.btf.synthetic._materials").MATERIALS
    for n in materials():
        a = synth.analogue(n)
        tun = {k: v for k, v in dataclasses.asdict(mats[n].tuning).items()
               if v != getattr(synth.Tuning(), k)}
        lines.append(f"| {n} | {a.name} | {', '.join(map(str, a.ranks))} | {a.psnr:.2f} | "
                     f"{tun or 'as designed'} |")
    lines += ["", "## View 0: the (x, y, c, l) sub-tensor", "",
              "One view (theta 0), all 81 lights, 256 x 256 texels, 8-bit: the light and x modes' "
              "best rank-k relative errors and the TT-SVD (float16) compression ratio against the "
              "uint8 bytes at 24/27/30 dB (TT ranks in brackets). The first row is the real "
              "UBO2003 measurement recorded in the project's BTF facts.", "",
              "| material | light r1 | r2 | r4 | r8 | r16 | x r8 | r16 | r32 | r64 | TT 24 dB | "
              "TT 27 dB | TT 30 dB |", "|---" * 13 + "|"]
    rl, rx, rt = REAL_VIEW0["light"], REAL_VIEW0["x"], REAL_VIEW0["tt"]
    lines.append("| real UBO2003 (wallpaper-like) | " + " | ".join(
        f"{rl[k]:.3f}" for k in (1, 2, 4, 8, 16)) + " | " + " | ".join(
        f"{rx[k]:.3f}" for k in (8, 16, 32, 64)) + " | " + " | ".join(
        f"{r:.0f}:1 ({', '.join(map(str, k))})" for r, k in rt.values()) + " |")
    for n in names:
        e = v0[n]
        le, xe = e["light_errors"], e["x_errors"]
        lines.append(f"| {n} | " + " | ".join(f"{le[k - 1]:.3f}" for k in (1, 2, 4, 8, 16))
                     + " | " + " | ".join(f"{xe[k - 1]:.3f}" for k in (8, 16, 32, 64)) + " | "
                     + " | ".join(_tt_cell(e["tt"], p) for p in PSNRS) + " |")
    lines += ["", "![spectra at view 0](realism.png)", "",
              "### The issue's must-show checks at view 0", "",
              f"| material | TT 27 dB >= {MIN_TT27:g}:1 | light r1 <= {MAX_LIGHT1} | "
              f"x r64 <= {MAX_X64} | light r16 >= {MIN_LIGHT16} (still hard) | "
              "wallpaper within 2x of 125:1 |", "|---|---|---|---|---|---|"]
    for n in names:
        e = v0[n]
        r27 = e["tt"]["27"]["ratio"]
        wall = (_ok(125 / 2 <= r27 <= 125 * 2) + f" ({r27:.0f}:1)") if n == WALLPAPER else "-"
        lines.append(f"| {n} | {_ok(r27 >= MIN_TT27)} ({r27:.1f}:1) | "
                     f"{_ok(e['light_errors'][0] <= MAX_LIGHT1)} ({e['light_errors'][0]:.3f}) | "
                     f"{_ok(e['x_errors'][63] <= MAX_X64)} ({e['x_errors'][63]:.3f}) | "
                     f"{_ok(e['light_errors'][15] >= MIN_LIGHT16)} ({e['light_errors'][15]:.3f}) "
                     f"| {wall} |")
    some = next(iter(v0.values()), None)
    if some:
        lines += ["", f"Measured {some['when']} ({some['machine']}, load "
                      f"{', '.join(f'{x:.1f}' for x in some['load'])}; numpy {some['numpy']})."]
    lines += _ablation_lines(data)
    lines += ["", "## Whole material: N-SVD at the analogue's paper ranks", "",
              "Full size (256 x 256 x 3 x 81 x 81), N-SVD = Tucker, HOSVD + 3 HOOI iterations, "
              "float16 coefficients, PSNR against the 8-bit data; the goal is the paper's PSNR "
              f"for the analogue within {NSVD_TOLERANCE_DB} dB.", "",
              "| material | analogue | ranks | PSNR (dB) | paper (dB) | difference | within "
              f"{NSVD_TOLERANCE_DB} dB | ratio | generate / N-SVD (s) | load |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for n, e in ((n, e) for n in materials() for e in ns.get(n, [None])):
        if e is None or e["size"] != 256 and not any(f["size"] == 256 for f in ns.get(n, [])):
            a = synth.analogue(n)
            lines.append(f"| {n} | {a.name} | {', '.join(map(str, a.ranks))} | not run at full "
                         f"size | {a.psnr:.2f} | | **not measured** | | | |")
        if e is None:
            continue
        d = e["psnr"] - e["paper"]
        size = "" if e["size"] == 256 else f" (size {e['size']})"
        within = (_ok(abs(d) <= NSVD_TOLERANCE_DB) if e["size"] == 256
                  else "not measured at full size")
        lines.append(f"| {n}{size} | {e['analogue']} | {', '.join(map(str, e['ranks']))} | "
                     f"{e['psnr']:.2f} | {e['paper']:.2f} | {d:+.2f} | "
                     f"{within} | {e['ratio']:.1f}:1 | "
                     f"{e['t_generate_s']:.0f} / {e['t_nsvd_s']:.0f} | {e['load'][0]:.1f} |")
    if any(e["size"] != 256 for es in ns.values() for e in es):
        lines += ["", "A row marked with a size was measured on the material rendered at that "
                  "size (the same geometry in tile units, seen at a lower resolution) with the "
                  "texel ranks scaled by size / 256 and the direction ranks as the paper's: an "
                  "indicator of the full-size value, not the full-size measurement the goal "
                  "asks for."]
    lines += _explore_lines(data)
    lines += ["", "## Reproduce", "", "```",
              "PYTHONPATH=. python benchmarks/realism.py view0",
              "PYTHONPATH=. python benchmarks/realism.py ablation --materials corduroy,"
              "embossed_wallpaper",
              "nice -n 19 env PYTHONPATH=. python benchmarks/realism.py nsvd --size 64  "
              "# and --size 128: indicators",
              "PYTHONPATH=. python benchmarks/realism.py explore --size 64 --materials "
              "corduroy --knob drape --values 0,0.015",
              "flock /work/heavy.lock env PYTHONPATH=. python benchmarks/realism.py nsvd  "
              "# full size; or --materials NAME",
              "PYTHONPATH=. python benchmarks/realism.py report",
              "PYTHONPATH=. python docs/make_contact_sheet.py", "```", ""]
    out_md.write_text("\n".join(lines))
    if v0:
        _plot({n: v0[n] for n in names}, out_png)


def _explore_lines(data: Path) -> list[str]:
    """Measurements of a knob away from its calibrated value (``explore``) and the one-off
    full-size checks (docs/realism/checks.json), where made with today's generator."""
    rows = []
    for k, e in sorted(_load(data / "explore.json").items()):
        name = k.split("@")[0]
        base = {**e, "tuning": {**e["tuning"], e["knob"]: _tuning(name)[e["knob"]]}}
        if _current(name, base):
            rows.append(f"| {name} | {e['size']} | {e['knob']} {e['value']:g} | "
                        f"{', '.join(map(str, e['ranks']))} | {e['psnr']:.2f} | "
                        f"{e['paper']:.2f} | {e['load'][0]:.1f} |")
    for e in _load(data / "checks.json").get("checks", []):
        rows.append(f"| {e['material']} | {e['size']} | {e['variant']} | "
                    f"{', '.join(map(str, e['ranks']))} | {e['psnr']:.2f} | {e['paper']:.2f} | "
                    f"{e['load']:.1f} |")
    if not rows:
        return []
    return ["", "### The whole-tensor knobs away from their calibrated values", "",
            "View 0 holds far less redundancy than the whole tensor, and the calibrated view 0 "
            "left the whole materials 1.3 to 9 dB too easy for N-SVD at reduced size "
            "(generator version 5). Two things a real measurement has and the generator "
            "lacked, both invisible (registration) or nearly so (drape) at view 0: a sample "
            "that does not lie flat (`drape`, tile units: rectified to the base plane, its "
            "undulation shows as parallax that varies across the sample) and views "
            "registered imperfectly to view 0 (`registration`, texels at 256). N-SVD at the "
            "analogue's paper ranks (texel ranks scaled at reduced size) with one knob "
            "changed; the rows from docs/realism/checks.json are one-off checks measured by "
            "a scratch script on the same renderer before the knobs became tuning fields "
            "(the camera's registration instead; a row says when it is the version-5 "
            "material). Registration costs far more at full size than at 64 texels "
            "(the detail it moves survives the camera's blur at 256), so the 64-texel "
            "indicator is biased for it.", "",
            "The drape is biased the same way: the knobs chosen on 64-texel indicators (rows "
            "'as first calibrated') left every material 1.4 to 4.9 dB below the paper at full "
            "size, against 0.2 to 4 dB above it at 64 texels. They were re-chosen at full size "
            "(2026-12-22): the change a knob makes was measured on a proxy, all 256 x 256 "
            "texels but every third view and light (27 x 27 directions, direction ranks scaled "
            "by 27 / 81, about a ninth of the cost; the 'proxy' rows), then each choice was "
            "checked by the full-size run in the table above. The proxy's absolute PSNR is no "
            "estimate (0.7 to 4 dB below the full size, depending on the material), but its "
            "changes point the right way, and the full size's change was 1.1 to 2.2 times "
            "the proxy's (satin drape 0.007 -> 0: 1.09, corduroy 0.03 -> 0.02: 1.13, pullover "
            "0.023 -> 0: 1.65, leather 0.02 -> 0.012: 2.2), so each knob was set aiming "
            "inside the 1.5 dB band for the whole range of factors. The wool needed its relief "
            "lowered too (0.9, drape 0; the proxy rows show the drape alone was not enough).",
            "",
            "| material | size | variant | ranks | N-SVD PSNR (dB) | paper (dB) | load |",
            "|---|---|---|---|---|---|---|", *rows]


def _ablation_lines(data: Path) -> list[str]:
    """The calibration undone one step at a time (``ablation`` step), where measured."""
    ab = {n: e for n, e in _load(data / "ablation.json").items() if _current(n, e)}
    if not ab:
        return []
    lines = ["", "### What each calibration step does (view 0, one step undone at a time)", "",
             "The generator's camera models what made real images smooth at the texel scale: "
             "the footprint of a camera sample on the surface (lens blur, pixel area and the "
             "rectification's resampling, a Gaussian of 0.55 texels head-on, stretched by "
             "1 / cos(theta_v) along the view azimuth) and baseline JPEG at quality 90 "
             "(UBO2003 stores JPEGs). Sensor noise stays as it was (0.45 + 0.1 sqrt(level) "
             "levels). The materials' tunings lower the per-texel random variation (`grain`), "
             "the relief or the specular share where one material's light spectrum was too "
             "flat, and add sub-surface scattering (`translucency`, `scatter`) for the fabrics, "
             "which softens shadow edges as real fibres do. The whole-tensor knobs (`drape`, "
             "`registration`) come after view 0 was calibrated; the drape also moves view 0 "
             "a little (broad shading and shadows), the registration not at all.", "",
             "| material | variant | light r1 | light r16 | x r64 | TT 27 dB (ranks) |",
             "|---|---|---|---|---|---|"]
    for n, e in ab.items():
        for label, r in e["runs"].items():
            lines.append(f"| {n} | {label} | {r['light_r1']:.3f} | {r['light_r16']:.3f} | "
                         f"{r['x_r64']:.3f} | {r['tt27']:.1f}:1 "
                         f"({', '.join(map(str, r['ranks']))}) |")
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=("view0", "ablation", "nsvd", "explore", "report"))
    ap.add_argument("--knob", choices=("drape", "registration"), default="registration",
                    help="explore: the tuning field to vary")
    ap.add_argument("--values", default="0,2,4", help="explore: its values, comma-separated")
    ap.add_argument("--materials", default=None, help="comma-separated (default: all six)")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "REALISM.md")
    ap.add_argument("--plot", type=Path, default=ROOT / "docs" / "realism.png")
    args = ap.parse_args(argv)
    names = args.materials.split(",") if args.materials else materials()
    if args.step == "view0":
        view0(names, args.size, args.data)
    elif args.step == "ablation":
        ablation(names if args.materials else ["corduroy"], args.size, args.data)
    elif args.step == "nsvd":
        nsvd(names, args.size, args.data)
    elif args.step == "explore":
        explore(names, args.size, args.data, args.knob, [float(v) for v in args.values.split(",")])
    else:
        report(args.data, args.out, args.plot)


if __name__ == "__main__":
    sys.exit(main())
