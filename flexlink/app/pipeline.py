"""The joining layer: what one task needs from another, as plain functions of the configuration.

Tasks 3 to 5 need Task 2's optimum (``ensure_nominal``); Task 5 needs the
closed loop of Task 3 or 4 (``ensure_tracking``). Each ``ensure_*`` reads the
result file where the configuration puts it (``result_path``), and uses it
only when ``results_io.read`` proves that it fits: same format, complete,
finite, a true rollout, made with exactly the configuration slice the run
needs and from the same upstream result. Otherwise it says why in one line
and computes the result with the same functions the task's own script uses
(``compute_*``), saves it, and goes on. A computation that fails raises
``errors.NumericalError`` with its status.
"""

import pathlib

from flexlink.app import optimal_trajectory, results_io, runs
from flexlink.base.errors import NumericalError
from flexlink.loop.nominal import Nominal

FILES = {"task1": "task1", "task1_compare": "task1_T10", "task2": "task2", "task3": "task3", "task4": "task4"}
KINDS = {"task1": "trajectory", "task1_compare": "trajectory", "task2": "trajectory", "task3": "tracking",
         "task4": "mpc"}
LABELS = {"task2": "Task 2's optimum", "task3": "Task 3's closed loop", "task4": "Task 4's closed loop"}


def result_path(config, task, results_root):
    """``results_root/<tag>/<file>.npz``: the default configuration writes straight into ``results_root``."""
    return config.folder(results_root, task) / f"{FILES[task]}.npz"


def compute_trajectory(config, task, results_root, log=None):
    """Solve the trajectory case ``task`` and save its result file (whatever its status).

    Returns ``(TrajectoryRun, path)``.
    """
    run = optimal_trajectory.solve(config, task, log=log)
    path = results_io.save(result_path(config, task, results_root), "trajectory", config.slice(task),
                           optimal_trajectory.result_arrays(run, config))
    return run, path


def nominal_from(data, config):
    """The ``Nominal`` of a Task 2 result's arrays."""
    return Nominal(t=data["t"], x=data["x"], u=data["u"], params=config.params, dt=config.dt,
                            method=config.method, fingerprint=results_io.content_fingerprint(data))


def _read(config, task, path, source=""):
    # a closed loop ran on the plant, which may differ from the model (mismatch settings)
    plant = runs.plant_of(config, config.params) if task in ("task3", "task4") else config.params
    return results_io.read(path, KINDS[task], config.slice(task), source_fingerprint=source, params=plant,
                           method=config.method)


def read(config, task, results_root, source=""):
    """``results_io.Loaded`` of ``task``'s result file for ``config`` (``source``: the nominal's fingerprint)."""
    return _read(config, task, result_path(config, task, results_root), source)


def ensure_nominal(config, results_root, log=print):
    """Task 2's optimum for ``config``: read when it fits, else recomputed (one line says why) and saved."""
    path = result_path(config, "task2", results_root)
    loaded = _read(config, "task2", path)
    if loaded.data is None:
        log(f"recomputing {LABELS['task2']}: {loaded.reason}")
        run, _ = compute_trajectory(config, "task2", results_root)
        if not run.result.converged:
            raise NumericalError(run.result.status, f"{LABELS['task2']} did not converge: {run.result.message}")
        loaded = _read(config, "task2", path)
        if loaded.data is None:
            raise NumericalError("unreadable", f"the recomputed result does not read back: {loaded.reason}")
    return nominal_from(loaded.data, config)


def compute_tracking(config, task, results_root, nominal, lin=None):
    """Run Task 3 or 4 on ``nominal`` (``lin``: its ``linearize``, computed when not given)
    and save its result file. Returns ``(TrackingRun, path)``.

    A closed loop that diverged is saved too (with its status), then ``NumericalError`` is raised
    by the caller that needs it (``ensure_tracking``) or reported by the script.
    """
    run = (runs.run_task3 if task == "task3" else runs.run_task4)(config, nominal, lin)
    path = results_io.save(result_path(config, task, results_root), KINDS[task], config.slice(task),
                           runs.result_arrays(run, config), source_fingerprint=nominal.fingerprint)
    return run, path


def ensure_tracking(config, task, results_root, log=print):
    """The result arrays of Task 3 or 4 for ``config`` (and its nominal), read or recomputed."""
    nominal = ensure_nominal(config, results_root, log)
    path = result_path(config, task, results_root)
    loaded = _read(config, task, path, nominal.fingerprint)
    if loaded.data is None:
        log(f"recomputing {LABELS[task]}: {loaded.reason}")
        run, _ = compute_tracking(config, task, results_root, nominal)
        if run.metrics.status == "diverged":
            raise NumericalError("diverged", f"{LABELS[task]} diverged: {run.metrics.line()}")
        if run.metrics.status == "lost":
            raise NumericalError("lost", f"{LABELS[task]}: {run.metrics.lost_text()}")
        loaded = _read(config, task, path, nominal.fingerprint)
        if loaded.data is None:
            raise NumericalError("unreadable", f"the recomputed result does not read back: {loaded.reason}")
    return loaded.data


def relative(path):
    """``path`` relative to the working directory when it lies below it (for printing)."""
    path = pathlib.Path(path)
    try:
        return path.resolve().relative_to(pathlib.Path.cwd().resolve())
    except ValueError:
        return path
