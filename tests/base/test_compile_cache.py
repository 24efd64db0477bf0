"""The compile cache's size limit: the least recently used entries go, safely while another process uses
them; recent entries, temporaries and foreign files stay; ``python -m flexlink.cache`` shows and clears."""

import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest

from flexlink import cache as cache_cli
from flexlink.base import compile_cache, fastcall, generated
from flexlink.base.errors import InputError

ROOT = pathlib.Path(__file__).resolve().parents[2]
needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
N = 50  # stages of the test kernels: map(N + i) for kernel i, all of one size

# Loads kernel 0 (a cache hit), says "ready", and when told goes on: it evaluates the library it has loaded
# (removed from the cache meanwhile), then asks fastcall for the kernel again (compiled once more).
USER = """
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from test_compile_cache import kernel, N
from flexlink.base import fastcall
x = np.linspace(0.5, 1.5, N)
loaded = fastcall.compiled(kernel(0))
first = np.array(loaded(x)).ravel().tolist()
print(json.dumps([loaded.class_name(), first]), flush=True)
sys.stdin.readline()
again = np.array(loaded(x)).ravel().tolist()
reloaded = fastcall.compiled(kernel(0))
print(json.dumps([again, reloaded.class_name(), np.array(reloaded(x)).ravel().tolist()]), flush=True)
"""


def lambdified():
    import sympy as sp

    a = sp.Symbol("a")
    return sp.lambdify([a], sp.sin(a) * a, "math")


def kernel(i):
    x = ca.SX.sym("x")
    return ca.Function("f", [x], [ca.sin(x) * x]).map(N + i)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("FLEXLINK_CACHE", str(folder))
    for name in ("FLEXLINK_JIT", "CC", "FLEXLINK_CACHE_MAX_MB"):
        monkeypatch.delenv(name, raising=False)
    compile_cache.reset_for_tests()
    yield folder
    compile_cache.reset_for_tests()


def age(path, seconds):
    """Set the last use of ``path`` to ``seconds`` ago."""
    t = time.time() - seconds
    os.utime(path, (t, t))


def names(folder):
    return sorted(p.name for p in folder.iterdir())


