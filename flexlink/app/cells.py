"""Batches of closed loops as plain data, so that any worker can run them: on a fork of this process or on a
dask worker of another machine (``base.executor``, ``base.dask_pool``).

A ``Loops`` names a controller by what builds it, not by the object: a configuration, a task and the index of
the controller in ``trials.controllers(config, task, nominal, lin)``. A chunk of work is a ``Loops``, the
``Nominal`` it tracks (sent to each worker once, ``Pool.share``) and a list of perturbations ``(n, 4)``;
what comes back is arrays (``Cells``). A worker builds each controller once, from the configuration, with
its own compiled kernels (the compile cache of its machine, ``FLEXLINK_CACHE``), and keeps it for the chunks
that follow (``_built``); ``reset()`` before each chunk makes a chunk's numbers independent of what ran
before it on that worker, of which worker ran it and of the other loops in its batch (every batched
operation is row by row), so that a map assembled from chunks is the same on any pool.
"""

import time
from typing import NamedTuple

import numpy as np

from flexlink.app import trials as trials_mod
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import loop


class Loops(NamedTuple):
    """A controller as data: ``trials.controllers(config, task, nominal, lin)[index]``."""

    config: object  # config.Config (a frozen dataclass: it pickles)
    task: str  # "task3" or "task4"
    index: int


class Cells(NamedTuple):
    """The outcomes of a chunk's loops, one entry per perturbation."""

    status: np.ndarray  # (n,) str, of loop.metrics.STATUSES
    last_window_error: np.ndarray  # (n,) [rad, rad/s]; inf when diverged
    max_error: np.ndarray  # (n,)
    violation: np.ndarray  # (n,) [N m]; nan for a controller without bounds
    time_s: float  # the chunk's wall time in its worker
    kept: tuple = None  # (error norms (N,), applied torque (N-1,)) of the loop ``keep``, when asked for


_built = {}  # (nominal fingerprint, configuration fingerprint, task) -> [trials.Controller], per process
_linearized = {}  # nominal fingerprint -> Linearization


def controller(loops, nominal):
    """The ``trials.Controller`` of ``loops`` along ``nominal``, built once per process (its batch kernels
    loaded, so that forked children inherit them)."""
    key = (nominal.fingerprint, loops.config.fingerprint("all"), loops.task)
    if key not in _built:
        if nominal.fingerprint not in _linearized:
            _linearized.clear()  # one nominal at a time: a new one replaces the old
            _built.clear()
            _linearized[nominal.fingerprint] = linearize(nominal)
        _built[key] = trials_mod.controllers(loops.config, loops.task, nominal, _linearized[nominal.fingerprint])
    c = _built[key][loops.index]
    if hasattr(c.mpc, "prepare_batch"):
        c.mpc.prepare_batch()
    return c


def run_cells(loops, nominal, deltas, ids=None, keep=None):
    """The ``Cells`` of ``loops``' controller from ``x_opt_0 + deltas (n, 4)``, the loops advanced together.
    ``ids (n,)`` number them (their noise seeds, and ``keep``: the id of a loop whose error norms and torque
    come back too)."""
    t0 = time.perf_counter()
    c = controller(loops, nominal)
    deltas = np.asarray(deltas, dtype=float)
    ids = np.arange(len(deltas)) if ids is None else np.asarray(ids)
    part = trials_mod.trial_part(loops.config, nominal, c, deltas, ids, with_loops=keep is not None)
    ms = part.metrics
    kept = next(((part.error_norms[k], np.asarray(loop(part.closed, k).u, dtype=float))
                 for k, i in enumerate(ids) if i == keep), None)
    return Cells(np.array([m.status for m in ms]), np.array([m.last_window_error for m in ms]),
                 np.array([m.max_error for m in ms]), np.array([m.bound_violation for m in ms]),
                 time.perf_counter() - t0, kept)


def chunks(n, size):
    """Index arrays of ``ceil(n / size)`` chunks of ``range(n)``, each every ``len``-th index (so that the far
    and near cells, which cost unequally, spread over the chunks). Depends on ``n`` and ``size`` only."""
    count = max(1, -(-n // size))
    return [np.arange(k, n, count) for k in range(count) if k < n]


def join(parts, orders, n):
    """One ``Cells`` of ``n`` loops from the chunks' ``parts`` and their index arrays ``orders``: each entry
    in its place, whatever ran it (``time_s``: the chunks' worker seconds added up)."""
    out = {name: np.empty(n, dtype=getattr(parts[0], name).dtype) for name in Cells._fields[:4]}
    for part, order in zip(parts, orders):
        for name in out:
            out[name][order] = getattr(part, name)
    kept = next((p.kept for p in parts if p.kept is not None), None)
    return Cells(**out, time_s=float(sum(p.time_s for p in parts)), kept=kept)


def run(pool, loops, nominal, deltas, size, keep=None, on_cells=None):
    """``loops``' controller from every perturbation of ``deltas (n, 4)`` through ``pool`` in chunks of at most
    ``size``: one ``Cells`` in the order of ``deltas``. ``on_cells(k)`` is told of ``k`` more loops done as
    each chunk comes back."""
    return run_many(pool, [loops], nominal, [deltas], size, keep, on_cells)[0]


def run_many(pool, specs, nominal, deltas, size, keep=None, on_cells=None):
    """Several controllers at once (``specs`` ``[Loops]``, ``deltas`` one ``(n, 4)`` array each) through one
    ``pool.map``, so that the workers stay busy from the first controller to the last: ``[Cells]``."""
    if pool.local:  # a fork pool: build in this process once, the children inherit
        for spec in specs:
            controller(spec, nominal)
    shared = pool.share(nominal)
    items, whose = [], []
    parts = [chunks(len(d), size) for d in deltas]
    for k in range(max(map(len, parts))):  # the controllers' chunks in turn: the rate so far is the whole map's
        for j, (spec, d) in enumerate(zip(specs, deltas)):
            if k < len(parts[j]):
                items.append((spec, shared, d[parts[j][k]], parts[j][k], keep))
                whose.append((j, parts[j][k]))
    done = None if on_cells is None else (lambda k, value: on_cells(len(value.status)))
    parts = pool.map(run_cells, items, done)
    return [join([p for p, (i, _) in zip(parts, whose) if i == j], [o for i, o in whose if i == j], len(d))
            for j, d in enumerate(deltas)]


def _trial_part(loops, nominal, deltas, rows):
    return trials_mod.trial_part(loops.config, nominal, controller(loops, nominal), deltas, rows)


def run_trials(pool, loops, nominal, deltas, size):
    """The robustness trials of ``loops``' controller from ``x_opt_0 + deltas (n, 4)`` through ``pool``, in
    contiguous parts of at most ``size``: the ``trials._Part`` of each, in order (``trials.trials``)."""
    if pool.local:
        controller(loops, nominal)
    shared = pool.share(nominal)
    rows = np.arange(len(deltas))
    parts = [rows[k : k + size] for k in range(0, len(rows), size)]
    return pool.map(_trial_part, [(loops, shared, deltas[r], r) for r in parts])
