"""Result files: atomic writes, provenance, and reads that prove a file fits the run.

Every result is a ``.npz`` of SI arrays, rows in time (``t (N,)``, ``x (N, 4)``,
``u (N-1,)``, the inputs that act: ``u[k]`` takes ``x[k]`` to ``x[k+1]``). Next
to its arrays a file stores its provenance:

- ``format_version`` (``FORMAT_VERSION``) and ``kind`` (``trajectory``,
  ``tracking`` or ``mpc``);
- ``config``: the JSON of the configuration slice that made it
  (``Config.slice``: parameter values, ``dt``, method, horizon, weights,
  reference, tolerance, Hessian, bounds, perturbation, seed, ...) and its
  ``fingerprint``;
- ``source_fingerprint``: for a result computed from another one (Tasks 3 to
  5 use Task 2's optimum), the ``content_fingerprint`` of that one, else "";
- ``status``: the solver's or the closed loop's status;
- ``code``: a hash of the source of every module its computation imports, and the versions of numpy,
  casadi and sympy (``code_version``): a file made by other code is recomputed, and the line says which
  module changed.

``read`` returns the arrays only when the file is readable, of the right
format version and kind, has every key with the right type and shape, holds
only finite numbers, has an accepted status, was made with exactly the
configuration slice the run needs (parameter values included) by the same code
from the same source, and its ``x`` is a trajectory of the model under its ``u``: each step
``x[k+1] = f(x[k], u[k])`` holds to ``ROLLOUT_TOL``. Otherwise it returns one
line that names the file and the first reason, so that the caller can say it
and recompute. Nothing is reused silently.

Writes are atomic (``base.files.atomic_write``).
"""

import hashlib
import json
import pathlib
import zipfile
from typing import NamedTuple

import numpy as np

import dynamics
from flexlink.app import code_version
from flexlink.app import config as config_mod
from flexlink.base.files import atomic_write, reason

FORMAT_VERSION = 3  # of the result files; raised whenever their content changes (3: the record of the code)
PROVENANCE_KEYS = ("format_version", "kind", "config", "fingerprint", "source_fingerprint", "code")  # save's own
MISSING = "is missing"
ROLLOUT_TOL = 1e-9  # largest one-step defect |x[k+1] - f(x[k], u[k])|, relative to max(1, |x|)


class Kind(NamedTuple):
    """The arrays of one kind of result file: name -> shape, with "N" the number of samples."""

    arrays: dict  # float arrays; "N", "N-1" and "*" (any length) are symbolic sizes
    scalars: dict  # name -> "int" | "float" | "bool" | "str" (0-d arrays)
    statuses: tuple  # statuses a reader accepts


_COMMON_ARRAYS = {"t": ("N",), "x": ("N", 4), "u": ("N-1",), "params": (12,)}
_COMMON_SCALARS = {"dt": "float", "param_set": "int", "wall_time_s": "float", "format_version": "int",
                   "kind": "str", "config": "str", "fingerprint": "str", "source_fingerprint": "str",
                   "status": "str", "code": "str"}
_TRACKING_ARRAYS = {**_COMMON_ARRAYS, "x_opt": ("N", 4), "u_opt": ("N-1",), "delta": (4,), "u_cmd": ("N-1",)}
_TRACKING_SCALARS = {**_COMMON_SCALARS, "max_error": "float", "final_error": "float",
                     "last_window_error": "float"}
KINDS = {
    "trajectory": Kind(
        arrays={**_COMMON_ARRAYS, "x_ref": ("N", 4), "u_ref": ("N",), "Q": (4, 4), "R": (1, 1), "QT": (4, 4),
                "cost_history": ("*",), "descent_norm_history": ("*",), "step_sizes": ("*",)},
        scalars={**_COMMON_SCALARS, "converged": "bool", "solve_time_s": "float", "iterations": "int",
                 "hessian": "str", "reference": "str", "T": "float"},
        statuses=("converged",),
    ),
    "tracking": Kind(
        arrays={**_TRACKING_ARRAYS, "K": ("N-1", 1, 4)},
        scalars=_TRACKING_SCALARS,
        statuses=("settled", "not_settled"),
    ),
    "mpc": Kind(
        # (the comparison TV-LQR's x_tvlqr, u_tvlqr are stored too; they may be NaN after it diverged)
        arrays={**_TRACKING_ARRAYS, "qp_time_s": ("N-1",), "qp_status": ("N-1",), "qp_path": ("N-1",)},
        scalars={**_TRACKING_SCALARS, "u_min": "float", "u_max": "float", "horizon": "int", "fallbacks": "int",
                 "terminal": "str", "qp_solves": "int", "mpc_kind": "str", "mpc_name": "str",
                 "sqp_iterations": "int"},
        statuses=("settled", "not_settled"),
    ),
    "study": Kind(  # the tables and arrays of main_studies.py; written for the record, not read back by the tasks
        arrays={},
        scalars={k: v for k, v in _COMMON_SCALARS.items() if k not in ("dt", "param_set")},
        statuses=("ok",),
    ),
}