@needs_cc
def test_the_least_recently_used_go_while_a_second_process_uses_one(cache, monkeypatch):
    x = np.linspace(0.5, 1.5, N)
    libraries = []
    for i in range(4):
        assert fastcall.compiled(kernel(i)).class_name() == "External"
        libraries.append(max(cache.glob("*.so"), key=lambda p: p.stat().st_mtime_ns))
    assert len(set(libraries)) == 4
    source = generated.cached(["a key"], lambdified, vars(math))
    assert source(0.5) == math.sin(0.5) * 0.5
    (json_file,) = cache.glob("lambdified-*.json")
    user = subprocess.Popen([sys.executable, "-c", USER, str(pathlib.Path(__file__).parent)], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        name, first = json.loads(user.stdout.readline())
        assert name == "External"  # kernel 0 loaded from the cache, not compiled again: no new file
        assert len(list(cache.glob("*.so"))) == 4
        # the uses, oldest first: kernel 0 (as if the second process had loaded it an hour ago), the
        # generated source, kernels 1, 2, 3
        for seconds, path in zip((3600, 3000, 2400, 1800, 1200), [libraries[0], json_file, *libraries[1:]]):
            age(path, seconds)
        size = libraries[3].stat().st_size
        # room for three kernels and a half: adding a fifth must remove kernel 0, the source and kernel 1
        monkeypatch.setenv("FLEXLINK_CACHE_MAX_MB", str(3.5 * size / 1e6))
        assert fastcall.compiled(kernel(4)).class_name() == "External"
        remaining = sorted(cache.glob("*.so"))
        assert libraries[0] not in remaining and libraries[1] not in remaining and not json_file.exists()
        assert libraries[2] in remaining and libraries[3] in remaining and len(remaining) == 3
        assert sum(p.stat().st_size for p in cache.iterdir()) <= 3.5 * size
        out, err = user.communicate("go\n", timeout=120)
    finally:
        user.kill()
        user.wait()
    assert user.returncode == 0, err
    again, reloaded_name, reloaded = json.loads(out)
    expected = (np.sin(x) * x).tolist()
    # the removed library still runs where it was loaded; asked again, it is compiled again
    assert np.allclose(first, expected, rtol=1e-15) and again == first
    assert reloaded_name == "External" and reloaded == first
    assert "compiling kernels to C" in err


def entry(folder, name, size, seconds_ago):
    path = folder / name
    path.write_bytes(b"\0" * size)
    age(path, seconds_ago)
    return path


def test_recent_entries_temporaries_and_foreign_files_stay(cache, monkeypatch):
    cache.mkdir()
    old = [entry(cache, f"k{i}_{i:020x}.so", 1000, 600 - i) for i in range(3)]
    recent = entry(cache, f"k9_{9:020x}.so", 1000, compile_cache.GRACE_S / 2)  # perhaps about to be loaded
    tmp = entry(cache, ".tmp-k5_abc.c", 500, 600)  # a compile under way: counted, not removed
    foreign = entry(cache, "notes.txt", 10**6, 10**5)  # not the cache's: neither counted nor removed
    monkeypatch.setenv("FLEXLINK_CACHE_MAX_MB", "0.0025")  # 2500 bytes: the recent one, the tmp, one old
    removed = compile_cache.trim(cache)
    assert removed == old[:2]  # the two least recently used
    assert names(cache) == sorted(p.name for p in (old[2], recent, tmp, foreign))
    monkeypatch.setenv("FLEXLINK_CACHE_MAX_MB", "0")
    assert compile_cache.trim(cache, keep=[old[2]]) == []  # kept by its writer, the rest recent
    assert compile_cache.trim(cache) == [old[2]]
    assert names(cache) == sorted(p.name for p in (recent, tmp, foreign))


@pytest.mark.parametrize("value", ["abc", "-1", "nan", "inf"])
def test_a_bad_limit_is_refused_naming_the_variable(cache, monkeypatch, value):
    monkeypatch.setenv("FLEXLINK_CACHE_MAX_MB", value)
    with pytest.raises(InputError, match=f"FLEXLINK_CACHE_MAX_MB must be a non-negative number.*{value}"):
        fastcall.compiled(kernel(0))
    assert cache_cli.main([]) == 2


def test_the_command_shows_and_clears_the_cache(cache, monkeypatch, capsys):
    cache.mkdir()
    for i in range(3):
        entry(cache, f"k{i}_{i:020x}.so", 2 * 10**5, 3600 * (i + 1))
    entry(cache, f"lambdified-{7:020x}.json", 10**5, 60)
    young_tmp = entry(cache, ".tmp-k5_abc.c", 10**5, 10)
    entry(cache, ".tmp-k6_def.c", 10**5, 2 * 3600)  # of a killed compile
    foreign = entry(cache, "notes.txt", 10, 0)
    monkeypatch.setenv("FLEXLINK_CACHE_MAX_MB", "2")
    assert cache_cli.main([]) == 0
    out = capsys.readouterr().out
    assert f"compile cache: {cache}" in out and "size 0.9 MB of at most 2.0 MB" in out
    assert "3 compiled libraries (0.6 MB), 1 generated sources (0.1 MB), 2 temporaries of compiles (0.2 MB)" in out
    assert f"the oldest 3 h ago (k2_{2:020x}.so)" in out
    assert cache_cli.main(["--clear"]) == 0
    assert capsys.readouterr().out == f"removed 0.8 MB from {cache}\n"
    assert names(cache) == sorted([young_tmp.name, foreign.name])
    with pytest.raises(SystemExit) as exit_:
        cache_cli.main(["--clear", "extra"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_the_module_runs_with_exit_status_2_for_a_usage_mistake(cache):
    done = subprocess.run([sys.executable, "-m", "flexlink.cache", "--no-such-flag"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == ["python -m flexlink.cache: error: unrecognized arguments: --no-such-flag"]


def test_an_entry_rebuilt_or_used_after_the_listing_is_not_removed(cache, monkeypatch):
    # another process may rename a rebuilt library into the same name, or touch one to load it, between a
    # trim's listing and its removal: the trim looks again just before removing, and spares it
    cache.mkdir()
    rebuilt = entry(cache, f"k1_{1:020x}.so", 1000, 600)
    used = entry(cache, f"k2_{2:020x}.so", 1000, 500)
    gone = entry(cache, f"k3_{3:020x}.so", 1000, 400)
    stale = compile_cache._listing(cache)
    replacement = entry(cache, "rebuilt.tmp", 1000, 600)
    os.replace(replacement, rebuilt)  # a new file under the old name, with the old time
    age(used, 300)  # used since the listing (as if touched three hundred seconds ago)
    monkeypatch.setattr(compile_cache, "_listing", lambda folder: stale)
    monkeypatch.setenv("FLEXLINK_CACHE_MAX_MB", "0")
    assert compile_cache.trim(cache) == [gone]
    assert names(cache) == sorted([rebuilt.name, used.name])
