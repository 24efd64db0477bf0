"""The project's entry points agree with each other."""

import pathlib
import re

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


def test_requirements_have_lower_bounds():
    lines = [line for line in (ROOT / "requirements.txt").read_text().splitlines() if line.strip()]
    names = {re.split(r"[<>=\[]", line)[0].lower() for line in lines}
    assert names == {"numpy", "sympy", "casadi", "matplotlib", "pillow", "scipy", "pytest", "pytest-xdist",
                     "selenium", "dask"}
    assert all(">=" in line for line in lines)
