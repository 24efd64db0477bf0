"""The settings as a user types them: each configuration field's flag, its text parser and its help, and the
one line that names a bad value.

Both front ends read this table: the command line (``cli``) builds its parsers from it, the explorer
(``flexlink.explorer``) its input fields, so that a value typed into either is parsed by the same function
and a bad one is refused in the same words (``message``). The parsers only turn text into values (raising
``argparse.ArgumentTypeError``, which the command line reports as ``argument FLAG: ...``); every range and
cross-field check lives in ``config``.
"""

import argparse
import math
from typing import NamedTuple

from flexlink.app import config
from flexlink.base.errors import InputError

# --------------------------------------------------------------------------
# Text to values. Range checks live in config; these only parse.
# --------------------------------------------------------------------------


def number(flag, kind=float):
    """A parser of one finite number (``kind`` float or int) for ``flag``."""

    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{flag} must be {'an integer' if kind is int else 'a number'}, got {text!r}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{flag} must be finite, got {text!r}")
        return value

    return parse


def numbers(flag, count):
    """A parser of ``count`` finite numbers separated by commas for ``flag``: a tuple."""

    def parse(text):
        try:
            values = tuple(float(p) for p in text.split(","))
        except ValueError:
            values = ()
        if len(values) != count or not all(math.isfinite(v) for v in values):
            names = ",".join("abcdefgh"[:count])
            raise argparse.ArgumentTypeError(f"{flag} must be {count} finite numbers {names}, got {text!r}")
        return values

    return parse


def sigmas(flag):
    """A parser of one or more finite numbers separated by commas for ``flag``: a tuple."""

    def parse(text):
        try:
            values = tuple(float(p) for p in text.split(","))
        except ValueError:
            values = ()
        if not values or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"{flag} must be one or more finite numbers a[,b,...], got {text!r}")
        return values

    return parse


def perturbation(text):
    """``report``, ``random`` or four numbers ``a,b,c,d``."""
    return text if text in ("report", "random") else numbers("--perturbation", 4)(text)


def params_settings(text):
    """``KEY=VALUE[,KEY=VALUE...]`` or a TOML file: a list of ``(path, value, source)``."""
    if "=" not in text:
        return config.read_params_file(text)
    items = []
    for part in text.split(","):
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"--params: expected KEY=VALUE, got {part!r}")
        items.append(param_setting(key, value))
    return items


def param_setting(key, text):
    """``("params.<key>", value, "--params")`` of one field of ``--params``; a value that is not a number
    raises ``InputError`` (field ``params.<key>``)."""
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"--params: {key} must be a number, got {text!r}", field=f"params.{key}") from None
    return f"params.{key}", value, "--params"


class Flag(NamedTuple):
    """A flag that sets the configuration field ``path``."""

    name: str
    path: str
    type: object  # text -> value; None for a switch (store_true)
    help: str
    metavar: str = None


