"""ttcore must never pull in a GUI or plotting library."""

import json
import subprocess
import sys

FORBIDDEN = ["qtpy", "PySide6", "vtk", "vtkmodules", "pyvista", "pyvistaqt", "matplotlib",
             "superqt"]


def _loaded_after(statement: str) -> list[str]:
    code = (
        f"import sys, json\n{statement}\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_ttcore_imports_no_gui_library():
    assert _loaded_after("import ttcore, ttcore.decompositions, ttcore.metrics") == []


def test_every_ttcore_module_imports_no_gui_library():
    stmt = (
        "import pkgutil, importlib, ttcore\n"
        "for m in pkgutil.walk_packages(ttcore.__path__, 'ttcore.'):\n"
        "    importlib.import_module(m.name)"
    )
    assert _loaded_after(stmt) == []


def test_cli_imports_no_gui_library():
    assert _loaded_after("import ttbtf_app.cli") == []


def test_guard_detects_a_gui_import():
    # the guard itself must be able to fail
    assert "matplotlib" in _loaded_after("import matplotlib")
