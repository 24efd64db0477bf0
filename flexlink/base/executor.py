"""Work in forked processes, behind the standard ``concurrent.futures.Executor`` interface.

``ForkExecutor`` runs each submitted call in a ``multiprocessing`` ``Process``
of the *fork* start method: the child shares the parent's memory at that
moment (compiled kernels, arrays, closures), so nothing is pickled on the
way in; only the return value comes back, pickled through a pipe. At most
``max_workers`` children run at once. ``submit`` returns a
``concurrent.futures.Future``; its ``result()`` collects the child (no
background thread, so forking stays safe). A child that raises one of the
project's errors raises it again in the parent; one that fails otherwise or
dies (a signal) gives a ``WorkerError`` of one line; it never hangs.

``SerialExecutor`` has the same interface and runs each call at once, in
this process: where ``os.fork`` does not exist, for ``jobs = 1``, and when
windows are open. ``executor(jobs)`` picks one of the two; any object with
``submit(fn, *args) -> future`` works where these are used (a
``dask.distributed.Client``, say). ``split_map`` runs a function on
contiguous parts of a sequence over an executor.
"""

import concurrent.futures
import multiprocessing
import os
import sys
import traceback

from flexlink.base.errors import InputError, NumericalError, OutputError

CAN_FORK = "fork" in multiprocessing.get_all_start_methods()


class WorkerError(RuntimeError):
    """A call in a worker process failed; the message is one line."""


def cores():
    """The number of cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _child(fn, args, kwargs, conn):
    try:
        value = ("ok", fn(*args, **kwargs))
    except (InputError, NumericalError, OutputError) as err:  # one line, raised again in the parent
        value = ("raise", err)
    except BaseException as err:  # a bug: its traceback, and one line for the parent
        traceback.print_exc()
        value = ("error", f"{type(err).__name__}: {err}".splitlines()[0])
    try:
        conn.send(value)
    except Exception as err:  # an unpicklable value
        conn.send(("error", f"the result could not be sent back ({type(err).__name__}: {err})"))
    finally:
        conn.close()
        sys.stdout.flush()
        sys.stderr.flush()


class _Future(concurrent.futures.Future):
    """A future whose ``result()`` first collects its child process."""

    def __init__(self, owner):
        super().__init__()
        self._owner = owner

    def result(self, timeout=None):
        self._owner._collect(self)
        return super().result(timeout)

    def exception(self, timeout=None):
        self._owner._collect(self)
        return super().exception(timeout)


class ForkExecutor(concurrent.futures.Executor):
    """Each call in a forked child, at most ``max_workers`` at once (default: the cores)."""

    def __init__(self, max_workers=None):
        self.max_workers = max(1, cores() if max_workers is None else int(max_workers))
        self._context = multiprocessing.get_context("fork")
        self._running = {}  # future -> (process, connection)

    def submit(self, fn, /, *args, **kwargs):
        while len(self._running) >= self.max_workers:
            self._collect(next(iter(self._running)))
        sys.stdout.flush()
        sys.stderr.flush()
        receive, send = self._context.Pipe(duplex=False)
        process = self._context.Process(target=_child, args=(fn, args, kwargs, send), daemon=True)
        process.start()
        send.close()
        future = _Future(self)
        self._running[future] = (process, receive)
        return future

    def _collect(self, future):
        if future not in self._running:
            return
        process, receive = self._running.pop(future)
        try:
            kind, value = receive.recv()
        except (EOFError, OSError):
            kind, value = "error", None
        receive.close()
        process.join()
        if kind == "ok" and process.exitcode == 0:
            future.set_result(value)
        elif kind == "raise":
            future.set_exception(value)
        else:
            detail = value or f"it exited with status {process.exitcode}"
            future.set_exception(WorkerError(f"a worker process failed: {detail}"))

    def shutdown(self, wait=True, *, cancel_futures=False):
        for future in list(self._running):
            self._collect(future)


class SerialExecutor(concurrent.futures.Executor):
    """The same interface, each call run at once in this process."""

    max_workers = 1

    def submit(self, fn, /, *args, **kwargs):
        future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as err:
            future.set_exception(err)
        return future


def executor(jobs=None):
    """A ``ForkExecutor`` of ``jobs`` workers (default: the cores), or a ``SerialExecutor`` when
    ``jobs <= 1`` or this system cannot fork."""
    jobs = cores() if jobs is None else jobs
    return ForkExecutor(jobs) if CAN_FORK and jobs > 1 else SerialExecutor()


def split_map(fn, items, jobs, pool=None):
    """``fn`` on ``jobs`` contiguous parts of ``items`` at once; the parts' results in order.

    The first part runs in this process, the others through ``pool`` (default: a ``ForkExecutor`` of
    ``jobs - 1`` workers, so that ``jobs = 2`` runs the second part in a worker, not after the first).
    """
    jobs = max(1, min(jobs, len(items)))
    bounds = [round(i * len(items) / jobs) for i in range(jobs + 1)]
    parts = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    if jobs == 1:
        return [fn(parts[0])]
    if pool is None:
        pool = ForkExecutor(jobs - 1) if CAN_FORK else SerialExecutor()
    futures = [pool.submit(fn, part) for part in parts[1:]]
    first = fn(parts[0])
    return [first] + [f.result() for f in futures]
