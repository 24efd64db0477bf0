"""The scenarios and the robustness trials of Tasks 3 and 4, for every controller of a task.

A ``Controller`` is a name, a plot style, its bounds and a function
``simulate(x0, w=None, ids=None) -> Closed`` that runs it (one initial state
or a batch) on the configuration's plant and sensing. ``trials`` advances all
the trials of a controller together (the MPC's QP runs only for the trials
whose window has an active bound), split over the cores.
"""

import math
import time
from typing import Callable, NamedTuple

import numpy as np

from flexlink.app.runs import (
    build_mpc,
    metrics_of,
    plant_of,
    predicted_rms,
    sensing_of,
    tracking_gains,
)
from flexlink.base import executor
from flexlink.loop.metrics import error_norms
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import (
    gain_loop,
    loop,
    simulate,
    torque_pulse,
    trial_perturbations,
)


class Controller(NamedTuple):
    """One controller of a task's studies."""

    name: str
    style: str  # the plot style (present.style.STYLE)
    simulate: Callable  # (x0, w=None, ids=None) -> Closed
    bounds: tuple  # (u_min, u_max), or (None, None) for a controller without bounds
    mpc: object = None  # the MPC whose counters the trials read (None for a gain controller)


def controllers(config, task, nominal, lin):
    """The controllers of a task's studies, each on ``config``'s plant and sensing. Task 3: its TV-LQR.
    Task 4: the TV-LQR with the MPC's weights (unconstrained), the MPC, and that TV-LQR clipped to the MPC's
    bounds (the baseline of what the MPC adds where a bound is active)."""
    plant, sensing = plant_of(config, nominal.params), sensing_of(config, nominal, lin)

    def gains(K, bounds=(None, None)):
        return lambda x0, w=None, ids=None: gain_loop(nominal, K, x0, plant, sensing, w, ids, bounds)

    if task == "task3":
        return [Controller("TV-LQR", "actual", gains(tracking_gains(config, lin)), (None, None))]
    mpc, K = build_mpc(config, nominal, lin)
    run = lambda x0, w=None, ids=None: simulate(nominal, mpc, x0, plant, w, sensing, ids)  # noqa: E731
    bounds = (mpc.u_min, mpc.u_max)
    return [Controller("TV-LQR, MPC weights", "tvlqr", gains(K), (None, None)),
            Controller(f"{config.mpc.label} ({mpc.terminal})", "mpc", run, bounds, mpc),
            Controller(CLIPPED, "clipped", gains(K, bounds), bounds)]


CLIPPED = "TV-LQR, clipped"  # the TV-LQR with the MPC's weights, its torque saturated to the MPC's bounds
COUNTS = {"task3": 1, "task4": 3}  # how many controllers ``controllers`` gives a task (a progress bar's total)


class ScenarioRun(NamedTuple):
    """One controller's loop in a scenario."""

    name: str
    style: str
    closed: object  # Closed
    metrics: object  # Metrics
    bounds: tuple = (None, None)  # the controller's torque bounds [N m]


class Scenario(NamedTuple):
    """One disturbance scenario from ``x_opt_0``: its label, file name and each controller's loop."""

    label: str
    name: str
    runs: list  # [ScenarioRun]


def pulse_scenario(config, nominal, items, log=print):
    """Every controller from ``x_opt_0`` (no perturbation) on the run's plant, with a torque pulse at the
    start of the transition."""
    s = config.tracking
    start = config.task2.transition[0]
    w = torque_pulse(nominal, start, s.pulse_duration, s.pulse_amplitude)
    label = f"torque pulse {s.pulse_amplitude:+g} N m on [{start:.2f}, {start + s.pulse_duration:.2f}) s"
    runs = []
    for c in items:
        if c.mpc is not None:
            c.mpc.reset()
        closed = c.simulate(nominal.x[0], w)
        m = metrics_of(config, nominal, closed, c.bounds)
        log(f" pulse, {c.name}:\n   {m.line()}")
        runs.append(ScenarioRun(c.name, c.style, closed, m, c.bounds))
    return Scenario(label, "scenario_pulse", runs)


