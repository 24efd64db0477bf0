"""fastcall's compiled kernels: same results as the virtual machine, and a cache
that survives concurrent processes, corrupt files and broken compilers."""

import json
import os
import pathlib
import shutil
import subprocess
import sys
import time
import types

import casadi as ca
import numpy as np
import pytest

from flexlink.base import compile_cache, fastcall

ROOT = pathlib.Path(__file__).resolve().parents[2]
N = 600  # samples of the test sweeps
SYSTEM_CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(SYSTEM_CC is None, reason="no C compiler")

# Compiles f.mapaccum(n) for every n on the command line and prints, per kernel,
# what was loaded (External or the virtual machine's MXFunction) and the result.
# With a path as first argument, it waits for that file to exist first, so that
# several processes start compiling at the same moment.
SCRIPT = """
import json, os, sys, time
import casadi as ca, numpy as np
from flexlink.base import fastcall
args = sys.argv[1:]
if args and not args[0].isdigit():
    go = args.pop(0)
    open(go + "." + str(os.getpid()), "w").close()
    while not os.path.exists(go):
        time.sleep(0.002)
x, u = ca.SX.sym("x"), ca.SX.sym("u")
f = ca.Function("f", [x, u], [ca.sin(x) * u])
for n in map(int, args):
    sweep = fastcall.compiled(f.mapaccum(n))
    y = sweep(0.3, np.linspace(0.5, 1.5, n))
    print(json.dumps([sweep.class_name(), np.array(y).ravel().tolist()]))
"""


def kernel():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return ca.Function("f", [x, u], [ca.sin(x) * u])


def vm_result(n):
    """What SCRIPT prints for ``n``, computed in CasADi's virtual machine."""
    return np.array(kernel().mapaccum(n)(0.3, np.linspace(0.5, 1.5, n))).ravel().tolist()


def run_script(*args):
    """Run SCRIPT in a fresh process; returns ``(per-kernel [class, result], stderr lines)``."""
    done = subprocess.run([sys.executable, "-c", SCRIPT, *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines()], done.stderr.splitlines()


def listing(folder):
    """Every file in ``folder`` (temporaries included) with its size and mtime."""
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir()}


def one_warning(stderr):
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("fastcall: ") and "virtual machine" in lines[0]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache folder for this test, compiling on, and a fresh fastcall process state."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("FLEXLINK_CACHE", str(folder))
    for name in ("FLEXLINK_JIT", "CC"):
        monkeypatch.delenv(name, raising=False)
    compile_cache.reset_for_tests()
    yield folder
    compile_cache.reset_for_tests()


def shell_script(path, text):
    path.write_text("#!/bin/sh\n" + text)
    path.chmod(0o755)
    return path


@pytest.fixture
def logged_cc(tmp_path, monkeypatch):
    """CC: the system compiler behind a script that logs its calls and fails to
    compile (``--version`` still works) while the file ``fail`` exists."""
    log, fail = tmp_path / "cc.log", tmp_path / "fail"
    script = shell_script(tmp_path / "logged-cc", f"""
echo "$*" >> "{log}"
case "$*" in *-shared*) [ -e "{fail}" ] && exit 1;; esac
exec "{SYSTEM_CC}" "$@"
""")
    monkeypatch.setenv("CC", str(script))

    def calls(word):
        return sum(word in line for line in log.read_text().splitlines()) if log.exists() else 0

    return types.SimpleNamespace(fail=fail, compiles=lambda: calls("-shared"),
                                 versions=lambda: calls("--version"))


@needs_cc
@pytest.mark.parametrize("accumulate", [False, True], ids=["map", "mapaccum"])
def test_compiled_sweep_equals_virtual_machine(cache, monkeypatch, capsys, accumulate):
    rng = np.random.default_rng(0)
    x = rng.uniform(-2, 2, N)
    u = rng.uniform(0.5, 1.5, N)
    args = (x[0], u) if accumulate else (x, u)

    fast = swept(kernel(), N, accumulate)
    assert fast.fn.class_name() == "External"
    monkeypatch.setenv("FLEXLINK_JIT", "0")
    slow = swept(kernel(), N, accumulate)
    assert slow.fn.class_name() != "External"

    np.testing.assert_allclose(fast(*args)[0], slow(*args)[0], rtol=0, atol=1e-12)
    assert capsys.readouterr().err == (
        f"fastcall: compiling kernels to C into {cache} (once per kernel; "
        "FLEXLINK_JIT=0 turns this off)\n")


@needs_cc
def test_compiling_line_is_printed_once_per_process(cache, capsys):
    for n in (N, N + 1):
        assert fastcall.compiled(kernel().map(n)).class_name() == "External"
    assert len(capsys.readouterr().err.splitlines()) == 1
    assert len(list(cache.glob("*.so"))) == 2


