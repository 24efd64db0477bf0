"""The explorer's fields: each is a configuration key, parsed by its flag's parser, and a bad value is refused
in the command line's words (the reference: the scripts run on the same text)."""


import pytest

import main_task2
import main_task3
import main_task4
from conftest import cli_error
from flexlink import cli
from flexlink.app import config, limits
from flexlink.base.errors import InputError
from flexlink.explorer import fields, words

SCRIPTS = {"task2": main_task2.main, "task3": main_task3.main, "task4": main_task4.main}


def explorer_message(raw):
    with pytest.raises(InputError) as raised:
        fields.configure(raw)
    return raised.value.field, cli.message(raised.value)


def command_line_message(script, args, tmp_path, capsys):
    status, lines = cli_error(SCRIPTS[script], [*args, "--no-plots", "--results", str(tmp_path)], capsys)
    assert status == 2 and len(lines) == 1, lines
    return lines[0].split(": error: ", 1)[1]


@pytest.mark.parametrize("script, args, key, text", [
    ("task2", ["--T", "-1"], "task2.T", "-1"),
    ("task2", ["--T", "abc"], "task2.T", "abc"),
    ("task2", ["--T", "0.001"], "task2.T", "0.001"),  # a check across fields: T and dt
    ("task2", ["--params", "k=-1"], "params.k", "-1"),
    ("task2", ["--params", "m1=heavy"], "params.m1", "heavy"),
    ("task2", ["--R", "0"], "task2.R", "0"),
    ("task2", ["--Q", "1,2"], "task2.Q", "1,2"),
    ("task2", ["--set", "7"], "set", "7"),
    ("task2", ["--method", "rk5"], "method", "rk5"),
    ("task2", ["--hessian", "bfgs"], "newton.hessian", "bfgs"),
    ("task2", ["--max-iter", "-3"], "newton.max_iter", "-3"),
    ("task4", ["--horizon", "0"], "mpc.horizon", "0"),
    ("task4", ["--horizon", "1.5"], "mpc.horizon", "1.5"),
    ("task4", ["--u-min", "20"], "mpc.u_min", "20"),
    ("task4", ["--terminal", "zero"], "mpc.terminal", "zero"),
    ("task3", ["--perturbation", "1,2"], "tracking.perturbation", "1,2"),
    ("task3", ["--noise", "-1"], "tracking.noise", "-1"),
    ("task3", ["--mass-mismatch", "-2"], "tracking.mass_mismatch", "-2"),
])
def test_a_bad_value_gets_the_command_line_message(script, args, key, text, tmp_path, capsys):
    field, message = explorer_message({key: text})
    assert field == key or key in field  # T's samples name both T and dt
    assert message == command_line_message(script, args, tmp_path, capsys)


def test_a_check_across_fields_names_the_field_and_words_it_as_the_command_line(tmp_path, capsys):
    raw = {"tracking.estimator": "off", "tracking.measure": "positions"}
    field, message = explorer_message(raw)
    assert field == "tracking.estimator"  # applied after --measure, as the command line applies them
    assert message == command_line_message("task3", ["--estimator", "off", "--measure", "positions"], tmp_path,
                                           capsys)


def test_the_horizon_memory_check_is_the_command_lines(monkeypatch, tmp_path, capsys):
    """The command line's words, with the largest horizon that the explorer's time bound allows too (issue 24:
    never a largest horizon that the next check refuses)."""
    monkeypatch.setattr(limits, "available_memory", lambda: 24 * 2**30)
    field, message = explorer_message({"mpc.horizon": "100000"})
    both = limits.largest_horizon(config.DEFAULT, fields.MAX_MPC_SECONDS, 24 * 2**30)
    memory = limits.largest_horizon(config.DEFAULT, None, 24 * 2**30)
    assert field == "mpc.horizon" and message.endswith(f"the largest horizon that fits is H = {both}")
    line = command_line_message("task4", ["--horizon", "100000"], tmp_path, capsys)
    assert line.endswith(f"the largest horizon that fits is H = {memory}") and both < memory
    assert message.rsplit(";", 1)[0] == line.rsplit(";", 1)[0]  # the same words up to the horizon named
    fields.configure({"mpc.horizon": str(both)})  # which the explorer then accepts
    fields.configure({"mpc.horizon": "100000", "tracker": "tvlqr"})  # Task 3 has no MPC, as main_task3


