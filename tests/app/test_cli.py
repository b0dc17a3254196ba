"""The ttbtf command line, end to end in subprocesses, on a tiny cut of the default material."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import ttcore.format
import ttcore.methods

ROOT = Path(__file__).resolve().parents[2]
#: 8 x 8 texels, 9 views x 9 lights of the built-in material: the whole file stays quick
TINY = ["--size", "8", "--views", "0:81:10", "--lights", "0:81:10"]


def ttbtf(*args: str, env: dict[str, str] | None = None,
          cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    # tiny arrays: a multi-threaded BLAS only spins on a busy 2-core machine
    e.setdefault("OPENBLAS_NUM_THREADS", "1")
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "ttbtf_app", *args], capture_output=True,
                          text=True, env=e, cwd=cwd or ROOT, timeout=300)


def ok_json(*args: str) -> dict:
    r = ttbtf(*args, "--json")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout          # exactly one JSON object
    return json.loads(lines[0])


def failed(r: subprocess.CompletedProcess[str], code: int, match: str) -> str:
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    err = r.stderr.strip()
    assert "Traceback" not in r.stderr
    assert len(err.splitlines()) == 1, err
    assert match in err, err
    return err


KEYS = {"method", "shape", "order", "ranks", "nbytes", "psnr", "relative_error", "seconds"}


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def tt_file(work) -> tuple[Path, dict]:
    out = work / "tiny.ttbtf"
    obj = ok_json("compress", *TINY, "-o", str(out), "--method", "tt", "--eps", "0.05")
    return out, obj


def in_process(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``ttbtf`` in this process (for the many cheap checks; exit codes come from main())."""
    from ttbtf_app.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_help_for_every_command(capsys):
    r = ttbtf("--help")
    assert r.returncode == 0
    for cmd in ("synth", "info", "compress", "decode", "compare", "bench"):
        assert cmd in r.stdout
        code, out, _ = in_process(capsys, cmd, "--help")
        assert code == 0 and "usage: ttbtf " + cmd in out
    code, _, err = in_process(capsys)
    assert code == 2 and "COMMAND" in err


def test_help_texts_name_the_methods_the_registry_lists(capsys):
    import dataclasses

    from ttbtf_app.cli.parser import build_parser

    def helps() -> str:
        parser = build_parser()
        sub = next(a for a in parser._actions if a.choices and "compare" in a.choices)
        return "\n".join([parser.format_help(), *(sub.choices[c].format_help()
                                                  for c in ("compare", "bench", "compress"))])

    before = helps()
    assert "TT and PCA vs Tucker" in before and "N-SVD, TT(1), TT(2), PCA(1), PCA(2)" in before
    # a fourth method with Table-1 rows, a sweep and an order-sensitive kernel shows up
    extra = dataclasses.replace(ttcore.methods.get("tt"), name="tt4", short="TT4", position=9)
    ttcore.methods.register(extra)
    try:
        after = " ".join(helps().split())
    finally:
        ttcore.methods.unregister("tt4")
    assert "TT, PCA and TT4 vs Tucker" in after or "TT and PCA and TT4 vs Tucker" in after
    assert "PCA(2), TT4(1), TT4(2))" in after and "TT/Tucker/PCA/TT4 sweeps" in after
    assert "TT/TT4 mode order" in after


def test_compress_prints_the_contract(tt_file):
    out, obj = tt_file
    assert KEYS <= obj.keys()
    assert obj["method"] == "tt" and obj["shape"] == [8, 8, 3, 9, 9]
    assert obj["order"] == "x,y,c,v,l" and len(obj["ranks"]) == 4
    assert 0 < obj["relative_error"] <= 0.06 and obj["psnr"] > 20
    assert obj["nbytes"] > 0 and out.is_file() and obj["file_bytes"] == out.stat().st_size


def test_compress_tucker_with_ranks_and_auto_order(work):
    obj = ok_json("compress", *TINY, "-o", str(work / "tk.ttbtf"), "--method", "tucker",
                  "--ranks", "4,4,3,3,3")
    assert obj["method"] == "tucker" and obj["ranks"] == [4, 4, 3, 3, 3]
    obj = ok_json("compress", *TINY, "-o", str(work / "auto.ttbtf"), "--order", "auto")
    assert obj["settings"]["order_mode"] == "auto" and len(obj["order"].split(",")) == 5


