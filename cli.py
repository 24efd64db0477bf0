"""Command-line helpers shared by the main scripts.

A mistake on the command line prints one line, ``prog: error: message``, and
exits with status 2, without a traceback.
"""

import argparse
import math
import pathlib
import sys

from dynamics import DT, PARAMETER_SETS


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` with one-line errors (status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _number(text, kind, name):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name} must be {'an integer' if kind is int else 'a number'}, "
                                         f"got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
    return value


def positive_float(name):
    """An argparse type: a finite number > 0."""

    def parse(text):
        value = _number(text, float, name)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {text!r}")
        return value

    return parse


def finite_float(name):
    """An argparse type: a finite number."""
    return lambda text: _number(text, float, name)


def int_at_least(name, low):
    """An argparse type: an integer >= ``low``."""

    def parse(text):
        value = _number(text, int, name)
        if value < low:
            raise argparse.ArgumentTypeError(f"{name} must be at least {low}, got {text!r}")
        return value

    return parse


def vector4(name):
    """An argparse type: four finite numbers separated by commas."""

    def parse(text):
        parts = text.split(",")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            values = []
        if len(values) != 4 or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"{name} must be four finite numbers a,b,c,d, got {text!r}")
        return values

    return parse


def add_common(parser, out, results, plots=True):
    """Options of every task script: parameter set, ``dt``, output folders, plotting.

    ``plots=False`` leaves out ``--no-plots`` (for a script whose output is a figure).
    """
    parser.add_argument("--set", dest="param_set", type=int, choices=sorted(PARAMETER_SETS), default=1,
                        help="parameter set of the SPEC (default 1)")
    parser.add_argument("--dt", type=positive_float("--dt"), default=DT, help=f"sampling time [s] (default {DT})")
    parser.add_argument("--out", default=out, help=f"folder of the figures (default {out})")
    parser.add_argument("--results", default=results, help=f"folder of the result files (default {results})")
    if plots:
        parser.add_argument("--no-plots", action="store_true", help="write no figures")
    parser.add_argument("--show", action="store_true", help="also open the figures in windows")


def run(main, argv=None):
    """Run ``main(argv)``; a ``ValueError`` from bad input becomes a one-line error, status 2."""
    try:
        return main(argv)
    except ValueError as err:
        print(f"{pathlib.Path(sys.argv[0]).name}: error: {err}", file=sys.stderr)
        return 2


def perturbation_arg(text):
    """``report``, ``random`` or four finite numbers ``a,b,c,d`` [rad, rad, rad/s, rad/s]."""
    if text in ("report", "random"):
        return text
    return vector4("--perturbation")(text)


def add_tracking(parser, task):
    """Options of the tracking scripts (Tasks 3 and 4)."""
    parser.add_argument("--T", type=positive_float("--T"), default=30.5,
                        help="horizon of the nominal (Task 2) trajectory [s] (default 30.5)")
    parser.add_argument("--seed", type=int_at_least("--seed", 0), default=0,
                        help="seed of the random perturbation and of the trials (default 0)")
    parser.add_argument("--perturbation", type=perturbation_arg, default="report",
                        help=f"initial perturbation delta: 'report' (the report's vector for {task}, default), "
                             "'random' (U[0, 0.5]^4 from --seed) or a,b,c,d")
    parser.add_argument("--trials", type=int_at_least("--trials", 0), default=0,
                        help="robustness study: N seeded perturbations from U[0, 0.5]^4 (default 0: none)")
    parser.add_argument("--pulse", action="store_true",
                        help="scenario: a +3 N m torque pulse for 0.2 s at t = 13 s")
    parser.add_argument("--mass-mismatch", type=finite_float("--mass-mismatch"), default=None, nargs="?",
                        const=0.1, metavar="FRACTION",
                        help="scenario: plant masses and inertias larger by FRACTION (default 0.1)")
