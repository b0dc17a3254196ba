"""``ttbtf compress`` on a store with a budget, and ``ttbtf batch``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ttbtf_app.cli import main
from ttcore.btf import Directions, zarrstore

pytest.importorskip("zarr")


def _store(path, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.random((10, 10, 3, 1, 1)) * rng.random((1, 1, 1, 7, 7))
    a = (200 * base + 20 * rng.random(base.shape)).astype(np.uint8)
    d = Directions(np.linspace(0, 70, 7), np.zeros(7))
    return zarrstore.write_store(path, a.shape, a.dtype, lambda t: a[t.x0:t.x1, t.y0:t.y1],
                                 views=d, lights=d, tile=4)


def test_compress_store_states_the_plan(tmp_path, capsys):
    st = _store(tmp_path / "m.zarr")
    out = tmp_path / "m.ttbtf"
    assert main(["compress", str(st.path), "-o", str(out), "--eps", "0.1", "--memory", "64MB",
                 "-q"]) == 0
    err = capsys.readouterr().err
    assert "plan: streamed TT-SVD" in err and "3 passes" in err and "peak" in err
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["settings"]["streamed"] is True and info["relative_error"] <= 0.1


def test_a_method_without_a_streamed_version_is_refused_naming_those_with_one(tmp_path,
                                                                              capsys):
    st = _store(tmp_path / "m.zarr")
    out = tmp_path / "m.ttbtf"
    assert main(["compress", str(st.path), "-o", str(out), "--method", "pca", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("ttbtf: error: --method pca has no streamed version (a .zarr input or "
                   "--memory/--workers/--scheduler); use tt or tucker"), err
    assert not out.exists()


def test_too_small_budget_exits_2_before_any_work(tmp_path, capsys, monkeypatch):
    st = _store(tmp_path / "m.zarr")
    from ttcore.scale import kernels

    def never(*a, **k):
        raise AssertionError("a pass ran")

    monkeypatch.setattr(kernels, "tt_gram_last", never)
    out = tmp_path / "m.ttbtf"
    assert main(["compress", str(st.path), "-o", str(out), "--memory", "4kB", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ttbtf: error: streamed TT-SVD") and "needs at least" in err
    assert "budget is 3.91 kiB" in err and "passes" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zarr"]
    assert main(["compress", str(st.path), "-o", str(out), "--memory", "lots", "-q"]) == 2


def test_a_plan_refused_for_a_converted_input_names_the_input_not_the_cache(tmp_path, capsys):
    from ttcore.btf import BTF, bonn81, save_ubo2003

    data = np.random.default_rng(2).integers(0, 256, (2, 2, 3, 81, 81), dtype=np.uint8)
    src = save_ubo2003(BTF(data, bonn81(), bonn81(), name="m"), tmp_path / "walls.zip",
                       format="png")
    out = tmp_path / "m.ttbtf"
    assert main(["compress", str(src), "-o", str(out), "--memory", "4kB", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("ttbtf: error: ") and "walls.zip" in err[0], err
    assert ".zarr" not in err[0], err          # the cache's key is no name a user knows
    assert not out.exists()


def test_batch_writes_a_summary_and_resumes(tmp_path, capsys):
    inputs = [str(_store(tmp_path / f"m{i}.zarr", i).path) for i in range(2)]
    out = tmp_path / "out"
    argv = ["batch", *inputs, "-o", str(out), "--method", "tt,tucker", "--eps", "0.2", "-q"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "4 done, 0 skipped" in text
    rows = json.loads((out / "summary.json").read_text())["jobs"]
    assert {r["method"] for r in rows} == {"tt", "tucker"}
    assert len((out / "summary.csv").read_text().splitlines()) == 5
    assert main([*argv, "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert (obj["done"], obj["skipped"]) == (0, 4)
    assert main(["batch", "no-such-material", "-o", str(out), "-q"]) == 2


def test_input_above_the_memory_goes_streamed_through_a_cached_store(tmp_path, capsys,
                                                                       monkeypatch):
    import ttcore
    from ttcore import codec

    def too_big(*a, **k):  # the in-core job does not fit (forced: any machine has more memory)
        raise ttcore.InsufficientMemoryError("TT-SVD of the input needs about 40 GiB but only "
                                             "20 GiB may be used; work on a crop")

    monkeypatch.setattr(codec, "compress", too_big)
    out = tmp_path / "s.ttbtf"
    argv = ["compress", "--size", "8", "--views", "0:81:10", "--lights", "0:81:10", "-o",
            str(out), "--eps", "0.2", "-q"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "compressing streamed from a chunked store in the cache" in err
    assert "plan: streamed TT-SVD" in err
    from ttcore.btf import cache

    stores = list(cache.cache_dir("stores").glob("*.zarr"))
    assert stores and out.is_file()
    assert main([*argv, "--json"]) == 0  # the cached store is used again
    assert list(cache.cache_dir("stores").glob("*.zarr")) == stores


def test_convert_writes_a_store_any_reader_opens(tmp_path, capsys):
    import zarr

    out = tmp_path / "w.zarr"
    assert main(["convert", "--size", "8", "--views", "0:81:20", "--lights", "0:81:20", "-o",
                 str(out), "--tile", "4", "-q"]) == 0
    assert "4 tiles" in capsys.readouterr().out
    raw = zarr.open_array(str(out), mode="r")
    assert raw.shape == (8, 8, 3, 5, 5) and raw.chunks == (4, 4, 3, 5, 5)
    assert dict(raw.attrs)["ttbtf"]["name"] == "corduroy"
    assert main(["compress", str(out), "-o", str(tmp_path / "w.ttbtf"), "-q", "--json"]) == 0
    assert main(["convert", "--size", "8", "-o", str(tmp_path / "w.xyz"), "-q"]) == 2
    assert "the output suffix picks the format" in capsys.readouterr().err


def test_info_describes_a_store_whole(tmp_path, capsys):
    st = _store(tmp_path / "m.zarr")
    assert main(["info", str(st.path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["shape"] == [10, 10, 3, 7, 7] and info["image_size"] == [10, 10]
    assert info["reader"] == "zarr store" and info["raw_bytes"] == st.nbytes


def test_a_fallback_that_cannot_fit_either_says_so_in_a_short_first_line(tmp_path, capsys,
                                                                         monkeypatch):
    """In core too big, streamed too big as well: one error (exit 2) whose first line is the
    cause, the in-core reason, the plan's numbers and the remedy after it; nothing is made."""
    import ttcore
    import ttcore._validate as validate
    from ttcore import codec
    from ttcore.btf import BTF, cache, save_imagestack

    rng = np.random.default_rng(3)
    d = Directions(np.linspace(0, 70, 7), np.zeros(7))
    data = (255 * rng.random((10, 10, 3, 7, 7))).astype(np.uint8)
    stack = save_imagestack(BTF(data, d, d, name="s"), tmp_path / "stack", format="png")

    def too_big(*a, **k):  # the in-core job does not fit (forced: any machine has more memory)
        raise ttcore.InsufficientMemoryError("TT-SVD of the input needs about 40 GiB but only "
                                             "20 GiB may be used; work on a crop")

    monkeypatch.setattr(codec, "compress", too_big)
    monkeypatch.setattr(validate, "available_memory", lambda: 60_000)  # streamed: 30 kB
    out = tmp_path / "s.ttbtf"
    stores = set(cache.cache_dir("stores").glob("*.zarr"))
    assert main(["compress", str(stack), "-o", str(out), "--eps", "0.2", "-q"]) == 2
    lines = capsys.readouterr().err.rstrip("\n").splitlines()
    first, rest = lines[0], "\n".join(lines[1:])
    assert first.startswith("ttbtf: error: ") and len(first) <= 200, lines
    assert "does not fit" in first and "budget" in first and "..." not in first, first
    assert len(lines) >= 3 and all(ln.startswith("  ") for ln in lines[1:]), lines
    assert "in core: TT-SVD of the input needs about 40 GiB" in rest
    assert "passes" in rest and "raise --memory" in rest
    assert not out.exists() and set(cache.cache_dir("stores").glob("*.zarr")) == stores
