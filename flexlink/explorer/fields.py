"""The explorer's inputs: one per setting of the scripts, in groups, each named by its configuration key.

A field's text is parsed by the parser of the command line's flag for that key (``cli``), with the
flag as its source, so that a bad value is refused in the command line's words: ``--T: T must be > 0, got
-1.0``, ``argument --horizon: --horizon must be an integer, got 'x'``, ``--params: Params.k must be
non-negative, got -1.0``. A key that only TOML files set (``task2.reference``, ``tracking.settle_window``,
...) is worded as a TOML file words it, without the file: ``[tracking] settle_window: ...``. An empty field
is the default. ``tracker`` is the page's own choice of closed loop (``TRACKERS``), not a configuration key.
"""

import argparse
from typing import NamedTuple

from dynamics import METHODS, PARAM_NAMES, PARAMETER_SETS
from flexlink import cli
from flexlink.app import config, limits
from flexlink.base.errors import InputError
from flexlink.explorer import words
from flexlink.solvers.estimator import MEASUREMENTS
from flexlink.solvers.newton import HESSIANS
from reference_curve import REFERENCES
from solver_MPC import QP_SOLVERS, TERMINALS

MAX_TEXT = 200  # characters in one field
MAX_STEPS = 200_000  # steps of Task 2 one request may ask for (1000 s at dt = 5 ms); the scripts have no bound
MAX_MPC_SECONDS = 30.0  # the longest an MPC of one request may take (limits.check's mpc_time)
MAX_TRIALS = {"task3": 200, "task4": 20}  # trials one request may ask for, of the TV-LQR and of an MPC


class Tracker(NamedTuple):
    """A closed loop the page can show: the task whose run and metrics it is, and the settings it implies."""

    name: str  # the value of the "tracker" select
    label: str
    task: str  # "task3" (app.runs.run_task3) or "task4" (app.runs.run_task4)
    style: str  # its colour when it is overlaid on another (present.style.STYLE)
    settings: tuple = ()  # ((dotted.key, value), ...) applied on top of the page's fields
    part: str = "closed"  # the closed loop of the task's TrackingRun it is (another one has its "_metrics")


# One line per tracker: the page offers each as the tracker shown and as an overlay of the others. A loop that
# a task's run computes beside its controller is a line with its ``part``.
TRACKERS = (
    Tracker("ltv-mpc", "LTV MPC (Task 4)", "task4", "mpc"),
    Tracker("tvlqr", "TV-LQR (Task 3)", "task3", "tvlqr"),
    Tracker("nmpc", "non-linear MPC, RTI (Task 4, --mpc nonlinear)", "task4", "nmpc", (("mpc.kind", "nonlinear"),)),
    Tracker("clipped", "TV-LQR clipped to the MPC's bounds (Task 4)", "task4", "clipped", part="clipped"),
)
DEFAULT_TRACKER = TRACKERS[0].name
SWITCH = ("false", "true")

CHOICES = {
    "set": tuple(str(s) for s in sorted(PARAMETER_SETS)), "method": METHODS, "task2.reference": REFERENCES,
    "newton.hessian": HESSIANS, "tracker": tuple(t.name for t in TRACKERS), "mpc.terminal": TERMINALS,
    "mpc.solver": QP_SOLVERS, "tracking.measure": MEASUREMENTS, "tracking.estimator": config.ESTIMATORS,
    "tracking.offset_free": SWITCH, "tracking.pulse": SWITCH,
}
PARAM_UNITS = dict(m1="kg", m2="kg", l1="m", l2="m", lc1="m", lc2="m", I1="kg m²", I2="kg m²", f1="N m s/rad",
                   f2="N m s/rad", k="N m/rad", g="m/s²")
GROUPS = (
    ("Model", ("set",) + tuple(f"params.{name}" for name in PARAM_NAMES) + ("dt", "method")),
    ("Reference", ("task2.reference", "task2.T", "task2.window")),
    ("Task 2: cost and Newton", ("task2.Q", "task2.R", "task2.QT", "newton.hessian", "newton.tol",
                                 "newton.max_iter")),
    ("Tracker", ("tracker", "mpc.sqp_iterations", "mpc.horizon", "mpc.terminal", "mpc.u_min", "mpc.u_max",
                 "mpc.solver", "mpc.Q", "mpc.R", "mpc.QT", "tracking.Q", "tracking.R", "tracking.QT")),
    ("Perturbation", ("tracking.perturbation", "tracking.seed", "tracking.perturbation_high")),
    ("Real conditions", ("tracking.measure", "tracking.noise", "tracking.torque_noise", "tracking.mass_mismatch",
                         "tracking.stiffness_mismatch", "tracking.friction_mismatch", "tracking.estimator",
                         "tracking.offset_free", "tracking.kf_noise", "tracking.kf_process",
                         "tracking.kf_disturbance")),
    ("Settling", ("tracking.settle_tol", "tracking.settle_window")),
    ("Robustness and pulse", ("tracking.trials", "tracking.pulse", "tracking.pulse_amplitude",
                              "tracking.pulse_duration")),
    ("Task 1: step reference", ("task1.T", "task1_compare.T", "task1.Q", "task1.R", "task1.QT")),
)