def test_an_mpc_that_could_take_minutes_is_refused_by_the_explorer_alone():
    largest = limits._largest(lambda h: limits.worst_mpc_seconds(config.DEFAULT, h) <= fields.MAX_MPC_SECONDS)
    assert 400 < largest < 20000  # the default and the studies' horizons pass, a 100 s window does not
    fields.configure({"mpc.horizon": str(largest)})
    field, message = explorer_message({"mpc.horizon": str(largest + 1)})
    assert field == "mpc.horizon" and message.startswith("--horizon: ")
    assert f"at most H = {largest} steps at T = 30.5 s" in message and message.endswith(f"got {largest + 1}")
    fields.configure({"mpc.horizon": str(largest + 1), "tracker": "tvlqr"})  # Task 3 has no MPC
    fields.configure({"mpc.horizon": str(largest + 50), "task2.T": "5"})  # fewer steps, a longer window


def test_a_key_of_the_toml_files_only_is_worded_as_a_toml_file_words_it(tmp_path, capsys):
    path = tmp_path / "run.toml"
    path.write_text("[tracking]\nsettle_window = -1\n")
    field, message = explorer_message({"tracking.settle_window": "-1"})
    assert field == "tracking.settle_window"
    assert command_line_message("task3", ["--config", str(path)], tmp_path, capsys) == f"{path}: {message}"


@pytest.mark.parametrize("raw, words", [
    ({"results": "/tmp/x"}, "unknown setting 'results'"),
    ({"config": "/etc/passwd"}, "unknown setting 'config'"),
    ({"params.k": "/etc/passwd"}, "k must be a number"),
    ({"task2.T": 10}, "must be a text"),
    ({"task2.T": "1" * 201}, "at most 200 characters"),
    ({"tracker": "nmpc-from-the-future"}, "tracker must be one of"),
    ({"task2.T": "2000"}, "the explorer solves at most 200000 steps"),
    ("task2.T=10", "must be an object"),
])
def test_other_bad_requests_are_refused_with_one_line(raw, words):
    with pytest.raises(InputError, match=words):
        fields.configure(raw)


def test_every_field_is_a_configuration_key_that_takes_its_own_default_text():
    defaults = fields.values(config.DEFAULT, fields.TRACKERS[0])
    full = config.DEFAULT.to_dict()  # the keys whose default is None show a derived value, which is not None
    raw = {key: text for key, text in defaults.items() if key == "tracker" or config.lookup(full, key) is not None}
    cfg, tracker = fields.configure(raw)
    for task in ("task2", "task3", "task4"):
        assert cfg.fingerprint(task) == config.DEFAULT.fingerprint(task), task
    assert tracker == fields.TRACKERS[0]
    assert all(f.key in words.HELP and f.help for f in fields.FIELDS.values())
    assert len({t.name for t in fields.TRACKERS}) == len(fields.TRACKERS)
    assert {t.task for t in fields.TRACKERS} <= {"task3", "task4"}


def test_values_show_the_defaults_that_depend_on_other_settings():
    cfg, tracker = fields.configure({"set": "2"})
    values = fields.values(cfg, tracker)
    assert values["params.m1"] == config.short(cfg.params.m1)
    assert values["mpc.u_max"] == config.short(cfg.torque_bounds()[1])
    assert values["task2.window"] == ",".join(config.short(v) for v in cfg.task2.transition)


def test_the_exported_toml_gives_the_same_configuration_to_the_command_line(tmp_path):
    raw = {"set": "2", "params.k": "0.8", "task2.T": "12.5", "task2.Q": "50,60,1,2", "mpc.horizon": "30",
           "mpc.terminal": "dare", "tracking.perturbation": "0.1,0.2,0,0", "tracking.offset_free": "true",
           "tracking.noise": "0.001", "task2.reference": "step", "tracking.settle_window": "4", "tracker": "ltv-mpc"}
    cfg, _ = fields.configure(raw)
    path = tmp_path / "export.toml"
    path.write_text(fields.toml(cfg, raw))
    again = config.build(toml=path)
    for task in ("task2", "task3", "task4"):
        assert again.fingerprint(task) == cfg.fingerprint(task), task
    assert again.animation.source == "task4"
    assert "python main_task4.py --config" in path.read_text()
