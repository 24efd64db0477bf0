"""The cache of generated (lambdified) functions: the same function from its stored source, a new file for a
new key, a damaged file made again, nothing stored that would not compile to the same function."""

import json
import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

from flexlink.base import generated

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXLINK_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def lambdified():
    x, y = sp.symbols("x y")
    return sp.lambdify([x, y], sp.sin(x) * y + sp.cos(x + y) ** 2 / 3, "math", cse=True)


def never():
    raise AssertionError("make() was called although the source is cached")


def test_the_stored_source_gives_the_same_function(cache):
    fn = generated.cached(["a key"], lambdified, vars(math))
    files = list(cache.glob("lambdified-*.json"))
    assert len(files) == 1
    again = generated.cached(["a key"], never, vars(math))
    assert again is not fn
    for x, y in np.random.default_rng(0).uniform(-3, 3, (50, 2)):
        assert again(x, y) == fn(x, y)  # the same operations: the same numbers, to the last bit


def test_a_use_is_recorded_for_the_size_limit(cache):
    # the compile cache removes the least recently used entries first: a hit sets the file's time to now
    generated.cached(["a key"], lambdified, vars(math))
    (file,) = cache.glob("lambdified-*.json")
    os.utime(file, (1e9, 1e9))  # used in 2001
    generated.cached(["a key"], never, vars(math))
    assert file.stat().st_mtime > 1.5e9


def test_another_key_makes_another_file(cache):
    generated.cached(["one"], lambdified, vars(math))
    generated.cached(["two"], lambdified, vars(math))
    assert len(list(cache.glob("lambdified-*.json"))) == 2


@pytest.mark.parametrize("damage", ["not json", json.dumps({"name": "f", "source": "def f(:"}), "{}"])
def test_a_damaged_file_is_made_again(cache, damage):
    generated.cached(["key"], lambdified, vars(math))
    (file,) = cache.glob("lambdified-*.json")
    file.write_text(damage)
    calls = []
    fn = generated.cached(["key"], lambda: calls.append(1) or lambdified(), vars(math))
    assert calls == [1] and fn(0.5, 2.0) == lambdified()(0.5, 2.0)
    assert generated.cached(["key"], never, vars(math))(0.5, 2.0) == fn(0.5, 2.0)


def test_a_function_bound_to_other_objects_is_not_stored(cache):
    namespace = {**vars(math), "sin": np.sin}  # not what lambdify bound
    fn = generated.cached(["key"], lambdified, namespace)
    assert fn(0.5, 2.0) == lambdified()(0.5, 2.0)  # what make() returned
    assert not cache.exists() or not list(cache.glob("lambdified-*.json"))


def test_an_unwritable_folder_only_costs_the_generation(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("FLEXLINK_CACHE", str(blocker / "cache"))
    assert generated.cached(["key"], lambdified, vars(math))(0.5, 2.0) == lambdified()(0.5, 2.0)


MODEL = """
import sys
import numpy as np
import dynamics, equilibrium
(x1, u1), (x2, u2) = equilibrium.equilibria(dynamics.PARAMETER_SETS[2])
m = dynamics.model(dynamics.PARAMETER_SETS[2])
out = [x1, [u1], x2, [u2]] + [np.ravel(f(np.array([0.3, -0.2, 0.5, 0.1]), 1.2)) for f in (m.step, m.f_ct)]
out += [np.ravel(a) for a in m.jac(np.array([0.3, -0.2, 0.5, 0.1]), 1.2)]
print("sympy" in sys.modules, np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in out]).tobytes().hex())
"""


def test_a_start_with_a_warm_cache_imports_no_sympy_and_builds_the_same_model(tmp_path):
    env = {"FLEXLINK_CACHE": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin"}
    runs = [subprocess.run([sys.executable, "-c", MODEL], cwd=ROOT, env=env, capture_output=True, text=True,
                           check=True).stdout.split() for _ in range(2)]
    assert runs[0][0] == "True" and runs[1][0] == "False"  # derived with SymPy once, then from the cache
    assert runs[0][1] == runs[1][1]  # the equilibria and the model's functions, bit for bit