@needs_cc
def test_second_process_hits_the_cache(cache):
    kernels, stderr = run_script(N)
    assert kernels == [["External", vm_result(N)]]
    assert len(stderr) == 1 and stderr[0].startswith("fastcall: compiling kernels to C into ")
    files = listing(cache)
    assert len(files) == 1 and next(iter(files)).endswith(".so")

    (name, (size, built)), = files.items()
    os.utime(cache / name, ns=(built - 10**9, built - 10**9))  # as if built a second earlier
    kernels, stderr = run_script(N)
    assert kernels == [["External", vm_result(N)]]
    assert stderr == []
    (again, (size_again, used)), = listing(cache).items()
    # the same file, not rebuilt; its time is its last use, now (what the size limit removes by)
    assert (again, size_again) == (name, size) and used > built - 10**9


@needs_cc
def test_concurrent_processes_on_an_empty_cache(cache, tmp_path):
    sizes = [N, N + 1, N + 2]
    go = tmp_path / "go"
    processes = [subprocess.Popen([sys.executable, "-c", SCRIPT, str(go), *map(str, sizes)],
                                  cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for _ in range(4)]
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("go.*"))) < len(processes) and time.monotonic() < deadline:
        time.sleep(0.005)
    go.touch()
    for process in processes:
        out, err = process.communicate(timeout=120)
        assert process.returncode == 0, err
        kernels = [json.loads(line) for line in out.splitlines()]
        assert kernels == [["External", vm_result(n)] for n in sizes], err
        assert len(err.splitlines()) <= 1, err
    files = sorted(os.listdir(cache))
    assert len(files) == 3 and all(name.endswith(".so") and not name.startswith(".") for name in files)


