"""The whole pipeline: Tasks 1 to 5 in order, the studies, a summary table and REPORT.md.

One configuration for every task (the defaults, --config, then the flags).
Each task runs through its script's ``run`` and reuses the result files of
the one before (Tasks 3 and 4 track Task 2's optimum, Task 5 replays Task 3).
Every task runs that can: a task that fails gets a FAIL row, and the exit
status is 1 when any did. The studies of main_studies.py follow (skip them
with --no-studies), then REPORT.md, which embeds every figure with its
caption, beside the figures' folder (REPORT-<hash>.md for other settings).

    python run_all.py [--set 1] [--params k=0.6] [--config FILE.toml] [--dt 0.005] [--fast] [--no-gif]
                      [--no-studies]

--fast runs short horizons (for the tests): Task 1 on 6 s and 4 s, Tasks 2
to 5 on 10 s, a small GIF and the studies' reduced grids.
"""

import sys
import time
from typing import Callable, NamedTuple

import numpy as np

import main_studies
import main_task1
import main_task2
import main_task3
import main_task4
import main_task5
from equilibrium import equilibria
from flexlink import cli
from flexlink.app import pipeline
from flexlink.base.errors import InputError, NumericalError, OutputError
from flexlink.base.executor import WorkerError, executor
from flexlink.present import console, plotting, report, style

FLAGS = cli.COMMON
FAST = [("task1.T", 6.0, "--fast"), ("task1_compare.T", 4.0, "--fast"), ("task2.T", 10.0, "--fast"),
        ("animation.skip", 100, "--fast"), ("animation.dpi", 40, "--fast")]


def parse(argv):
    parser = cli.build_parser(__doc__, FLAGS)
    parser.add_argument("--fast", action="store_true", help="short horizons and a small GIF (for the tests)")
    parser.add_argument("--no-gif", action="store_true", help="skip Task 5")
    parser.add_argument("--no-studies", action="store_true", help="skip the studies of main_studies.py")
    parser.add_argument("--no-report", action="store_true", help="write no REPORT.md")
    return parser.parse_args(argv)


def _trajectory_text(run):
    r = run.result
    return f"J = {r.cost:.10g}, {r.iterations} it., ||du|| {r.descent_norm_history[-1]:.1e}, {r.solve_time_s:.3f} s"


def _status(metrics):
    return {"settled": "ok", "not_settled": "not settled", "diverged": "FAIL"}[metrics.status]


def _tracking_text(run):
    m = run.metrics
    if m.status == "diverged":
        return m.line()
    text = f"max |e| {m.max_error:.3f}, final {m.final_error:.1e}"
    if run.mpc is not None:
        us = 1e6 * np.median(run.closed.step_time_s)
        text += f", {run.mpc.steps_qp} QP, {us:.1f} us"
        if run.mpc.fallbacks:
            text += f", {run.mpc.fallbacks} fallbacks"
    return text


class Later(NamedTuple):
    """A task running in a worker (``future`` of ``(seconds, result)``) and how its result makes its rows."""

    future: object
    rows: Callable  # result -> ([(row label, status, text)], files)


def _timed(fn, *args):
    t0 = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - t0, result


def tasks(config, out, args, drawer, runs, background):
    """``[(label, callable -> ([(row label, status, text)], files) or Later)]`` in the order they run; each
    callable also puts its task's result into ``runs``. The figures of Tasks 1 to 4 are drawn by ``drawer``
    while the next task computes, Task 5's GIF by ``background`` (an executor) while the studies do."""
    def task1():
        (main, compare), files = main_task1.run(config, out, drawer=drawer)
        runs["task1"] = (main, compare)
        rows = [(main.title, main), (compare.title + " (compare)", compare)]
        return [(title, "ok" if r.result.converged else "FAIL", _trajectory_text(r)) for title, r in rows], files

    def task2():
        r, files = main_task2.run(config, out, drawer=drawer)
        runs["task2"] = r
        return [(r.title, "ok" if r.result.converged else "FAIL", _trajectory_text(r))], files

    def task3():
        r, files = main_task3.run(config, out, drawer=drawer)
        runs["task3"] = r
        return [("Task 3, TV-LQR", _status(r.metrics), _tracking_text(r))], files

    def task4():
        r, files = main_task4.run(config, out, drawer=drawer)
        runs["task4"] = r
        return [(f"Task 4, MPC ({r.mpc.terminal})", _status(r.metrics), _tracking_text(r))], files

    def task5():  # the longest single job: rendered in a worker while the studies compute
        def rows(result):
            rendered, files = result
            runs["task5"] = rendered
            return [("Task 5, animation", "ok", f"GIF {rendered.gif.stat().st_size / 1e6:.2f} MB, "
                     f"{len(rendered.frames)} frames of {rendered.frame_ms} ms")], files
        return Later(background.submit(_timed, main_task5.run, config, out), rows)

    def studies():
        done, files = main_studies.run(config, out, quick=args.fast, log=lambda line: None, drawer=drawer)
        runs["studies"] = done
        total = sum(s.time_s for s in done)
        return [("Studies", "ok" if all(s.ok for s in done) else "FAIL", f"{len(done)} studies, {total:.1f} s")], \
            files

    items = [("Task 1", task1), ("Task 2", task2), ("Task 3", task3), ("Task 4", task4)]
    if not args.no_gif:
        items.append(("Task 5", task5))
    if not args.no_studies:
        items.append(("Studies", studies))
    return items


