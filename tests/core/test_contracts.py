"""Import contracts (import-linter, configured in pyproject.toml) and the module graph.

- the decompositions import nothing from btf, codec or format; the linear-algebra layer
  nothing from the decompositions up; ttcore's layers only import downwards;
- ttcore imports no Qt, VTK, pyvista or matplotlib;
- the app imports ttcore only through its public modules;
- there is no import cycle in ttcore or the app (a strongly connected component of the
  module graph, function-level imports included, ``if TYPE_CHECKING:`` ones aside).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _lint(config: Path | None = None) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command;"
           " sys.exit(lint_imports_command())", "--no-cache"]
    if config is not None:
        cmd += ["--config", str(config)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)


def test_import_contracts_are_kept():
    run = _lint()
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 broken" in run.stdout


def test_a_broken_contract_is_reported(tmp_path):
    # the guard itself must be able to fail: the codec does import the btf package
    cfg = tmp_path / "broken.toml"
    cfg.write_text('[tool.importlinter]\nroot_package = "ttcore"\n\n'
                   '[[tool.importlinter.contracts]]\nname = "codec without btf"\n'
                   'type = "forbidden"\nsource_modules = ["ttcore.codec"]\n'
                   'forbidden_modules = ["ttcore.btf"]\n', encoding="utf-8")
    run = _lint(cfg)
    assert run.returncode != 0 and "BROKEN" in run.stdout


def _cycles(graph: grimp.ImportGraph, modules: set[str]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root) & modules)))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(
                        graph.find_modules_directly_imported_by(child) & modules))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph("ttcore", "ttbtf_app", exclude_type_checking_imports=True,
                             cache_dir=None)


def test_no_import_cycle_in_ttcore_or_the_app(graph):
    modules = set(graph.modules)
    assert _cycles(graph, modules) == []


@pytest.mark.parametrize(("importer", "imported"), [
    ("ttcore.linalg.norms", "ttcore.codec.result"),
    ("ttbtf_app.cli.common", "ttbtf_app.cli.run"),     # run imports common (through parser)
])
def test_the_cycle_finder_finds_a_cycle(graph, importer, imported):
    graph.add_import(importer=importer, imported=imported)
    try:
        found = _cycles(graph, set(graph.modules))
    finally:
        graph.remove_import(importer=importer, imported=imported)
    assert any(importer in c and imported in c for c in found)


# ---- sizes ---------------------------------------------------------------------------------

MAX_FILE_LINES = 700
MAX_FUNCTION_LINES = 100
#: Product code held to the sizes.
SIZED = ["ttcore", "ttbtf_app"]


def _long_pieces(roots: list[str]) -> list[str]:
    """Files over the line limit and functions over theirs whose docstring does not say
    why ("long because ...")."""
    out = []
    for root in roots:
        for path in sorted((ROOT / root).rglob("*.py")):
            src = path.read_text(encoding="utf-8")
            rel = path.relative_to(ROOT)
            if src.count("\n") > MAX_FILE_LINES:
                out.append(f"{rel}: {src.count(chr(10))} lines")
            for node in ast.walk(ast.parse(src)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                    doc = (ast.get_docstring(node) or "").lower()
                    if n > MAX_FUNCTION_LINES and "long because" not in doc:
                        out.append(f"{rel}:{node.lineno} {node.name}(): {n} lines")
    return out


def test_product_code_comes_in_small_pieces():
    assert _long_pieces(SIZED) == []


def test_the_size_check_sees_a_long_function(tmp_path, monkeypatch):
    body = "\n".join(f"    x{k} = {k}" for k in range(MAX_FUNCTION_LINES + 1))
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text(f"def f():\n{body}\n", encoding="utf-8")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert any("f()" in p for p in _long_pieces(["pkg"]))


# ---- the registry of methods -----------------------------------------------------------------


def _own_packages() -> dict[str, Path]:
    """Each registered method's own package: the one that holds its decomposition class."""
    import ttcore
    from ttcore import methods

    del ttcore  # imported so every method is registered
    out = {}
    for m in methods.all_methods():
        module = m.decomposition.__module__.split(".")
        out[m.name] = ROOT.joinpath(*module[:-1])
    return out


def _method_names_outside(roots: list[str], own: dict[str, Path]) -> list[str]:
    """String constants equal to a registered method's name or label in product modules
    outside that method's own package (``__all__`` lists, which name functions, aside)."""
    from ttcore import methods

    words = {}
    for m in methods.all_methods():
        for w in {m.name, m.label, m.short, m.table_name}:
            words[w] = m.name
    out = []
    for root in roots:
        for path in sorted((ROOT / root).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            exports = {id(n) for node in ast.walk(tree) if isinstance(node, ast.Assign)
                       and any(isinstance(t, ast.Name) and t.id == "__all__"
                               for t in node.targets) for n in ast.walk(node.value)}
            for node in ast.walk(tree):
                if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                        and node.value in words and id(node) not in exports \
                        and own[words[node.value]] not in path.parents:
                    out.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.value!r}")
    return out


def test_no_module_outside_a_methods_own_package_names_it():
    # the rest reads ttcore.methods (names, labels, parameters, hooks)
    assert _method_names_outside(SIZED, _own_packages()) == []


def test_the_name_check_sees_a_method_named(tmp_path, monkeypatch):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text('__all__ = ["tucker"]\n'
                                           'def f(m):\n    return m == "tucker"\n',
                                           encoding="utf-8")
    own = _own_packages()
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert _method_names_outside(["pkg"], own) == ["pkg/m.py:3 'tucker'"]
