"""The project's entry points agree with each other."""

import ast
import importlib.metadata
import pathlib
import re
import sys
import tomllib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def quickstart_commands():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quickstart", 1)[1]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_quickstart_has_the_pipeline_the_tests_and_the_explorer():
    commands = quickstart_commands()
    assert len(commands) == 3, commands
    assert all("requirements.txt" in command for command in commands)
    assert "run_all.py" in commands[0] and "pytest" in commands[1]
    assert commands[2].endswith(".venv/bin/python explore.py")


def test_the_quickstarts_explorer_command_exists_and_explains_itself(capsys):
    import explore

    with pytest.raises(SystemExit) as stop:
        explore.main(["--help"])
    out = capsys.readouterr().out
    assert stop.value.code == 0
    assert all(flag in out for flag in ("--port", "--host", "--allow-remote", "--no-browser"))


def test_ci_runs_the_readme_test_command():
    ci_lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert quickstart_commands()[1] in ci_lines


def _requirements(text_lines):
    """``{distribution name (normalized): specifier}`` of requirement lines."""
    out = {}
    for line in text_lines:
        line = line.split("#", 1)[0].strip()
        if line:
            name = re.split(r"[<>=!~\[ ]", line, maxsplit=1)[0]
            out[re.sub(r"[-_.]+", "-", name).lower()] = line[len(name):].strip()
    return out


def test_requirements_have_lower_bounds_and_cover_every_third_party_import():
    requirements = _requirements((ROOT / "requirements.txt").read_text().splitlines())
    assert all(">=" in spec for spec in requirements.values()), requirements
    # every module the project's code and tests import from outside the standard library and the project
    # is provided by a distribution that requirements.txt names
    provided = importlib.metadata.packages_distributions()
    missing = {}
    for module in sorted(_third_party_imports()):
        dists = {re.sub(r"[-_.]+", "-", d).lower() for d in provided.get(module, [])}
        if not dists & set(requirements):
            missing[module] = sorted(dists)
    assert not missing, f"imported but not in requirements.txt: {missing}"


def _third_party_imports():
    local = {p.stem for p in ROOT.glob("*.py")} | {"flexlink", "tests", "benchmarks", "conftest", "reference",
                                                   "served", "headless", "browsing"}
    found = set()
    for path in [*ROOT.glob("*.py"), *ROOT.glob("flexlink/**/*.py"), *ROOT.glob("tests/**/*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return {m for m in found - local if m not in sys.stdlib_module_names}


def test_pyproject_installs_the_course_files_and_the_runtime_requirements():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    root_modules = {p.stem for p in ROOT.glob("*.py")}
    assert set(project["tool"]["setuptools"]["py-modules"]) == root_modules
    # the runtime's dependencies are requirements.txt's, with the same lower bounds
    runtime = _requirements(project["project"]["dependencies"])
    requirements = _requirements((ROOT / "requirements.txt").read_text().splitlines())
    assert {name: requirements.get(name) for name in runtime} == runtime
    assert {"numpy", "sympy", "casadi", "matplotlib", "pillow"} <= set(runtime)
    assert project["tool"]["setuptools"]["package-data"]["flexlink.explorer"] == ["static/*"]


def test_the_readme_is_short_and_its_links_and_those_of_the_docs_exist():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)", page.read_text()):
            if not target.startswith(("http://", "https://")):
                assert (page.parent / target).exists(), f"{page.relative_to(ROOT)} links a missing {target}"
    assert not re.search(r"slower day|later run|earlier run", readme)  # no dated figures in the README
