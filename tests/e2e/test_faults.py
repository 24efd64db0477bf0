"""Bad values, sizes and operating-system faults: one line, the right exit status, nothing computed before a
refusal, nothing partial left behind. Each row of the matrices below is a case that was tried by hand."""

import errno
import pathlib
import re
import subprocess
import sys

import pytest

import main_studies
import main_task1
import main_task2
import main_task3
import main_task4
import main_task5
import run_all
from conftest import cli_error
from flexlink.app import config, limits
from flexlink.base.errors import InputError

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCRIPTS = {"main_task1": main_task1, "main_task2": main_task2, "main_task3": main_task3, "main_task4": main_task4,
           "main_task5": main_task5, "main_studies": main_studies, "run_all": run_all}
BAD = {  # a flag's parser -> values that must be refused (argparse or the configuration)
    "number": ["x", "", "nan", "inf", "1e400", "--", "1,2"],
    "integer": ["x", "2.5", "1e3", "", "nan"],
    "vector": ["1,2,3", "a,b,c,d", "1,2,3,nan", "", "1;2;3;4"],
    "choice": ["bogus", "", "1", "TRUE"],
}


def kind(flag):
    if flag.type is None:
        return None
    name = getattr(flag.type, "__qualname__", "")
    if flag.type is str:
        return "choice"
    if name.split(".")[0] in ("numbers", "sigmas", "perturbation"):
        return "vector"
    default = config.lookup(config.DEFAULT.to_dict(), flag.path if flag.path != "set" else "set")
    return "integer" if isinstance(default, int) and not isinstance(default, bool) or flag.name in (
        "--set", "--seed", "--trials", "--horizon", "--skip", "--gif-dpi", "--max-iter") else "number"


def cases():
    """Each flag once (on the first script that has it), with the bad values of its kind."""
    seen, out = set(), []
    for name, script in SCRIPTS.items():
        for flag in script.FLAGS:
            if kind(flag) and flag.name not in seen:
                seen.add(flag.name)
                out += [(name, flag.name, value) for value in BAD[kind(flag)]]
    return out


CASES = cases()


@pytest.mark.parametrize("script, flag, value", CASES)
def test_every_bad_value_of_every_flag_is_one_line_and_exit_2_before_computing(script, flag, value, capsys,
                                                                               no_solver, tmp_path):
    status, lines = cli_error(SCRIPTS[script].main, [flag, value, "--results", str(tmp_path / "r"), "--out",
                                                     str(tmp_path / "i")], capsys)
    assert status == 2 and len(lines) == 1, lines
    assert flag in lines[0] and "Traceback" not in lines[0]


LIMITS = [  # (script, args, what the line says)
    ("main_task1", ["--T", "1e9"], r"--T: task1.T = 1e\+09 s \(200000000000 samples .* needs about .* TiB, more than "
                                   r"half of the .* available; the largest T that fits is \d+"),
    ("main_task1", ["--dt", "1e-9"], r"error: --dt: task1.T = 30.5 s \(30500000000 samples of dt = 1e-09 s"),
    ("main_task2", ["--max-iter", "1000000000"], r"--max-iter: Newton's method with max_iter = 1000000000 on 6100 "
                                                 r"samples needs about .* the largest max_iter that fits is \d+"),
    ("main_task3", ["--T", "100000"], r"--T: task2.T = 100000 s .* the largest T that fits is"),
    ("main_task3", ["--trials", "1000000000"], r"--trials: 1000000000 trials of 6100 samples .* the largest number of "
                                               r"trials that fits is \d+"),
    ("main_task4", ["--horizon", "100000000"], r"--horizon: the MPC's 6099 windows of H = 100000000 steps needs about "
                                               r".* the largest horizon that fits is H = \d+"),
    ("main_task5", ["--skip", "1000000"], r"--skip: skip = 1000000 gives frames of 5000 s, longer than the 655.35 s a "
                                          r"GIF frame can last; the largest skip is 131070"),
    ("main_task5", ["--fps", "1e-300"], r"--fps: animation.fps must be >= 0.0015259, got 1e-300"),
    ("main_task5", ["--size", "1e300,5"], r"--size: animation.size x dpi = 1e\+300 x 5 in at 80 dpi gives .* this "
                                          r"size is too large at any dpi"),
    ("main_task5", ["--size", "1000,1000"], r"this size is too large at any dpi"),
    ("main_task5", ["--size", "50,50"], r"the largest dpi for this size is 40$"),
    ("main_task5", ["--gif-dpi", "100000"], r"--gif-dpi: animation.size x dpi = 5 x 5 in at 100000 dpi"),
    ("main_task4", ["--u-min", "20"], r"--u-min: u_min must be below u_max, got 20 >= 15 \(the default u_max"),
    ("run_all", ["--u-min", "20"], r"unrecognized arguments: --u-min 20"),
    ("main_task2", ["--T", "0.01"], r"error: --T: T = 0.01 s ends at t = 0.005 s, before the end of the "
                                    r"transition window"),
    ("main_task2", ["--tol", "-1e-6"], r"--tol: newton.tol must be > 0, got -1e-06"),
    ("main_task2", ["--results", ""], r"--results: the folder name is empty"),
    ("main_task2", ["--results", "r" * 300], r"--results: cannot write to r{300} \(the name is too long\)"),
    ("main_task2", ["--out", "o" * 300], r"--out: cannot write to o{300} \(the name is too long\)"),
]


