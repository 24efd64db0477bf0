"""Work in worker processes: forked children on this machine, or a dask.distributed cluster (``dask_pool``).

Both pools have one interface, and neither claims to be a ``concurrent.futures.Executor``:

- ``map(fn, items, on_result=None)`` runs ``fn(*item)`` for every tuple of ``items`` in the workers and
  returns the results in the order of ``items``, whichever worker ran what and in whatever order they
  finished. ``on_result(k, value)`` is called in this process as each item finishes (for progress). The
  first item that fails raises its error here, after the others are cancelled.
- ``share(value)``: a handle to a value that many items take as an argument (fork: the value itself;
  dask: the value sent to every worker once).
- ``submit(fn, *args)``: a ``Job`` whose ``result(timeout=None)`` waits for it and returns its value (or
  raises its error; ``TimeoutError`` after ``timeout`` seconds, the call going on). A fork job starts at
  once when fewer than ``workers`` children run, else ``submit`` waits for the oldest; it is collected in
  ``result()``. Use ``map`` to hear of each item as it finishes.
- ``workers``, ``close()``, and ``with pool: ...``.

``ForkPool`` forks one child per item or job (the *fork* start method): the child shares the parent's memory
at that moment (compiled kernels, arrays, closures), so nothing is pickled on the way in and ``fn`` may be a
closure; only the return value comes back, pickled through a pipe. Everything runs in the caller's thread
(``multiprocessing.connection.wait`` on the children's pipes), no thread is started, so forking stays safe.
A child that raises one of the project's errors raises it again in the parent; one that fails otherwise
gives a ``WorkerError`` of one line (its traceback on stderr); a child killed by a signal has its item run
again, at most ``RETRIES`` times, then a ``WorkerError``. A child exits quietly (status 130, no traceback)
on SIGINT or SIGTERM. On Ctrl-C in the parent its children are ended and reaped before the interruption
goes on.

``SerialPool`` has the same interface and runs everything at once in this process: where ``os.fork`` does
not exist, for one job, and when windows are open. ``pool(jobs)`` picks one of the two; ``split_map``
runs a function on contiguous parts of a sequence, the first part in this process.
"""

import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import traceback

from flexlink.base.errors import InputError, NumericalError, OutputError

CAN_FORK = "fork" in multiprocessing.get_all_start_methods()
RETRIES = 2  # times an item whose child was killed by a signal is run again
INTERRUPTED = 130  # a child's exit status after SIGINT or SIGTERM


class WorkerError(RuntimeError):
    """A call in a worker failed, or no worker could be reached; the message is one line."""


PROJECT_ERRORS = (InputError, NumericalError, OutputError, WorkerError)  # a worker's one-line errors


