"""The command line of every script: configuration, output paths, and exit statuses (the flags' table and
their parsers: ``flags``).

Every flag that changes a result sets one field of ``config.Config`` (its
``path``); the configuration is the defaults, then ``--config FILE.toml``,
then the flags (``config.build``). Output flags (``--out``, ``--results``,
``--format``, ``--dpi``, ``--no-plots``, ``--show``) are not part of it.

Exit statuses (``run``):

- 0: done;
- 2: bad input (``errors.InputError``, or an argparse mistake): one line
  ``prog: error: ...`` naming the flag or field and the value, no traceback,
  before any computing;
- 1: a numerical failure (``errors.NumericalError``): one line
  ``prog: failed: status: ...``; a closed loop that diverged or was lost
  (``loop.metrics``) is one.
"""

import argparse
import contextlib
import os
import pathlib
import signal
import sys
import tempfile
from typing import NamedTuple

from flexlink.app import config, limits
from flexlink.base.errors import InputError, NumericalError, OutputError
from flexlink.base.executor import EXECUTORS, WorkerError
from flexlink.base.executor import open_pool as open_executor
from flexlink.base.files import make_folder, reason
from flexlink.cli.flags import (  # the flags' table and its parsers, used by every script as cli.NAME
    ALL,
    ANIMATION,
    COMMON,
    MPC,
    MPC_KIND,
    NEWTON,
    NOMINAL,
    TASK1,
    TASK2,
    TRACKING,
    WEIGHTS,
    ArgumentParser,
    Flag,
    default_text,
    metavar,
    number,
    numbers,
    param_setting,
    params_settings,
    perturbation,
    sigmas,
    weight_flags,
)
from flexlink.present.style import DPI
from flexlink.present.style import FIGURE_FORMATS as FORMATS

__all__ = [  # the flags' names (flags) and the command line's own
    "ALL", "ANIMATION", "ArgumentParser", "build_parser", "check_folder", "check_limits", "COMMON", "configuration",
    "default_text", "exit_status", "Flag", "flag_of", "message", "metavar", "MPC", "MPC_KIND", "NEWTON", "NOMINAL",
    "number", "numbers", "open_pool", "Outputs", "outputs", "param_setting", "params_settings", "perturbation",
    "program", "run", "sigmas", "trials_pool", "TASK1", "TASK2", "TRACKING", "weight_flags", "WEIGHTS",
]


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
            group.add_argument(flag.name, dest=_dest(flag), type=flag.type, default=None, metavar=metavar(flag),
                               help=text)
    if outputs:
        out = parser.add_argument_group("outputs (not part of the configuration)")
        out.add_argument("--out", default="images", metavar="FOLDER",
                         help="root folder of the figures (default images)")
        out.add_argument("--results", default="results", metavar="FOLDER",
                         help="root folder of the result files (default results)")
        if plots:
            out.add_argument("--no-plots", action="store_true", help="write no figures")
        out.add_argument("--format", default="png", metavar="png[,pdf,svg]", type=_formats,
                         help="file formats of the figures, several separated by commas (default png)")
        out.add_argument("--dpi", type=number("--dpi", int), default=DPI,
                         help=f"resolution of the raster figures (default {DPI})")
        out.add_argument("--show", action="store_true", help="also open the figures in windows")
        out.add_argument("--jobs", type=number("--jobs", int), default=None, metavar="N",
                         help="processes for the trials and the figures (default: the cores; 1: this one only)")
        out.add_argument("--executor", default="fork", choices=EXECUTORS,
                         help="where the studies' closed loops run: fork (processes of this machine) or dask "
                              "(a LocalCluster of --jobs workers, or the cluster of --scheduler) (default fork)")
        out.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                         help="with --executor dask: the address of a running dask scheduler")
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
    executor: str = "fork"  # where the studies' loops run (base.executor.open_pool)
    scheduler: str = None  # a dask scheduler's address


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
    if not str(path).strip():
        raise InputError(f"{flag}: the folder name is empty")
    path = pathlib.Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise InputError(f"{flag}: {path} is a file, not a folder")
        make_folder(path)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-check."):
            pass
    except OSError as err:
        raise InputError(f"{flag}: cannot write to {path} ({reason(err)})") from None
    return path


def outputs(args, plots=True):
    """The ``Outputs`` of parsed ``args``; the folders are checked before any computing."""
    draw = plots and not getattr(args, "no_plots", False)
    if not 10 <= args.dpi <= 2400:
        raise InputError(f"--dpi must be between 10 and 2400, got {args.dpi}")
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    scheduler = getattr(args, "scheduler", None)
    executor = getattr(args, "executor", "fork")
    if scheduler is not None and executor != "dask":
        raise InputError(f"--scheduler needs --executor dask, got --executor {executor}")
    out = check_folder("--out", args.out) if draw else pathlib.Path(args.out)
    return Outputs(out, check_folder("--results", args.results), draw, args.format, args.dpi, args.show, jobs,
                   executor, scheduler)