WHOSE = {"mpc": "MPC", "tracking": "TV-LQR"}  # whose weights a section's Q, R, QT are


class Field(NamedTuple):
    """One input of the page."""

    key: str  # the configuration key: the input's data-testid
    group: str
    label: str
    choices: tuple  # the options of a select; () for a text field
    help: str  # what it is, its unit, what raising it does (words.HELP)
    flag: str  # the command line's flag for it, "" when only a TOML file sets it
    tasks: tuple  # the views whose results it changes
    section: str  # the heading of docs/model.md that explains it
    anchor: str  # and its id in the page /docs/model


LABELS = {"task1.T": "T, main case", "task1_compare.T": "T, comparison", "tracking.trials": "trials",
          "tracking.pulse": "pulse"}


def _tasks(key):
    if key.startswith(("task1.", "task1_compare.")):
        return ("task1",)
    if key == "tracking.trials":
        return ("trials",)
    if key.startswith("tracking.pulse"):
        return ("pulse",)
    if key.startswith("mpc."):
        return ("task4",)
    if key in ("tracking.Q", "tracking.R", "tracking.QT"):
        return ("task3",)  # the MPC and its comparison use the MPC's weights
    if key.startswith("tracking.") or key == "tracker":
        return ("task3", "task4")
    return ("task2", "task3", "task4")


def _field(group, key):
    flag = None if key.startswith("params.") else next((f for f in cli.ALL if f.path == key), None)
    section, _, label = key.rpartition(".")
    if section == "params":
        label += f" [{PARAM_UNITS[label]}]"
    elif section in WHOSE and label in ("Q", "R", "QT"):
        label += f" ({WHOSE[section]})"
    heading, anchor = words.section(key)
    return Field(key, group, LABELS.get(key, label), CHOICES.get(key, ()),
                 words.help_text(key),
                 flag.name if flag else ("--params" if key.startswith("params.") else ""), _tasks(key), heading,
                 anchor)


FIELDS = {key: _field(group, key) for group, keys in GROUPS for key in keys}
# The order in which the command line applies a configuration's settings, which decides the field a check
# across fields names: a TOML file's keys first (those without a flag: -1), then --params, then the flags
# in their table's order.
ORDER = {**{f"params.{name}": i for i, name in enumerate(PARAM_NAMES)},
         **{flag.path: len(PARAM_NAMES) + i for i, flag in reversed(list(enumerate(cli.ALL)))}}


def setting(key, text):
    """``(path, value, source)`` of ``text`` typed into the field ``key``, parsed as the command line parses
    its flag. Raises ``InputError`` (``field = key``) in the command line's words."""
    section, _, name = key.rpartition(".")
    if section == "params":
        return cli.param_setting(name, text)
    flag = next((f for f in cli.ALL if f.path == key), None)
    if flag is None:  # a key of the TOML files only: an integer or a number when it reads as one, as in TOML
        return key, _toml_like(text), f"[{section}] {name}"
    if flag.type is None:  # a switch: the command line can only turn it on; here it is true or false
        return key, {"true": True, "false": False}.get(text, text), flag.name
    try:
        return key, flag.type(text), flag.name
    except argparse.ArgumentTypeError as err:  # argparse's own wording of a type error
        raise InputError(f"argument {flag.name}: {err}", field=key, source=flag.name) from None


