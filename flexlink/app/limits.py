"""What a configuration asks of the machine, checked before anything is computed.

Every size that a configuration implies is estimated from the configuration
alone, as an upper bound of the bytes its run allocates: the samples of each
horizon (``T / dt``) with Newton's iterations, the closed loops and the MPC's
windows, the robustness trials, the GIF's frames and pixels. ``check`` refuses
a run whose estimate passes half the memory available, naming the field, the
estimate and the largest value that fits. Errors name the configuration field
(``InputError.field``), which each front end turns into its own words (the
command line into its flag, the explorer into its input). The estimates are
calibrated against measured peaks (tracemalloc) in ``tests/app/test_limits.py``.
"""

import math
import os

from dynamics import DT
from flexlink.base.errors import InputError
from flexlink.solvers import nmpc
from solver_MPC import AUTO, RICCATI, memory_estimate, qp_path

GIF_MAX_FPS = 100  # a GIF's delays are whole centiseconds: at most one frame per 0.01 s
GIF_MAX_DELAY_S = 655.35  # and at most 65535 cs
GIF_MIN_FPS = 1 / GIF_MAX_DELAY_S
GIF_MAX_PIXELS = 4e6  # pixels of a GIF frame (2000 x 2000): the renderer keeps 16 frames to choose the palette
GIF_MAX_FRAMES = 20000  # about two minutes of rendering
GIF_DEFAULT_FRAMES = 350  # at most, with the default skip (gif.MAX_FRAMES)
FRACTION = 0.5  # of the available memory that a run may take
BYTES = 8  # of a double
# doubles per sample (and per iteration, per trial) of each part of a run, measured with margin
NEWTON_PER_ITERATION, NEWTON_FIXED = 12, 160  # iterates, directions, histories; workspace, references
TRACKING_FIXED = 400  # linearization, TV-LQR, closed loops, filter, result arrays (Task 4 adds the MPC)
PER_TRIAL = 24  # a trial's states, torques, noises, estimates and error norms
GIF_BYTES_PER_PIXEL = 120  # the palette's 16 sample frames, their mosaic, the canvas
FIXED = 2**23  # the compiled kernels' buffers (chunks of 1024 stages) and the like, whatever the horizon
# time, as an estimate: a step of the MPC whose window needs the QP. By the Riccati passes (solver_MPC's default
# path) it costs about RICCATI_STEP_S + RICCATI_STAGE_S H, linear in H (benchmarks/bench_mpc_scaling.py, the
# median processor time of the bound-active steps on a loaded 2-core machine: LTV MPC 63 us at H = 25, 0.22 ms
# at 400, 2.1 ms at 4000; NMPC 61 us, 0.51 ms and 4.5 ms; wall times up to twice that, hence the margin); by a
# conic plugin on the condensed QP, about QP_STEP_S at H = QP_STEP_H, growing as H^3 (30 us at H = 25, 0.20 s
# at H = 500)
RICCATI_STEP_S = {"ltv": 1e-4, "nonlinear": 1e-4}
RICCATI_STAGE_S = {"ltv": 1e-6, "nonlinear": 2.5e-6}
QP_STEP_S, QP_STEP_H = 3e-5, 25
SLOW_RUN_S = 60.0  # a Task 4 that may take longer than this is said so before it starts


def available_memory():
    """Bytes of memory available to a new allocation (``MemAvailable``), or ``None`` when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _largest(fits, start=1):
    """The largest integer ``n >= start`` with ``fits(n)`` (``fits`` monotone decreasing), or ``start - 1``
    when even ``start`` does not fit."""
    if not fits(start):
        return start - 1
    if not fits(max(start, 1)):
        return start
    lo = max(start, 1)
    while fits(lo * 2):
        lo *= 2
    hi = lo * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def samples(config, task):
    """``N = round(T / dt)`` of a trajectory task, or of the nominal that Tasks 3 to 5 track."""
    case = config.case(task if task in ("task1", "task1_compare") else "task2")
    return round(case.T / config.dt)


def newton_bytes(N, max_iter):
    """Newton's method on ``N`` samples with at most ``max_iter`` iterations (all their iterates kept)."""
    return BYTES * N * (NEWTON_PER_ITERATION * (max_iter + 2) + NEWTON_FIXED) + FIXED


def tracking_bytes(N, horizon=None, kind="ltv", solver=AUTO):
    """A task's closed loops on ``N`` samples (Task 3; with ``horizon``, Task 4 and its MPC of ``kind``, its window
    QP by ``solver``)."""
    estimate = nmpc.memory_estimate if kind == "nonlinear" else memory_estimate
    mpc = 0 if horizon is None else estimate(N - 1, horizon, solver)
    return BYTES * N * TRACKING_FIXED + mpc + FIXED


