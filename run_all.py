"""The whole pipeline: Tasks 1 to 5 in order, the studies, a summary table and REPORT.md.

One configuration for every task (the defaults, --config, then the flags).
Each task runs through its script's ``run`` and reuses the result files of
the one before (Tasks 3 and 4 track Task 2's optimum, Task 5 replays Task 3).
Every task runs that can: a task that fails gets a FAIL row, and the exit
status is 1 when any did. The studies of main_studies.py follow (skip them
with --no-studies), then REPORT.md, which embeds every figure with its
caption (REPORT-<hash>.md for other settings): beside the default images/ folder, inside another --out,
or at --report PATH. A file there that this script did not write (its first line says so) is refused
before anything is computed.

    python run_all.py [--set 1] [--params k=0.6] [--config FILE.toml] [--dt 0.005] [--fast] [--no-gif]
                      [--no-studies] [--mpc ltv|nonlinear] [--sqp-iterations N]

--fast runs short horizons (for the tests): Task 1 on 6 s and 4 s, Tasks 2
to 5 on 10 s, a small GIF and the studies' reduced grids.
"""

import json
import math
import pathlib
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
from benchmarks import wrong_m11
from equilibrium import equilibria
from flexlink import cli
from flexlink.app import pipeline
from flexlink.base.errors import InputError, NumericalError, OutputError
from flexlink.base.executor import WorkerError, pool
from flexlink.base.files import write_text
from flexlink.present import console, plotting, report, style

FLAGS = cli.COMMON + cli.MPC_KIND
COARSE_BASIN = 5  # cells a side of the basin map in the default run (main_studies.py --grid draws the fine one)
FAST = [("task1.T", 6.0, "--fast"), ("task1_compare.T", 4.0, "--fast"), ("task2.T", 10.0, "--fast"),
        ("animation.skip", 100, "--fast"), ("animation.dpi", 40, "--fast")]


def parse(argv):
    parser = cli.build_parser(__doc__, FLAGS)
    parser.add_argument("--fast", action="store_true", help="short horizons and a small GIF (for the tests)")
    parser.add_argument("--no-gif", action="store_true", help="skip Task 5")
    parser.add_argument("--no-studies", action="store_true", help="skip the studies of main_studies.py")
    parser.add_argument("--no-report", action="store_true", help="write no REPORT.md")
    parser.add_argument("--report", metavar="PATH", default=None,
                        help="where the report goes (default: REPORT.md beside the default images/ folder, or "
                             "inside another --out); a file that run_all.py did not write is never overwritten")
    return parser.parse_args(argv)


class Row(NamedTuple):
    """One line of the summary: what the report shows, and the times the console adds."""

    name: str
    status: str  # ok, not settled, FAIL
    text: str  # counts and numbers: the same on every run of the same configuration
    seconds: float = math.nan  # the task's wall time (its first row only)
    timing: str = ""  # the solver's own times, for the console


def _trajectory_row(title, run):
    r = run.result
    return Row(title, "ok" if r.converged else "FAIL",
               f"J = {r.cost:.10g}, {r.iterations} it., ||du|| {r.descent_norm_history[-1]:.1e}",
               timing=f"Newton {r.solve_time_s:.3f} s")


def _status(metrics):
    return {"settled": "ok", "not_settled": "not settled", "lost": "FAIL: lost", "diverged": "FAIL"}[metrics.status]


def _tracking_row(name, run):
    m = run.metrics
    if m.status == "diverged":
        return Row(name, _status(m), m.line())
    if m.status == "lost":
        return Row(name, _status(m), m.lost_text())
    text = f"max |e| {m.max_error:.3f}, final {m.final_error:.1e}"
    timing = ""
    if run.mpc is not None:
        text += f", {run.mpc.steps_qp} QP"
        if run.mpc.fallbacks:
            text += f", {run.mpc.fallbacks} fallbacks"
        timing = f"step {1e6 * np.median(run.closed.step_time_s):.1f} us"
    return Row(name, _status(m), text, timing=timing)


class Later(NamedTuple):
    """A task running in a worker (``future`` of ``(seconds, result)``) and how its result makes its rows."""

    future: object
    rows: Callable  # result -> ([Row], files)