def _toml_like(text):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read(raw):
    """``(settings, tracker)`` of the page's fields ``{key: text}``; empty fields are the defaults.

    Raises ``InputError`` naming the field for an unknown key, a text that is not a string or is too long,
    or a value that does not parse.
    """
    if not isinstance(raw, dict):
        raise InputError(f"the settings must be an object of field texts, got {type(raw).__name__}")
    tracker = next(t for t in TRACKERS if t.name == DEFAULT_TRACKER)
    settings = []
    for key, text in raw.items():
        if key not in FIELDS:
            raise InputError(f"unknown setting {str(key)[:MAX_TEXT]!r}", field=None)
        if not isinstance(text, str) or len(text) > MAX_TEXT:
            raise InputError(f"{key} must be a text of at most {MAX_TEXT} characters, got {str(text)[:40]!r}",
                             field=key)
        text = text.strip()
        if key == "tracker":
            tracker = _tracker(text or DEFAULT_TRACKER)
        elif text:
            settings.append(setting(key, text))
    settings.sort(key=lambda item: ORDER.get(item[0], -1))  # in the command line's order (see ORDER)
    return settings + [(k, v, f"tracker {tracker.name}") for k, v in tracker.settings], tracker


def _tracker(name):
    for tracker in TRACKERS:
        if tracker.name == name:
            return tracker
    raise InputError(f"tracker must be one of {', '.join(t.name for t in TRACKERS)}, got {name!r}",
                     field="tracker")


def configure(raw, available=None):
    """``(Config, Tracker)`` of the page's fields, through every check the scripts make before computing
    (``config.build``; the memory check of ``app.limits``, as ``main_task4`` makes it for an MPC) and the
    explorer's bounds of one request: the steps of Task 2, the number of trials and the MPC's time. Raises
    ``InputError``; ``cli.message`` words it."""
    settings, tracker = read(raw)
    cfg = config.build(settings)
    limits.check_steps(cfg, MAX_STEPS, what="the explorer")
    trials = cfg.tracking.trials
    if trials > MAX_TRIALS[tracker.task]:
        raise InputError(f"the explorer runs at most {MAX_TRIALS[tracker.task]} trials of {tracker.label} "
                         f"(the scripts run any number), got {trials}", field="tracking.trials")
    # what the scripts check before computing, and a bound of the explorer's own on the MPC's time: a refused
    # horizon names the one limit that applies, with the largest horizon that passes both (limits.check)
    limits.check(cfg, ("task1", "task1_compare", "task2", tracker.task), available,
                 mpc_time=(MAX_MPC_SECONDS, "the explorer"))
    return cfg, tracker


def _text(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ",".join(_text(v) for v in value)
    return config.short(value) if isinstance(value, float) else str(value)


def values(cfg, tracker):
    """``{key: text}`` of the value every field has in ``cfg``: the placeholders of empty fields (defaults
    that depend on others included: the set's parameters, the scaled torque bounds, the transition window;
    words for an unset noise)."""
    full = cfg.to_dict()
    derived = {"mpc.u_min": cfg.torque_bounds()[0], "mpc.u_max": cfg.torque_bounds()[1],
               "task2.window": cfg.task2.transition, "task2.QT": cfg.task2.Q, "tracking.QT": cfg.tracking.Q,
               "task1.QT": cfg.task1.Q,
               "mpc.QT": cfg.mpc.Q, "tracker": tracker.name, "tracking.noise": "none",
               "tracking.kf_noise": "the noise", "tracking.mass_mismatch": 0.0, "tracking.stiffness_mismatch": 0.0,
               "tracking.friction_mismatch": 0.0}
    out = {}
    for key in FIELDS:
        value = config.lookup(full, key)
        value = derived.get(key) if value is None else value
        out[key] = "" if value is None else _text(value)
    return out


def value_of(cfg, key):
    """The value of the configuration key ``key`` in ``cfg``."""
    return config.lookup(cfg.to_dict(), key)


def toml(cfg, raw):
    """The page's settings as a TOML file that ``--config`` reads back to ``cfg`` (the same fingerprints),
    headed by the command that runs them."""
    settings, tracker = read(raw)
    chosen = {path: value for path, value, _ in settings}
    chosen["animation.source"] = tracker.task  # Task 5 replays the loop the page shows
    script = "main_task3.py" if tracker.task == "task3" else "main_task4.py"
    head = (f"# flexlink explorer, config {cfg.fingerprint(tracker.task)[:8]} ({tracker.label})\n"
            f"# python {script} --config this-file.toml\n")
    return head + config.toml_text(chosen)


def describe():
    """The fields as the page builds its form from them (JSON-ready)."""
    return [dict(key=f.key, group=f.group, label=f.label, choices=list(f.choices), help=f.help, flag=f.flag,
                 tasks=list(f.tasks), section=f.section, anchor=f.anchor) for f in FIELDS.values()]