def main(argv=None):
    args = parse(argv)
    config = cli.configuration(args, FLAGS, FAST if args.fast else ())
    out = cli.outputs(args)
    cli.check_limits(config)
    style.setup(out.show, out.plots)
    print(console.config_line(config, "all"))
    _, (x_eq2, u_eq2) = equilibria(config.params)
    x_deg = ", ".join(f"{v:g}" for v in np.degrees(x_eq2[:2]).round(4))
    rows = [("Task 0, equilibria", "ok", f"u_eq2 = {u_eq2:.6g} N m at th = [{x_deg}] deg", 0.0)]
    written = []
    t_all = time.perf_counter()
    drawer = plotting.Drawer.for_outputs(out)
    runs = {}
    rows += run_tasks(tasks(config, out, args, drawer, runs, executor(1 if out.jobs == 1 else 2)), written)
    try:
        written += drawer.wait()
    except (WorkerError, OutputError) as err:  # a figure failed (a bug's traceback is above); the results stand
        rows.append(("Figures", "FAIL", str(err), np.nan))
    total = time.perf_counter() - t_all
    table = summary_table(rows)
    if not args.no_report and out.plots:
        written.append(report.write(config, out.out, runs, table, runs.get("studies", ()), out.out, total))
    print()
    print(table)
    print(f"total {total:.1f} s")
    console.files_written(map(pipeline.relative, written))
    return 0 if all(row[1] in ("ok", "not settled") for row in rows) else 1


def _failed(label, err):
    print(f"{label} failed: {err}")
    return [(label, "FAIL", f"{type(err).__name__}: {err}")], []


def _resolve(label, later):
    """``(rows, files, seconds)`` of a task that ran in a worker (a FAIL row when it failed, even by a bug:
    the worker printed its traceback)."""
    try:
        seconds, result = later.future.result()
        results, files = later.rows(result)
    except (NumericalError, InputError, OutputError, WorkerError) as err:
        (results, files), seconds = _failed(label, err), np.nan
    return results, files, seconds


def run_tasks(items, written):
    """Run ``tasks``' items in order (a ``Later`` one finishes while the next ones run); returns the summary
    rows in the items' order and adds the files written to ``written``."""
    done = []  # (label, Later or None, (rows, files, seconds) or None)
    for label, job in items:
        print(f"\n=== {label}", flush=True)
        t0 = time.perf_counter()
        try:
            value = job()
        except (NumericalError, InputError, OutputError) as err:
            value = _failed(label, err)
        later = value if isinstance(value, Later) else None
        done.append((label, later, None if later else (*value, time.perf_counter() - t0)))
    rows = []
    for label, later, outcome in done:
        results, files, seconds = _resolve(label, later) if later else outcome
        written += files
        rows += [(name, status, text, seconds if i == 0 else np.nan) for i, (name, status, text) in enumerate(results)]
    return rows


def summary_table(rows):
    """The summary as fixed-width text: case, status, time, key numbers."""
    width = max(len(r[0]) for r in rows)
    lines = [f"{'case':{width}s}  {'status':11s}  {'time [s]':>8s}  key numbers"]
    for name, status, text, seconds in rows:
        time_text = "" if np.isnan(seconds) else f"{seconds:8.1f}"
        lines.append(f"{name:{width}s}  {status:11s}  {time_text:>8s}  {text}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(cli.run(main))
