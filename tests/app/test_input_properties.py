"""Property-based tests of every input: any key, any value of any type, sign and magnitude.

A configuration built from drawn settings either is a valid ``Config`` or is refused with an ``InputError``
whose one line names where the value came from; nothing else may escape (no ``TypeError``, no
``OverflowError``, no traceback). The same through the command line's parser, with drawn texts for drawn
flags, and through a TOML file. The keys come from the configuration's declaration, so new fields are
drawn too.
"""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dynamics
from flexlink import cli
from flexlink.app import config, schema
from flexlink.app import settings as settings_mod
from flexlink.base.errors import InputError

KEYS = (["set", "dt", "method"] + [f"params.{n}" for n in dynamics.PARAM_NAMES]
        + [f"{section}.{f.name}" for section, cls in settings_mod.SECTIONS.items() for f in schema.declared(cls)])
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1e-320, -1e-320, 1e308, -1e308, 1e12, 1e13, 1e6, 1e7, 0.5, 2.0]))
SCALARS = st.one_of(FLOATS, st.integers(-10**30, 10**30), st.booleans(), st.none(), st.text(max_size=12),
                    st.sampled_from(["report", "random", "ltv", "nonlinear", "step", "smooth", "Q", "dare",
                                     "cost-to-go", "positions", "full", "on", "off", "auto", "task4", "rk4"]))
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=5), st.tuples(FLOATS, FLOATS),
                   st.lists(FLOATS, min_size=4, max_size=4), st.dictionaries(st.text(max_size=3), SCALARS, max_size=2))
FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def one_line(err):
    text = str(err)
    return "\n" not in text and len(text) < 2000


@FAST
@given(st.lists(st.tuples(st.sampled_from(KEYS), VALUES), min_size=1, max_size=4))
def test_any_settings_give_a_configuration_or_one_line_naming_their_source(items):
    try:
        cfg = config.build([(key, value, f"src:{key}") for key, value in items])
    except InputError as err:
        assert one_line(err) and str(err).startswith("src:"), str(err)
        return
    for task in config.TASKS:
        assert len(cfg.fingerprint(task)) == 16
    assert cfg.torque_bounds()[0] < cfg.torque_bounds()[1]


# the flags of Task 4's script (the library's tests do not import a script)
TASK4_FLAGS = cli.COMMON + cli.NOMINAL + cli.TRACKING + cli.MPC + cli.MPC_KIND + cli.weight_flags("mpc", "the MPC")
FLAGS = [f for f in TASK4_FLAGS if f.type is not None]
TEXTS = st.one_of(st.text(max_size=15), FLOATS.map(repr), st.integers(-10**20, 10**20).map(str),
                  st.lists(FLOATS.map(repr), min_size=1, max_size=5).map(",".join),
                  st.sampled_from(["nan", "-inf", "inf", "1e400", "-1e-400", "", ",", "1,,2", "0x10", "1_000"]))


@FAST
@given(st.lists(st.tuples(st.sampled_from(FLAGS), TEXTS), min_size=1, max_size=3))
def test_any_flag_text_is_parsed_checked_and_sized_or_refused_in_one_line(pairs):
    argv = [part for flag, text in pairs for part in (flag.name, text)]
    parser = cli.build_parser("Task 4", TASK4_FLAGS)
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # argparse's error: one line, status 2 (ArgumentParser.error)
        assert stop.code == 2
        return
    try:
        cfg = cli.configuration(args, TASK4_FLAGS)
        cli.check_limits(cfg, ("task2", "task3", "task4"))
    except InputError as err:
        line = cli.message(err)
        assert one_line(line) and line.startswith("-"), line  # it names the flag
        return
    assert cfg.mpc.horizon >= 1 and math.isfinite(cfg.dt)


@settings(max_examples=40, deadline=None)
@given(st.dictionaries(st.sampled_from(KEYS), st.one_of(st.floats(allow_nan=False), st.integers(-10**6, 10**6),
                                                        st.booleans(), st.text(max_size=8),
                                                        st.lists(st.floats(allow_nan=False), max_size=4)),
                       min_size=1, max_size=4))
def test_any_toml_file_gives_a_configuration_or_one_line_naming_the_file_and_key(tmp_path_factory, table):
    tables = {}
    for key, value in table.items():
        section, _, name = key.rpartition(".")
        tables.setdefault(section, {})[name] = value
    path = tmp_path_factory.mktemp("toml") / "run.toml"
    try:
        path.write_text(config.toml_text(table))
    except InputError:  # a value TOML cannot hold (infinity): refused in one line
        return
    try:
        config.build(toml=path)
    except InputError as err:
        assert one_line(err) and str(err).startswith(str(path)), str(err)
