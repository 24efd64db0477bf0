"""Property-based tests of the scripts: drawn settings through a whole run end with a result, a status or one
line naming the flag (exit 0, 1 or 2), never a traceback. The runs are short (T = 1 s) and few, so that the
suite keeps its time; tests/app/test_input_properties.py draws hundreds of configurations without running
them."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import main_task3
import main_task4
import run_all
from conftest import cli_error

EXTREME = st.sampled_from(["0", "-1", "1e-300", "1e300", "nan", "inf", "-inf", "1e12", "1e6", "0.5", "3", "x", ""])
CHOICES = {"--terminal": ["Q", "dare", "cost-to-go", "nope"], "--mpc": ["ltv", "nonlinear", "nope"],
           "--measure": ["full", "positions", "x"], "--estimator": ["on", "off", "auto", "x"],
           "--solver": ["daqp", "qpoases", "osqp", "x"]}
# (the plant's mismatches are drawn by tests/app/test_input_properties.py: each value here would compile a model)
NUMERIC = ["--horizon", "--u-min", "--u-max", "--R", "--settle-tol", "--torque-noise", "--kf-process",
           "--kf-disturbance", "--seed", "--sqp-iterations"]
LISTS = ["--Q", "--QT", "--perturbation", "--noise", "--kf-noise"]
ARGS = st.one_of(
    st.tuples(st.sampled_from(sorted(CHOICES)), st.data()).map(lambda p: p),
    st.tuples(st.sampled_from(NUMERIC), EXTREME),
    st.tuples(st.sampled_from(LISTS), st.lists(EXTREME, min_size=1, max_size=4).map(",".join)),
)


def argv_of(data, draws):
    out = []
    for flag, value in draws:
        if flag in CHOICES:
            value = value.draw(st.sampled_from(CHOICES[flag]))
        out += [flag, value]
    return out


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_drawn_flags_through_task4_end_with_a_status_never_a_traceback(data, tmp_path, capsys):
    draws = data.draw(st.lists(ARGS, min_size=1, max_size=3))
    argv = argv_of(data, draws) + ["--T", "1", "--no-plots", "--results", str(tmp_path / "r")]
    main = data.draw(st.sampled_from([main_task3.main, main_task4.main]))
    if main is main_task3.main:
        argv = [a for i, a in enumerate(argv) if not _mpc_only(argv, i)]
    status, lines = cli_error(main, argv, capsys)
    assert status in (0, 1, 2), (argv, status)
    if status:
        assert len(lines) == 1 and ": error: " in lines[0] or ": failed: " in lines[0], (argv, lines)


def _mpc_only(argv, i):
    mpc = ("--horizon", "--u-min", "--u-max", "--terminal", "--mpc", "--solver", "--sqp-iterations")
    return argv[i] in mpc or (i > 0 and argv[i - 1] in mpc)


@pytest.mark.parametrize("main", [main_task4.main, run_all.main])
def test_a_toml_file_that_is_not_a_table_of_settings_is_refused(main, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    for text in ("x = [1, [2]]\n", "[mpc]\nhorizon = {a = 1}\n", "set = 1979-05-27\n", "\x00"):
        path.write_text(text)
        status, lines = cli_error(main, ["--config", str(path), "--results", str(tmp_path), "--no-plots"], capsys)
        assert status == 2 and len(lines) == 1 and str(path) in lines[0], (text, lines)
