"""The configuration as the scripts build it: flags over a TOML file over the defaults, bad values named by
their flag, and the round trip through a result file."""

import json

import numpy as np
import pytest

import dynamics
import main_task2
import main_task4
from conftest import cli_error
from flexlink import cli
from flexlink.app import config, pipeline, results_io
from flexlink.present import console


def build_from(main_module, argv):
    args = cli.build_parser(main_module.__doc__, main_module.FLAGS).parse_args(argv)
    return cli.configuration(args, main_module.FLAGS)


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



