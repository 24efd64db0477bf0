"""The configuration: defaults, TOML file, flags; validation; tags; round trips through result files."""


import pytest

import dynamics
from flexlink.app import config
from flexlink.base.errors import InputError
from flexlink.present import console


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