def default_text(path):
    """The default of the configuration field ``path`` as a help text shows it (``None`` when unset)."""
    value = config._lookup(config.DEFAULT.to_dict(), path if path != "param_set" else "set")
    if value is None:
        return None
    if isinstance(value, list):
        return ",".join(f"{v:g}" for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def weight_flags(section, what):
    """``--Q``, ``--R``, ``--QT`` setting the diagonal weights of ``section`` (e.g. ``"mpc"``)."""
    return [
        Flag("--Q", f"{section}.Q", numbers("--Q", 4), f"diagonal of Q of {what}", "a,b,c,d"),
        Flag("--R", f"{section}.R", number("--R"), f"R of {what}", "r"),
        Flag("--QT", f"{section}.QT", numbers("--QT", 4), f"diagonal of QT of {what} (default: Q)", "a,b,c,d"),
    ]


COMMON = [
    Flag("--set", "set", number("--set", int), "parameter set: 1, 2 or 3"),
    Flag("--dt", "dt", number("--dt"), "sampling time [s]"),
    Flag("--method", "method", str, "discretization: euler or rk4"),
]
NEWTON = [
    Flag("--max-iter", "newton.max_iter", number("--max-iter", int), "at most this many Newton iterations"),
    Flag("--tol", "newton.tol", number("--tol"), "stop when ||du||_2 <= tol [N m]"),
    Flag("--hessian", "newton.hessian", str, "gauss-newton or exact"),
]
NOMINAL = [Flag("--T", "task2.T", number("--T"), "horizon of the nominal (Task 2) trajectory [s]")]
TRACKING = [
    Flag("--perturbation", "tracking.perturbation", perturbation,
         "initial perturbation delta: report (the report's vector), random (U[0, 0.5]^4 from --seed) or a,b,c,d",
         "report|random|a,b,c,d"),
    Flag("--seed", "tracking.seed", number("--seed", int), "seed of the random perturbation and the trials"),
    Flag("--settle-tol", "tracking.settle_tol", number("--settle-tol"),
         "settled: largest |e| over the last 5 s below this [rad, rad/s]"),
    Flag("--trials", "tracking.trials", number("--trials", int),
         "robustness study: N seeded perturbations from U[0, 0.5]^4 (0: none)", "N"),
    Flag("--pulse", "tracking.pulse", None, "scenario: a +3 N m torque pulse for 0.2 s at the transition start"),
    Flag("--mass-mismatch", "tracking.mass_mismatch", number("--mass-mismatch"),
         "plant masses and inertias larger by FRACTION than the model's (every closed loop)", "FRACTION"),
    Flag("--stiffness-mismatch", "tracking.stiffness_mismatch", number("--stiffness-mismatch"),
         "plant stiffness k larger by FRACTION", "FRACTION"),
    Flag("--friction-mismatch", "tracking.friction_mismatch", number("--friction-mismatch"),
         "plant frictions f1, f2 larger by FRACTION", "FRACTION"),
    Flag("--measure", "tracking.measure", str, "what the controller measures: full (the state) or positions"),
    Flag("--noise", "tracking.noise", sigmas("--noise"),
         "sigma of the seeded measurement noise [rad, rad/s]: one number or one per measured state", "SIGMA"),
    Flag("--torque-noise", "tracking.torque_noise", number("--torque-noise"),
         "sigma of a seeded noise on the applied torque [N m]", "SIGMA"),
    Flag("--estimator", "tracking.estimator", str,
         "Kalman filter on the error: on, off or auto (on with --measure positions or --offset-free)"),
    Flag("--offset-free", "tracking.offset_free", None,
         "estimate a constant input disturbance and cancel it (integral action)"),
    Flag("--kf-noise", "tracking.kf_noise", sigmas("--kf-noise"),
         "the filter's measurement sigma (default: --noise, at least 1e-6)", "SIGMA"),
    Flag("--kf-process", "tracking.kf_process", number("--kf-process"),
         "the filter's process-noise sigma on the velocities per step [rad/s]", "SIGMA"),
    Flag("--kf-disturbance", "tracking.kf_disturbance", number("--kf-disturbance"),
         "the filter's random-walk sigma of the disturbance per step [N m]", "SIGMA"),
]
MPC = [
    Flag("--horizon", "mpc.horizon", number("--horizon", int), "prediction horizon [steps]", "H"),
    Flag("--terminal", "mpc.terminal", str, "terminal weight: cost-to-go, Q (the report's code) or dare"),
    Flag("--u-min", "mpc.u_min", number("--u-min"), "lower torque bound [N m] (default -1.5 for Set 1, "
         "scaled with u_eq2 for the other sets)"),
    Flag("--u-max", "mpc.u_max", number("--u-max"), "upper torque bound [N m] (default 15 for Set 1, scaled)"),
    Flag("--solver", "mpc.solver", str, "CasADi QP plugin: daqp, qpoases, osqp or proxqp"),
]


TASK1 = [
    Flag("--T", "task1.T", number("--T"), "horizon of the main case [s]"),
    Flag("--T-compare", "task1_compare.T", number("--T-compare"), "horizon of the comparison case [s]"),
]
TASK2 = [
    Flag("--T", "task2.T", number("--T"), "horizon [s]"),
    Flag("--window", "task2.window", numbers("--window", 2),
         "transition window t_start,t_end [s] (default: [13, 17.5] s scaled to T)", "a,b"),
]
ANIMATION = [
    Flag("--source", "animation.source", str, "closed loop to replay: task3 (TV-LQR) or task4 (MPC)"),
    Flag("--skip", "animation.skip", number("--skip", int),
         "use every K-th sample (default: real-time frames of whole 1/100 s)", "K"),
    Flag("--fps", "animation.fps", number("--fps"),
         "frame rate, at most 100 (default: real time; stored as whole 1/100 s per frame)", "F"),
    Flag("--gif-dpi", "animation.dpi", number("--gif-dpi", int), "resolution of the GIF"),
    Flag("--size", "animation.size", numbers("--size", 2), "size of the GIF [in]", "W,H"),
    Flag("--torque-bar", "animation.torque_bar", None, "draw the torque as a bar beside the arm"),
]
WEIGHTS = {"task1": "the main case", "task2": "the problem", "tracking": "the TV-LQR", "mpc": "the MPC"}
ALL = COMMON + NEWTON + NOMINAL + TRACKING + MPC + TASK1 + TASK2 + ANIMATION + [
    f for section, what in WEIGHTS.items() for f in weight_flags(section, what)]


def flag_of(field, flags=None):
    """The flag that sets the configuration ``field`` (e.g. ``"--horizon"`` for ``"mpc.horizon"``), or None."""
    for flag in ALL if flags is None else flags:
        if flag.path == field:
            return flag.name
    return None


def message(err):
    """The one line of an ``InputError``: with the flag of its field in front when it does not name it."""
    text = str(err)
    flag = flag_of(err.field) if getattr(err, "field", None) else None
    # a parse error is argparse's "argument --T: ...", which names its flag already
    return f"{flag}: {text}" if flag and not text.startswith(("-", flag, "argument ")) else text
