"""Write docs/RESULTS.md and the sweep charts from a ``ttbtf bench table1 --out DIR`` run.

Usage::

    PYTHONPATH=. python -m ttbtf_app bench table1 --size 32 --out docs/results
    PYTHONPATH=. python docs/make_results.py [--results docs/results] [--out docs/RESULTS.md]

A run split into several commands (one per group of materials, e.g. in parallel)
is merged first: ``--merge DIR1 DIR2 ...`` reads each ``DIRk/table1.json`` and
writes the combined ``table1.json``, ``table1.md`` and ``table1.csv`` (materials in
the order given) into ``--results``.

The table, the comparisons with the seed paper's claims and the charts come from
``DIR/table1.json`` (the command's output); nothing is typed in by hand except the
explanations around them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

from ttbtf_app.charts import write_sweep_charts  # noqa: E402
from ttcore.bench import table1 as t1  # noqa: E402
from ttcore.btf.synthetic import analogue  # noqa: E402

#: The seed paper's Table 1 (UBO2003, 256 x 256 x 3 x 81 x 81), per material and row:
#: (space in MB, T_R in ms, PSNR in dB) of N-SVD, TT(1), TT(2), as printed.
PAPER_ROWS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "CORDUROY": ((47.6, 6.8820, 27.6246), (15.4, 0.1195, 27.7397), (49.0, 0.2519, 29.7186)),
    "IMPALLA": ((14.0, 2.0003, 23.4342), (1.0, 0.0580, 23.6490), (14.6, 0.1282, 28.9794)),
    "PROPOSTE": ((44.6, 4.9417, 26.3326), (5.1, 0.1097, 26.5019), (43.4, 0.2092, 30.9604)),
    "PULLI": ((86.5, 9.2653, 27.2433), (15.0, 0.1662, 27.4470), (85.9, 1.1698, 31.8687)),
    "WALLPAPER": ((16.7, 2.4571, 28.0912), (1.1, 0.0542, 28.2279), (17.2, 0.1092, 32.2044)),
    "WOOL": ((21.8, 2.7699, 27.6590), (14.9, 0.1218, 27.7264), (21.7, 0.1362, 28.3385)),
}
#: Derived per material: T_R speed-up of TT(1) and TT(2) over N-SVD, TT(1) size / N-SVD
#: size, TT(2) PSNR gain.
PAPER = {name: (n[1] / a[1], n[1] / b[1], a[0] / n[0], b[2] - n[2])
         for name, (n, a, b) in PAPER_ROWS.items()}


def _analogue(material: str) -> str | None:
    """The UBO2003 material a built-in stand-in is calibrated against (None: not built in)."""
    try:
        return analogue(material).name
    except ValueError:
        return None


def beside_paper(results: list[dict[str, Any]]) -> list[str]:
    """Each stand-in's rows beside its UBO2003 analogue's rows of the paper, as Markdown.

    Empty when no material of the run has an analogue (a run on a user's BTF).
    """
    lines = []
    for res in results:
        name = _analogue(res["material"])
        if name is None or name not in PAPER_ROWS:
            continue
        n, a, b = (res["rows"][k] for k in range(3))
        pn, pa, pb = PAPER_ROWS[name]
        v1, v2 = res["vs_tucker"][0], res["vs_tucker"][1]
        lines.append(
            f"| {res['material']} | {name} | {n['space_mb']:.1f} / {pn[0]:.1f} | "
            f"{n['psnr']:.2f} / {pn[2]:.2f} | {a['space_mb']:.2f} / {pa[0]:.1f} | "
            f"{v1['size_ratio']:.3f} / {pa[0] / pn[0]:.3f} | {b['psnr']:.2f} / {pb[2]:.2f} | "
            f"{v2['psnr_gain_db']:+.2f} / {pb[2] - pn[2]:+.2f} | "
            f"{v1['t_random_speedup']:.0f}x / {pn[1] / pa[1]:.0f}x | "
            f"{v2['t_random_speedup']:.1f}x / {pn[1] / pb[1]:.1f}x |")
    if not lines:
        return []
    return [
        "### Beside the paper, material by material",
        "",
        "Each stand-in against the row of the UBO2003 material it is calibrated against "
        "(docs/REALISM.md), as **ours / the paper's**. The paper's sizes, PSNRs and T_R are "
        "its Table 1 as printed (MATLAB on the authors' machine, so compare T_R as ratios only).",
        "",
        "| Stand-in | Analogue | N-SVD MB | N-SVD PSNR | TT(1) MB | TT(1) / N-SVD size | "
        "TT(2) PSNR | TT(2) gain (dB) | TT(1) T_R speed-up | TT(2) T_R speed-up |",
        "|" + "---|" * 10,
        *lines,
        "",
    ]


def _nsvd_rule(results: list[dict[str, Any]]) -> str:
    """The Method section's N-SVD bullet: how the run chose the N-SVD ranks."""
    ch = [r["choice"] for r in results]
    paper = all(c.get("rule") == "given" and _analogue(r["material"]) in PAPER_ROWS
                and list(c.get("ranks", [])) == list(analogue(r["material"]).ranks)
                for r, c in zip(results, ch, strict=True))
    head = ("- **N-SVD**: Tucker, HOSVD initialisation + 3 HOOI iterations, ranks of the "
            "paper's shape (R, R, 3, r, r)")
    if paper:
        return (head + ": for each stand-in, the paper's own N-SVD ranks for its UBO2003 "
                "analogue (`--tucker-ranks paper`; the table below names the analogue), so "
                "the N-SVD row is the paper's rule and its PSNR sits beside the paper's.")
    if all(c.get("rule") == "given" for c in ch):
        return head + ": the ranks given on the command line (`--tucker-ranks`)."
    rule_psnr = [r["material"] for r, c in zip(results, ch, strict=True) if c["rule"] == "psnr"]
    return (head + " with R / X = r / 81. Rule for R: the paper-shaped "
            f"ranks for {ch[0].get('psnr_target')} dB when that Tucker compresses at least "
            f"{ch[0].get('min_ratio')}:1 against the 8-bit data, else the largest paper-shaped "
            f"ranks within {ch[0].get('fallback_ratio')}:1 (about the paper's rows, which "
            "compress 15:1 to 92:1). The paper's own rows are all about 23-28 dB at those "
            f"ratios. Here the 30 dB rule applied to: {', '.join(rule_psnr) or 'none'}; the "
            "ratio rule to the others (the second table says what ratio 30 dB would have "
            "needed).")


def _range(vals: list[float], spec: str) -> str:
    return f"{format(min(vals), spec)} to {format(max(vals), spec)}"


def claims(results: list[dict[str, Any]], retimed: bool = False) -> list[str]:
    """The paper's three claims checked row by row, as Markdown bullet lines.

    ``retimed``: the section "The N-SVD measured twice" follows (a T_R cross-check).
    """
    n = len(results)
    v1 = [r["vs_tucker"][0] for r in results]
    v2 = [r["vs_tucker"][1] for r in results]
    rows = [r["rows"] for r in results]
    smaller = sum(v["size_ratio"] < 1 for v in v1)
    better = sum(v["psnr_gain_db"] > 0 for v in v2)
    faster1 = sum(v["t_random_speedup"] > 1 for v in v1)
    faster2 = sum(v["t_random_speedup"] > 1 for v in v2)
    real1 = [v["t_random_speedup"] / v["ops_ratio"] for v in v1]
    real2 = [v["t_random_speedup"] / v["ops_ratio"] for v in v2]
    td = [rw[1]["t_decompose_s"] / rw[0]["t_decompose_s"] for rw in rows]
    p1 = [p[0] for p in PAPER.values()]
    p2 = [p[1] for p in PAPER.values()]
    ps = [p[2] for p in PAPER.values()]
    pg = [p[3] for p in PAPER.values()]
    return [
        f"- **TT(1) is smaller at equal PSNR**: {smaller} of {n} materials; TT(1) / N-SVD size "
        f"{_range([v['size_ratio'] for v in v1], '.3f')} (paper: {_range(ps, '.2f')}).",
        f"- **TT(2) has a better PSNR at equal size**: {better} of {n}; gain "
        f"{_range([v['psnr_gain_db'] for v in v2], '+.2f')} dB (paper: "
        f"{_range(pg, '+.2f')} dB).",
        f"- **TT's random access is faster**: TT(1) in {faster1} of {n}, "
        f"{_range([v['t_random_speedup'] for v in v1], '.1f')}x (paper "
        f"{_range(p1, '.0f')}x); TT(2) in {faster2} of {n}, "
        f"{_range([v['t_random_speedup'] for v in v2], '.1f')}x (paper "
        f"{_range(p2, '.0f')}x)."
        + (" Each row was timed on its own, minutes apart, so a ratio moves with the load "
           "between them; the same-run ratios under \"The N-SVD measured twice\" below are "
           "the ones to quote." if retimed else ""),
        f"- **...consistent with the operation counts?** TT(1) needs "
        f"{_range([v['ops_ratio'] for v in v1], '.0f')}x fewer operations, TT(2) "
        f"{_range([v['ops_ratio'] for v in v2], '.1f')}x fewer; the measured speed-up "
        f"realises {_range(real1, '.3f')} (TT(1)) and {_range(real2, '.3f')} (TT(2)) of "
        "that factor.",
        f"- **T_D**: TT(1) (one TT-SVD plus rounding) takes {_range(td, '.1f')}x the N-SVD "
        "time (the paper: TT 1.2-6x slower than N-SVD too).",
    ]


def remeasured(obj: dict[str, Any], sw: dict[str, Any]) -> list[str]:
    """The table's N-SVD beside the sweep's Tucker point at the same ranks (another run).

    Empty unless the sweeps come from a separate run at the table's size: then the same
    decomposition was timed twice, which shows how much of T_D and T_R is the machine
    and the code version rather than the method.
    """
    if sw is obj or list(sw["shape"]) != list(obj["shape"]):
        return []
    lines, speed, bounds = [], [], []
    for res in obj["results"]:
        nsvd = res["rows"][0]
        pts = sw["sweeps"].get(res["material"], [])
        same = [p for p in pts
                if p["method"] == "tucker" and list(p["ranks"]) == list(nsvd["ranks"])]
        if not same:
            continue
        p = same[0]
        lines.append(f"| {res['material']} | {', '.join(map(str, nsvd['ranks']))} | "
                     f"{nsvd['t_decompose_s']:.1f} | {p['t_decompose_s']:.1f} | "
                     f"{nsvd['t_random_ms']:.4f} | {p['t_random_ms']:.4f} | "
                     f"{nsvd['psnr']:.2f} | {p['psnr']:.2f} |")
        tt = [q for q in pts if q["method"] == "tt"]
        # the sweep's own stand-ins for TT(1) and TT(2), timed in the same run as that N-SVD
        one = min((q for q in tt if q["psnr"] >= p["psnr"]), key=lambda q: q["nbytes"],
                  default=None)
        two = max((q for q in tt if q["nbytes"] <= p["nbytes"]), key=lambda q: q["psnr"],
                  default=None)
        cells = []
        for q in (one, two):
            cells.append("- | - | - | -" if q is None else
                         f"{q['algorithm'].split('=')[-1]}: {q['space_mb']:.1f} MB, "
                         f"{q['psnr']:.2f} dB | {q['t_random_ms']:.4f} | "
                         f"{p['t_random_ms'] / q['t_random_ms']:.1f}x | "
                         f"{p['ops_per_texel'] / q['ops_per_texel']:.0f}x")
        speed.append(f"| {res['material']} | {p['t_random_ms']:.4f} | " + " | ".join(cells)
                     + " |")
        t1_, t2_ = res["rows"][1], res["rows"][2]
        bounds.append(f"| {res['material']} | {t1_['t_random_ms']:.5f} | "
                      f"{p['t_random_ms'] / t1_['t_random_ms']:.1f}x | "
                      f"{t2_['t_random_ms']:.5f} | {p['t_random_ms'] / t2_['t_random_ms']:.1f}x |")
    if not lines:
        return []
    return [
        "### The N-SVD measured twice",
        "",
        "The sweep run's Tucker point at the table's N-SVD ranks is the same decomposition, "
        "made again by the current code on a quieter machine:",
        "",
        "| Material | Ranks | T_D table (s) | T_D sweep (s) | T_R table (ms) | T_R sweep (ms) | "
        "PSNR table | PSNR sweep |",
        "|" + "---|" * 8,
        *lines,
        "",
        "T_R speed-ups within the sweep run alone (every T_R of a line timed in one process, "
        "minutes apart, at load 2-5): the N-SVD point above against the smallest TT point of "
        "the sweep with at least its PSNR (a stand-in for TT(1), larger than TT(1) because "
        "the sweep's tolerances are coarse) and the best-PSNR TT point no larger than it (for "
        "TT(2)):",
        "",
        "| Material | N-SVD T_R (ms) | TT >= its PSNR (eps: size, PSNR) | T_R (ms) | speed-up | "
        "ops ratio | TT <= its size (eps: size, PSNR) | T_R (ms) | speed-up | ops ratio |",
        "|" + "---|" * 10,
        *speed,
        "",
        "And for the table's own TT(1) and TT(2): their T_R (timed under the table run's "
        "load, so no faster than on a quiet machine) against the sweep run's N-SVD T_R above "
        "(timed at load 2-5 with one BLAS thread, the same 0.33-0.42 ms for all six). A TT "
        "measured too slow only lowers the ratio, so these are close to lower bounds on the "
        "speed-ups of the table's own rows:",
        "",
        "| Material | TT(1) T_R table (ms) | N-SVD sweep / TT(1) | TT(2) T_R table (ms) | "
        "N-SVD sweep / TT(2) |",
        "|" + "---|" * 5,
        *bounds,
        "",
    ]


def _shape(shape: list[int]) -> str:
    return " x ".join(map(str, shape))


def _ratios(obj: dict[str, Any]) -> str:
    """The Tucker sweep's compression ratios, from the points' algorithm labels."""
    ks = sorted({float(p["algorithm"].split("1:")[1]) for pts in obj["sweeps"].values()
                 for p in pts if p["method"] == "tucker" and "1:" in p["algorithm"]},
                reverse=True)
    return ", ".join(f"{k:g}:1" for k in ks) or "no ratios"


def _sweeps_text(obj: dict[str, Any], sw: dict[str, Any]) -> list[str]:
    """The Sweeps section's text above the charts: where the sweeps come from, how made."""
    return [
        ("" if sw is obj else
         f"> **The sweeps come from a second command at the same size**, `{sw['command']}`, "
         "which took the table rows above from the first run's `table1.json` instead of "
         f"measuring them again (its output: `{sw.get('where', 'its directory')}/`). It ran "
         f"at load average {sw['machine'].get('load_average')} at the end.\n"
         if list(sw["shape"]) == list(obj["shape"]) else
         f"> **The sweeps are at {_shape(sw['shape'])}**, not the table's size: each "
         "Tucker point is a full HOSVD + 3 HOOI, which at full size on this shared machine "
         "would have taken hours more per material. Produced by "
         f"`{sw['command']}` (its table, notes and raw sweep numbers: "
         f"`{sw.get('where', 'its directory')}/`); the outlined markers are that run's own "
         "Table-1 rows.\n"),
        "One TT-SVD at a tight tolerance per material, rounded to each tolerance of the "
        "sweep by a chain of roundings, tightest first, each from the previous one (so a "
        "point's T_D is that TT-SVD plus the roundings up to it: it grows slightly as the "
        "tolerance loosens, unlike a fresh TT-SVD per point, which would get faster); Tucker "
        f"ranks of the paper's shape for {_ratios(sw)}, each a full HOSVD + 3 HOOI; PCA "
        "points are prefixes of one SVD (T_D: that SVD's time). Large "
        "outlined markers (not joined to the lines) mark the three Table-1 rows. Raw numbers: "
        f"`{sw.get('where', 'results')}/sweep_<material>.csv`; the whole run: "
        "`results/table1.json`, `results/table1.csv`.",
        "",
    ]


def render(obj: dict[str, Any], charts: list[str], sweeps: dict[str, Any] | None = None
           ) -> str:
    """RESULTS.md from the command's JSON output and the chart file names.

    ``sweeps`` is the run the sweeps come from when it is not ``obj`` (a smaller size).
    """
    sw = obj if sweeps is None else sweeps
    results = obj["results"]
    shape = obj["shape"]
    m = obj["machine"]
    x = shape[0]
    full = x >= 256
    retimed = remeasured(obj, sw)
    speed = [f"{r['material']} {r['vs_tucker'][0]['t_random_speedup']:.1f}x (TT(1)) / "
             f"{r['vs_tucker'][1]['t_random_speedup']:.1f}x (TT(2))" for r in results]
    lines = [
        "# Results: the seed paper's Table 1 on the calibrated synthetic materials",
        "",
        ("" if full else
         f"> **Reduced size.** These numbers are for {shape[0]} x {shape[1]} texels and "
         f"{shape[3]} x {shape[4]} directions, not the paper's 256 x 256 x 81 x 81: "
         f"{math.prod(shape) / (256 ** 2 * 3 * 81 * 81) * 100:.2g} % of a full UBO2003 "
         "BTF. The full-size run (`ttbtf bench table1`, no `--size`) is still to be done; "
         "absolute sizes, times and ranks do not carry over, ratios only roughly.\n"),
        (f"> **Unfinished.** This run covers {', '.join(r['material'] for r in results)} "
         "so far" + (f"; {', '.join(obj['missing'])} still to be run (see the notes at the "
                     "end)" if obj.get("missing") else "; the commands below were stopped "
                     "before the other materials") + ".\n"
         if obj.get("unfinished") else ""),
        "Produced by:",
        "",
        "```",
        *obj["command"].split("; "),
        " ".join(["PYTHONPATH=. python docs/make_results.py", *sys.argv[1:]]),
        "```",
        "",
        f"Machine: {m['cpu']}, {m['cpus']} cores shared with other jobs (load average "
        f"{m.get('load_average')} at the end), {m['platform']}; Python {m['python']}, "
        f"numpy {m['numpy']} ({m.get('blas', '?')}, threads "
        f"{m.get('blas_threads') or 'default'}), scipy {m['scipy']}, ttbtf {m['ttbtf']}. "
        + (f"The run took {obj['seconds'] / 60:.1f} min." if obj.get("parts", 1) == 1 else
         f"The run was split into {obj['parts']} commands (one line each above); they "
         f"took {obj['seconds_total'] / 60:.1f} min in all, the longest "
         f"{obj['seconds'] / 60:.1f} min."),
        "",
        "## Method",
        "",
        _nsvd_rule(results),
        "- **TT(1)**: the smallest TT whose PSNR is at least the N-SVD's; **TT(2)**: the "
        "best-PSNR TT no larger than the N-SVD (`ttcore.codec.match_tucker`: one TT-SVD at a "
        "tolerance tight enough to exceed the N-SVD size, then bisection on the rounding "
        "tolerance). Mode order x, y, c, v, l (the paper's).",
        "- **Space**: MB = 2^20 bytes of 16-bit (float16) coefficients, as the paper. "
        "**PSNR** against the 8-bit input (peak 255), measured exactly over the whole tensor "
        "after the float16 cast.",
        "- **T_D**: wall time of the decomposition (for TT(1)/TT(2): the TT-SVD plus the "
        "rounding, not the search). **T_R**: ms per texel with its 3 colours, 1000 random "
        "texels decoded in one batch from float32 copies of the coefficients, the BLAS held "
        "to one thread for both methods (`ttcore.codec.time_random_access`; a renderer "
        "decodes on one worker thread), best of 5 batches after an untimed first call (on a "
        "shared machine other jobs only ever slow a run down). **T_R single** (in the CSV): "
        "the same texels one call each, which adds Python's per-call overhead of some "
        "microseconds. **Operations**: sums plus products per texel, counted as the paper. "
        "**ns / op** = T_R / operations and **GFLOP/s** = operations / T_R: how close "
        "decoding runs to the machine's arithmetic rate (float32 GEMM reaches 150-290 "
        "GFLOP/s on both cores of this machine, about half that on one).",
        "",
        "## Table 1",
        "",
        obj["markdown"],
        "",
        "Per-material T_R speed-up of TT over N-SVD: " + "; ".join(speed) + ".",
        "",
        "## Against the paper's claims",
        "",
        *claims(results, retimed=bool(retimed)),
        "",
        *beside_paper(results),
        *retimed,
        "## Sweeps",
        "",
        *(_sweeps_text(obj, sw) if any(sw["sweeps"].values()) else [
            "No sweeps in this run (`--no-sweep`): the table's rows only. Run "
            "`ttbtf bench table1 --rows-from results/table1.json` for the sweeps and charts "
            "(the rows are reused, not measured again).",
            ""]),
    ]
    for name, path in charts:
        lines += [f"### {name}", "", f"![{name}: PSNR against size, T_R and T_D]({path}) "
                  f"([SVG]({Path(path).with_suffix('.svg').as_posix()}))", ""]
    return "\n".join(lines)


def _run(d: Path) -> dict[str, Any]:
    """A run's ``table1.json``, or what an unfinished run has kept (``table1.partial.json``).

    A partial run lacks the summary fields; they are filled in here (the machine as it is
    now, the time its materials took) and ``unfinished`` is set.
    """
    done = d / "table1.json"
    if done.is_file():
        return json.loads(done.read_text(encoding="utf-8"))
    part = json.loads((d / "table1.partial.json").read_text(encoding="utf-8"))
    results = part["results"]
    return {"suite": "table1", "command": part["command"] + " (unfinished)",
            "materials": [r["material"] for r in results],
            "shape": results[0]["shape"] if results else None, "results": results,
            "sweeps": part.get("sweeps", {}), "machine": t1.machine(),
            "seconds": sum(r["seconds"] for r in results), "unfinished": True}


def merge(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One ``table1.json`` object from the outputs of several runs over disjoint materials."""
    if not parts:
        raise ValueError("nothing to merge")
    parts = [p for p in parts if p["results"]]
    shapes = {tuple(p["shape"]) for p in parts}
    if len(shapes) != 1:
        raise ValueError(f"runs of different shapes cannot be merged: {sorted(shapes)}")
    names = [n for p in parts for n in p["materials"]]
    if len(set(names)) != len(names):
        raise ValueError(f"a material appears in more than one run: {names}")
    results = [r for p in parts for r in p["results"]]
    missing = _missing(parts, names)
    loads = [p["machine"].get("load_average") for p in parts]
    machine = dict(parts[-1]["machine"], load_average=max(
        (tuple(a) for a in loads if a), default=None))
    return {"suite": "table1", "command": "; ".join(p["command"] for p in parts),
            "materials": names, "shape": list(shapes.pop()), "results": results,
            "sweeps": {k: v for p in parts for k, v in p["sweeps"].items()},
            "machine": machine, "seconds": max(p["seconds"] for p in parts),
            "seconds_total": sum(p["seconds"] for p in parts), "parts": len(parts),
            "unfinished": bool(missing),
            "missing": [m for m in missing if m != "?"],
            "markdown": t1.to_markdown(results)}


def _missing(parts: list[dict[str, Any]], names: list[str]) -> list[str]:
    """Materials an unfinished part was asked for (its ``--materials``) that no part has.

    A command stopped part-way whose remaining materials were run by later commands leaves
    nothing missing; one whose material list cannot be read counts as missing something.
    """
    missing: list[str] = []
    for p in parts:
        if not p.get("unfinished"):
            continue
        words = p["command"].split()
        if "--materials" not in words[:-1]:
            return ["?"]
        asked = words[words.index("--materials") + 1].split(",")
        missing += [m for m in asked if m not in names and m not in missing]
    return missing


def write_merged(obj: dict[str, Any], out: Path) -> None:
    """The merged run's ``table1.json``, ``.md`` and ``.csv`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    t1.write_csv(out / "table1.csv", [r for res in obj["results"] for r in res["rows"]])
    (out / "table1.md").write_text(obj["markdown"] + "\n", encoding="utf-8")
    (out / "table1.json").write_text(json.dumps(obj, indent=1, allow_nan=False) + "\n",
                                     encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).parent
    ap.add_argument("--results", type=Path, default=here / "results")
    ap.add_argument("--out", type=Path, default=here / "RESULTS.md")
    ap.add_argument("--notes", type=Path, default=here / "results" / "notes.md",
                    help="hand-written discussion appended at the end (optional)")
    ap.add_argument("--sweeps", type=Path, metavar="DIR",
                    help="take the sweeps and charts from this run (e.g. a smaller size)")
    ap.add_argument("--merge", type=Path, nargs="+", metavar="DIR",
                    help="merge the table1.json of these runs into --results first")
    args = ap.parse_args()
    if args.merge:
        merged = merge([_run(d) for d in args.merge])
        write_merged(merged, args.results)
    obj = json.loads((args.results / "table1.json").read_text(encoding="utf-8"))
    sw = (obj if args.sweeps is None else
          dict(_run(args.sweeps),
               where=Path(os.path.relpath(args.sweeps, args.out.parent)).as_posix()))
    charts = []
    for res in sw["results"]:
        name = res["material"]
        if not sw["sweeps"].get(name):
            continue
        stem = args.results / f"sweep_{name}"
        write_sweep_charts(stem, sw["sweeps"].get(name, []), res["rows"],
                           title=f"{name} {_shape(res['shape'])}")
        charts.append((name, stem.with_suffix(".png").relative_to(args.out.parent).as_posix()))
    text = render(obj, charts, None if sw is obj else sw)
    peers = args.results / "peers.md"
    if peers.is_file():
        sizes = sorted({o["shape"][0] for o in json.loads(
            (args.results / "peers.json").read_text(encoding="utf-8"))})
        cmd = "PYTHONPATH=. python benchmarks/bench_table1_peers.py" + (
            f" --size {sizes[0]}" if len(sizes) == 1 else "")
        text += (f"\n## Peers\n\n`{cmd}` on the "
                 "same materials at the size given in the table (tensorly holds float64 "
                 "copies, so a full-size BTF is out of its reach), with the N-SVD's spatial "
                 "ranks scaled to that size: tensorly's `tensor_train` at ttcore's TT "
                 "ranks, teneva's `svd` at the same tolerance (its own ranks), tensorly's "
                 "`tucker` (HOSVD init, 3 iterations) at the N-SVD ranks. Time ratios are "
                 "peer / ttcore (above 1: ttcore faster), error differences peer - ttcore "
                 "(relative Frobenius error, before float16 storage).\n\n"
                 + peers.read_text(encoding="utf-8") + "\n")
    if args.notes.is_file():
        text += "\n" + args.notes.read_text(encoding="utf-8")
    args.out.write_text(text.rstrip("\n") + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
