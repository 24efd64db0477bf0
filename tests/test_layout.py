"""The architecture holds: each layer imports only the layers below it, no function is too long, and the
root holds only the course's files and the scripts (docs/architecture.md)."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CORE = ("dynamics", "equilibrium", "reference_curve", "cost", "ltv_solver_LQR", "solver_MPC")
SCRIPTS = ("main_task1", "main_task2", "main_task3", "main_task4", "main_task5", "main_studies", "run_all",
           "explore")
LEVELS = {"flexlink.base": 0, "core": 1, "flexlink.solvers": 2, "flexlink.loop": 3, "flexlink.app": 4,
          "flexlink.present": 5, "flexlink.cli": 6, "flexlink.cache": 6, "flexlink.explorer": 7, "script": 8}
MAX_LINES = 60  # of code in one function, without its docstring, comments and blank lines


def layer(module):
    """The layer of a project module's dotted name, or None for a module of another package."""
    top = module.split(".")[0]
    if top in CORE:
        return "core"
    if top in SCRIPTS:
        return "script"
    if top == "flexlink":
        parts = module.split(".")
        return ".".join(parts[:2]) if len(parts) > 1 else "flexlink"
    return None


def project_files(root=ROOT):
    files = [p for p in root.glob("*.py")] + sorted((root / "flexlink").rglob("*.py"))
    return [p for p in files if p.name != "__init__.py" or p.parent != root]


def module_name(path, root=ROOT):
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports(path):
    """Every module that ``path`` imports, at the top or inside functions, as dotted names."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:  # "from flexlink.app import config" imports flexlink.app.config
                yield f"{node.module}.{alias.name}" if layer(f"{node.module}.{alias.name}") else node.module, \
                    node.lineno


def violations(root=ROOT):
    """``path:line (layer) imports name (layer)`` for every import of the tree at ``root`` that goes up."""
    broken = []
    for path in project_files(root):
        own = layer(module_name(path, root))
        for name, line in imports(path):
            other = layer(name)
            if other is None or other == "flexlink" or own is None:
                continue
            if LEVELS[other] > LEVELS[own] or (own != "script" and other == "script"):
                broken.append(f"{path.relative_to(root)}:{line} ({own}) imports {name} ({other})")
    return broken


def test_every_import_goes_down_the_layers():
    assert violations() == []


def test_the_rule_itself_catches_an_upward_import(tmp_path):
    files = {
        "dynamics.py": "import numpy as np\nfrom flexlink.base import errors\nfrom flexlink.app import config\n",
        "flexlink/solvers/fast.py": "import dynamics\n\n\ndef f():\n    import flexlink.present.style\n",
        "flexlink/loop/ok.py": "from flexlink.solvers import fast\nfrom flexlink.loop import other\n",
        "flexlink/app/calls_a_script.py": "import main_task2\n",
        "main_task2.py": "from flexlink import cli\nimport run_all\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert sorted(violations(tmp_path)) == [
        "dynamics.py:3 (core) imports flexlink.app.config (flexlink.app)",
        "flexlink/app/calls_a_script.py:1 (flexlink.app) imports main_task2 (script)",
        "flexlink/solvers/fast.py:5 (flexlink.solvers) imports flexlink.present.style (flexlink.present)",
    ]


def code_lines(node, source_lines):
    """Lines of code of a function: without its docstring, comments and blank lines."""
    body = node.body
    start = body[0].end_lineno + 1 if (body and isinstance(body[0], ast.Expr)
                                       and isinstance(body[0].value, ast.Constant)
                                       and isinstance(body[0].value.value, str)) else body[0].lineno
    lines = source_lines[start - 1 : node.end_lineno]
    return sum(1 for line in lines if line.strip() and not line.strip().startswith("#"))


def functions():
    for path in project_files():
        source = path.read_text()
        lines = source.splitlines()
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield f"{path.relative_to(ROOT)}:{node.lineno} {node.name}", code_lines(node, lines)


def test_no_function_is_longer_than_a_screen():
    long = sorted((n, name) for name, n in functions() if n > MAX_LINES)
    assert long == []


def test_the_root_holds_only_the_course_files_and_the_scripts():
    names = {p.stem for p in ROOT.glob("*.py")}
    assert names <= set(CORE) | set(SCRIPTS), sorted(names - set(CORE) - set(SCRIPTS))
    assert set(CORE) <= names


@pytest.mark.parametrize("core", CORE)
def test_the_core_files_import_only_the_base_and_each_other(core):
    path = ROOT / f"{core}.py"
    for name, line in imports(path):
        if layer(name) is not None:
            assert layer(name) in ("core", "flexlink.base"), f"{core}.py:{line} imports {name}"


LIBRARY_TESTS = ("base", "core", "solvers", "loop", "app", "present")  # the tests of the layers below the front ends


@pytest.mark.parametrize("folder", LIBRARY_TESTS)
def test_no_test_of_a_library_layer_imports_a_script(folder):
    # (the explorer's tests may: they check that the page's numbers equal the command line's; tests/e2e runs them)
    found = [f"{path.relative_to(ROOT)}:{line} imports {name}"
             for path in sorted((ROOT / "tests" / folder).rglob("*.py")) for name, line in imports(path)
             if layer(name) == "script"]
    assert found == []


def test_no_module_is_longer_than_500_lines():
    long = sorted((len(p.read_text().splitlines()), str(p.relative_to(ROOT))) for p in project_files()
                  if len(p.read_text().splitlines()) > 500)
    assert long == []
