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

import numpy as np

import dynamics
from flexlink.app import optimal_trajectory, results_io, runs
from flexlink.base.errors import NumericalError, OutputError
from flexlink.loop.nominal import Nominal
from flexlink.loop.simulate import Closed
from flexlink.solvers import newton

FILES = {"task1": "task1", "task1_compare": "task1_T10", "task2": "task2", "task3": "task3", "task4": "task4"}
KINDS = {"task1": "trajectory", "task1_compare": "trajectory", "task2": "trajectory", "task3": "tracking",
         "task4": "mpc"}
LABELS = {"task2": "Task 2's optimum", "task3": "Task 3's closed loop", "task4": "Task 4's closed loop"}


def result_path(config, task, results_root):
    """``results_root/<tag>/<file>.npz``: the default configuration writes straight into ``results_root``."""
    return config.folder(results_root, task) / f"{FILES[task]}.npz"


def _writable(path):
    """Refuse, before computing, a result path that the save could not replace (a folder in its place)."""
    if path.is_dir():
        raise OutputError(path, "it is a folder, not a file")
    return path


def compute_trajectory(config, task, results_root, log=None):
    """Solve the trajectory case ``task`` and save its result file (whatever its status).

    Returns ``(TrajectoryRun, path)``.
    """
    _writable(result_path(config, task, results_root))
    run = optimal_trajectory.solve(config, task, log=log)
    path = results_io.save(result_path(config, task, results_root), "trajectory", config.slice(task),
                           optimal_trajectory.result_arrays(run, config))
    return run, path


def nominal_from(data, config):
    """The ``Nominal`` of a Task 2 result's arrays."""
    return Nominal(t=data["t"], x=data["x"], u=data["u"], params=config.params, dt=config.dt,
                            method=config.method, fingerprint=results_io.content_fingerprint(data))


CLOSE = 1e-12  # relative tolerance of an array that a result file must hold as the configuration implies
COST_TOL = 1e-10  # relative: the stored cost against the cost recomputed from x and u


def _close(a, b, tol=CLOSE):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= tol * np.maximum(1.0, np.abs(b))))


def trajectory_mismatch(config, task, data):
    """Why the arrays of a trajectory file are not the optimum that ``config`` implies (``None`` when they
    are): the samples ``t = dt arange(N)``, the reference, the weights and ``x_0`` recomputed and compared,
    the stored ``J`` against the cost of ``x`` and ``u``, and ``u`` stationary (Newton's ``||du||`` at it,
    recomputed by one backward sweep, within the tolerance)."""
    cost, x0, _ = optimal_trajectory.build_problem(config, task)
    N = cost.N
    if data["t"].shape != (N,):
        return (f"holds {data['t'].shape[0]} samples, not the {N} of T = {config.case(task).T:g} s at "
                f"dt = {config.dt:g} s")
    if not np.array_equal(data["t"], np.arange(N) * config.dt):
        return f"t is not dt * arange(N) for dt = {config.dt:g} s"
    for key, want in (("x_ref", cost.x_ref), ("u_ref", cost.u_ref), ("Q", cost.Q), ("R", cost.R), ("QT", cost.QT)):
        if not _close(data[key], want):
            return f"{key} is not the configuration's"
    if not _close(data["x"][0], x0):
        return "x[0] is not x_eq1"
    J = cost.total(data["x"], data["u"])
    if not abs(J - data["cost_history"][-1]) <= COST_TOL * max(1.0, abs(J)):
        return f"stores J = {data['cost_history'][-1]:.10g}, but its x and u cost {J:.10g}"
    model = dynamics.model(config.params, config.dt, config.method)
    norm = newton.descent_norm(model, cost, data["x"], data["u"], config.newton.hessian)
    if not norm <= config.newton.tol:
        return f"u is not an optimum: ||du|| = {norm:.2e} > tol {config.newton.tol:g}"
    return None