class TrialSummary(NamedTuple):
    """Robustness study of one controller over ``n`` perturbations."""

    name: str
    success_rate: float  # fraction of trials that settled
    worst_error: float  # max over trials of the largest error
    worst_last_window_error: float
    max_bound_violation: float  # [N m]; nan for a controller without bounds
    diverged: int  # trials that diverged
    error_norms: np.ndarray  # (n, N) |e_t| of every trial (NaN after a divergence)
    fallbacks: int  # MPC fallbacks over all trials (0 for TV-LQR)
    qp_steps: int  # MPC steps that needed the QP solver (0 for TV-LQR)
    time_s: float
    rms_last_window: float  # the largest RMS error over the last window among trials that did not diverge
    estimator_rms: float  # the largest estimator RMS error among them (nan without estimator)
    window_s: float  # the settle window [s]
    lost: int = 0  # trials that were lost (loop.metrics)
    noise_success_rate: float = math.nan  # with noise: the fraction within NOISE_FACTOR of the predicted RMS
    noise_bar: float = math.nan  # with noise: the RMS that the loop's information predicts (runs.predicted_rms)

    def line(self):
        violation = "" if math.isnan(self.max_bound_violation) else f", viol. {self.max_bound_violation:.2g}"
        failed = "".join(f", {n} {what}" for n, what in ((self.lost, "lost"), (self.diverged, "diverged")) if n)
        mpc = f", {self.qp_steps} QP" if self.qp_steps else ""
        mpc += f", {self.fallbacks} fallbacks" if self.fallbacks else ""
        noise = "" if math.isnan(self.noise_success_rate) else \
            f" ({100 * self.noise_success_rate:.0f} % within {NOISE_FACTOR:g}x the predicted RMS {self.noise_bar:.1e})"
        return (f"{self.name}: success {100 * self.success_rate:.0f} %{noise}{failed}, "
                f"worst |e| {self.worst_error:.3g}, last {self.window_s:g} s {self.worst_last_window_error:.0e}"
                f"{violation}{mpc}, {self.time_s:.1f} s")


NOISE_FACTOR = 2.0  # success under noise: RMS over the last window at most this many times runs.predicted_rms


class _Part(NamedTuple):
    """What a worker sends back of its part of the trials."""

    metrics: list
    error_norms: np.ndarray
    fallbacks: int
    qp_steps: int
    closed: object = None  # the loops (``Closed``), when asked for


def _worst(values):
    """The largest of ``values`` that is not NaN (NaN when there is none)."""
    values = [v for v in values if not math.isnan(v)]
    return max(values) if values else math.nan


def _noise_success(parts, bar):
    """The fraction of trials whose RMS error over the last window is at most ``NOISE_FACTOR`` times ``bar``
    (``runs.predicted_rms``; a diverged trial fails); nan without noise."""
    if math.isnan(bar):
        return math.nan
    ms = [m for p in parts for m in p.metrics]
    return float(np.mean([m.status != "diverged" and m.rms_last_window <= NOISE_FACTOR * bar for m in ms]))


def _summary(name, parts, window_s, time_s, bar=math.nan):
    ms = [m for p in parts for m in p.metrics]
    kept = [m for m in ms if m.status != "diverged"]
    return TrialSummary(
        name=name, success_rate=float(np.mean([m.status == "settled" for m in ms])),
        worst_error=max(m.max_error for m in ms),
        worst_last_window_error=max(m.last_window_error for m in kept) if len(kept) == len(ms) else math.inf,
        max_bound_violation=max((m.bound_violation for m in ms), default=math.nan),
        diverged=len(ms) - len(kept), error_norms=np.concatenate([p.error_norms for p in parts]),
        fallbacks=sum(p.fallbacks for p in parts), qp_steps=sum(p.qp_steps for p in parts), time_s=time_s,
        rms_last_window=_worst(m.rms_last_window for m in kept), estimator_rms=_worst(m.estimator_rms for m in kept),
        window_s=window_s, lost=sum(m.status == "lost" for m in ms), noise_success_rate=_noise_success(parts, bar),
        noise_bar=bar)


