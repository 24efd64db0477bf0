"""What a configuration asks of the machine, checked before anything is computed.

``available_memory`` reads what a new allocation may take; ``check_mpc_size``
refuses an MPC horizon whose precomputed data would not fit, with the
estimate and the largest horizon that fits. Errors name the configuration
field (``InputError.field``), which each front end turns into its own words.
"""

import os

from flexlink.base.errors import InputError
from flexlink.solvers import nmpc
from solver_MPC import memory_estimate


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
    """The largest integer ``n >= start`` with ``fits(n)`` (``fits`` monotone, ``fits(start)`` true)."""
    lo = start
    while fits(lo * 2):
        lo *= 2
    hi = lo * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def check_mpc_size(config, available=None, fraction=0.5):
    """Raise ``InputError`` (field ``mpc.horizon``) when the MPC's data would not fit in ``fraction`` of
    the available memory, with the estimate and the largest horizon that fits."""
    steps = round(config.task2.T / config.dt) - 1
    H = config.mpc.horizon
    available = available_memory() if available is None else available
    if available is None:
        return
    estimate = nmpc.memory_estimate if config.mpc.kind == "nonlinear" else memory_estimate
    need = estimate(steps, H)
    budget = fraction * available
    if need <= budget:
        return
    fits = _largest(lambda h: estimate(steps, h) <= budget)
    raise InputError(f"the condensed QPs of {steps} windows of H = {H} steps need about "
                     f"{need / 2**30:.1f} GiB, more than half of the {available / 2**30:.1f} GiB available; "
                     f"the largest horizon that fits is H = {fits}", field="mpc.horizon")