def open_pool(out):
    """The pool of the ``Outputs``' ``--executor``, ``--jobs`` and ``--scheduler``; a scheduler that cannot
    be reached is a ``WorkerError`` (one line, exit 1), before any computing."""
    return open_executor(out.executor, out.jobs, out.scheduler)


@contextlib.contextmanager
def trials_pool(out, cfg):
    """A script's pool for its trials: the dask cluster of ``--executor dask`` when ``cfg`` asks for trials
    (connected now, before any work), else ``None`` (the trials fork as they always do); closed afterwards."""
    pool = open_pool(out) if out.executor == "dask" and cfg.tracking.trials else None
    try:
        yield pool
    finally:
        if pool is not None:
            pool.close()


def program():
    return pathlib.Path(sys.argv[0]).name or "flexlink"


def _terminate(signum, frame):
    # SIGTERM ends the run like Ctrl-C: temporary files are removed on the way out
    raise KeyboardInterrupt


def flag_of(field, flags=None):
    """The flag that sets the configuration ``field`` (e.g. ``"--horizon"`` for ``"mpc.horizon"``), or None."""
    for flag in ALL if flags is None else flags:
        if flag.path == field:
            return flag.name
    return None


def check_limits(cfg, tasks, trials=0):
    """The size checks of ``app.limits`` for the ``tasks`` a script runs (and a study's ``trials``), before
    any computing."""
    try:
        limits.check(cfg, tasks, trials=trials)
    except InputError as err:  # named by the flag or the file and key its value came from
        raise cfg.named(err) from None


def message(err):
    """The one line of an ``InputError``: with the flags of its fields in front when it does not name them."""
    text = str(err)
    fields = getattr(err, "field", None) or ()
    fields = (fields,) if isinstance(fields, str) else fields
    flags = [f for f in (flag_of(name) for name in fields) if f is not None]
    if not flags or getattr(err, "source", None) or text.startswith("-"):  # it names where it came from
        return text
    return f"{', '.join(dict.fromkeys(flags))}: {text}"


def exit_status(m, name, settle_tol, settle_window):
    """A script's exit for the closed loop's ``Metrics`` ``m``: 0 when settled or not settled (said in one
    line), ``NumericalError`` (exit 1, one line) when diverged or lost."""
    if m.status == "diverged":
        raise NumericalError("diverged", f"{name}'s closed loop {m.line()}")
    if m.status == "lost":
        raise NumericalError("lost", m.lost_text())
    if m.status == "not_settled":
        print(f"{name}: not settled: largest error over the last {settle_window:g} s {m.last_window_error:.1e} "
              f"> {settle_tol:g} (slow, or an offset)")
    return 0


def run(main, argv=None):
    """Run ``main(argv)`` and turn each kind of failure into one line and an exit status.

    ``InputError`` -> 2; ``NumericalError``, ``OutputError`` (a file the system refused) and ``WorkerError``
    (a worker failed, or no cluster could be reached) -> 1; an
    interruption (Ctrl-C, SIGTERM) -> 130. Anything else is a bug and keeps its traceback.
    """
    previous = signal.signal(signal.SIGTERM, _terminate) if _main_thread() else None
    stdout, sys.stdout = sys.stdout, _Guarded(sys.stdout)
    try:
        status = main(argv)
        sys.stdout.flush()
        return status
    except InputError as err:
        print(f"{program()}: error: {message(err)}", file=sys.stderr)
        return 2
    except NumericalError as err:
        print(f"{program()}: failed: {err}", file=sys.stderr)
        return 1
    except OutputError as err:
        if isinstance(err, _StdoutError):  # nothing more may go there, not even at the exit's flush
            _silence(stdout)
        print(f"{program()}: failed: cannot write {err}", file=sys.stderr)
        return 1
    except WorkerError as err:  # a worker failed (a bug's traceback is above), or no cluster could be reached
        print(f"{program()}: failed: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the files being written were removed on the way out
        print(f"{program()}: interrupted", file=sys.stderr)
        if getattr(main, "__module__", None) == "__main__":  # a script: end now (see _end_now)
            _end_now(130)
        return 130
    finally:
        sys.stdout = stdout
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class _StdoutError(OutputError):
    """The standard output refused a write (a full disk, a closed pipe)."""


class _Guarded:
    """The standard output, whose write errors are ``_StdoutError`` (one line and exit 1, not a traceback)."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except OSError as err:
            raise _StdoutError("the standard output", reason(err)) from None

    def flush(self):
        try:
            self._stream.flush()
        except OSError as err:
            raise _StdoutError("the standard output", reason(err)) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _silence(stream):
    """Point ``stream``'s file descriptor at ``/dev/null`` (its buffer would fail again at the exit)."""
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def _end_now(status, wait_s=0.5):
    """End the process with ``status`` at once, after an interruption. Its files were removed on the way out,
    but the interpreter's own teardown (every compiled kernel and array) can take more than a second; so the
    forked workers get SIGTERM and at most ``wait_s`` to remove theirs, as the normal exit would do, and the
    process ends without the teardown."""
    import multiprocessing

    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    for child in children:
        child.join(wait_s / max(1, len(children)))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def _main_thread():
    import threading

    return threading.current_thread() is threading.main_thread() and os.name == "posix"
