"""Seeded generators of hostile inputs and command lines for ``ttbtf``, and the one checker.

Shared by ``tests/app/test_fuzz.py`` (a few hundred cases, CI) and
``benchmarks/bench_fuzz.py`` (thousands, with counts). Every case is a command line
run in-process (:func:`ttbtf_app.cli.main`) under a time limit (SIGALRM), and
:func:`check` holds it to the command line's promises at its borders:

* exit 0 (a mutation that left a valid input) or 2 (bad input or usage): never 1
  (an undocumented error type), never a traceback;
* on exit 2, one short first line ``ttbtf: error: ...`` (a long cause's detail may
  follow on indented lines);
* no hang: the case ends within its time limit;
* on failure, no output file and no temporary file left in the output folder;
* the inputs are untouched (content hashes of every file, link and FIFO under them).

Sources (:class:`Sources`) are built once: a tiny ``.ttbtf``, image stacks with CSV
and JSON manifests, and a UBO2003 "skeleton" archive and folder (all 6,561 names,
one 2 x 2 JPEG each). Mutations of the UBO2003 sources keep to what the reader
refuses from the listing or the first image (a full 6,561-image decode takes
seconds).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import logging
import os
import shutil
import signal
import stat
import sys
import time
import warnings
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Per-case time limit (seconds): a case past it is a hang.
TIME_LIMIT = 20.0
HOSTILE_VALUES: list[Any] = [None, [], {}, "x", "", -1, 0, 1, 2**63, 1e308, -1e308, True,
                             "nan", [1, 2], [[[[[]]]]], {"a": 1}, 0.5, -0.0, "../../etc/passwd"]


class CaseTimeout(BaseException):
    """Raised by the alarm: the case did not finish within its limit."""


@dataclass
class Case:
    """One command line and what it may touch."""

    kind: str
    what: str
    argv: list[str]
    inputs: list[Path]
    outputs: list[Path] = field(default_factory=list)
    undo: Callable[[], None] | None = None


@dataclass
class Result:
    case: Case
    code: int | None
    stderr: str
    seconds: float
    problems: list[str]


# ---- sources -------------------------------------------------------------------------------


def _tiny_jpeg() -> bytes:
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(oiio.ImageSpec(2, 2, 3, "uint8"))
    oiio.ImageBufAlgo.fill(buf, [0.2, 0.5, 0.8])
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"ttbtf-fuzz-{os.getpid()}.jpg"
    try:
        buf.write(str(path))
        return path.read_bytes()
    finally:
        path.unlink(missing_ok=True)


def ubo_names(numbered: bool = True) -> list[str]:
    """Every member name of a UBO2003 archive (numbered or not), in (view, light) order."""
    from ttcore.btf import bonn81
    from ttcore.btf.ubo2003 import running_number, ubo_name

    d = bonn81()
    return [ubo_name((d.theta[v], d.phi[v]), (d.theta[l], d.phi[l]),
                     running_number(v, l) if numbered else None)
            for v in range(len(d)) for l in range(len(d))]  # noqa: E741


@dataclass
class Sources:
    """The valid inputs every mutation starts from (built once in ``root``)."""

    root: Path
    ttbtf: bytes = b""
    jpeg: bytes = b""
    names: list[str] = field(default_factory=list)

    def build(self) -> Sources:
        from ttcore import codec
        from ttcore import format as fmt
        from ttcore.btf import BTF, Directions, save_imagestack

        self.root.mkdir(parents=True, exist_ok=True)
        rng = np.random.default_rng(15)
        d = Directions([0, 30, 60], [0, 90, 180])
        btf = BTF(rng.random((4, 4, 3, 3, 3)).astype(np.float32), d, d, encoding="linear",
                  name="fuzz")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # random data does not compress: said, not news
            c = codec.compress(btf, eps=0.1)
        self.ttbtf = fmt.save(self.root / "src.ttbtf", c).read_bytes()
        save_imagestack(btf, self.root / "stack_csv", format="png")
        save_imagestack(btf, self.root / "stack_json", format="exr", manifest="json")
        self.jpeg = _tiny_jpeg()
        self.names = ubo_names()
        return self

    def ubo_zip(self, path: Path, names: list[str] | None = None,
                extra: list[tuple[zipfile.ZipInfo | str, bytes]] = ()) -> Path:
        with warnings.catch_warnings(), zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
            warnings.simplefilter("ignore")     # duplicate names are one of the mutations
            for n in self.names if names is None else names:
                z.writestr(n, self.jpeg)
            for info, data in extra:
                z.writestr(info, data)
        return path

    def ubo_folder(self, path: Path) -> Path:
        for n in self.names:
            p = path / n
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(self.jpeg)
        return path


def fingerprint(paths: list[Path]) -> dict[str, str]:
    """Content of everything under ``paths`` (without following links), for 'untouched'."""
    out: dict[str, str] = {}

    def one(p: Path) -> None:
        st = os.lstat(p)
        if stat.S_ISLNK(st.st_mode):
            out[str(p)] = "link:" + os.readlink(p)
        elif stat.S_ISDIR(st.st_mode):
            out[str(p)] = "dir"
            for q in sorted(p.iterdir()):
                one(q)
        elif stat.S_ISREG(st.st_mode):
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = f"special:{stat.S_IFMT(st.st_mode)}"

    for p in paths:
        if os.path.lexists(p):
            one(p)
    return out


# ---- generators ----------------------------------------------------------------------------


def _reseal(raw: bytes, header: Any, plen: int | None = None) -> bytes:
    """``raw``'s payload under a replaced header, with valid lengths and checksum."""
    from ttcore import format as fmt

    hlen = int.from_bytes(raw[12:16], "little")
    old_plen = int.from_bytes(raw[16:24], "little")
    start = -(-(24 + hlen) // 64) * 64
    payload = raw[start:start + old_plen]
    hb = header if isinstance(header, bytes) else json.dumps(header).encode()
    p = len(payload) if plen is None else plen
    body = (fmt.MAGIC + fmt.FORMAT_VERSION.to_bytes(4, "little") + len(hb).to_bytes(4, "little")
            + p.to_bytes(8, "little") + hb)
    body += bytes(-(-len(body) // 64) * 64 - len(body)) + payload
    return body + hashlib.sha256(body).digest()


def _paths_in(obj: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths_in(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:8]):
            yield from _paths_in(v, (*prefix, i))


def _mutate_header(rng: np.random.Generator, header: dict[str, Any]) -> tuple[Any, str]:
    h = copy.deepcopy(header)
    paths = [p for p in _paths_in(h) if p]
    where = paths[int(rng.integers(len(paths)))]
    parent = h
    for k in where[:-1]:
        parent = parent[k]
    how = int(rng.integers(3))
    if how == 0 and isinstance(parent, dict):
        del parent[where[-1]]
        return h, f"header {'/'.join(map(str, where))} removed"
    value = HOSTILE_VALUES[int(rng.integers(len(HOSTILE_VALUES)))]
    parent[where[-1]] = value
    return h, f"header {'/'.join(map(str, where))} = {value!r}"


def _header_of(raw: bytes) -> dict[str, Any]:
    hlen = int.from_bytes(raw[12:16], "little")
    return dict(json.loads(raw[24:24 + hlen]))


def _ttbtf_bytes(rng: np.random.Generator, src: Sources) -> tuple[bytes, str]:
    raw = src.ttbtf
    kind = int(rng.integers(6))
    if kind == 0:
        n = int(rng.integers(0, len(raw)))
        return raw[:n], f"truncated at {n}"
    if kind == 1:
        b = bytearray(raw)
        for _ in range(int(rng.integers(1, 5))):
            b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
        return bytes(b), "bits flipped"
    if kind == 2:
        return _reseal(raw, _header_of(raw), plen=int(rng.integers(0, 2**40))), "payload length"
    if kind == 3:
        tokens = [b"NaN", b"Infinity", b"1e999", b"[" * 2000, b"{\"a\":", b"\xff\xfe", b"null"]
        return _reseal(raw, tokens[int(rng.integers(len(tokens)))]), "non-JSON header"
    if kind == 4:
        hlen = int.from_bytes(raw[12:16], "little")
        start = -(-(24 + hlen) // 64) * 64
        b = bytearray(raw[:-32])
        for _ in range(int(rng.integers(1, 6))):
            b[start + int(rng.integers(len(b) - start))] = int(rng.integers(256))
        return bytes(b) + hashlib.sha256(bytes(b)).digest(), "payload bytes, re-signed"
    h, what = _mutate_header(rng, _header_of(raw))
    return _reseal(raw, h), what + ", re-signed"


def gen_ttbtf(rng: np.random.Generator, src: Sources, work: Path) -> Case:
    """A corrupt or re-signed ``.ttbtf`` given to ``info`` or ``decode``."""
    data, what = _ttbtf_bytes(rng, src)
    f = work / "in.ttbtf"
    f.write_bytes(data)
    out = work / "out" / ("slice.png" if rng.random() < 0.5 else "texels.csv")
    cmd = int(rng.integers(3))
    if cmd == 0:
        argv = ["info", str(f)] + (["--json"] if rng.random() < 0.5 else [])
        return Case("ttbtf", what, argv, [f])
    if out.suffix == ".png":
        v, l = (int(x) for x in rng.integers(-1, 4, 2))  # noqa: E741
        argv = ["decode", str(f), "--slice", f"{v},{l}", "-o", str(out)]
    else:
        idx = work / "idx.csv"
        idx.write_text("x,y,v,l\n" + "\n".join(",".join(str(int(t)) for t in
                       rng.integers(-1, 5, 4)) for _ in range(3)) + "\n", encoding="utf-8")
        argv = ["decode", str(f), "--texels", str(idx), "-o", str(out)]
    return Case("ttbtf", what, argv, [f], [out])


def _zip_mutation(rng: np.random.Generator, src: Sources, z: Path) -> str:
    names = list(src.names)
    kind = int(rng.integers(8))
    extra: list[tuple[zipfile.ZipInfo | str, bytes]] = []
    if kind == 0:
        k = int(rng.integers(1, 50))
        drop = set(rng.choice(len(names), k, replace=False).tolist())
        names = [n for i, n in enumerate(names) if i not in drop]
        what = f"{k} images missing"
    elif kind == 1:
        i, j = (int(x) for x in rng.choice(len(names), 2, replace=False))
        names[i] = names[j]
        what = "a duplicate name"
    elif kind == 2:
        i = int(rng.integers(len(names)))
        head, _, tail = names[i].partition("/")
        names[i] = f"{head}/{int(rng.integers(100000)):05d} {tail.split(' ', 1)[1]}"
        what = "a wrong running number"
    elif kind == 3:
        extra = [(rng.choice(["../", "../evil.jpg", "/abs.jpg", "C:/x.jpg", "a/../../b.jpg"]),
                  b"")]
        what = f"hostile entry {extra[0][0]}"
    elif kind == 4:
        info = zipfile.ZipInfo("zz/bomb.jpg")
        info.compress_type = zipfile.ZIP_DEFLATED
        extra = [(info, bytes(int(rng.integers(2, 40)) << 20))]
        what = "a highly compressed member"
    elif kind == 5:
        i = int(rng.integers(len(names)))
        names[i] = names[i].replace("tl", "tl9", 1)
        what = "an angle off the sampling"
    elif kind == 6:
        z.write_bytes(os.urandom(int(rng.integers(0, 4096))))
        return "random bytes"
    else:
        src.ubo_zip(z, names)
        raw = z.read_bytes()
        n = int(rng.integers(0, len(raw)))
        z.write_bytes(raw[:n])
        return f"archive truncated at {n}"
    src.ubo_zip(z, names, extra)
    return what


def gen_ubo_zip(rng: np.random.Generator, src: Sources, work: Path) -> Case:
    """A hostile UBO2003 archive given to ``info`` or ``compress``."""
    z = work / "material.zip"
    what = _zip_mutation(rng, src, z)
    if rng.random() < 0.4:
        return Case("ubo2003-zip", what, ["info", str(z)], [z])
    out = work / "out" / "m.ttbtf"
    return Case("ubo2003-zip", what, ["compress", str(z), "-o", str(out), "-q"], [z], [out])


def gen_ubo_folder(rng: np.random.Generator, src: Sources, work: Path,
                   base: Path) -> Case:
    """The unpacked skeleton (``base``, built once) with one reversible hostile change."""
    names = src.names
    victim = base / names[0 if rng.random() < 0.5 else int(rng.integers(len(names)))]
    kind = int(rng.integers(5))
    aside = work / "aside.jpg"
    shutil.move(victim, aside)
    if kind == 0:
        os.mkfifo(victim)
        what = "a FIFO named like an image"
    elif kind == 1:
        os.symlink(victim.name, victim)
        what = "a symbolic link loop"
    elif kind == 2:
        outside = work / "outside.jpg"
        outside.write_bytes(src.jpeg)
        os.symlink(outside, victim)
        what = "a link outside the folder"
    elif kind == 3:
        victim.mkdir()
        what = "a folder named like an image"
    else:
        what = "an image missing"

    def undo() -> None:
        if victim.is_dir() and not victim.is_symlink():
            victim.rmdir()
        elif os.path.lexists(victim):
            victim.unlink()
        shutil.move(aside, victim)

    out = work / "out" / "m.ttbtf"
    argv = (["info", str(base)] if rng.random() < 0.4
            else ["compress", str(base), "-o", str(out), "-q"])
    return Case("ubo2003-folder", what, argv, [base], [out], undo)


def _stack_mutation(rng: np.random.Generator, stack: Path) -> str:
    manifest = next(p for p in stack.iterdir() if p.name.startswith("manifest"))
    images = sorted(p for p in stack.iterdir() if p != manifest)
    kind = int(rng.integers(7))
    if kind == 0:
        text = manifest.read_text(encoding="utf-8")
        n = int(rng.integers(len(text)))
        manifest.write_text(text[:n], encoding="utf-8")
        return f"manifest truncated at {n}"
    if kind == 1:
        bad = ["nan", "inf", "-1e999", "1e20", "", "x", "[" * 5000, "\"\"", "-90"]
        text = manifest.read_text(encoding="utf-8")
        digits = [i for i, ch in enumerate(text) if ch.isdigit()]
        i = digits[int(rng.integers(len(digits)))]
        token = bad[int(rng.integers(len(bad)))]
        manifest.write_text(text[:i] + token + text[i + 1:], encoding="utf-8")
        return f"manifest value {token!r}"
    victim = images[int(rng.integers(len(images)))]
    if kind == 2:
        victim.unlink()
        os.mkfifo(victim)
        return "a FIFO image"
    if kind == 3:
        victim.unlink()
        return "an image missing"
    if kind == 4:
        raw = victim.read_bytes()
        victim.write_bytes(raw[: int(rng.integers(len(raw)))])
        return "a truncated image"
    if kind == 5:
        victim.unlink()
        os.symlink("../../../../etc/hostname", victim)
        return "an image linked outside"
    manifest.write_text("[" * 100000 if manifest.suffix == ".json" else "a," * 300000,
                        encoding="utf-8")
    return "a deep or huge manifest"


def gen_stack(rng: np.random.Generator, src: Sources, work: Path) -> Case:
    """A copy of an image stack with one hostile change, given to ``info`` or ``compress``."""
    base = src.root / ("stack_csv" if rng.random() < 0.5 else "stack_json")
    stack = work / "stack"
    shutil.copytree(base, stack)
    what = _stack_mutation(rng, stack)
    out = work / "out" / "s.ttbtf"
    argv = (["info", str(stack)] if rng.random() < 0.4
            else ["compress", str(stack), "-o", str(out), "-q"])
    return Case("stack", what, argv, [stack], [out])


def gen_misuse(rng: np.random.Generator, src: Sources, work: Path) -> Case:
    """The command line misused: bad values, outputs onto inputs or special files."""
    good = work / "good.ttbtf"
    good.write_bytes(src.ttbtf)
    stack = src.root / "stack_csv"
    out = work / "out" / "o.ttbtf"
    link = work / "out" / "dangling.ttbtf"
    choices: list[tuple[str, list[str], list[Path]]] = [
        ("-o onto the input", ["compress", str(good), "-o", str(good)], []),
        ("-o onto the input by another name",
         ["compress", str(good), "-o", str(work / "out" / ".." / "good.ttbtf")], []),
        ("-o /dev/null", ["compress", str(stack), "-o", "/dev/null", "-q"], []),
        ("-o a dangling link", ["compress", str(stack), "-o", str(link), "-q"], [link]),
        ("-o empty", ["compress", str(stack), "-o", ""], []),
        ("-o a long name", ["compress", str(stack), "-o", str(work / ("n" * 300))], []),
        ("-o in a missing folder", ["compress", str(stack), "-o", str(work / "no" / "x.ttbtf")],
         []),
        ("synth -o a folder", ["synth", "corduroy", "--size", "2", "-o", str(work / "out")], []),
    ]
    for flag in ("--eps", "--ranks", "--step", "--size", "--views", "--crop", "--order"):
        value = ["nan", "inf", "-1", "1e20", "0", "", "x", "1:2:0", "99999999999999999999",
                 "0:0,0:0", "x,y,x,v,l"][int(rng.integers(11))]
        choices.append((f"{flag} {value!r}", ["compress", str(stack), flag, value, "-o",
                                             str(out)], [out]))
    choices += [
        ("decode --slice huge", ["decode", str(good), "--slice", "1e20,0", "-o",
                                 str(work / "out" / "s.png")], [work / "out" / "s.png"]),
        ("bench --min-ratio nan", ["bench", "table1", "--min-ratio", "nan", "--out",
                                   str(work / "out" / "b")], [work / "out" / "b"]),
        ("an unknown option", ["info", str(good), "--frobnicate"], []),
        ("no such input", ["info", str(work / "missing.zip")], []),
    ]
    what, argv, outputs = choices[int(rng.integers(len(choices)))]
    if "dangling" in what:
        link.parent.mkdir(exist_ok=True)
        os.symlink(work / "nowhere", link)
    return Case("misuse", what, argv, [good, stack], outputs or [out])


# ---- running and checking ------------------------------------------------------------------


@contextlib.contextmanager
def _alarm(seconds: float) -> Iterator[None]:
    def fire(signum: int, frame: Any) -> None:
        raise CaseTimeout(f"no answer within {seconds:g} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run(case: Case, limit: float = TIME_LIMIT) -> Result:
    """Run ``case`` in this process; stdout is dropped, stderr kept."""
    from ttbtf_app.cli import main

    for o in case.outputs:
        o.parent.mkdir(parents=True, exist_ok=True)
    before = fingerprint(case.inputs)
    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    code: int | None = None
    problems: list[str] = []
    handlers = logging.root.handlers[:]
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), _alarm(limit):
            code = main(case.argv)
    except CaseTimeout as exc:
        problems.append(f"hang: {exc}")
    except BaseException as exc:  # noqa: BLE001 - anything escaping main is a finding
        problems.append(f"escaped main: {type(exc).__name__}: {exc}")
    finally:
        logging.root.handlers[:] = handlers   # main's basicConfig bound this case's stderr
    seconds = time.perf_counter() - t0
    res = Result(case, code, err.getvalue(), seconds, problems)
    try:
        problems += check(res, before)
    finally:
        if case.undo is not None:
            case.undo()
    return res


def check(res: Result, before: dict[str, str]) -> list[str]:
    """The promises at the border (module docstring) that ``res`` breaks."""
    case, problems = res.case, []
    lines = res.stderr.rstrip("\n").splitlines()
    if "Traceback" in res.stderr:
        problems.append("a traceback")
    if res.code not in (0, 2, None):
        problems.append(f"exit {res.code}: {lines[:1]}")
    if res.code == 2:
        errors = [n for n in lines if not n.startswith((" ", "\t"))
                  and not n.startswith("ttbtf: warning")]
        if len(errors) != 1 or not (errors[0].startswith("ttbtf: error:")
                                    or errors[0].startswith("usage:")
                                    or errors[0].startswith("ttbtf ")):
            problems.append(f"not one error line: {lines[:4]}")
        elif len(errors[0]) > 400:
            problems.append(f"a {len(errors[0])}-character first line")
    if res.code != 0:
        for o in case.outputs:
            if o.exists() and not o.is_symlink():
                problems.append(f"output left: {o.name}")
    folders = {o.parent for o in case.outputs} | {p.parent for p in case.inputs}
    for folder in folders:
        if folder.is_dir():
            left = [p.name for p in folder.iterdir() if ".ttbtf-" in p.name
                    or p.name.endswith(".tmp") or ".tmp." in p.name]
            if left:
                problems.append(f"temporary files left: {left}")
    if fingerprint(case.inputs) != before:
        problems.append("an input changed")
    return problems


GENERATORS = {"ttbtf": gen_ttbtf, "ubo2003-zip": gen_ubo_zip, "stack": gen_stack,
              "misuse": gen_misuse}


def cases(root: Path, n: int, seed: int, limit: float = TIME_LIMIT,
          folder_share: float = 0.1) -> Iterator[Result]:
    """``n`` cases from every generator in turn (seeded), each in a fresh work folder;
    yields each result as soon as its case has run (so a run stopped early has counts)."""
    src = Sources(root / "sources").build()
    ubo = src.ubo_folder(root / "ubo_folder" / "material")
    rng = np.random.default_rng(seed)
    kinds = list(GENERATORS)
    for i in range(n):
        work = root / f"case{i:05d}"
        work.mkdir()
        if rng.random() < folder_share:
            case = gen_ubo_folder(rng, src, work, ubo)
        else:
            case = GENERATORS[kinds[i % len(kinds)]](rng, src, work)
        result = run(case, limit)
        shutil.rmtree(work, ignore_errors=True)
        yield result


def campaign(root: Path, n: int, seed: int, limit: float = TIME_LIMIT,
             folder_share: float = 0.1) -> list[Result]:
    """All results of :func:`cases`."""
    return list(cases(root, n, seed, limit, folder_share))


if __name__ == "__main__":  # pragma: no cover - a quick look: python tests/fuzzing.py N
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        rs = campaign(Path(tmp), int(sys.argv[1]) if len(sys.argv) > 1 else 40, 0)
        for r in rs:
            if r.problems:
                print(r.case.kind, r.case.what, r.case.argv, r.problems, r.stderr[:300])
        print(len(rs), "cases,", sum(bool(r.problems) for r in rs), "with problems")