def tracking_mismatch(config, task, data, nominal):
    """Why the arrays of a Task 3 or 4 file are not the closed loop that ``config`` and ``nominal`` imply
    (``None`` when they are): ``t``, ``x_opt`` and ``u_opt`` the nominal's, the perturbation and the MPC's
    bounds, horizon and terminal weight the configuration's, and the stored metrics and status those of
    ``x`` (recomputed)."""
    for key, want in (("t", nominal.t), ("x_opt", nominal.x), ("u_opt", nominal.u),
                      ("delta", config.tracking.delta(task))):
        if not (data[key].shape == np.shape(want) and np.array_equal(data[key], want)):
            return f"{key} is not the {'configuration' if key == 'delta' else 'nominal'}'s"
    bounds = (None, None)
    if task == "task4":
        bounds = config.torque_bounds()
        for key, want in (("u_min", bounds[0]), ("u_max", bounds[1]), ("horizon", config.mpc.horizon),
                          ("terminal", config.mpc.terminal)):
            if data[key].item() != want:
                return f"{key} = {data[key].item()!r} is not the configuration's {want!r}"
    closed = Closed(data["x"], data["u"], np.zeros(nominal.steps), np.zeros(nominal.steps, dtype=int),
                    np.array(-1), data["u_cmd"], data.get("e_hat"), data.get("d_hat"))
    m = runs.metrics_of(config, nominal, closed, bounds)
    for key, value in (("status", m.status), ("max_error", m.max_error), ("final_error", m.final_error),
                       ("last_window_error", m.last_window_error)):
        stored = data[key].item()
        if not (stored == value if key == "status" else _close(stored, value)):
            return f"stores {key} = {stored!r}, but its x gives {value!r}"
    return None


def _read(config, task, path, source="", nominal=None):
    # a closed loop ran on the plant, which may differ from the model (mismatch settings)
    plant = runs.plant_of(config, config.params) if task in ("task3", "task4") else config.params
    loaded = results_io.read(path, KINDS[task], config.slice(task), source_fingerprint=source, params=plant,
                             method=config.method)
    if loaded.data is None:
        return loaded
    if KINDS[task] == "trajectory":
        reason = trajectory_mismatch(config, task, loaded.data)
    else:
        reason = tracking_mismatch(config, task, loaded.data, nominal)
    return loaded if reason is None else results_io.Loaded(None, f"{path}: {reason}")


def read(config, task, results_root, nominal=None):
    """``results_io.Loaded`` of ``task``'s result file for ``config``; a closed loop (Task 3 or 4) must have
    been computed from ``nominal``, the ``Nominal`` it tracks."""
    source = "" if nominal is None else nominal.fingerprint
    return _read(config, task, result_path(config, task, results_root), source, nominal)


def _say(log, label, loaded):
    """One line: a first run computes, a file that does not fit is recomputed, and why."""
    if loaded.missing:
        log(f"computing {label} ({loaded.reason.rsplit(': ', 1)[0]} does not exist yet)")
    else:
        log(f"recomputing {label}: {loaded.reason}")


def ensure_nominal(config, results_root, log=print, written=None):
    """Task 2's optimum for ``config``: read when it fits, else recomputed (one line says why) and saved
    (its path appended to ``written``)."""
    path = result_path(config, "task2", results_root)
    loaded = _read(config, "task2", path)
    if loaded.data is None:
        _say(log, LABELS["task2"], loaded)
        run, _ = compute_trajectory(config, "task2", results_root)
        if written is not None:
            written.append(path)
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
    _writable(result_path(config, task, results_root))
    run = (runs.run_task3 if task == "task3" else runs.run_task4)(config, nominal, lin)
    path = results_io.save(result_path(config, task, results_root), KINDS[task], config.slice(task),
                           runs.result_arrays(run, config), source_fingerprint=nominal.fingerprint)
    return run, path


def ensure_tracking(config, task, results_root, log=print, written=None):
    """The result arrays of Task 3 or 4 for ``config`` (and its nominal), read or recomputed (the paths of
    what was saved appended to ``written``)."""
    nominal = ensure_nominal(config, results_root, log, written)
    path = result_path(config, task, results_root)
    loaded = _read(config, task, path, nominal.fingerprint, nominal)
    if loaded.data is None:
        _say(log, LABELS[task], loaded)
        run, _ = compute_tracking(config, task, results_root, nominal)
        if written is not None:
            written.append(path)
        if run.metrics.status == "diverged":
            raise NumericalError("diverged", f"{LABELS[task]} diverged: {run.metrics.line()}")
        if run.metrics.status == "lost":
            raise NumericalError("lost", f"{LABELS[task]}: {run.metrics.lost_text()}")
        loaded = _read(config, task, path, nominal.fingerprint, nominal)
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
