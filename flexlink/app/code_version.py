"""Which code made a result: the source of every module its computation imports, and the numerical packages.

A result file stores ``code``, the JSON of ``record(kind)``: a hash of the source of each project module that
the kind's computation imports, directly or through others (``ROOTS``, followed through every ``import`` of
the project's own modules, function-local ones included), and the versions of the packages that compute
(``PACKAGES``); what a kind's roots import only for another kind is left out (``NOT_RUN``). A reader
recomputes a file whose record differs and says why (``changed``): "the code of solver_MPC changed", "casadi
3.8.2, not 3.7.0". The presentation layer, the command line and the explorer sit above ``app`` and are never
imported by a computation, so a change there recomputes nothing.
"""

import ast
import functools
import hashlib
import importlib.metadata
import importlib.util
import json

ROOTS = {  # the modules whose functions compute each kind of result
    "trajectory": ("flexlink.app.optimal_trajectory",),  # Tasks 1 and 2
    "tracking": ("flexlink.app.runs",),  # Task 3
    "mpc": ("flexlink.app.runs",),  # Task 4
    # the studies, the attraction study and the basins, Task 4's cases, the weight study
    "study": ("flexlink.app.studies", "flexlink.app.regions", "flexlink.app.cases", "flexlink.app.weight_study"),
}
# modules a kind's roots import for the other kinds only: not followed (tests/app/test_code_version.py runs
# Task 3 and checks that none of their code executes)
NOT_RUN = {"tracking": ("solver_MPC", "flexlink.solvers.nmpc")}
PACKAGES = ("numpy", "casadi", "sympy")
_PROJECT = ("flexlink", "dynamics", "equilibrium", "reference_curve", "cost", "ltv_solver_LQR", "solver_MPC")


def _origin(name):
    """The source file of the module ``name``, or ``None`` when it is no module (a name inside a package)."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    return spec.origin if spec is not None and spec.origin and spec.origin.endswith(".py") else None


def _imports(name, path):
    """The project modules that the source of module ``name`` at ``path`` imports."""
    with open(path, "rb") as fh:
        tree = ast.parse(fh.read())
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # a relative import
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}  # "from flexlink.app import config"
    return {m for m in found if m.split(".")[0] in _PROJECT and _origin(m) is not None}


@functools.lru_cache(maxsize=None)
def modules(kind):
    """``{module: source file}`` of everything the computation of ``kind`` imports of the project."""
    todo, seen, skip = list(ROOTS[kind]), {}, set(NOT_RUN.get(kind, ()))
    while todo:
        name = todo.pop()
        if name in seen or name in skip:
            continue
        seen[name] = _origin(name)
        todo.extend(_imports(name, seen[name]) - set(seen))
    return dict(sorted(seen.items()))


@functools.lru_cache(maxsize=None)
def source_hash(path):
    """The SHA-256 (16 hex digits) of a source file's bytes."""
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()[:16]


def record(kind):
    """What a result of ``kind`` stores of the code that made it: ``{"modules": {name: hash}, "packages":
    {name: version}}``."""
    return {"modules": {name: source_hash(path) for name, path in modules(kind).items()},
            "packages": {name: importlib.metadata.version(name) for name in PACKAGES}}


def record_json(kind):
    return json.dumps(record(kind), sort_keys=True, separators=(",", ":"))


def changed(stored_json, kind):
    """Why the code of a stored result differs from the current one (one phrase), or ``None``."""
    try:
        stored = json.loads(stored_json)
        old_modules, old_packages = dict(stored["modules"]), dict(stored["packages"])
    except (ValueError, TypeError, KeyError):
        return "stores no readable record of its code"
    now = record(kind)
    for name, version in now["packages"].items():
        if old_packages.get(name) != version:
            return f"was computed with {name} {old_packages.get(name, 'unknown')}, not {version}"
    differ = [name for name in sorted(set(now["modules"]) | set(old_modules))
              if now["modules"].get(name) != old_modules.get(name)]
    if differ:
        names = ", ".join(differ[:3]) + (f" and {len(differ) - 3} more" if len(differ) > 3 else "")
        return f"the code of {names} changed since it was computed"
    return None