def cores():
    """The number of cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


STOPS = (signal.SIGINT, signal.SIGTERM)  # a child exits quietly on either
END_S = 2.0  # seconds a child ended by SIGTERM has to exit before SIGKILL


def _ignore(signum, frame):
    """A stop after the first. Not ``SIG_IGN``: a second signal already caught by the interpreter (Ctrl-C to the
    group, then the parent's SIGTERM) would then raise ``OSError: Signal 15 ignored due to race condition``
    in the cleanup, with a traceback."""


def _stop(signum, frame):
    for sig in STOPS:  # once: the cleanup on the way out is not interrupted again
        signal.signal(sig, _ignore)
    raise KeyboardInterrupt


def _child(fn, args, conn):
    for sig in STOPS:
        signal.signal(sig, _stop)
    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOPS)  # held by the parent around the fork: may raise here
        try:
            value = ("ok", fn(*args))
        except PROJECT_ERRORS as err:  # one line, raised in the parent
            value = ("raise", err)
        except KeyboardInterrupt:
            raise
        except BaseException as err:  # a bug: its traceback, and one line for the parent
            traceback.print_exc()
            value = ("error", f"{type(err).__name__}: {err}".splitlines()[0])
        try:
            conn.send(value)
        except KeyboardInterrupt:
            raise
        except Exception as err:  # an unpicklable value
            conn.send(("error", f"the result could not be sent back ({type(err).__name__}: {err})"))
        sys.stdout.flush()
        sys.stderr.flush()
    except KeyboardInterrupt:  # the run was interrupted (files being written were removed): the parent says so
        os._exit(INTERRUPTED)
    for sig in STOPS:  # done: nothing may raise on the way out of multiprocessing
        signal.signal(sig, _ignore)
    conn.close()


class _Child:
    """One forked child running ``fn(*args)``, and how to collect it."""

    def __init__(self, context, fn, args):
        sys.stdout.flush()
        sys.stderr.flush()
        self.receive, send = context.Pipe(duplex=False)
        self.process = context.Process(target=_child, args=(fn, args, send), daemon=True)
        # a signal between the fork and the child's own handlers would end it with a traceback: held until then
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)
        try:
            self.process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        send.close()

    def collect(self, timeout=None):
        """``("ok", value)``, ``("raise", error)``, ``("killed", detail)`` or ``("error", detail)``; a
        ``TimeoutError`` when nothing came within ``timeout`` seconds (the child goes on)."""
        if timeout is not None and not self.receive.poll(timeout):
            raise TimeoutError(f"the worker process did not finish within {timeout:g} s")
        try:
            kind, value = self.receive.recv()
        except (EOFError, OSError):
            kind, value = "error", None
        self.receive.close()
        self.process.join()
        code = self.process.exitcode
        if kind == "ok" and code == 0 or kind == "raise":
            return kind, value
        if value is None:
            value = f"it exited with status {code}"
            if code is not None and code < 0:
                return "killed", value
        return "error", value

    def end(self, wait_s=END_S):
        """End the child: SIGTERM (it removes its temporary files and exits quietly), then SIGKILL when it is
        still there after ``wait_s`` (a child forked from a process with other threads can hang before its
        handlers are installed, with SIGTERM held)."""
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(wait_s)
            if self.process.is_alive():
                self.process.kill()
        self.process.join()
        self.receive.close()


def _outcome(kind, value):
    if kind == "ok":
        return value
    if kind == "raise":
        raise value
    raise WorkerError(f"a worker process failed: {value}")


class Job:
    """A submitted call: ``result(timeout=None)`` waits for it (``TimeoutError`` after ``timeout`` seconds, the
    call going on) and returns its value or raises its error."""

    def __init__(self, child=None, outcome=None):
        self._child, self._outcome = child, outcome

    def done(self):
        """The call has been collected (``result()`` returns at once)."""
        return self._outcome is not None

    def _collect(self, timeout=None):
        if self._outcome is None:
            self._outcome = self._child.collect(timeout)
            self._child = None

    def result(self, timeout=None):
        self._collect(timeout)
        return _outcome(*self._outcome)


class ForkPool:
    """Each item or job in a forked child, at most ``workers`` at once (default: the cores)."""

    local = True  # the work runs on copies of this process's memory: build what it needs here, once

    def __init__(self, workers=None):
        self.workers = max(1, cores() if workers is None else int(workers))
        self._context = multiprocessing.get_context("fork")
        self._jobs = []  # submitted jobs not yet collected, oldest first

    def share(self, value):
        return value

    def submit(self, fn, /, *args):
        self._jobs = [job for job in self._jobs if not job.done()]
        while len(self._jobs) >= self.workers:
            self._jobs.pop(0)._collect()
        job = Job(_Child(self._context, fn, args))
        self._jobs.append(job)
        return job

    def map(self, fn, items, on_result=None):
        items = [tuple(item) for item in items]
        results, todo, tries = [None] * len(items), list(range(len(items))), [0] * len(items)
        running = {}  # pipe -> (item index, _Child)
        try:
            while todo or running:
                while todo and len(running) < self.workers:
                    k = todo.pop(0)
                    child = _Child(self._context, fn, items[k])
                    running[child.receive] = (k, child)
                for pipe in multiprocessing.connection.wait(list(running)):
                    k, child = running.pop(pipe)
                    kind, value = child.collect()
                    if kind == "killed" and tries[k] < RETRIES:  # a lost worker: its item runs again
                        tries[k] += 1
                        todo.insert(0, k)
                        continue
                    results[k] = _outcome(kind, value)
                    if on_result is not None:
                        on_result(k, results[k])
        finally:  # a failure or Ctrl-C: end the other children before going on
            for _, child in running.values():
                child.end()
        return results

    def close(self):
        for job in self._jobs:
            job._collect()
        self._jobs = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.close()
        else:
            for job in self._jobs:
                if job._child is not None:
                    job._child.end()
        return False


class SerialPool:
    """The same interface, each call run at once in this process."""

    workers = 1
    local = True

    def share(self, value):
        return value

    def submit(self, fn, /, *args):
        try:
            return Job(outcome=("ok", fn(*args)))
        except Exception as err:  # raised by result(), as a fork job's would be
            return Job(outcome=("raise", err))

    def map(self, fn, items, on_result=None):
        results = []
        for k, item in enumerate(items):
            results.append(fn(*item))
            if on_result is not None:
                on_result(k, results[-1])
        return results

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def pool(jobs=None):
    """A ``ForkPool`` of ``jobs`` workers (default: the cores), or a ``SerialPool`` when ``jobs <= 1`` or
    this system cannot fork."""
    jobs = cores() if jobs is None else jobs
    return ForkPool(jobs) if CAN_FORK and jobs > 1 else SerialPool()


EXECUTORS = ("fork", "dask")  # what --executor takes


def open_pool(kind="fork", jobs=None, scheduler=None):
    """The pool of ``--executor kind`` (``fork``: ``pool(jobs)``; ``dask``: a ``dask_pool.DaskPool`` of
    ``jobs`` local workers, or of the cluster at ``scheduler``). dask is imported only for ``dask``."""
    if kind not in EXECUTORS:
        raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {kind!r}", source="--executor")
    if kind == "fork":
        if scheduler is not None:
            raise InputError("--scheduler needs --executor dask", source="--scheduler")
        return pool(jobs)
    from flexlink.base.dask_pool import DaskPool  # here only: the fork path imports nothing of dask

    return DaskPool(jobs, scheduler)


def split_map(fn, items, jobs, pool=None):
    """``fn`` on ``jobs`` contiguous parts of ``items`` at once; the parts' results in order.

    The first part runs in this process, the others through ``pool`` (default: a ``ForkPool`` of
    ``jobs - 1`` workers, so that ``jobs = 2`` runs the second part in a worker, not after the first).
    """
    jobs = max(1, min(jobs, len(items)))
    bounds = [round(i * len(items) / jobs) for i in range(jobs + 1)]
    parts = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    if jobs == 1:
        return [fn(parts[0])]
    if pool is None:
        pool = ForkPool(jobs - 1) if CAN_FORK else SerialPool()
    with pool:
        jobs_ = [pool.submit(fn, part) for part in parts[1:]]
        first = fn(parts[0])
        return [first] + [job.result() for job in jobs_]