def trial_part(config, nominal, c, deltas, rows, with_loops=False):
    """The ``_Part`` of the trials ``rows`` of the ``Controller`` ``c`` from ``x_opt_0 + deltas (len(rows),
    4)``; ``with_loops``: with their closed loops (for the caller's own process: they are large)."""
    if c.mpc is not None:
        c.mpc.reset()
    closed = c.simulate(nominal.x[0] + deltas, ids=rows)
    e = error_norms(nominal, closed)
    ms = [metrics_of(config, nominal, loop(closed, i), c.bounds, e[i]) for i in range(len(rows))]
    counters = (c.mpc.fallbacks, c.mpc.steps_qp) if c.mpc is not None else (0, 0)
    return _Part(ms, e, *counters, closed if with_loops else None)


def trials(config, nominal, items, log=print, jobs=None, progress=None, pool=None, lin=None, task=None, first=0):
    """The robustness study: ``config.tracking.trials`` seeded perturbations for every ``Controller``.

    Returns ``[TrialSummary]``. Each controller advances its trials together, split over ``jobs``
    processes (default: the cores); a process sends back only the trials' metrics and error norms. With a
    cluster's ``pool`` (``base.dask_pool``, not a local one) and the ``task`` whose ``controllers`` from index
    ``first`` on are ``items``, the parts run through the pool instead, one per worker, each building its
    controller (``cells.Loops``). ``progress()`` is called once per controller done. ``lin``: the nominal's
    linearization, when the caller has it (for the noise bar).
    """
    remote = pool is not None and not pool.local and task is not None
    s = config.tracking
    deltas = trial_perturbations(s.trials, s.seed, s.perturbation_high)
    lin = linearize(nominal) if lin is None and s.noise is not None else lin
    bar = predicted_rms(config, nominal, lin) if s.noise is not None else math.nan
    jobs = executor.cores() if jobs is None else jobs
    out = []
    for k, c in enumerate(items):
        t0 = time.perf_counter()
        if remote:
            from flexlink.app import cells  # it builds controllers with this module: imported when used

            size = -(-len(deltas) // pool.workers)
            parts = cells.run_trials(pool, cells.Loops(config, task, first + k), nominal, deltas, size)
        else:
            if hasattr(c.mpc, "prepare_batch"):  # the NMPC's batch kernels, loaded once before the workers fork
                c.mpc.prepare_batch()
            parts = executor.split_map(lambda rows, c=c: trial_part(config, nominal, c, deltas[rows], rows),
                                       np.arange(len(deltas)), jobs if len(deltas) >= 8 else 1)
        summary = _summary(c.name, parts, s.settle_window, time.perf_counter() - t0, bar)
        if progress is not None:
            progress()
        log(f" {summary.line()}")
        out.append(summary)
    return out


def task_studies(config, task, nominal, lin, log=print, jobs=None, progress=None, pool=None):
    """The scenarios and the trials that ``config`` asks of Task 3 or 4: ``(scenarios, trial summaries)``; the
    trials' loops through ``pool`` when it is a cluster's (``base.dask_pool``), else forked."""
    if not (config.tracking.pulse or config.tracking.trials):
        return [], []  # nothing asked: the controllers are not built a second time
    items = controllers(config, task, nominal, lin)
    scenarios = [pulse_scenario(config, nominal, items, log)] if config.tracking.pulse else []
    summaries = trials(config, nominal, items, log, jobs, progress, pool=pool, lin=lin, task=task) \
        if config.tracking.trials else []
    return scenarios, summaries