@needs_cc
@pytest.mark.parametrize("damage", ["random bytes", "truncated"])
def test_corrupt_library_is_rebuilt_once(cache, logged_cc, damage):
    assert fastcall.compiled(kernel().mapaccum(N)).class_name() == "External"
    [library] = cache.glob("*.so")
    data = library.read_bytes()
    if damage == "truncated":  # dlopen of this one dies of SIGBUS unless it is caught first
        library.write_bytes(data[: len(data) // 3])
    else:
        library.write_bytes(np.random.default_rng(1).bytes(len(data)))
    assert logged_cc.compiles() == 1

    # A fresh process: this one may still hold the first library open.
    kernels, stderr = run_script(N)
    assert kernels == [["External", vm_result(N)]]
    assert len(stderr) <= 1
    assert logged_cc.compiles() == 2
    assert [p.name for p in cache.iterdir()] == [library.name]
    assert compile_cache.is_sealed(library)


@needs_cc
def test_failed_rebuild_falls_back_with_one_line(cache, logged_cc, capsys):
    fastcall.compiled(kernel().mapaccum(N))
    [library] = cache.glob("*.so")
    library.write_bytes(b"not a library")
    logged_cc.fail.touch()
    compile_cache.reset_for_tests()
    capsys.readouterr()

    sweep = fastcall.compiled(kernel().mapaccum(N))
    assert sweep.class_name() != "External"
    assert np.array(sweep(0.3, np.linspace(0.5, 1.5, N))).ravel().tolist() == vm_result(N)
    assert logged_cc.compiles() == 2
    one_warning(capsys.readouterr().err)
    assert [p.name for p in cache.iterdir()] == [library.name]  # no temporaries


@needs_cc
def test_library_that_does_not_evaluate_is_rebuilt(cache, logged_cc, monkeypatch):
    fastcall.compiled(kernel().map(N))
    compile_cache.reset_for_tests()
    works, verdicts = fastcall._evaluates, []

    def fails_first(ext, fn):
        verdicts.append(bool(verdicts) and works(ext, fn))
        return verdicts[-1]

    monkeypatch.setattr(fastcall, "_evaluates", fails_first)

    assert fastcall.compiled(kernel().map(N)).class_name() == "External"
    assert verdicts == [False, True]
    assert logged_cc.compiles() == 2


@needs_cc
def test_compiler_identity_is_in_the_key_and_asked_once(cache, logged_cc, monkeypatch):
    for n in (N, N + 1):
        fastcall.compiled(kernel().map(n))
    assert logged_cc.versions() == 1
    wrapped = {p.name for p in cache.glob("*.so")}

    monkeypatch.delenv("CC")  # the same compiler under another path: another key
    fastcall.compiled(kernel().map(N))
    assert len({p.name for p in cache.glob("*.so")} - wrapped) == 1


@needs_cc
def test_compiling_removes_temporaries_of_killed_processes(cache):
    cache.mkdir()
    stale, live = cache / ".tmp-f_0-abc.so", cache / ".tmp-f_0-def.c"
    for tmp in (stale, live):
        tmp.write_text("")
    os.utime(stale, (time.time() - 2 * 3600,) * 2)
    fastcall.compiled(kernel().map(N))
    assert not stale.exists() and live.exists()


def test_key_covers_compiler_version_flags_and_casadi(cache, monkeypatch):
    compiler = ["/usr/bin/cc"]
    compile_cache._versions["/usr/bin/cc"] = "cc 1.0"  # asked once per process: this answer sticks
    keys = {compile_cache.cache_key("code", compiler), compile_cache.cache_key("other code", compiler)}
    compile_cache._versions["/usr/bin/cc"] = "cc 2.0"
    keys.add(compile_cache.cache_key("code", compiler))
    monkeypatch.setattr(compile_cache, "CFLAGS", ("-O2", "-shared", "-fPIC"))
    keys.add(compile_cache.cache_key("code", compiler))
    monkeypatch.setattr(ca, "__version__", "0.0.0")
    keys.add(compile_cache.cache_key("code", compiler))
    assert len(keys) == 5


def partial_cc(tmp_path):
    """A compiler that writes half a library and then fails."""
    return shell_script(tmp_path / "partial-cc", """
while [ $# -gt 0 ]; do
    if [ "$1" = -o ]; then printf '\\177ELF half a library' > "$2"; fi
    shift
done
exit 1
""")


@pytest.mark.parametrize("compiler", ["/bin/false", "/bin/true", "partial"])
def test_broken_compiler_falls_back_with_one_line(cache, tmp_path, monkeypatch, capsys, compiler):
    monkeypatch.setenv("CC", str(partial_cc(tmp_path)) if compiler == "partial" else compiler)
    u = np.linspace(0.5, 1.5, N)
    for accumulate in (True, False):  # the second failure stays silent
        sweep = swept(kernel(), N, accumulate)
        assert sweep.fn.class_name() != "External"
        expected = (kernel().mapaccum(N)(0.3, u) if accumulate else kernel().map(N)(0.3, u))
        assert sweep(0.3, u)[0].tolist() == np.array(expected).ravel().tolist()
    one_warning(capsys.readouterr().err)
    assert list(cache.iterdir()) == []


def test_unwritable_cache_falls_back_with_one_line(cache, tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "a file"
    blocker.write_text("")
    monkeypatch.setenv("FLEXLINK_CACHE", str(blocker / "cache"))
    for n in (N, N + 1):
        assert fastcall.compiled(kernel().map(n)).class_name() != "External"
    one_warning(capsys.readouterr().err)


def test_jit_off_is_silent(cache, monkeypatch, capsys):
    monkeypatch.setenv("FLEXLINK_JIT", "0")
    assert fastcall.compiled(kernel().map(N)).class_name() != "External"
    assert capsys.readouterr().err == ""
    assert not cache.exists()


def test_cache_location(monkeypatch, tmp_path):
    for name in ("FLEXLINK_CACHE", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert fastcall.cache_folder() == tmp_path / "home" / ".cache" / "flexlink"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")
    assert fastcall.cache_folder() == tmp_path / "home" / ".cache" / "flexlink"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert fastcall.cache_folder() == tmp_path / "xdg" / "flexlink"
    monkeypatch.setenv("FLEXLINK_CACHE", str(tmp_path / "new"))
    assert fastcall.cache_folder() == tmp_path / "new"


def swept(fn, n, accumulate):
    """``fn`` mapped (or mapaccum-ed) over ``n`` samples, compiled when possible, bound to buffers."""
    return fastcall.Buffered(fastcall.compiled(fn.mapaccum(n) if accumulate else fn.map(n)))


@pytest.mark.parametrize("n", [1, 63, 64, 65, 700, 2500])
def test_sweep_of_any_length_equals_one_exact_map(n, cache):
    x, c, w = ca.SX.sym("x"), ca.SX.sym("c"), ca.SX.sym("w", 2)
    stage = ca.Function("stage", [x, c, w], [ca.sin(x) * c + w[0], x * w[1] + c])
    rng = np.random.default_rng(n)
    cs = rng.uniform(-1, 1, n)
    w0 = np.array([0.3, -0.7])
    acc = fastcall.Sweep(stage, accumulate=True, constant=(2,))
    acc.set_constant(2, w0)
    carries, out = acc(0.25, cs)
    ref_c, ref_o = stage.mapaccum(n)(0.25, cs, ca.repmat(w0, 1, n))
    np.testing.assert_allclose(carries[:, 0], np.array(ref_c).ravel(), rtol=0, atol=1e-13)
    np.testing.assert_allclose(out[:, 0], np.array(ref_o).ravel(), rtol=0, atol=1e-13)
    final, out2 = acc(0.25, cs, carries=False)
    assert final[0] == carries[-1, 0] and np.array_equal(out2, out)
    plain = fastcall.Sweep(stage, accumulate=False)
    a, b = plain(cs, cs, np.tile(w0, (n, 1)))
    ref_a, ref_b = stage.map(n)(cs, cs, ca.repmat(w0, 1, n))
    np.testing.assert_allclose(a[:, 0], np.array(ref_a).ravel(), rtol=0, atol=1e-13)
    np.testing.assert_allclose(b[:, 0], np.array(ref_b).ravel(), rtol=0, atol=1e-13)