# --------------------------------------------------------------------------
# Provenance.
# --------------------------------------------------------------------------


TIMING_SUFFIX = "time_s"  # the keys of times, which differ on every run of the same computation


def content_fingerprint(data):
    """A hash of every array and scalar of a result but its times and its code record (names, types, shapes
    and bytes; the record is checked on its own): what a result computed from it stores as
    ``source_fingerprint``. A result computed again to the same numbers (by new code of the same outcome, or
    on another run) keeps its fingerprint, so that what was computed from it stays valid."""
    h = hashlib.sha256()
    for key in sorted(k for k in data if not k.endswith(TIMING_SUFFIX) and k != "code"):
        value = np.ascontiguousarray(data[key])
        h.update(f"{key}:{value.dtype.str}:{value.shape}:".encode())
        h.update(value.tobytes())
    return h.hexdigest()[:16]


def save(path, kind, config_slice, arrays, source_fingerprint=""):
    """Write a result of ``kind`` with its provenance, atomically. Returns the path.

    ``arrays`` holds the arrays and scalars of ``KINDS[kind]`` (extra keys are kept).
    """
    spec = KINDS[kind]
    data = dict(arrays)
    data.update(format_version=FORMAT_VERSION, kind=kind,
                config=config_mod.canonical_json(config_slice), fingerprint=config_mod.fingerprint(config_slice),
                source_fingerprint=source_fingerprint, code=code_version.record_json(kind))
    missing = [k for k in list(spec.arrays) + list(spec.scalars) if k not in data]
    if missing:
        raise KeyError(f"result of kind {kind} lacks {', '.join(missing)}")  # a bug in the caller
    path = pathlib.Path(path)
    atomic_write(path, lambda fh: np.savez(fh, **{k: np.asarray(v) for k, v in data.items()}))
    return path


class Loaded(NamedTuple):
    """What ``read`` returns: the arrays, or why the file cannot be used."""

    data: dict  # None when the file cannot be used
    reason: str  # None when it can; else one line naming the file

    @property
    def missing(self):
        """There is no file at all (a first run)."""
        return self.reason is not None and self.reason.endswith(f": {MISSING}")


def read(path, kind, config_slice, source_fingerprint="", params=None, method="euler", statuses=None):
    """Read a result file and prove that it fits the run (see the module docstring).

    ``config_slice`` is the slice the run needs; ``params`` the plant whose
    model ``x`` must follow under ``u`` (default: the stored parameters);
    ``statuses`` the accepted statuses (default: those of the kind).
    Returns ``Loaded``.
    """
    path = pathlib.Path(path)
    try:
        data = _check(path, kind, config_slice, source_fingerprint, params, method, statuses)
    except _Unusable as bad:
        return Loaded(None, f"{path}: {bad}")
    return Loaded(data, None)


class _Unusable(Exception):
    pass


