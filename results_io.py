"""Result files of the tasks (SPEC section 6): atomic writes and checked reads.

Every file is a ``.npz`` with SI arrays, rows in time. ``save`` writes to a
temporary file in the same folder and renames it, so an interrupted run never
leaves a broken file. ``load`` returns the arrays only when the file is
readable, complete and was made for the expected parameter set, ``dt`` and
horizon; otherwise it says why, so that the caller can recompute.
"""

import os
import pathlib
import tempfile
import zipfile

import numpy as np

COMMON_KEYS = ("t", "x", "u", "dt", "param_set", "params", "wall_time_s")
TRAJECTORY_KEYS = COMMON_KEYS + (
    "x_ref", "u_ref", "Q", "R", "QT", "cost_history", "descent_norm_history", "step_sizes", "converged",
    "solve_time_s",
)
TRACKING_KEYS = COMMON_KEYS + ("x_opt", "u_opt", "delta")
MPC_KEYS = TRACKING_KEYS + ("u_min", "u_max", "horizon", "qp_time_s", "qp_status", "fallbacks")


def save(path, **arrays):
    """Write ``arrays`` to ``path`` (``.npz``) atomically. Returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp.npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path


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