def trials_bytes(N, trials):
    """``trials`` closed loops of ``N`` samples advanced together."""
    return BYTES * N * trials * PER_TRIAL


def gif_frames(config):
    """The most frames the GIF can have (``GIF_DEFAULT_FRAMES`` with the default skip)."""
    skip = config.animation.skip
    return GIF_DEFAULT_FRAMES if skip is None else math.ceil(samples(config, "task5") / skip) + 1


class _Budget:
    def __init__(self, available):
        self.available = available
        self.bytes = None if available is None else FRACTION * available

    def refuse(self, what, need, field, largest):
        raise InputError(f"{what} needs about {_size(need)}, more than half of the {_size(self.available)} "
                         f"available; {largest}", field=field)


def _size(n):
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n / 2**10:.3g} KiB"


def _horizon_field(config, task):
    name = task if task in ("task1", "task1_compare") else "task2"
    return (f"{name}.T", "dt") if config.dt != DT else f"{name}.T"


def _check_newton(config, task, budget):
    N, max_iter = samples(config, task), config.newton.max_iter
    need = newton_bytes(N, max_iter)
    if need <= budget.bytes:
        return
    name = task if task in ("task1", "task1_compare") else "task2"
    T_max = _largest(lambda n: newton_bytes(n, max_iter) <= budget.bytes, 2) * config.dt
    if N <= 1_000_000 and config.newton.max_iter > 1000:  # a modest horizon: the iterations are the excess
        fits = max(0, _largest(lambda k: newton_bytes(N, k) <= budget.bytes, 0))
        budget.refuse(f"Newton's method with max_iter = {max_iter} on {N} samples", need, "newton.max_iter",
                      f"the largest max_iter that fits is {fits}")
    budget.refuse(f"{name}.T = {config.case(name).T:g} s ({N} samples of dt = {config.dt:g} s, max_iter = "
                  f"{max_iter})", need, _horizon_field(config, task), f"the largest T that fits is {T_max:g} s")


