"""Every field of the configuration changes the fingerprint of exactly the tasks whose results depend on it.

The fields come from the configuration's own declaration (``schema.declared`` of each settings class, the
parameters of ``dynamics.Params``), so a field added later is covered without editing this test. Each field
is changed in turn to another valid value; the fingerprint of every task whose slice must hold it changes,
and that of every other task does not. A field left out of a slice would let a result of another
configuration be reused (the mutation "mpc.kind dropped from Task 4's slice" of tests/mutations.py).
"""

import dataclasses

import pytest

import dynamics
from flexlink.app import config, schema, settings
from flexlink.base.errors import InputError

TOP = ("set", "dt", "method")
SECTIONS_OF = {  # the tables each task's results depend on (the top-level keys and params: every task's)
    "task1": {"newton", "task1"},
    "task1_compare": {"newton", "task1_compare"},
    "task2": {"newton", "task2"},
    "task3": {"newton", "task2", "tracking"},
    "task4": {"newton", "task2", "tracking", "mpc"},
    "task5": {"newton", "task2", "tracking", "animation"},  # the default source is Task 3
}
COMPANIONS = {  # settings a changed value needs to pass the checks across fields
    "mpc.sqp_iterations": [("mpc.kind", "nonlinear", "test")],
}
NUMBERS = (1.5, 2.0, 0.5, 3.0, 1.0, 0.25, 10.0, 0.01)


def _real_candidates(value):
    base = [] if value is None else [value * 1.5, value + 1.0, value * 0.5, value - 0.5]
    return base + list(NUMBERS)


def candidates(check, value):
    """Values of a declared field other than ``value``, that its check accepts, best first."""
    if isinstance(check, schema.Optional):
        return ([None] if value is not None else []) + candidates(check.check, None)
    if isinstance(check, schema.Either):
        words = [w for w in check.words if w != value]
        return words + candidates(check.check, None if isinstance(value, str) else value)
    if isinstance(check, schema.Choice):
        return [c for c in check.choices if c != value]
    if isinstance(check, schema.Flag):
        return [not value]
    if isinstance(check, schema.Integer):
        return [(value if value is not None else check.low) + d for d in (1, 2, 5)]
    if isinstance(check, schema.Real):
        return _real_candidates(value)
    if isinstance(check, schema.Sigmas):
        return [(v,) for v in NUMBERS] if value is None else [tuple(2 * v + 0.1 for v in value)]
    if isinstance(check, schema.Vector):
        if value is None:
            return [tuple(float(i + k) for i in range(check.size)) for k in (1, 2)]  # ascending: a window too
        return [(v,) + tuple(value[1:]) for v in _real_candidates(value[0])]
    raise AssertionError(f"no candidates for the check {check!r}: teach this test the new kind")


def every_field():
    """``(dotted path, default value, check)`` of every declared setting."""
    out = [("set", 1, schema.Choice((2, 3))), ("dt", dynamics.DT, schema.Real(0.0, low_open=True)),
           ("method", "euler", schema.Choice(dynamics.METHODS))]
    out += [(f"params.{name}", getattr(config.DEFAULT.params, name), schema.Real(0.0))
            for name in dynamics.PARAM_NAMES]
    for section, cls in settings.SECTIONS.items():
        current = getattr(config.DEFAULT, section)
        out += [(f"{section}.{f.name}", getattr(current, f.name), f.check) for f in schema.declared(cls)]
    return out


def changed(path, value, check):
    """``(base, other)`` configurations that differ in ``path`` only (with its companions in both)."""
    base_settings = COMPANIONS.get(path, [])
    base = config.build(base_settings)
    for candidate in candidates(check, value):
        if candidate == value:
            continue
        try:
            other = config.build(base_settings + [(path, candidate, "test")])
        except InputError:
            continue
        if config.lookup(other.to_dict(), path) != config.lookup(base.to_dict(), path):  # None can be the default
            return base, other
    raise AssertionError(f"{path}: no other value passes the checks; add a companion setting to COMPANIONS")


def expected_tasks(path):
    section = path.split(".")[0]
    if section in TOP or section == "params":
        return set(SECTIONS_OF)
    return {task for task, sections in SECTIONS_OF.items() if section in sections}


def test_the_declaration_covers_every_field_of_every_settings_class():
    for section, cls in settings.SECTIONS.items():
        assert {f.name for f in schema.declared(cls)} == {f.name for f in dataclasses.fields(cls)}, section


@pytest.mark.parametrize("path, value, check", every_field(), ids=lambda v: v if isinstance(v, str) else "")
def test_a_field_changes_the_fingerprint_of_exactly_the_tasks_that_depend_on_it(path, value, check):
    base, other = changed(path, value, check)
    moved = {task for task in SECTIONS_OF if base.fingerprint(task) != other.fingerprint(task)}
    assert moved == expected_tasks(path), (path, sorted(moved))
