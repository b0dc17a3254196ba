"""mypy over ttcore and ttbtf_app with the configuration in pyproject.toml ([tool.mypy]).

``py.typed`` is shipped, so the annotations are a promise to users' type checkers: every
module is checked (no ``ignore_errors`` override) and every ``# type: ignore`` names its code.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _mypy(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mypy", *args], cwd=ROOT, capture_output=True,
                          text=True, check=False, timeout=900)


@pytest.fixture(scope="module")
def mypy_available():
    pytest.importorskip("mypy", reason="mypy is in the test extra: pip install -e '.[test]'")


def test_ttcore_and_the_app_type_check(mypy_available):
    r = _mypy()   # files and options from [tool.mypy]
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_the_check_sees_a_type_error(mypy_available, tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from ttcore.codec.result import check_storage\n"
                   "n: int = check_storage('float16')\n", encoding="utf-8")
    r = _mypy(str(bad))
    assert r.returncode == 1 and "Incompatible types in assignment" in r.stdout, r.stdout


def test_no_module_is_excused_and_every_ignore_is_targeted():
    tomllib = pytest.importorskip("tomllib")
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    excused = [o["module"] for o in cfg["tool"]["mypy"].get("overrides", [])
               if o.get("ignore_errors")]
    assert not excused, f"modules not type-checked: {excused}"
    blanket = [f"{p.relative_to(ROOT)}:{n}" for pkg in ("ttcore", "ttbtf_app")
               for p in sorted((ROOT / pkg).rglob("*.py"))
               for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
               if re.search(r"#\s*type:\s*ignore(?!\[)", line)]
    assert not blanket, f"'# type: ignore' without an error code: {blanket}"