def _timed(fn, *args):
    t0 = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - t0, result


def tasks(config, out, args, drawer, runs, background, loops=None):
    """``[(label, callable -> ([Row], files) or Later)]`` in the order they run; each callable also puts its
    task's result into ``runs``. The figures of Tasks 1 to 4 are drawn by ``drawer`` while the next task
    computes, Task 5's GIF by ``background`` (a pool) while the studies do; the studies' closed loops run through
    ``loops`` (the pool of ``--executor``)."""
    def task1():
        (main, compare), files = main_task1.run(config, out, drawer=drawer)
        runs["task1"] = (main, compare)
        return [_trajectory_row(main.title, main), _trajectory_row(compare.title + " (compare)", compare)], files

    def task2():
        r, files = main_task2.run(config, out, drawer=drawer)
        runs["task2"] = r
        if out.plots and "task1" in runs and config.task1.T == config.task2.T:
            drawer.submit(plotting.task1_vs_task2, runs["task1"][0], r, config.folder(out.out, "task2", "Task2"),
                          out.formats, out.dpi)
        return [_trajectory_row(r.title, r)], files

    def task3():
        r, files = main_task3.run(config, out, drawer=drawer)
        runs["task3"] = r
        return [_tracking_row("Task 3, TV-LQR", r)], files

    def task4():
        r, files = main_task4.run(config, out, drawer=drawer)
        runs["task4"] = r
        return [_tracking_row(f"Task 4, {config.mpc.label}", r)], files

    def task5():  # the longest single job: rendered in a worker while the studies compute
        def rows(result):
            rendered, files = result
            runs["task5"] = rendered
            return [Row("Task 5, animation", "ok", f"GIF {len(rendered.frames)} frames of {rendered.frame_ms} ms",
                        timing=f"{rendered.gif.stat().st_size / 1e6:.2f} MB, "
                               f"rendered in {rendered.render_time_s:.1f} s")], files
        return Later(background.submit(_timed, main_task5.run, config, out), rows)

    def wrong():  # the course report's M11 (benchmarks/wrong_m11.py): for the report's comparison, in a worker
        def rows(peaks):
            runs["wrong_m11"] = peaks
            return [], []
        return Later(background.submit(_timed, wrong_m11.wrong_peaks), rows)

    def studies():
        done, files = main_studies.run(config, out, quick=args.fast, log=lambda line: None, drawer=drawer,
                                       basin=None if args.fast else COARSE_BASIN, pool=loops)
        runs["studies"] = done
        names = ", ".join(s.name for s in done)
        return [Row("Studies", "ok" if all(s.ok for s in done) else "FAIL", f"{len(done)} studies: {names}")], files

    items = [("Task 1", task1), ("Task 2", task2), ("Task 3", task3), ("Task 4", task4)]
    if not args.no_gif:
        items.append(("Task 5", task5))
    if out.plots and not args.no_report and not config.tag("all"):  # the comparison is of the default run
        items.append(("The course report's M11", wrong))
    if not args.no_studies:
        items.append(("Studies", studies))
    return items


def _failed(label, err):
    print(f"{label} failed: {err}")
    return [Row(label, "FAIL", f"{type(err).__name__}: {err}")], []


def _resolve(label, later):
    """``(rows, files, seconds)`` of a task that ran in a worker (a FAIL row when it failed, even by a bug:
    the worker printed its traceback)."""
    try:
        seconds, result = later.future.result()
        results, files = later.rows(result)
    except (NumericalError, InputError, OutputError, WorkerError) as err:
        (results, files), seconds = _failed(label, err), math.nan
    return results, files, seconds


def _run_tasks(items, drawer):
    """Run ``tasks``' items in order (a ``Later`` one finishes while the next ones run), then wait for the
    figures; returns the summary ``[Row]`` in the items' order and the files written."""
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
    rows, written = [], []
    for label, later, outcome in done:
        results, files, seconds = _resolve(label, later) if later else outcome
        written += files
        rows += [r._replace(seconds=seconds) if i == 0 else r for i, r in enumerate(results)]
    try:
        written += drawer.wait()
    except (WorkerError, OutputError) as err:  # a figure failed (a bug's traceback is above); the results stand
        rows.append(Row("Figures", "FAIL", str(err)))
    return rows, written


