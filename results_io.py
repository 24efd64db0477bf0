"""Result files of the tasks (SPEC section 6): atomic writes and checked reads.

Every file is a ``.npz`` with SI arrays, rows in time. ``save`` writes to a
temporary file in the same folder and renames it, so an interrupted run never
leaves a broken file. ``load`` returns the arrays only when the file is
readable, complete and was made for the expected parameter set, ``dt`` and
horizon; otherwise it says why, so that the caller can recompute.
"""

import os
import pathlib
import secrets
import zipfile

import numpy as np

COMMON_KEYS = ("t", "x", "u", "dt", "param_set", "params", "wall_time_s")
TRAJECTORY_KEYS = COMMON_KEYS + (
    "x_ref", "u_ref", "Q", "R", "QT", "cost_history", "descent_norm_history", "step_sizes", "converged",
    "solve_time_s",
)
TRACKING_KEYS = COMMON_KEYS + ("x_opt", "u_opt", "delta")
MPC_KEYS = TRACKING_KEYS + ("u_min", "u_max", "horizon", "qp_time_s", "qp_status", "fallbacks")


TMP_SUFFIX = ".tmp"


def _temporary_name(path):
    """``.name.<pid>.<random>.tmp`` beside ``path``: hidden, unique, and naming its writer."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TMP_SUFFIX}")


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(path):
    """Delete the temporary files that killed writers of ``path`` left behind.

    A temporary file names the process that wrote it; it is stale when that
    process no longer runs. Returns the paths removed.
    """
    path = pathlib.Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*{TMP_SUFFIX}"):
        parts = tmp.name[len(path.name) + 2 : -len(TMP_SUFFIX)].split(".")
        if len(parts) == 2 and parts[0].isdigit() and not _pid_alive(int(parts[0])):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def atomic_write(path, write):
    """Write ``path`` atomically: ``write(fh)`` fills a temporary file beside it, which is then renamed.

    A reader never sees a half-written file; a failed or interrupted write
    removes its temporary file (and one killed outright leaves it for the
    next writer to remove, see ``remove_stale_temporaries``). The file gets
    the permissions ``0o666`` minus the umask, like any file the user creates.
    Returns the path.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = _temporary_name(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def save(path, **arrays):
    """Write ``arrays`` to ``path`` (``.npz``) atomically. Returns the path."""
    return atomic_write(path, lambda fh: np.savez(fh, **arrays))


def load(path, keys, param_set=None, dt=None, N=None):
    """Read ``path`` and check it.

    Returns ``(data, None)`` with ``data`` a dict of arrays, or ``(None,
    reason)`` when the file is missing, unreadable, lacks one of ``keys``, or
    was made with another ``param_set``, ``dt`` or number of samples ``N``.
    """
    path = pathlib.Path(path)
    if not path.exists():
        return None, f"{path} is missing"
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {key: npz[key] for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        return None, f"{path} is corrupt ({type(err).__name__})"
    missing = [key for key in keys if key not in data]
    if missing:
        return None, f"{path} lacks {', '.join(missing)}"
    if param_set is not None and int(data["param_set"]) != param_set:
        return None, f"{path} was made with parameter set {int(data['param_set'])}, not {param_set}"
    if dt is not None and float(data["dt"]) != dt:
        return None, f"{path} was made with dt = {float(data['dt'])}, not {dt}"
    if N is not None and data["x"].shape[0] != N:
        return None, f"{path} holds {data['x'].shape[0]} samples, not {N}"
    return data, None
