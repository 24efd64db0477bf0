"""The configuration: defaults, TOML file, flags; validation; tags; round trips through result files."""

import json

import numpy as np
import pytest

import dynamics
import main_task2
import main_task4
from conftest import cli_error
from flexlink import cli
from flexlink.app import config, pipeline, results_io
from flexlink.base.errors import InputError
from flexlink.present import console


def build_from(main_module, argv):
    args = cli.build_parser(main_module.__doc__, main_module.FLAGS).parse_args(argv)
    return cli.configuration(args, main_module.FLAGS)


def test_defaults_are_the_reports():
    c = config.DEFAULT
    assert c.params == dynamics.PARAMETER_SETS[1] and c.dt == dynamics.DT == 0.005
    assert c.task1.T == c.task2.T == 30.5 and c.task1_compare.T == 10.0
    assert c.task2.transition == (13.0, 17.5) and c.task2.Q == (100.0, 100.0, 1.0, 1.0) and c.task2.R == 1.0
    assert c.task1_compare.Q == (100.0, 100.0, 0.1, 0.1) and c.task1_compare.R == 0.1
    assert c.tracking.Q == c.task2.Q and c.tracking.R == c.task2.R  # the report keeps Task 2's weights
    assert c.mpc.Q == (200.0, 200.0, 1.0, 1.0) and c.mpc.R == 0.1 and c.mpc.horizon == 25
    assert c.mpc.terminal == "cost-to-go" and c.newton.tol == 1e-6 and c.tracking.settle_tol == 1e-3
    assert all(c.tag(task) == "" for task in config.TASKS)


def test_each_set_has_its_own_default_tracking_weights_and_given_ones_follow_a_new_set():
    from cost import TRACKING_WEIGHTS

    explicit = config.build([("tracking.Q", (100, 100, 1, 1), "t"), ("tracking.R", 1.0, "t"),
                             ("mpc.Q", (200, 200, 1, 1), "t"), ("mpc.R", 0.1, "t")])
    # None is Set 1's weights: the same slices and fingerprints
    assert all(explicit.fingerprint(task) == config.DEFAULT.fingerprint(task) for task in config.TASKS)
    for s in (2, 3):
        c = config.build([("set", s, "t")])
        (Q, R), (Qm, Rm) = TRACKING_WEIGHTS[s]
        assert (c.tracking.Q, c.tracking.R, c.mpc.Q, c.mpc.R) == (Q, R, Qm, Rm) != (Q_SET1, 1.0, Q_SET1, 1.0)
        assert c.tag("task4") == f"set-{s}" and c.differences("task3") == [("set", s)]
        back = config.build([("set", 1, "t")], base=c)  # back to Set 1: its own defaults again, no tag
        assert back.fingerprint("all") == config.DEFAULT.fingerprint("all")
    given = config.build([("set", 2, "t"), ("tracking.R", 0.5, "t")])  # a given weight stays given
    assert given.tracking.R == 0.5 and given.tracking.Q == TRACKING_WEIGHTS[2].tvlqr[0]
    assert "R-0.5" in given.tag("task3")
    assert config.build([("set", 3, "t")], base=given).tracking.R == 0.5
    from cost import tracking_weights

    assert tracking_weights(4, "mpc") == TRACKING_WEIGHTS[1].mpc  # a set added without an entry takes Set 1's


Q_SET1 = (100.0, 100.0, 1.0, 1.0)


def test_precedence_defaults_then_file_then_flags(tmp_path):
    toml = tmp_path / "run.toml"
    toml.write_text('set = 2\n[params]\nk = 0.9\nf1 = 0.5\n[mpc]\nhorizon = 40\nterminal = "dare"\n'
                    '[task2]\nQ = [10, 10, 1, 1]\n')
    c = build_from(main_task4, ["--config", str(toml), "--horizon", "30", "--params", "k=0.7"])
    assert c.param_set == 2 and c.params.f1 == 0.5  # from the file, on top of set 2
    assert c.params.k == 0.7 and c.mpc.horizon == 30  # flags win over the file
    assert c.mpc.terminal == "dare" and c.task2.Q == (10.0, 10.0, 1.0, 1.0)
    assert c.params.m1 == dynamics.PARAMETER_SETS[2].m1
    # a --set flag resets the parameter values, then the overrides of the file and the flags apply on top
    c3 = build_from(main_task4, ["--config", str(toml), "--set", "3"])
    assert c3.param_set == 3 and c3.params.l1 == dynamics.PARAMETER_SETS[3].l1 and c3.params.k == 0.9


