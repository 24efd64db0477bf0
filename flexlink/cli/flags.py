"""The flags of the scripts: a table of ``Flag`` (name, configuration field, parser, help) and the parsers of
their texts. Range checks live in the configuration (``app.schema``); these only parse. The package
``flexlink.cli`` builds the parsers of the scripts from these tables.
"""

import argparse
import math
import re
from typing import NamedTuple

from flexlink.app import config
from flexlink.base.errors import InputError

_NUMBER = r"(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|inf|nan"


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` with one-line errors (status 2), and negative numbers in every notation (``-1e-6``), alone
    or first in a list (``--perturbation -0.1,0.2,0,0``, ``--window -1,5``), taken as values, to be refused by
    range where a field must be positive."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(rf"^-({_NUMBER})(\s*,\s*[-+]?({_NUMBER}))*$", re.I)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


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


def numbers(flag, count=None):
    """A parser of ``count`` (default: one or more) finite numbers separated by commas for ``flag``: a tuple."""

    def parse(text):
        try:
            values = tuple(float(p) for p in text.split(","))
        except ValueError:
            values = ()
        if values and (count is None or len(values) == count) and all(math.isfinite(v) for v in values):
            return values
        if count is None:
            raise argparse.ArgumentTypeError(f"{flag} must be one or more finite numbers a[,b,...], got {text!r}")
        names = ",".join("abcdefgh"[:count])
        raise argparse.ArgumentTypeError(f"{flag} must be {count} finite numbers {names}, got {text!r}")

    return parse


def sigmas(flag):
    """A parser of one or more finite numbers separated by commas for ``flag`` (a noise's sigmas): a tuple."""
    return numbers(flag)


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
        raise InputError(f"--params: {key} must be a number, got {text!r}", field=f"params.{key}",
                         source="--params") from None
    return f"params.{key}", value, "--params"


class Flag(NamedTuple):
    """A flag that sets the configuration field ``path``."""

    name: str
    path: str
    type: object  # text -> value; None for a switch (store_true)
    help: str
    metavar: str = None


def default_text(path):
    value = config.lookup(config.DEFAULT.to_dict(), path if path != "param_set" else "set")
    if value is None:
        return None
    if isinstance(value, list):
        return ",".join(f"{v:g}" for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def weight_flags(section, what):
    """``--Q``, ``--R``, ``--QT`` setting the diagonal weights of ``section`` (e.g. ``"mpc"``)."""
    QT = (f"diagonal of QT of {what}, the terminal weight of each window with --terminal Q (default: Q); the "
          f"terminal weights cost-to-go and dare are computed, and it is not used" if section == "mpc" else
          f"diagonal of QT of {what} (default: Q)")
    per_set = "; the default is Set 1's, other sets have their own" if section in ("tracking", "mpc") else ""
    return [
        Flag("--Q", f"{section}.Q", numbers("--Q", 4), f"diagonal of Q of {what}{per_set}", "a,b,c,d"),
        Flag("--R", f"{section}.R", number("--R"), f"R of {what}{per_set}", "r"),
        Flag("--QT", f"{section}.QT", numbers("--QT", 4), QT, "a,b,c,d"),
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
_T = config.DEFAULT.tracking  # the defaults quoted in the help texts
_HIGH = f"U[0, {_T.perturbation_high:g}]^4"
NOMINAL = [Flag("--T", "task2.T", number("--T"), "horizon of the nominal (Task 2) trajectory [s]")]
TRACKING = [
    Flag("--perturbation", "tracking.perturbation", perturbation,
         f"initial perturbation delta: report (the report's vector), random ({_HIGH} from --seed) or a,b,c,d",
         "report|random|a,b,c,d"),
    Flag("--seed", "tracking.seed", number("--seed", int), "seed of the random perturbation and the trials"),
    Flag("--settle-tol", "tracking.settle_tol", number("--settle-tol"),
         f"settled: largest |e| over the last {_T.settle_window:g} s below this [rad, rad/s]"),
    Flag("--trials", "tracking.trials", number("--trials", int),
         f"robustness study: N seeded perturbations from {_HIGH} (0: none)", "N"),
    Flag("--pulse", "tracking.pulse", None, f"scenario: a {_T.pulse_amplitude:+g} N m torque pulse for "
         f"{_T.pulse_duration:g} s at the transition start"),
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
    Flag("--u-min", "mpc.u_min", number("--u-min"), f"lower torque bound [N m] (default "
         f"{config.U_BOUNDS_SET1[0]:g} for Set 1, scaled with u_eq2 for the other sets)"),
    Flag("--u-max", "mpc.u_max", number("--u-max"), f"upper torque bound [N m] (default "
         f"{config.U_BOUNDS_SET1[1]:g} for Set 1, scaled)"),
    Flag("--solver", "mpc.solver", str, "window QP: auto (default), riccati, or a CasADi conic plugin on the "
         "condensed QP: daqp, qpoases, osqp, proxqp"),
]
MPC_KIND = [
    Flag("--mpc", "mpc.kind", str, "the MPC: ltv (on the error dynamics along the nominal) or nonlinear "
         "(real-time iteration on the non-linear model)"),
    Flag("--sqp-iterations", "mpc.sqp_iterations", number("--sqp-iterations", int),
         "--mpc nonlinear: QPs per step at most (1: the real-time iteration; more: SQP to convergence)", "N"),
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
ALL = COMMON + NEWTON + NOMINAL + TRACKING + MPC + MPC_KIND + TASK1 + TASK2 + ANIMATION + [
    f for section, what in WEIGHTS.items() for f in weight_flags(section, what)]


METAVARS = {"--dt": "SECONDS", "--T": "SECONDS", "--T-compare": "SECONDS", "--tol": "N_M", "--u-min": "N_M",
            "--u-max": "N_M", "--settle-tol": "X", "--fps": "FPS", "--gif-dpi": "DPI", "--seed": "N", "--set": "N"}


def metavar(flag):
    """The placeholder of a flag's value in ``--help``: its own, a plain word for its field, or ``NAME`` for a
    choice and ``X`` or ``N`` for a number."""
    if flag.metavar or flag.name in METAVARS:
        return flag.metavar or METAVARS[flag.name]
    if flag.type is str:
        return "NAME"
    return "N" if "int" in getattr(flag.type, "__qualname__", "") or "int" in repr(flag.type) else "X"