@pytest.mark.parametrize("script, args, message", LIMITS, ids=[" ".join(a) for _, a, _ in LIMITS])
def test_sizes_and_cross_field_mistakes_are_refused_before_computing(script, args, message, capsys, no_solver,
                                                                     tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(limits, "available_memory", lambda: 24 * 2**30)  # the estimates against a known budget
    status, lines = cli_error(SCRIPTS[script].main, args, capsys)
    assert status == 2 and len(lines) == 1, lines
    assert re.search(message, lines[0]), lines[0]


def test_a_toml_file_is_checked_like_the_flags(tmp_path, capsys, no_solver, monkeypatch):
    monkeypatch.setattr(limits, "available_memory", lambda: 24 * 2**30)
    for text, message in (("set = true", "set must be an integer, one of 1, 2, 3, got True"),
                          ("set = 2.0", "set must be an integer, one of 1, 2, 3, got 2.0"),
                          ("[tracking]\ntrials = 1000000000", "run.toml: [tracking] trials: 1000000000 trials"),
                          ("[tracking]\nnoise = true",
                           "run.toml: [tracking] noise: tracking.noise[0] must be a number, got True"),
                          ("[mpc]\nhorizon = 100000000", "run.toml: [mpc] horizon: the MPC's"),
                          ("[mpc]\nu_min = 20.0", "u_min must be below u_max, got 20 >= 15")):
        toml = tmp_path / "run.toml"
        toml.write_text(text + "\n")
        status, lines = cli_error(run_all.main, ["--config", str(toml), "--results", str(tmp_path / "r"), "--out",
                                                 str(tmp_path / "i")], capsys)
        assert status == 2 and len(lines) == 1 and message in lines[0], (text, lines)
        assert not (tmp_path / "r").exists() or not list((tmp_path / "r").rglob("*.npz"))


def test_every_configuration_key_refuses_a_bad_type_with_an_input_error():
    """Every key of the configuration against values of the wrong type: a clear InputError or a valid
    configuration, never another exception."""
    keys = [f"{k}.{s}" if isinstance(v, dict) else k for k, v in config.DEFAULT.to_dict().items()
            for s in (v if isinstance(v, dict) else [None])]
    keys = [k.removesuffix(".None") for k in keys]
    values = [True, 2.5, -1, "x", "", [1], [1, 2], [[1]], {}, {"a": 1}, float("nan"), ["a", "b", "c", "d"]]
    for key in keys:
        for value in values:
            try:
                config.build([(key, value, "test")])
            except InputError as err:
                assert str(err).startswith("test: ") and err.field == key, (key, value, str(err))


class FullDisk:
    """A write that fails as a full disk does (errno ENOSPC)."""

    def __init__(self, fh):
        self.fh = fh

    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.fh.close()
        return False

    def __getattr__(self, name):
        return getattr(self.fh, name)


@pytest.fixture
def full_disk(monkeypatch):
    """Every atomic write of the project fails with ENOSPC (results, figures, the GIF, REPORT.md)."""
    from flexlink.base import files

    real = files.os.fdopen
    monkeypatch.setattr(files.os, "fdopen", lambda fd, mode: FullDisk(real(fd, mode)))


@pytest.mark.parametrize("script, args", [
    (main_task2, ["--T", "2"]),
    (main_task3, ["--T", "2", "--no-plots"]),
    (main_task5, ["--T", "2", "--skip", "100", "--gif-dpi", "20"]),
    (run_all, ["--fast", "--no-studies", "--no-gif"]),
])
def test_a_full_disk_is_one_line_exit_1_and_leaves_no_temporary(script, args, tmp_path, capsys, full_disk):
    status, lines = cli_error(script.main, args + ["--results", str(tmp_path / "r"), "--out", str(tmp_path / "i")],
                              capsys)
    if script is run_all:  # every task gets a FAIL row; the report cannot be written either
        assert status == 1 and lines[-1].endswith("no space left on the device"), lines
    else:
        assert status == 1 and len(lines) == 1 and lines[0].endswith("no space left on the device"), lines
        assert "failed: cannot write " in lines[0]
    assert not [p for p in tmp_path.rglob("*") if p.name.startswith(".") and p.name.endswith(".tmp")]


def test_a_folder_where_the_result_file_goes_is_one_line_and_exit_1(tmp_path, capsys, no_solver):
    path = tmp_path / "r" / "T-2" / "task2.npz"
    path.mkdir(parents=True)
    status, lines = cli_error(main_task2.main, ["--T", "2", "--no-plots", "--results", str(tmp_path / "r")], capsys)
    assert status == 1 and lines == [f"main_task2.py: failed: cannot write {path}: it is a folder, not a file"] \
        or lines[0].endswith(f"cannot write {path}: it is a folder, not a file"), lines


def test_a_real_full_disk(tmp_path):
    """A 1 MB tmpfs as the results' folder (needs root to mount; skipped otherwise)."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        (mount / "filler").write_bytes(b"\0" * (1024 * 1024 - 64 * 1024))
        run = subprocess.run([sys.executable, "main_task2.py", "--T", "20", "--no-plots", "--results", str(mount)],
                             cwd=ROOT, capture_output=True, text=True)
        err = run.stderr.strip().splitlines()
        assert run.returncode == 1 and len(err) == 1 and err[0].endswith("no space left on the device"), run.stderr
        assert sorted(p.name for p in mount.rglob("*") if p.is_file()) == ["filler"]  # no temporary left
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)
