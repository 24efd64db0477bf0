"""The command line of every script: flags, configuration, output paths, and exit statuses.

The flags, their parsers and the wording of a bad value are the table of ``app.flags``, which the
explorer reads too. Every flag that changes a result sets one field of ``config.Config`` (its
``path``); the configuration is the defaults, then ``--config FILE.toml``,
then the flags (``config.build``). Output flags (``--out``, ``--results``,
``--format``, ``--dpi``, ``--no-plots``, ``--show``) are not part of it.

Exit statuses (``run``):

- 0: done;
- 2: bad input (``errors.InputError``, or an argparse mistake): one line
  ``prog: error: ...`` naming the flag or field and the value, no traceback,
  before any computing;
- 1: a numerical failure (``errors.NumericalError``): one line
  ``prog: failed: status: ...``.
"""

import argparse
import os
import pathlib
import signal
import sys
import tempfile
from typing import NamedTuple

from flexlink.app import config, limits
from flexlink.app.flags import (  # noqa: F401 (the table of flags, which the scripts read as cli.COMMON, ...)
    ALL,
    ANIMATION,
    COMMON,
    MPC,
    NEWTON,
    NOMINAL,
    TASK1,
    TASK2,
    TRACKING,
    WEIGHTS,
    Flag,
    default_text,
    flag_of,
    message,
    number,
    params_settings,
    weight_flags,
)
from flexlink.base.errors import InputError, NumericalError, OutputError
from flexlink.present.style import DPI
from flexlink.present.style import FIGURE_FORMATS as FORMATS


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` with one-line errors (status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(doc, flags, *, outputs=True, plots=True):
    """A parser with ``--config``, ``--params``, the configuration ``flags`` and the output flags."""
    parser = ArgumentParser(description=doc.strip().split("\n\n")[0],
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    group = parser.add_argument_group("configuration (defaults, then --config, then these flags)")
    group.add_argument("--config", metavar="FILE.toml", default=None,
                       help="settings from a TOML file, in the tables of the configuration")
    group.add_argument("--params", metavar="KEY=VALUE,...|FILE.toml", default=None,
                       help="override fields of the parameter set (m1 m2 l1 l2 lc1 lc2 I1 I2 f1 f2 k g), "
                            "e.g. f1=0.5,k=0, or read them from a TOML file")
    for flag in flags:
        default = default_text(flag.path)
        text = flag.help + (f" (default {default})" if default is not None and flag.type is not None else "")
        if flag.type is None:
            group.add_argument(flag.name, dest=_dest(flag), action="store_const", const=True, default=None, help=text)
        else:
            group.add_argument(flag.name, dest=_dest(flag), type=flag.type, default=None, metavar=flag.metavar,
                               help=text)
    if outputs:
        out = parser.add_argument_group("outputs (not part of the configuration)")
        out.add_argument("--out", default="images", help="root folder of the figures (default images)")
        out.add_argument("--results", default="results", help="root folder of the result files (default results)")
        if plots:
            out.add_argument("--no-plots", action="store_true", help="write no figures")
        out.add_argument("--format", default="png", metavar="png[,pdf,svg]", type=_formats,
                         help="file formats of the figures, several separated by commas (default png)")
        out.add_argument("--dpi", type=number("--dpi", int), default=DPI,
                         help=f"resolution of the raster figures (default {DPI})")
        out.add_argument("--show", action="store_true", help="also open the figures in windows")
        out.add_argument("--jobs", type=number("--jobs", int), default=None,
                         help="processes for the trials and the figures (default: the cores; 1: this one only)")
    return parser


def _dest(flag):
    return "cfg_" + flag.name.lstrip("-").replace("-", "_")


def _formats(text):
    formats = tuple(dict.fromkeys(p.strip().lower() for p in text.split(",") if p.strip()))
    bad = [f for f in formats if f not in FORMATS]
    if not formats or bad:
        raise argparse.ArgumentTypeError(f"--format must be one or more of {', '.join(FORMATS)}, got {text!r}")
    return formats


class Outputs(NamedTuple):
    """Where and how a script writes, and how many processes it uses (none of it changes a result)."""

    out: pathlib.Path
    results: pathlib.Path
    plots: bool
    formats: tuple
    dpi: int
    show: bool
    jobs: int = None  # processes for trials and figures; None: the cores


def configuration(args, flags, extra=()):
    """The ``Config`` of parsed ``args``: defaults, ``--config``, ``--params``, the flags, then ``extra``
    ``(path, value, source)`` settings (a script's own, e.g. ``--fast``). Raises ``InputError``."""
    settings = params_settings(args.params) if args.params is not None else []
    for flag in flags:
        value = getattr(args, _dest(flag))
        if value is not None:
            settings.append((flag.path, value, flag.name))
    return config.build(settings + list(extra), toml=args.config)


def check_folder(flag, path):
    """Create ``path`` if needed and prove it writable; raise ``InputError`` naming ``flag`` otherwise."""
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag}: {path} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-check."):
            pass
    except OSError as err:
        raise InputError(f"{flag}: cannot write to {path} ({err.strerror or err})") from None
    return path


def outputs(args, plots=True):
    """The ``Outputs`` of parsed ``args``; the folders are checked before any computing."""
    draw = plots and not getattr(args, "no_plots", False)
    if not 10 <= args.dpi <= 2400:
        raise InputError(f"--dpi must be between 10 and 2400, got {args.dpi}")
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    out = check_folder("--out", args.out) if draw else pathlib.Path(args.out)
    return Outputs(out, check_folder("--results", args.results), draw, args.format, args.dpi, args.show, jobs)


def program():
    return pathlib.Path(sys.argv[0]).name or "flexlink"


def _terminate(signum, frame):
    # SIGTERM ends the run like Ctrl-C: temporary files are removed on the way out
    raise KeyboardInterrupt


def check_limits(cfg):
    """The size checks of ``app.limits``, before any computing."""
    limits.check_mpc_size(cfg)


def exit_status(m, name, settle_tol, settle_window):
    """A script's exit for the closed loop's ``Metrics`` ``m``: 0 when settled or not settled (said in one
    line), ``NumericalError`` when diverged."""
    if m.status == "diverged":
        raise NumericalError("diverged", f"{name}'s closed loop {m.line()}")
    if m.status == "not_settled":
        print(f"{name}: not settled: largest error over the last {settle_window:g} s {m.last_window_error:.1e} "
              f"> {settle_tol:g} (slow, or an offset)")
    return 0


def run(main, argv=None):
    """Run ``main(argv)`` and turn each kind of failure into one line and an exit status.

    ``InputError`` -> 2; ``NumericalError`` and ``OutputError`` (a file the system refused) -> 1.
    Anything else is a bug and keeps its traceback.
    """
    previous = signal.signal(signal.SIGTERM, _terminate) if _main_thread() else None
    try:
        return main(argv)
    except InputError as err:
        print(f"{program()}: error: {message(err)}", file=sys.stderr)
        return 2
    except NumericalError as err:
        print(f"{program()}: failed: {err}", file=sys.stderr)
        return 1
    except OutputError as err:
        print(f"{program()}: failed: cannot write {err}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main_thread():
    import threading

    return threading.current_thread() is threading.main_thread() and os.name == "posix"