def _load(path):
    try:
        exists, is_file = path.exists(), path.is_file()
    except OSError as err:  # a name too long, a path through a file
        raise _Unusable(f"cannot be read ({reason(err)})") from None
    if not exists:
        raise _Unusable(MISSING)
    if not is_file:
        raise _Unusable("is not a file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise _Unusable(f"is not a readable result file ({type(err).__name__})") from None
    except Exception as err:  # numpy raises assorted errors on damaged archives
        raise _Unusable(f"is not a readable result file ({type(err).__name__})") from None


def _scalar(data, key, typ):
    value = data[key]
    if value.shape != ():
        raise _Unusable(f"{key} must be a scalar, got shape {value.shape}")
    ok = {"int": np.issubdtype(value.dtype, np.integer), "float": np.issubdtype(value.dtype, np.floating)
          or np.issubdtype(value.dtype, np.integer), "bool": value.dtype == np.bool_,
          "str": value.dtype.kind == "U"}[typ]
    if not ok:
        raise _Unusable(f"{key} must be a {typ}, got dtype {value.dtype}")
    return value.item()


def _check(path, kind, config_slice, source_fingerprint, params, method, statuses):
    data = _load(path)
    if "format_version" not in data:
        raise _Unusable(f"has no format version (written before format {FORMAT_VERSION})")
    version = _scalar(data, "format_version", "int")
    if version != FORMAT_VERSION:
        raise _Unusable(f"has format version {version}, not {FORMAT_VERSION}")
    spec = KINDS[kind]
    missing = [k for k in list(spec.scalars) + list(spec.arrays) if k not in data]
    if missing:
        raise _Unusable(f"lacks {', '.join(missing)}")
    values = {key: _scalar(data, key, typ) for key, typ in spec.scalars.items()}
    if values["kind"] != kind:
        raise _Unusable(f"holds a {values['kind']} result, not a {kind} one")
    accepted = spec.statuses if statuses is None else statuses
    if values["status"] not in accepted:
        raise _Unusable(f"holds a run with status {values['status']}")
    if spec.arrays:
        _check_shapes(data, spec)
    for key in spec.arrays:
        if np.issubdtype(data[key].dtype, np.floating) and not np.all(np.isfinite(data[key])):
            raise _Unusable(f"{key} holds NaN or Inf")
    for key, typ in spec.scalars.items():
        if typ == "float" and not np.isfinite(values[key]):
            raise _Unusable(f"{key} is not finite")
    try:
        stored = json.loads(values["config"])
    except json.JSONDecodeError:
        raise _Unusable("has an unreadable configuration") from None
    difference = config_mod.first_difference(stored, config_mod.plain(config_slice))
    if difference is not None:
        raise _Unusable(f"was made with {difference}")
    code = code_version.changed(values["code"], kind)
    if code is not None:
        raise _Unusable(code)
    if values["source_fingerprint"] != source_fingerprint:
        raise _Unusable("was computed from another source result than the current one")
    if "x" not in spec.arrays:
        return data  # a study: its tables and arrays are a record, not a trajectory
    try:
        stored_params = dynamics.Params(*data["params"].tolist())
    except ValueError as err:
        raise _Unusable(f"stores invalid parameters ({err})") from None
    if values["dt"] != stored["dt"]:
        raise _Unusable(f"stores dt = {values['dt']:g}, which disagrees with its configuration")
    named = [stored["params"].get(name) for name in dynamics.PARAM_NAMES]
    if stored_params.as_array().tolist() != named or values["param_set"] != stored["set"]:
        raise _Unusable("stores a parameter set that disagrees with its configuration")
    defect = rollout_defect(data["x"], data["u"], stored_params if params is None else params, values["dt"], method)
    if not defect <= ROLLOUT_TOL:
        raise _Unusable(f"x is not a rollout of u under the stored parameters (largest defect {defect:.1e})")
    if "x_opt" in data and "delta" in data:
        start = np.abs(data["x"][0] - data["x_opt"][0] - data["delta"]).max()
        if not start <= ROLLOUT_TOL:
            raise _Unusable(f"x[0] is not x_opt[0] + delta (off by {start:.1e})")
    return data


def _check_shapes(data, spec):
    N = data["t"].shape[0] if data["t"].ndim == 1 else None
    if N is None or N < 2:
        raise _Unusable(f"t must have shape (N,) with N >= 2, got {data['t'].shape}")
    sizes = {"N": N, "N-1": N - 1}
    for key, shape in spec.arrays.items():
        value = data[key]
        if not (np.issubdtype(value.dtype, np.floating) or np.issubdtype(value.dtype, np.integer)):
            raise _Unusable(f"{key} must hold numbers, got dtype {value.dtype}")
        want = tuple(sizes.get(s, s) for s in shape)
        if value.ndim != len(want) or any(w != "*" and w != s for w, s in zip(want, value.shape)):
            raise _Unusable(f"{key} has shape {value.shape}, not {tuple(str(w) for w in want)}".replace("'", ""))


def rollout_defect(x, u, params, dt, method="euler"):
    """Largest one-step defect ``|x[k+1] - f(x[k], u[k])| / max(1, |x[k+1]|)`` of a stored trajectory."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    x_next = dynamics.step(x[:-1], u, params, dt, method)
    scale = np.maximum(1.0, np.abs(x[1:]))
    return float(np.max(np.abs(x_next - x[1:]) / scale))
