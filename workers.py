"""Work in forked processes: figures drawn while the next task computes, robustness trials on every core.

``start(fn, *args)`` runs ``fn(*args)`` in a child made with ``os.fork``: it
shares the parent's memory at that moment (compiled kernels, arrays,
closures), so nothing has to be pickled on the way in; its return value comes
back pickled through a pipe. ``Job.result()`` waits for it and raises
``RuntimeError`` when the child failed (its traceback went to stderr).
Where ``os.fork`` does not exist, ``start`` runs ``fn`` at once.
"""

import os
import pickle
import sys

CAN_FORK = hasattr(os, "fork")


def cores():
    """The number of cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class Job:
    """A running (or, without fork, finished) call of ``start``."""

    def __init__(self, pid=None, read=None, value=None):
        self._pid, self._read, self._value = pid, read, value

    def result(self):
        """The value ``fn`` returned (waits for the child)."""
        if self._pid is None:
            return self._value
        chunks = []
        while True:
            chunk = os.read(self._read, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
        os.close(self._read)
        _, status = os.waitpid(self._pid, 0)
        self._pid = None
        if status != 0:
            raise RuntimeError(f"a worker process failed (wait status {status}); see its traceback above")
        self._value = pickle.loads(b"".join(chunks))
        return self._value


def start(fn, *args):
    """Run ``fn(*args)`` in a forked child; returns a ``Job``."""
    if not CAN_FORK:
        return Job(value=fn(*args))
    sys.stdout.flush()
    sys.stderr.flush()
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: compute, send the value, leave without the parent's cleanup (atexit, pytest)
        code = 0
        try:
            os.close(read)
            data = pickle.dumps(fn(*args), protocol=pickle.HIGHEST_PROTOCOL)
            with os.fdopen(write, "wb") as fh:
                fh.write(data)
        except BaseException:
            import traceback

            traceback.print_exc()
            code = 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    os.close(write)
    return Job(pid, read)


def map_split(fn, items, jobs):
    """``fn`` on ``jobs`` contiguous parts of ``items`` at once (each in its own process); returns the
    list of the parts' results in order. One part runs here without forking."""
    jobs = max(1, min(jobs, len(items)))
    bounds = [round(i * len(items) / jobs) for i in range(jobs + 1)]
    parts = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    running = [start(fn, part) for part in parts[1:]]
    first = fn(parts[0])
    return [first] + [job.result() for job in running]
