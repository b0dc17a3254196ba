"""Where the ttbtf command line writes: inputs kept, special files refused, interruptions clean."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ttcore import _atomic
from ttcore import format as fmt

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--size", "8", "--views", "0:81:10", "--lights", "0:81:10"]


def run(capsys, *args: str) -> tuple[int, str, str]:
    from ttbtf_app.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_2(capsys, *args: str, match: str) -> str:
    code, _, err = run(capsys, *args)
    assert code == 2, (args, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert match in err, err
    return err


def temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("outputs")


@pytest.fixture(scope="module")
def material(work) -> Path:
    """A small UBO2003 zip (3 x 2 texels), written directly."""
    from ttcore.btf import BTF, bonn81, save_ubo2003

    data = np.random.default_rng(0).integers(0, 256, (3, 2, 3, 81, 81), dtype=np.uint8)
    return save_ubo2003(BTF(data, bonn81(), bonn81(), name="m"), work / "m.zip", format="png")


@pytest.fixture(scope="module")
def tt_file(work) -> Path:
    from ttbtf_app.cli import main

    out = work / "tiny.ttbtf"
    assert main(["compress", *TINY, "-o", str(out), "-q"]) == 0
    return out


def test_an_output_that_is_the_input_is_refused(capsys, work, material, tt_file):
    before = material.read_bytes()
    (work / "sub").mkdir(exist_ok=True)
    for spelling in (str(material), str(work / "sub" / ".." / material.name)):
        one_line_2(capsys, "compress", spelling, "-o", spelling, match="is the input")
    one_line_2(capsys, "compress", str(tt_file), "-o", str(tt_file), match="is the input")
    one_line_2(capsys, "decode", str(tt_file), "--slice", "1,1", "-o", str(tt_file),
               match="is the input")
    idx = work / "idx.csv"
    idx.write_text("0,0,0,0\n")
    one_line_2(capsys, "decode", str(tt_file), "--texels", str(idx), "-o", str(idx),
               match="is the input")
    assert material.read_bytes() == before and idx.read_text() == "0,0,0,0\n"
    fmt.load(tt_file)                                   # still a valid file
    assert temporaries(work) == []


def test_special_outputs_are_refused_before_any_work(capsys, work, tt_file, monkeypatch):
    import ttbtf_app.cli as cli

    worked = []
    monkeypatch.setattr(cli.common, "open_input", lambda *a, **k: worked.append(1))
    fifo = work / "pipe.ttbtf"
    os.mkfifo(fifo)
    dangling = work / "dangling.ttbtf"
    dangling.symlink_to(work / "nowhere" / "x.ttbtf")
    one_line_2(capsys, "compress", *TINY, "-o", str(fifo), match="FIFO")
    one_line_2(capsys, "compress", *TINY, "-o", str(dangling), match="leads nowhere")
    one_line_2(capsys, "decode", str(tt_file), "--slice", "1,1", "-o", str(fifo), match="FIFO")
    try:
        dev = work / "null"
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        one_line_2(capsys, "compress", *TINY, "-o", str(dev), match="character device")
        assert stat.S_ISCHR(os.lstat(dev).st_mode)
    except PermissionError:
        pass                                            # not root: no device node to test
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and dangling.is_symlink()
    assert not (work / "nowhere").exists() and worked == []


def test_bad_output_names_exit_2_with_one_line(capsys, work, monkeypatch):
    import ttbtf_app.cli as cli

    worked = []
    monkeypatch.setattr(cli.common, "open_input", lambda *a, **k: worked.append(1))
    one_line_2(capsys, "compress", *TINY, "-o", "", match="output name is empty")
    one_line_2(capsys, "compress", *TINY, "-o", str(work / ("n" * 300 + ".ttbtf")),
               match="bytes long")
    one_line_2(capsys, "compress", *TINY, "-o", str(work / "no" / "x.ttbtf"),
               match="does not exist")
    full = work / "full"
    full.mkdir()
    (full / "keep.txt").write_text("x")
    one_line_2(capsys, "synth", "ribbed_pullover", "--size", "8", "-o", str(full),
               match="not an empty folder")
    # an unwritable folder, found before any work (forced: root may write anywhere)
    real_open = os.open

    def deny(path, flags, mode=0o777, **kw):
        if os.path.dirname(os.fspath(path)) == str(work) and flags & os.O_CREAT:
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_open(path, flags, mode, **kw)

    monkeypatch.setattr(_atomic.os, "open", deny)
    one_line_2(capsys, "compress", *TINY, "-o", str(work / "x.ttbtf"),
               match="permission denied")
    assert worked == [] and (full / "keep.txt").exists()


def test_outputs_get_the_umask_permissions(capsys, work, tt_file):
    old = os.umask(0o022)
    try:
        outs = [work / "perm.ttbtf", work / "perm.png", work / "perm.csv"]
        assert run(capsys, "compress", *TINY, "-q", "-o", str(outs[0]))[0] == 0
        assert run(capsys, "decode", str(tt_file), "--slice", "1,1", "-o", str(outs[1]))[0] == 0
        idx = work / "perm-idx.csv"
        idx.write_text("0,0,0,0\n")
        assert run(capsys, "decode", str(tt_file), "--texels", str(idx), "-o",
                   str(outs[2]))[0] == 0
    finally:
        os.umask(old)
    for p in outs:
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p


def test_a_signal_after_the_commit_lets_the_command_finish(capsys, work, monkeypatch):
    out = work / "late.ttbtf"
    out.write_bytes(b"old")
    real_replace = os.replace

    def replace_then_interrupt(src, dst):
        real_replace(src, dst)
        if Path(dst) == out:
            signal.raise_signal(signal.SIGINT)           # as if Ctrl-C came right then

    monkeypatch.setattr(os, "replace", replace_then_interrupt)
    code, stdout, err = run(capsys, "compress", *TINY, "-q", "--json", "-o", str(out))
    assert code == 0 and '"output"' in stdout, err
    assert "SIGINT arrived after" in err and "finished normally" in err
    fmt.load(out)


_SLOW_COMMIT = """
import sys, time
from ttcore import _atomic
real = _atomic.AtomicOutput.commit
def slow(self):
    print("ready", self.tmp, flush=True)     # the output is complete, the rename not done
    time.sleep(120)
    return real(self)