def test_info_reads_back_what_compress_wrote(tt_file):
    out, made = tt_file
    obj = ok_json("info", str(out))
    assert KEYS <= obj.keys()
    for k in ("method", "shape", "order", "ranks", "nbytes", "psnr", "relative_error"):
        assert obj[k] == made[k], k
    text = ttbtf("info", str(out))
    assert text.returncode == 0 and "PSNR" in text.stdout and "x,y,c,v,l" in text.stdout


def test_decode_slice_png_and_exr(work, tt_file):
    import OpenImageIO as oiio

    from ttcore import format as fmt

    out, _ = tt_file
    png = work / "s.png"
    obj = ok_json("decode", str(out), "--slice", "2,3", "-o", str(png))
    assert obj["shape"] == [8, 8, 3]
    img = oiio.ImageBuf(str(png)).get_pixels(oiio.UINT8)
    want = np.clip(np.rint(fmt.load(out).image(2, 3)), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(img, want)
    exr = work / "s.exr"
    r = ttbtf("decode", str(out), "--slice", "2,3", "-o", str(exr))
    assert r.returncode == 0, r.stderr
    lin = oiio.ImageBuf(str(exr)).get_pixels(oiio.FLOAT)
    assert lin.shape == (8, 8, 3) and 0 <= lin.min() and lin.max() <= 1.001


def test_decode_texels_csv_and_npy(work, tt_file):
    from ttcore import format as fmt

    out, _ = tt_file
    idx = np.array([[0, 0, 0, 0], [7, 6, 8, 8], [3, 4, 1, 2]])
    src = work / "idx.csv"
    src.write_text("x,y,v,l\n" + "\n".join(",".join(map(str, r)) for r in idx) + "\n")
    want = fmt.load(out).texels(idx)
    dst = work / "t.csv"
    obj = ok_json("decode", str(out), "--texels", str(src), "-o", str(dst))
    assert obj["count"] == 3
    with open(dst, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["r", "g", "b"]
    np.testing.assert_allclose(np.array(rows[1:], float), want, rtol=1e-5)
    npy = work / "t.npy"
    assert ttbtf("decode", str(out), "--texels", str(src), "-o", str(npy)).returncode == 0
    np.testing.assert_array_equal(np.load(npy, allow_pickle=False), want)


def table_rows() -> list[str]:
    """The algorithm column of Table 1: the N-SVD, then (1) and (2) of every matched method."""
    from ttcore import methods

    return ["N-SVD"] + [f"{m.table_name} ({k})" for m in methods.all_methods()
                        if m.match is not None for k in (1, 2)]


def check_rows(rows: list[dict]) -> None:
    """Each method's (1) has at least the N-SVD's PSNR, its (2) at most its size."""
    assert [r["algorithm"] for r in rows] == table_rows()
    nsvd = rows[0]
    for first, second in zip(rows[1::2], rows[2::2], strict=True):
        assert first["psnr"] >= nsvd["psnr"] and second["nbytes"] <= nsvd["nbytes"]


def test_compare_prints_the_papers_rows():
    obj = ok_json("compare", *TINY, "--tucker-ranks", "4,4,3,3,3")
    assert table_rows()[:3] == ["N-SVD", "TT (1)", "TT (2)"]
    check_rows(obj["rows"])
    r = ttbtf("compare", *TINY, "--tucker-ranks", "4,4,3,3,3")
    assert r.returncode == 0 and "TT (1)" in r.stdout and "PSNR (dB)" in r.stdout


def test_bench_quick():
    obj = ok_json("bench", *TINY)
    assert obj["suite"] == "quick" and [r["algorithm"] for r in obj["rows"]] == ["TT", "Tucker"]
    assert obj["ratios"]["t_random_tucker_over_tt"] > 0


def test_bench_table1_writes_the_table_and_sweeps(work):
    out = work / "table1"
    obj = ok_json("bench", "table1", *TINY, "--materials", "corduroy,ribbed_pullover",
                  "--out", str(out), "--sweep-eps", "0.05,0.1,0.2", "--sweep-ratios", "50,12")
    assert obj["suite"] == "table1" and obj["materials"] == ["corduroy", "ribbed_pullover"]
    for res in obj["results"]:
        check_rows(res["rows"])
        assert all(r["ns_per_op"] > 0 for r in res["rows"] if r["ops_per_texel"])
    assert "--materials corduroy,ribbed_pullover" in obj["command"] and obj["machine"]["numpy"]
    with open(out / "table1.csv", newline="", encoding="utf-8") as fh:
        assert len(list(csv.DictReader(fh))) == 2 * len(table_rows())
    with open(out / "sweep_ribbed_pullover.csv", newline="", encoding="utf-8") as fh:
        pts = list(csv.DictReader(fh))
    assert {"tt", "tucker"} <= {p["method"] for p in pts}
    assert sum(p["method"] == "tt" for p in pts) == 3
    assert {p["algorithm"] for p in pts if p["method"] == "tucker"} <= {"N-SVD 1:50",
                                                                        "N-SVD 1:12"}
    assert json.loads((out / "table1.json").read_text())["markdown"] == obj["markdown"]
    assert not (out / "table1.partial.json").exists()      # only while a run is going
    for name in ("corduroy", "ribbed_pullover"):            # the charts, as PNG and SVG
        assert (out / f"sweep_{name}.png").stat().st_size > 0
        assert b"<svg" in (out / f"sweep_{name}.svg").read_bytes()[:2000]
    md = (out / "table1.md").read_text()
    # the rows, then each row but the N-SVD against it
    assert md.count("| corduroy | ") == 2 * len(table_rows()) - 1
    assert "| ribbed_pullover | TT (2) |" in md
    # the text output is the same Markdown plus the machine and command
    r = ttbtf("bench", "table1", *TINY, "--materials", "ribbed_pullover", "--no-sweep")
    assert r.returncode == 0 and "| ribbed_pullover | TT (1) |" in r.stdout
    assert "machine:" in r.stdout


def test_bench_table1_rows_from_an_earlier_run(work):
    """--rows-from keeps an earlier run's rows (no re-measuring) and still runs the sweeps."""
    first = work / "rows"
    ok_json("bench", "table1", *TINY, "--materials", "ribbed_pullover", "--no-sweep",
            "--out", str(first))
    before = json.loads((first / "table1.json").read_text())["results"][0]
    out = work / "sweeps"
    obj = ok_json("bench", "table1", *TINY, "--materials", "ribbed_pullover,corduroy",
                  "--out", str(out), "--rows-from", str(first),
                  "--sweep-eps", "0.1,0.2", "--sweep-ratios", "50")
    pullover, corduroy = obj["results"]
    assert pullover["rows"] == before["rows"] and pullover["rows_from"] == str(first)
    assert "rows_from" not in corduroy and len(corduroy["rows"]) == len(table_rows())  # afresh
    assert set(obj["sweeps"]) == {"ribbed_pullover", "corduroy"}
    assert (out / "sweep_ribbed_pullover.png").stat().st_size > 0
    # rows measured at another size are refused, and nothing is written
    bad = work / "bad"
    r = ttbtf("bench", "table1", "--size", "10", "--views", "0:81:10", "--lights", "0:81:10",
              "--materials", "ribbed_pullover", "--rows-from", str(first / "table1.json"),
              "--out", str(bad))
    failed(r, 2, "measured at")
    assert not (bad / "table1.json").exists()
    failed(ttbtf("bench", "table1", *TINY, "--rows-from", str(work / "nothing.json")), 2,
           "no such file")
    (work / "junk.json").write_text("[1, 2]")
    failed(ttbtf("bench", "table1", *TINY, "--rows-from", str(work / "junk.json")), 2,
           "not the table1.json")


def test_bench_table1_rejects_a_bad_sweep():
    failed(ttbtf("bench", "table1", *TINY, "--sweep-eps", "0.1,2"), 2, "--sweep-eps")
    failed(ttbtf("bench", "table1", *TINY, "--sweep-ratios", "25,0.5"), 2, "--sweep-ratios")
    swept = [m.name for m in ttcore.methods.all_methods() if m.sweep is not None]
    r = ttbtf("bench", "table1", *TINY, "--sweep-methods", f"{swept[0]},nonesuch")
    failed(r, 2, "'nonesuch' is not a method with a sweep")
    assert all(name in r.stderr for name in swept)        # the message lists the valid names
    failed(ttbtf("bench", "table1", *TINY, "--sweep-methods", ","), 2, "no method named")


def test_bench_table1_sweeps_only_the_methods_asked(work):
    swept = [m.name for m in ttcore.methods.all_methods() if m.sweep is not None]
    assert len(swept) >= 2
    obj = ok_json("bench", "table1", *TINY, "--materials", "ribbed_pullover", "--no-charts",
                  "--sweep-methods", swept[0], "--sweep-eps", "0.1,0.2", "--sweep-ratios", "50")
    pts = obj["sweeps"]["ribbed_pullover"]
    assert pts and {p["method"] for p in pts} == {swept[0]}


def test_synth_lists_and_writes(work):
    names = ok_json("synth", "--list")["materials"]
    assert len(names) >= 6
    out = work / "m.zip"
    obj = ok_json("synth", names[0], "--size", "8", "-o", str(out))
    assert out.is_file() and obj["shape"][:2] == [8, 8]
    with zipfile.ZipFile(out) as zf:         # JPEGs named as in the real archives
        members = zf.namelist()
    assert len(members) == 6561 and all(m.endswith(".jpg") for m in members)
    assert "m/tv030_pv030/00008 tl000 pl000 tv030 pv030.jpg" in members
    # what synth wrote is an INPUT for the other commands
    c = ok_json("compress", str(out), "--views", "0:81:20", "--lights", "0:81:20", "-o",
                str(work / "from_zip.ttbtf"))
    assert c["shape"] == [8, 8, 3, 5, 5]


# ---- failures --------------------------------------------------------------------------


def test_bad_usage_and_bad_input_exit_2(work, tt_file, capsys):
    out, _ = tt_file
    # in a subprocess: the exit code and stderr as a script sees them
    failed(ttbtf("info", str(work / "missing.ttbtf")), 2, "no such file")
    failed(ttbtf("compress", *TINY, "--eps", "x"), 2, "invalid float")
    # the rest through main() in this process: same code path, no interpreter start-up
    junk = work / "junk.ttbtf"
    junk.write_bytes(b"PK\x03\x04 not ours")
    idx = work / "bad.csv"
    idx.write_text("1,2,3\n")
    bad_png = work / "oob.png"
    cases = [
        (("info", str(junk)), "not a .ttbtf file"),
        (("compress", *TINY, "--eps", "1.5", "-o", str(work / "e.ttbtf")), "eps"),
        (("compress", "no-such-material", "-o", str(work / "n.ttbtf")), "neither an existing"),
        (("compress", *TINY), "needs -o"),
        (("compress", *TINY, "--method", "tucker", "--ranks", "4,4", "-o",
          str(work / "r.ttbtf")), "R,R,3,r,r"),
        (("compress", *TINY, "--views", "0,99", "-o", str(work / "v.ttbtf")), "0..80"),
        (("frobnicate",), "invalid choice"),
        (("decode", str(out), "--slice", "99,0", "-o", str(bad_png)), "out of range"),
        (("decode", str(out), "--slice", "1", "-o", str(bad_png)), "2 comma-separated"),
        (("decode", str(out), "-o", str(bad_png)), "exactly one of"),
        (("decode", str(out), "--slice", "1,1", "-o", str(work / "no" / "x.png")),
         "does not exist"),
        (("decode", str(out), "--slice", "1,1", "-o", str(work / "x.unknownext")),
         "no writer"),
        (("decode", str(out), "--texels", str(idx), "-o", str(work / "b.csv")), "line 1"),
        (("decode", str(out), "--texels", str(idx), "-o", str(work / "b.txt")), ".csv or .npy"),
        (("synth", "no-such", "-o", str(work / "s.zip")), "unknown material"),
        (("compare", *TINY, "--tucker-ranks", "4,4,3"), "5 comma-separated"),
        (("bench", "nosuch"), "invalid choice"),
    ]
    for args, match in cases:
        code, _, err = in_process(capsys, *args)
        assert code == 2, (args, err)
        assert len(err.strip().splitlines()) == 1 and match in err, (args, err)
    written = {p.name for p in work.iterdir()}
    assert not written & {"oob.png", "b.csv", "e.ttbtf", "n.ttbtf", "r.ttbtf", "v.ttbtf",
                          "x.unknownext", "s.zip"}


def test_other_failures_exit_1_and_write_nothing(work, tmp_path):
    dst = work / "mem.ttbtf"
    # enough for the --size check of the uint8 material (1.2 MiB, a usage error below it),
    # too little for generating it (an empty cache: no earlier test's copy is reused), so
    # the failure comes from the work itself
    r = ttbtf("compress", *TINY, "-o", str(dst),
              env={"TTBTF_MAX_BYTES": "2000000", "TTBTF_CACHE_DIR": str(tmp_path / "cache")})
    failed(r, 1, "InsufficientMemoryError")
    assert not dst.exists()
    assert not [p for p in work.iterdir() if p.name.startswith(".")]   # no temp files left


# ---- hard inputs (stability, issue 10) ---------------------------------------------------


def test_nan_btf_is_refused_with_its_location_and_nothing_is_written(work):
    from ttcore.btf import BTF, Directions, save_imagestack

    d = Directions([0, 30, 60], [0, 90, 180])
    data = np.random.default_rng(0).random((6, 5, 3, 3, 3)).astype(np.float32)
    data[1, 2, 0, 1, 1] = np.nan
    stack = work / "nanstack"
    save_imagestack(BTF(data, d, d, encoding="linear", name="nan"), stack, format="exr")
    out = work / "nan.ttbtf"
    err = failed(ttbtf("compress", str(stack), "-o", str(out)), 2, "NaN or Inf")
    assert "x=1, y=2, c=0, v=1, l=1" in err
    assert not out.exists() and not list(work.glob("nan.ttbtf*"))


def test_noise_btf_warns_that_it_does_not_compress(work):
    from ttcore.btf import BTF, bonn81, save_ubo2003

    rng = np.random.default_rng(1)
    noise = BTF(rng.integers(0, 256, (6, 6, 3, 81, 81), dtype=np.uint8), bonn81(), bonn81(),
                name="noise")
    src = work / "noise.zip"
    save_ubo2003(noise, src, format="png")
    r = ttbtf("compress", str(src), "-o", str(work / "noise.ttbtf"), "--eps", "0.05", "--json")
    assert r.returncode == 0, r.stderr
    warning = [line for line in r.stderr.splitlines() if line.startswith("ttbtf: warning:")]
    assert warning and "does not compress" in warning[0], r.stderr
    assert json.loads(r.stdout)["nbytes"] > noise.data.nbytes


def test_bench_table1_paper_ranks_and_kept_decompositions(work):
    keep = work / "keep"
    obj = ok_json("bench", "table1", "--size", "16", "--views", "0:81:10", "--lights", "0:81:10",
                  "--materials", "embossed_wallpaper", "--tucker-ranks", "paper",
                  "--keep", str(keep), "--no-sweep")
    rows = obj["results"][0]["rows"]
    # WALLPAPER's (74, 74, 3, 23, 23): the texel ranks scaled to 16 texels, the direction
    # ranks capped at the 9 views and lights of this cut
    assert rows[0]["algorithm"] == "N-SVD" and rows[0]["ranks"] == [5, 5, 3, 9, 9]
    names = {f"embossed_wallpaper_{re.sub('[^a-z0-9]+', '', r['algorithm'].lower())}.ttbtf"
             for r in rows}
    assert {p.name for p in keep.iterdir()} == names and "embossed_wallpaper_tt2.ttbtf" in names
    for r in rows:        # each file is the decomposition of its row
        label = re.sub("[^a-z0-9]+", "", r["algorithm"].lower())
        back = ttcore.format.load(keep / f"embossed_wallpaper_{label}.ttbtf")
        assert list(back.ranks) == r["ranks"]
