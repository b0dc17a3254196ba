"""The command line's borders (issue 15): shared options anywhere, -V, completion, info on any
input, a short first line for long errors, checks before work, finite numbers, exit 2."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

TINY = ["--size", "8", "--views", "0:81:10", "--lights", "0:81:10"]


def run(capsys, *args: str) -> tuple[int, str, str]:
    from ttbtf_app.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def refused(capsys, *args: str, match: str) -> str:
    code, _, err = run(capsys, *args)
    assert code == 2, (args, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert match in err, err
    return err


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("borders")


@pytest.fixture(scope="module")
def material(work) -> Path:
    """A 3 x 2-texel UBO2003 zip with all 6561 images."""
    from ttcore.btf import BTF, bonn81, save_ubo2003

    data = np.random.default_rng(1).integers(0, 256, (3, 2, 3, 81, 81), dtype=np.uint8)
    return save_ubo2003(BTF(data, bonn81(), bonn81(), name="m"), work / "m.zip", format="png")


@pytest.fixture(scope="module")
def tt_file(work) -> Path:
    from ttbtf_app.cli import main

    out = work / "tiny.ttbtf"
    assert main(["compress", *TINY, "-q", "-o", str(out)]) == 0
    return out


def test_shared_options_go_before_or_after_the_command(capsys, tt_file):
    for args in (["--json", "info", str(tt_file)], ["info", str(tt_file), "--json"],
                 ["--json", "-q", "info", "-v", str(tt_file)]):
        code, out, err = run(capsys, *args)
        assert code == 0, err
        assert json.loads(out)["method"] == "tt"
    code, out, _ = run(capsys, "info", str(tt_file))
    assert code == 0 and not out.startswith("{")       # without --json: the text


def test_version_and_shell_completion(capsys):
    import ttcore

    for flag in ("-V", "--version"):
        code, out, _ = run(capsys, flag)
        assert code == 0 and out.strip() == f"ttbtf {ttcore.__version__}"
    for shell in ("bash", "zsh"):
        code, out, _ = run(capsys, "--print-completion", shell)
        assert code == 0 and "ttbtf" in out
        assert all(c in out for c in ("compress", "decode", "synth", "--method"))
    refused(capsys, "--print-completion", "fish-like", match="invalid choice")


def test_info_describes_a_dataset_without_caching_it(capsys, work, material, monkeypatch,
                                                     tmp_path):
    from ttcore.btf import load, save_imagestack

    monkeypatch.setenv("TTBTF_CACHE_DIR", str(tmp_path / "cache"))
    folder = work / "unpacked"
    with zipfile.ZipFile(material) as zf:
        zf.extractall(folder)
    stack = save_imagestack(load(material, cache=False).crop(views=[0, 5], lights=[1, 2, 3]),
                            work / "stack", format="png")
    for src, shape, reader in ((material, [3, 2, 3, 81, 81], "ubo2003"),
                               (folder, [3, 2, 3, 81, 81], "ubo2003"),
                               (stack, [3, 2, 3, 2, 3], "imagestack")):
        code, out, err = run(capsys, "--json", "info", str(src))
        assert code == 0, err
        o = json.loads(out)
        assert o["kind"] == "dataset" and o["shape"] == shape, o
        assert reader in o["reader"].lower() and o["images"] == shape[3] * shape[4]
        assert o["raw_bytes"] == int(np.prod(shape)) and o["file_bytes"] > 0
        code, text, _ = run(capsys, "info", str(src))
        assert code == 0 and "images" in text and "raw size" in text
    code, out, _ = run(capsys, "--json", "info", "ribbed_pullover")
    assert code == 0 and json.loads(out)["shape"] == [256, 256, 3, 81, 81]
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*.npy"))
    refused(capsys, "info", str(work / "nothing.zip"), match="no such file")


def test_a_long_error_starts_with_a_short_line_that_says_the_cause(capsys, work, material):
    broken = work / "incomplete.zip"
    with zipfile.ZipFile(material) as src, zipfile.ZipFile(broken, "w") as dst:
        for name in src.namelist()[:-40]:                    # 40 images missing
            dst.writestr(name, src.read(name))
    code, _, err = run(capsys, "compress", str(broken), "-o", str(work / "x.ttbtf"))
    lines = err.rstrip("\n").splitlines()
    assert code == 2 and "Traceback" not in err
    assert len(lines[0]) <= 200 and "not a complete UBO2003 material" in lines[0], lines[0]
    assert "40 missing" in lines[0]                          # the cause comes first
    assert len(lines) >= 2 and all(ln.startswith("  ") for ln in lines[1:]), lines
    assert "each of the 81 x 81" in err                       # the detail, after it


def test_table1_refuses_an_unknown_material_before_making_its_folders(capsys, work):
    out, keep = work / "unknown-out", work / "unknown-keep"
    refused(capsys, "bench", "table1", "--materials", "corduroy,no_such_material", "--out",
            str(out), "--keep", str(keep), match="'no_such_material' is neither")
    assert not out.exists() and not keep.exists()


def test_table1_rows_from_is_checked_before_any_work(capsys, work, monkeypatch):
    import ttbtf_app.cli as cli

    rows = work / "rows.json"
    rows.write_text(json.dumps({"results": [{"material": "ribbed_pullover", "shape": [8, 8, 3, 9, 9],
                                             "rows": [], "vs_tucker": {}}]}))
    worked = []
    monkeypatch.setattr(cli.common, "open_input", lambda *a, **k: worked.append(1))
    out = work / "r2"
    refused(capsys, "bench", "table1", "--materials", "ribbed_pullover", "--rows-from", str(rows),
            "--out", str(out), match="measured at 8 x 8 x 3 x 9 x 9, this run is 256 x 256")
    refused(capsys, "bench", "table1", "--size", "10", "--views", "0:81:10", "--lights",
            "0:81:10", "--materials", "ribbed_pullover", "--rows-from", str(rows), match="10 x 10")
    assert worked == [] and not out.exists()


def test_progress_uses_tqdms_own_remaining_time(capsys):
    from ttbtf_app.cli import Bar

    with Bar(True) as bar:
        bar(0.0, "starting")
        bar(0.25, "TT-SVD step 1/4: Gram matrix (ETA 12s)")
        text = bar._bar.format_meter(**bar._bar.format_dict)
    assert "(ETA" not in text and "Gram matrix" in text
    assert "<" in text                                 # elapsed<remaining, tqdm's own field
    assert "{remaining}" in bar._bar.bar_format


@pytest.mark.parametrize("args, match", [
    (["bench", "table1", "--min-ratio", "nan"], "finite"),
    (["bench", "table1", "--tucker-psnr", "inf"], "finite"),
    (["compress", "--eps", "nan", "-o", "x.ttbtf"], "finite"),
    (["decode", "F", "--slice", "100000000000000000000,0", "-o", "s.png"], "out of range"),
    (["compress", "--views", "0:100000000000000000000", "-o", "x.ttbtf"], "out of range"),
    (["synth", "ribbed_pullover", "--size", "100000", "-o", "S"], "--size 100000"),
    (["compress", "ribbed_pullover", "--size", "100000", "-o", "x.ttbtf"], "--size 100000"),
])
def test_bad_numbers_exit_2_with_one_line(capsys, work, tt_file, args, match, monkeypatch):
    monkeypatch.chdir(work)
    monkeypatch.setenv("TTBTF_MAX_BYTES", str(2**34))    # 16 GiB on any machine
    args = [str(tt_file) if a == "F" else str(work / "s.zip") if a == "S" else a for a in args]
    err = run(capsys, *args)[2]
    assert err.count("\n") <= 2, err                       # the one line (and maybe its detail)
    first = err.splitlines()[0]
    assert first.startswith("ttbtf: error:") and match in err, err
    assert not (work / "s.zip").exists() and not (work / "x.ttbtf").exists()


def test_a_texel_index_too_large_for_numpy_exits_2(capsys, work, tt_file):
    idx = work / "huge.csv"
    idx.write_text("100000000000000000000,0,0,0\n")
    refused(capsys, "decode", str(tt_file), "--texels", str(idx), "-o", str(work / "t.csv"),
            match="out of range")
    assert not (work / "t.csv").exists()


def test_a_broken_pipe_ends_quietly(monkeypatch):
    import sys

    from ttbtf_app.cli import main

    class Gone(io.StringIO):
        def write(self, s: str) -> int:
            raise BrokenPipeError(32, "Broken pipe")

        def fileno(self) -> int:
            return sys.__stdout__.fileno() if sys.__stdout__ else 1

    err = io.StringIO()
    monkeypatch.setattr(sys, "stdout", Gone())
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.setattr("os.dup2", lambda a, b: None)
    assert main(["synth", "--list"]) == 1 and err.getvalue() == ""
