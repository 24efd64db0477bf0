"""One thread that computes the explorer's jobs in turn, and drops those that a newer one superseded.

The compiled kernels keep their buffers with their functions (``base.fastcall``), so two solves must never
run at once: every job, from every tab, runs on this one thread, in the order it came. Each job belongs to
a ``client`` (one tab) and carries that tab's sequence number ``seq``; a job whose client has submitted a
higher ``seq`` since is not run, and its future raises ``Superseded``. The page also ignores any answer
older than its latest change, so a stale result is never drawn.
"""

import collections
import concurrent.futures
import queue
import threading

MAX_PENDING = 64  # jobs waiting at once; more are refused (Busy)
MAX_CLIENTS = 1024  # clients whose latest seq is remembered


class Superseded(Exception):
    """The job's client asked for something newer before the job started."""


class Busy(Exception):
    """Too many jobs are waiting."""


class Worker:
    """``submit(client, seq, fn)`` returns a ``Future`` of ``fn()``, run on the worker's thread."""

    def __init__(self):
        self._queue = queue.Queue()
        self._latest = collections.OrderedDict()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name="explorer-worker", daemon=True)
        self._thread.start()

    def _newer(self, client, seq):
        return client is not None and self._latest.get(client, seq) > seq

    def submit(self, client, seq, fn):
        """Queue ``fn`` for ``client`` (``None``: a job that nothing supersedes) at sequence number ``seq``."""
        future = concurrent.futures.Future()
        with self._lock:
            if self._newer(client, seq):
                future.set_exception(Superseded())
                return future
            if self._queue.qsize() >= MAX_PENDING:
                future.set_exception(Busy())
                return future
            if client is not None:
                self._latest[client] = seq
                self._latest.move_to_end(client)
                while len(self._latest) > MAX_CLIENTS:
                    self._latest.popitem(last=False)
            self._queue.put((client, seq, fn, future))
        return future

    def _loop(self):
        while True:
            item = self._queue.get()
            if item is None:
                return
            client, seq, fn, future = item
            with self._lock:
                stale = self._newer(client, seq)
            if stale:
                future.set_exception(Superseded())
                continue
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn())
            except BaseException as err:  # noqa: BLE001 (the thread must outlive every job; the caller gets it)
                future.set_exception(err)

    def close(self, timeout=0.5):
        """Stop the thread after the job it is running (waiting ``timeout`` seconds at most: it is a daemon,
        so a solve still running does not keep the process alive)."""
        self._queue.put(None)
        self._thread.join(timeout)