_atomic.AtomicOutput.commit = slow
from ttbtf_app.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _compress_until_ready(out: Path) -> tuple[subprocess.Popen[str], Path]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-c", _SLOW_COMMIT, "compress", *TINY, "-q", "-o",
                          str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)
    assert p.stdout is not None
    line = p.stdout.readline().split()
    assert line and line[0] == "ready", p.communicate(timeout=60)
    return p, Path(line[1])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_an_interrupted_run_leaves_only_the_old_output(sig, tmp_path):
    out = tmp_path / "out.ttbtf"
    out.write_bytes(b"old output")
    p, tmp = _compress_until_ready(out)
    assert tmp.exists()
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert out.read_bytes() == b"old output"
    if sig == signal.SIGKILL:
        assert p.returncode == -signal.SIGKILL and tmp.exists()   # nothing can clean up ...
        env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
        r = subprocess.run([sys.executable, "-m", "ttbtf_app", "compress", *TINY, "-q", "-o",
                            str(tmp_path / "next.ttbtf")], capture_output=True, text=True,
                           env=env, timeout=300)
        assert r.returncode == 0, r.stderr                        # ... the next run does
        assert sorted(q.name for q in tmp_path.iterdir()) == ["next.ttbtf", "out.ttbtf"]
        return
    assert p.returncode == 128 + sig, err
    assert err.strip() == (f"ttbtf: interrupted ({signal.Signals(sig).name}); {out} was not "
                           "written (an earlier file there is unchanged)")
    assert [q.name for q in tmp_path.iterdir()] == ["out.ttbtf"]
