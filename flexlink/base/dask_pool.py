"""The pool of ``base.executor`` on a dask.distributed cluster: a ``LocalCluster`` of worker processes on this
machine, or an existing cluster at a scheduler's address.

``DaskPool`` has the interface of ``executor.ForkPool`` (``map``, ``share``, ``submit``, ``workers``,
``close``). What crosses the wire is pickled (``cloudpickle``): ``fn`` must be a function of a module that the
workers can import (the project's folder on their ``PYTHONPATH``), and its arguments plain data (a
configuration, arrays). A worker builds what it needs from them; see ``app.cells``.

- **Faults.** A worker that dies has its tasks run again on the others (the scheduler does this; the nanny
  starts a new worker), so a result does not change. A task that kills ``distributed.scheduler.allowed-failures``
  workers in a row gives a ``WorkerError``.
- **An unreachable scheduler** gives a ``WorkerError`` of one line within ``CONNECT_S`` seconds, before any work.
- **Ctrl-C** in ``map`` cancels the cluster's tasks of that map and goes on as a ``KeyboardInterrupt``.

Nothing here is imported unless ``--executor dask`` is asked for: the fork path imports nothing of dask.
"""

import contextlib
import logging
import traceback

from flexlink.base.executor import PROJECT_ERRORS, WorkerError, cores

CONNECT_S = 5.0  # seconds to reach a scheduler before giving up


def _quiet():
    """The cluster's own log lines below errors (workers starting and stopping are not news)."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _failure(err):
    """The error that a failed task raises here: the project's own as they are, anything else as one line
    (with its traceback on stderr)."""
    from distributed.scheduler import KilledWorker

    if isinstance(err, PROJECT_ERRORS):
        return err
    if isinstance(err, KilledWorker):
        return WorkerError(f"a task killed {err.args[1] if len(err.args) > 1 else 'several'} workers: "
                           f"{err.args[0]}")
    traceback.print_exception(err)
    return WorkerError(f"a worker process failed: {type(err).__name__}: {err}".splitlines()[0])


class _Job:
    """A submitted task: ``result()`` waits for it."""

    def __init__(self, future):
        self.future = future

    def done(self):
        return self.future.done()

    def result(self, timeout=None):
        try:
            return self.future.result(timeout)
        except TimeoutError:
            raise
        except Exception as err:
            raise _failure(err) from None


class DaskPool:
    """A dask.distributed pool: ``scheduler`` an address (``tcp://HOST:PORT``), or ``None`` for a
    ``LocalCluster`` of ``workers`` processes (default: the cores) of one thread each, on loopback."""

    local = False  # the workers build what they need themselves

    def __init__(self, workers=None, scheduler=None, env=None):
        _quiet()
        import distributed

        self.cluster = None
        if scheduler is None:
            self.cluster = distributed.LocalCluster(
                n_workers=cores() if workers is None else int(workers), threads_per_worker=1, processes=True,
                host="127.0.0.1", silence_logs=logging.ERROR, env=env or {},
                # no dashboard, and the scheduler's own HTTP routes on a free port of loopback (not 8787)
                dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False})
            self.client = distributed.Client(self.cluster, set_as_default=False)
            self.client.wait_for_workers(len(self.cluster.workers), timeout=60)
        else:
            try:
                self.client = distributed.Client(scheduler, timeout=CONNECT_S, set_as_default=False)
            except (OSError, TimeoutError) as err:
                raise WorkerError(f"cannot reach the dask scheduler at {scheduler} "
                                  f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else 'no answer'})"
                                  ) from None
        self.address = self.client.scheduler.address

    @property
    def workers(self):
        """The workers the scheduler has now (at least 1)."""
        return max(1, len(self.client.scheduler_info(n_workers=-1)["workers"]))

    def share(self, value):
        return self.client.scatter(value, broadcast=True, hash=False)

    def submit(self, fn, /, *args):
        return _Job(self.client.submit(fn, *args, pure=False))

    def map(self, fn, items, on_result=None):
        from distributed import as_completed

        futures = [self.client.submit(fn, *item, pure=False) for item in items]
        index = {future.key: k for k, future in enumerate(futures)}
        results = [None] * len(futures)
        try:
            for future in as_completed(futures, loop=self.client.loop):
                k = index[future.key]
                try:
                    results[k] = future.result()
                except Exception as err:
                    raise _failure(err) from None
                if on_result is not None:
                    on_result(k, results[k])
        except BaseException:  # a failure or Ctrl-C: the cluster drops the rest of this map
            with contextlib.suppress(Exception):
                self.client.cancel(futures, force=True)
            raise
        return results

    def close(self):
        with contextlib.suppress(Exception):
            self.client.close(timeout=CONNECT_S)
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close(timeout=CONNECT_S)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