def _check_tracking(config, task, budget, trials, max_mpc_seconds=None):
    N = samples(config, task)
    H, kind, solver = (config.mpc.horizon if task == "task4" else None), config.mpc.kind, config.mpc.solver
    need = tracking_bytes(N, H, kind, solver)
    if need > budget.bytes:
        if H is not None and tracking_bytes(N, 1, kind, solver) <= budget.bytes:
            fits = largest_horizon(config, max_mpc_seconds, budget.available)  # the time bound's too, if any
            budget.refuse(f"the MPC's {N - 1} windows of H = {H} steps", need, "mpc.horizon",
                          f"the largest horizon that fits is H = {fits}")
        T_max = _largest(lambda n: tracking_bytes(n, H, kind, solver) <= budget.bytes, 2) * config.dt
        budget.refuse(f"the closed loops of {N} samples", need, _horizon_field(config, task),
                      f"the largest T that fits is {T_max:g} s")
    if trials_bytes(N, trials) > budget.bytes - need:
        fits = max(0, int((budget.bytes - need) // trials_bytes(N, 1)))
        budget.refuse(f"{trials} trials of {N} samples", need + trials_bytes(N, trials), "tracking.trials",
                      f"the largest number of trials that fits is {fits}")


def _check_gif(config, budget):
    a = config.animation
    frames = gif_frames(config)
    if frames > GIF_MAX_FRAMES:
        smallest = math.ceil(samples(config, "task5") / (GIF_MAX_FRAMES - 1))
        raise InputError(f"skip = {a.skip} gives {frames} frames, more than the {GIF_MAX_FRAMES} a GIF may have; "
                         f"the smallest skip is {smallest}", field="animation.skip")
    need = GIF_BYTES_PER_PIXEL * a.size[0] * a.size[1] * a.dpi ** 2
    if budget.bytes is not None and need > budget.bytes:
        fits = int(math.sqrt(budget.bytes / (GIF_BYTES_PER_PIXEL * a.size[0] * a.size[1])))
        budget.refuse(f"a GIF of {a.size[0]:g} x {a.size[1]:g} in at {a.dpi} dpi", need, "animation.dpi",
                      f"the largest dpi that fits is {fits}")


def check(config, tasks, available=None, trials=0, mpc_time=None):
    """Raise ``InputError`` when a task of ``tasks`` ("task1", ..., "task5") would need more than half of the
    ``available`` memory (default: what the system says; nothing is checked when it cannot say). ``trials``:
    the trials a study runs besides the configuration's own. ``mpc_time = (max_seconds, what)``: a front end's
    bound on Task 4's MPC time too (``check_mpc_time``); then either refusal names the largest horizon that
    both allow, never one that the other refuses.
    """
    if "task5" in tasks:
        _check_gif(config, _Budget(None))  # the frame count does not depend on the memory
    budget = _Budget(available_memory() if available is None else available)
    max_seconds = None if mpc_time is None else mpc_time[0]
    for task in tasks if budget.bytes is not None else ():
        if task in ("task1", "task1_compare", "task2"):
            _check_newton(config, task, budget)
        elif task in ("task3", "task4"):
            _check_newton(config, "task2", budget)
            _check_tracking(config, task, budget, max(config.tracking.trials, trials),
                            max_seconds if task == "task4" else None)
        elif task == "task5":
            _check_gif(config, budget)
    if mpc_time is not None and "task4" in tasks:
        check_mpc_time(config, max_seconds, mpc_time[1], budget.available)


def _duration(seconds):
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


def qp_step_seconds(horizon, kind="ltv", solver=AUTO):
    """The estimated time of one step of the MPC of ``kind`` whose window needs the QP at ``horizon`` steps, on
    the path that ``solver`` takes there (``solver_MPC.qp_path``) [s]."""
    if qp_path(solver, horizon) == RICCATI:
        return RICCATI_STEP_S[kind] + RICCATI_STAGE_S[kind] * horizon
    return QP_STEP_S * (horizon / QP_STEP_H) ** 3


def worst_mpc_seconds(config, horizon=None):
    """The estimated longest time of Task 4's MPC (``horizon``: the configuration's): every step needing the
    QP, as a step with a bound active does [s]."""
    steps, s = samples(config, "task2") - 1, config.mpc
    return steps * qp_step_seconds(s.horizon if horizon is None else horizon, s.kind, s.solver)


def mpc_time_warning(config):
    """A warning line when Task 4's MPC may take longer than ``SLOW_RUN_S`` (``worst_mpc_seconds``), else
    ``None``: the memory check lets a long horizon through that takes minutes."""
    worst, s = worst_mpc_seconds(config), config.mpc
    if worst <= SLOW_RUN_S:
        return None
    return (f"warning: with H = {s.horizon} a step with a bound active takes about "
            f"{qp_step_seconds(s.horizon, s.kind, s.solver):.2g} s: Task 4 may take up to {_duration(worst)}")


def largest_horizon(config, max_seconds=None, available=None):
    """The largest MPC horizon of ``config`` (its other settings kept) whose windows fit half of the
    ``available`` memory (default: what the system says; unbounded when it cannot say) and, with
    ``max_seconds``, whose MPC is estimated to take at most that long (``worst_mpc_seconds``)."""
    available = available_memory() if available is None else available
    N, kind, solver = samples(config, "task4"), config.mpc.kind, config.mpc.solver

    def fits(h):
        if available is not None and tracking_bytes(N, h, kind, solver) > FRACTION * available:
            return False
        return max_seconds is None or worst_mpc_seconds(config, h) <= max_seconds

    return _largest(fits)


def check_mpc_time(config, max_seconds, what, available=None):
    """Raise ``InputError`` (field ``mpc.horizon``) when Task 4's MPC may take longer than ``max_seconds``
    (``worst_mpc_seconds``); ``what`` names the front end that sets the bound (the explorer bounds each request).
    The largest horizon it names is also one that fits the memory (``largest_horizon``)."""
    H = config.mpc.horizon
    if worst_mpc_seconds(config) <= max_seconds:
        return
    fits = largest_horizon(config, max_seconds, available)
    cost = "about H" if qp_path(config.mpc.solver, H) == RICCATI else "about H^3"
    raise InputError(f"{what} solves MPC windows of at most H = {fits} steps at T = {config.task2.T:g} s "
                     f"(a step with a bound active costs {cost}: up to {_duration(worst_mpc_seconds(config))} "
                     f"at H = {H}), got {H}", field="mpc.horizon")


def check_steps(config, max_steps, what):
    """Raise ``InputError`` (field ``task2.T``) when Task 2's horizon holds more than ``max_steps`` steps of
    ``dt``; ``what`` names the front end that sets the bound (the explorer bounds each request)."""
    steps = samples(config, "task2") - 1
    if steps > max_steps:
        raise InputError(f"{what} solves at most {max_steps} steps, got T / dt = {config.task2.T:g} s / "
                         f"{config.dt:g} s = {steps} steps; shorten T or lengthen dt", field="task2.T")