def write_timings(rows, runs, folder, total):
    """``timings.json`` beside the result files: every wall and solve time of the run (times change from run
    to run, so they stay out of the committed REPORT.md)."""
    times = {"total_s": total, "tasks": {r.name: {"wall_s": None if math.isnan(r.seconds) else r.seconds,
                                                  "solver": r.timing} for r in rows}}
    times["studies"] = {s.name: s.time_s for s in runs.get("studies", ())}
    return write_text(pathlib.Path(folder) / "timings.json", json.dumps(times, indent=1) + "\n")


def main(argv=None):
    args = parse(argv)
    config = cli.configuration(args, FLAGS, FAST if args.fast else ())
    out = cli.outputs(args)
    run = ("task1", "task1_compare", "task2", "task3", "task4") + (() if args.no_gif else ("task5",))
    cli.check_limits(config, run, 0 if args.no_studies else main_studies.trials(args.fast))
    report_file = None
    if not args.no_report and out.plots:  # checked before anything is computed
        report_file = report.check_report_path(report.report_path(config, out.out, args.report),
                                               "--report" if args.report is not None else "--out")
    style.setup(out.show, out.plots)
    print(console.config_line(config, "all"))
    _, (x_eq2, u_eq2) = equilibria(config.params)
    x_deg = ", ".join(f"{v:g}" for v in np.degrees(x_eq2[:2]).round(4))
    t_all = time.perf_counter()
    runs = {}
    drawer = plotting.Drawer.for_outputs(out)
    background = pool(1 if out.jobs == 1 else 2)
    with cli.open_pool(out) as loops:  # a cluster that cannot be reached stops the run here, before any work
        rows, written = _run_tasks(tasks(config, out, args, drawer, runs, background, loops), drawer)
    rows.insert(0, Row("Task 0, equilibria", "ok", f"u_eq2 = {u_eq2:.6g} N m at th = [{x_deg}] deg"))
    total = time.perf_counter() - t_all
    written.append(write_timings(rows, runs, config.folder(out.results, "all"), total))
    if report_file is not None:
        written.append(report.write(config, out.out, runs, summary_table(rows, times=False),
                                    runs.get("studies", ()), out.out, keep_studies=args.no_studies,
                                    wrong=_wrong(runs), path=report_file))
    print()
    print(summary_table(rows))
    print(f"total {total:.1f} s (each task's time includes the figures it queued; timings.json has them all)")
    console.files_written(map(pipeline.relative, written))
    if report_file is not None:
        print(f"start with {pipeline.relative(report_file)}: every figure with its caption")
    return 0 if all(row.status in ("ok", "not settled") for row in rows) else 1


def _wrong(runs):
    """``(peaks, table)`` of the course report's M11 for REPORT.md (``benchmarks.wrong_m11``), or ``None``."""
    if "wrong_m11" not in runs or "task2" not in runs:
        return None
    (main, compare), task2 = runs["task1"], runs["task2"]
    right = {}
    for (_, label), run in zip(wrong_m11.LABELS, (compare, main, task2)):
        x = run.result.x
        right[label] = (float(np.abs(x[:, 2]).max()), float(np.abs(x[:, 3]).max()))
    return runs["wrong_m11"], wrong_m11.table(right, runs["wrong_m11"])


def summary_table(rows, times=True):
    """The summary as fixed-width text: case, status, (wall time,) key numbers. The solvers' own times are
    in each task's lines above it and in ``timings.json``."""
    width = max(len(r.name) for r in rows)
    head = f"{'case':{width}s}  {'status':11s}  " + (f"{'wall [s]':>8s}  " if times else "") + "key numbers"
    lines = [head]
    for r in rows:
        wall = "" if math.isnan(r.seconds) else f"{r.seconds:8.1f}"
        lines.append(f"{r.name:{width}s}  {r.status:11s}  " + (f"{wall:>8s}  " if times else "") + r.text)
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(cli.run(main))