def test_params_from_a_file_and_from_the_command_line(tmp_path):
    p = tmp_path / "arm.toml"
    fields = dict(zip(dynamics.PARAM_NAMES, [2.0, 1.5, 1.2, 1.1, 0.6, 0.55, 0.4, 0.3, 0.8, 0.7, 0.65, 9.81]))
    p.write_text("[params]\n" + "".join(f"{k} = {v}\n" for k, v in fields.items()))
    c = build_from(main_task2, ["--params", str(p)])
    assert c.params == dynamics.Params(**fields)
    c = build_from(main_task2, ["--set", "1", "--params", "f1=0.5,f2=0.5,k=0"])
    assert (c.params.f1, c.params.f2, c.params.k) == (0.5, 0.5, 0.0)
    assert c.tag("task2") == "f1-0.5_f2-0.5_k-0"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--params", "k=-1"], "--params: Params.k must be non-negative, got -1.0"),
        (["--params", "m2=0"], "--params: Params.m2 must be positive, got 0.0"),
        (["--params", "mass=1"], "--params: unknown parameter 'mass'"),
        (["--params", "k="], "--params: k must be a number, got ''"),
        (["--params", "k"], "--params k: cannot read the file"),
        (["--Q", "1,2,nan,4"], "argument --Q: --Q must be 4 finite numbers"),
        (["--QT", "1,2,3,-4"], "--QT: task2.QT[3] must be >= 0, got -4.0"),
        (["--R", "-0.5"], "--R: task2.R must be > 0, got -0.5"),
        (["--window", "20,10"], "--window: task2.window must satisfy 0 <= t_start < t_end <= T = 30.5 s"),
        (["--window", "10,40"], "t_end <= T = 30.5 s, got (10.0, 40.0)"),
        (["--config", "/nonexistent.toml"], "/nonexistent.toml: cannot read the file"),
    ],
)
def test_bad_values_exit_2_with_one_line_naming_flag_field_and_value(argv, message, tmp_path, capsys):
    status, lines = cli_error(main_task2.main, [*argv, "--results", str(tmp_path), "--out", str(tmp_path)], capsys)
    assert status == 2 and len(lines) == 1 and message in lines[0], lines


@pytest.mark.parametrize(
    "text, message",
    [
        ("[mpc]\nhorizn = 3\n", "[mpc] horizn: unknown key 'horizn' in [mpc]"),
        ("[mpc]\nhorizon = 2.5\n", "[mpc] horizon: mpc.horizon must be an integer, got 2.5"),
        ("[tracking]\nQ = [1, 2]\n", "[tracking] Q: tracking.Q must be 4 numbers"),
        ("[params]\nm1 = -2\n", "[params] m1: Params.m1 must be positive, got -2"),
        ("dt = 0\n", ": dt: dt must be > 0, got 0"),
        ("[nonsense]\nx = 1\n", "unknown setting 'nonsense.x'"),
        ("this is not toml", "not valid TOML"),
    ],
)
def test_a_bad_toml_file_names_the_file_the_key_and_the_value(text, message, tmp_path):
    toml = tmp_path / "c.toml"
    toml.write_text(text)
    with pytest.raises(InputError, match=None) as err:
        config.build(toml=toml)
    assert str(toml) in str(err.value) and message in str(err.value), str(err.value)


def test_configuration_round_trips_through_the_result_file(tmp_path, capsys):
    argv = ["--T", "3", "--Q", "50,50,2,2", "--R", "0.5", "--QT", "80,80,1,1", "--params", "k=0.4", "--hessian",
            "exact", "--tol", "1e-8", "--no-plots", "--results", str(tmp_path)]
    assert main_task2.main(argv) == 0
    c = build_from(main_task2, argv[:-3])
    path = pipeline.result_path(c, "task2", tmp_path)
    assert path.parent.name == "Q-50,50,2,2_QT-80,80,1,1_R-0.5_T-3_hessian-exact_k-0.4_tol-1e-08"
    with np.load(path) as data:
        stored = json.loads(str(data["config"]))
        assert stored == json.loads(config.canonical_json(c.slice("task2")))
        assert int(data["format_version"]) == results_io.FORMAT_VERSION
        assert str(data["fingerprint"]) == c.fingerprint("task2")
        np.testing.assert_array_equal(data["Q"], np.diag([50.0, 50.0, 2.0, 2.0]))
        np.testing.assert_array_equal(data["QT"], np.diag([80.0, 80.0, 1.0, 1.0]))
        assert data["params"][10] == 0.4 and float(data["R"][0, 0]) == 0.5
    # a TOML file of the stored configuration rebuilds the same configuration
    toml = tmp_path / "again.toml"
    toml.write_text(_to_toml(stored))
    assert config.build(toml=toml).slice("task2") == c.slice("task2")
    out = capsys.readouterr().out
    assert out.splitlines()[0] == console.config_line(c, "task2") and len(out.splitlines()[0]) <= 100


def _to_toml(d):
    top = [f"{k} = {json.dumps(v)}" for k, v in d.items() if not isinstance(v, dict)]
    tables = []
    for k, v in d.items():
        if isinstance(v, dict):
            rows = [f"{kk} = {json.dumps(vv)}" for kk, vv in v.items() if vv is not None]
            tables.append(f"[{k}]\n" + "\n".join(rows))
    return "\n".join(top) + "\n" + "\n".join(tables) + "\n"


def test_tags_name_what_differs_and_stay_short():
    c = config.build([("mpc.terminal", "dare", "t")])
    assert c.tag("task4") == "terminal-dare" and c.tag("task2") == "" and c.tag("task3") == ""
    c = config.build([("tracking.Q", (1.0, 1.0, 1.0, 1.0), "t")])
    assert c.tag("task3") == "Q-1,1,1,1" and c.tag("task4") == "tvlqr-Q-1,1,1,1"
    c = config.build([(f"params.{k}", 0.123456789 + i, "t") for i, k in enumerate(dynamics.PARAM_NAMES[:8])])
    tag = c.tag("task2")
    assert len(tag) <= config.MAX_TAG and tag.endswith(c.fingerprint("task2")[:8])
    assert config.build([("animation.source", "task4", "t")]).tag("task5") == "source-task4"


def test_summary_line_fits_100_columns():
    c = config.build([(f"params.{k}", 0.5 + i, "t") for i, k in enumerate(dynamics.PARAM_NAMES)])
    line = console.config_line(c, "task4")
    assert len(line) <= 100 and "more" in line and line.startswith(f"task4 config {c.fingerprint('task4')[:8]}: ")
