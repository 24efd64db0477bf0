"""The region of attraction of the TV-LQR, the LTV MPC and the NMPC: the attraction study (the report's Task 4
delta scaled, and seeded random directions at five radii) and the basin maps (a grid of closed loops over a
plane of perturbations, SPEC section 4). Both run their loops as ``cells`` chunks through a pool of
``base.executor`` (forked children, or a dask cluster), so that the same code runs on one machine or many."""

import time

import numpy as np

from flexlink.app import cells, pipeline, results_io
from flexlink.app import config as config_mod
from flexlink.app.studies import GRIDS, Study, _set
from flexlink.base import executor
from flexlink.base.errors import InputError
from flexlink.loop.metrics import STATUSES

ATTRACTION_RADII = (1.0, 2.0, 3.0, 4.0, 5.0)  # random directions at these multiples of |delta_report|_2
ATTRACTION_FULL = 100  # directions per radius with --full
CONVERGED_SQP = 20  # QPs a step at most of the converged SQP


def attraction_cases(cfg, scales, directions):
    """The perturbations of the attraction study: ``scales`` times the report's Task 4 delta, then
    ``directions`` seeded unit directions (the same at every radius) at each of ``ATTRACTION_RADII`` times
    its 2-norm. Returns ``(scaled (len(scales), 4), random (5 directions, 4))``."""
    delta = np.array(config_mod.REPORT_PERTURBATIONS["task4"])
    rng = np.random.default_rng(cfg.tracking.seed)
    unit = rng.standard_normal((directions, 4))
    unit /= np.linalg.norm(unit, axis=1)[:, None]
    scaled = np.array(scales)[:, None] * delta
    radii = np.linalg.norm(delta) * np.repeat(ATTRACTION_RADII, directions)
    return scaled, radii[:, None] * np.tile(unit, (len(ATTRACTION_RADII), 1))


def specs(cfg):
    """``{key: (label, cells.Loops)}``: the TV-LQR with the MPC's weights, the LTV MPC, the NMPC by real-time
    iteration and with converged SQP, each with the configuration's terminal weight, bounds and conditions."""
    ltv = _set(cfg, ("mpc.kind", "ltv"), ("mpc.sqp_iterations", 1))
    rti = _set(cfg, ("mpc.kind", "nonlinear"), ("mpc.sqp_iterations", 1))
    sqp = _set(cfg, ("mpc.kind", "nonlinear"), ("mpc.sqp_iterations", CONVERGED_SQP))
    return {"tvlqr": ("TV-LQR", cells.Loops(ltv, "task4", 0)), "ltv": ("LTV MPC", cells.Loops(ltv, "task4", 1)),
            "rti": ("NMPC RTI", cells.Loops(rti, "task4", 1)),
            "sqp": (f"NMPC SQP {CONVERGED_SQP}", cells.Loops(sqp, "task4", 1))}


def _counts(status):
    """``settled/not settled/lost/diverged`` counts of ``status`` as one cell."""
    return "/".join(str(int(np.count_nonzero(status == s))) for s in STATUSES)


ATTRACTION_EXAMPLE = 4.0  # the scale of the loops the figure draws: where the linear trackers are lost


def attraction(cfg, results_root, scales=None, directions=None, jobs=None, note=None, pool=None):
    """The region of attraction: every controller of ``specs`` from the scaled and the random perturbations of
    ``attraction_cases`` (the converged SQP on the scaled ones only), through ``pool`` (default: a fork pool of
    ``jobs`` processes); ``note``, if given, gets a line as each controller is done."""
    t0 = time.perf_counter()
    scales = GRIDS["attraction"][0][0] if scales is None else tuple(scales)
    directions = GRIDS["attraction"][0][1] if directions is None else directions
    nominal = pipeline.ensure_nominal(cfg, results_root)
    scaled, random = attraction_cases(cfg, scales, directions)
    every = np.concatenate([scaled, random])
    controllers = specs(cfg)
    pool = executor.pool(jobs) if pool is None else pool
    delta = scaled[0] / scales[0]
    example = scales.index(ATTRACTION_EXAMPLE) if ATTRACTION_EXAMPLE in scales else int(np.argmax(scales))
    arrays = {"t": nominal.t, "example_scale": np.array(scales[example])}
    found = {}
    for k, (key, (label, loops)) in enumerate(controllers.items()):
        deltas = scaled if key == "sqp" else every
        t1 = time.perf_counter()
        found[key] = (label, cells.run(pool, loops, nominal, deltas, -(-len(deltas) // pool.workers),
                                       keep=None if key == "sqp" else example))  # the figure's loops
        found[key] = (label, found[key][1]._replace(time_s=time.perf_counter() - t1))
        if key != "sqp":
            arrays[f"example_{key}_error"], arrays[f"example_{key}_u"] = found[key][1].kept
        if note is not None:
            note(f"{label} done, {len(found[key][1].status)} loops ({k + 1} of {len(controllers)} controllers)")
    n = len(scaled)
    rows = [(f"delta x {s:g}", float(np.linalg.norm(d)), *(o.status[i] for _, o in found.values()))
            for i, (s, d) in enumerate(zip(scales, scaled))]
    arrays.update({"scales": np.array(scales), "radii": np.array(ATTRACTION_RADII), "statuses": np.array(STATUSES),
                   "delta_norm": np.array(float(np.linalg.norm(delta))),
                   "delta_max": np.array(float(np.abs(delta).max())), "directions": np.array(directions),
                   "bounds": np.array(cfg.torque_bounds(), dtype=float)})
    for k, r in enumerate(ATTRACTION_RADII):
        part = slice(n + k * directions, n + (k + 1) * directions)
        rows.append((f"{directions} directions at r = {r:g}", float(r * np.linalg.norm(delta)),
                     *(_counts(o.status[part]) for key, (_, o) in found.items() if key != "sqp"), "-"))
    for key, (label, o) in found.items():
        arrays[f"{key}_status"] = o.status
        arrays[f"{key}_last_window_error"] = o.last_window_error
        arrays[f"{key}_violation"] = o.violation
        arrays[f"{key}_time_s"] = np.array(o.time_s)
        if key != "sqp":
            settled = (o.status[n:] == "settled").reshape(len(ATTRACTION_RADII), directions)
            arrays[f"{key}_success"] = settled.mean(axis=1)
    arrays["labels"] = np.array([label for label, _ in found.values()])
    title = (f"Region of attraction: the report's Task 4 delta scaled, and {directions} seeded directions per "
             "radius (counts settled/not settled/lost/diverged)")
    return Study("attraction", title, ("case", "|delta|_2", *(label for label, _ in found.values())), rows, arrays,
                 True, time.perf_counter() - t0)


# --------------------------------------------------------------------------
# The basin maps: a grid of closed loops over a plane of perturbations.
# --------------------------------------------------------------------------

BASIN_GRID = GRIDS["basin"][0]  # cells a side by default (--grid)
BASIN_EXTENT = 8.0  # each axis from -8 to +8 times |delta_report|_2
BASIN_PLANE = ("delta", "th2")  # the report's delta, and the direction orthogonal to it that moves th2 most
DIRECTIONS = ("delta", "th1", "th2", "dth1", "dth2")  # the names --plane takes
BASIN_CONTROLLERS = ("tvlqr", "ltv", "rti")
BASIN_CHUNK = 16  # cells a chunk: what goes to a worker at a time
BASIN_FORMAT = 1  # of the arrays of basin.npz, raised whenever they change


def plane(names=BASIN_PLANE):
    """The directions ``(d1, d2)`` ``(4,)`` of the plane named by ``names`` (two of ``DIRECTIONS``): ``d1``
    along the first, ``d2`` along the part of the second orthogonal to ``d1``, each as long as the report's
    Task 4 delta (so that the default ``d2`` is the direction orthogonal to delta that moves th2 most)."""
    delta = np.array(config_mod.REPORT_PERTURBATIONS["task4"])
    bad = [n for n in names if n not in DIRECTIONS]
    if len(names) != 2 or bad:
        raise InputError(f"--plane must be two of {', '.join(DIRECTIONS)} separated by a comma, "
                                    f"got {','.join(names)!r}", source="--plane")
    vectors = [delta if n == "delta" else np.eye(4)[DIRECTIONS.index(n) - 1] for n in names]
    d1 = vectors[0] / np.linalg.norm(vectors[0])
    d2 = vectors[1] - (vectors[1] @ d1) * d1
    if np.linalg.norm(d2) < 1e-9:
        raise InputError(f"--plane: {names[0]} and {names[1]} are parallel, got {','.join(names)!r}",
                                    source="--plane")
    length = np.linalg.norm(delta)
    return length * d1, length * d2 / np.linalg.norm(d2)


def basin_cases(n, d1, d2):
    """The grid's coordinates ``a = b = linspace(-8, 8, n)`` and its perturbations ``(n * n, 4)``: cell
    ``(i, j)`` (row ``i`` along ``d2``, column ``j`` along ``d1``) is ``deltas[i * n + j] = a_j d1 + b_i d2``."""
    a = np.linspace(-BASIN_EXTENT, BASIN_EXTENT, n)
    B, A = np.meshgrid(a, a, indexing="ij")
    return a, (A.reshape(-1, 1) * d1 + B.reshape(-1, 1) * d2)


def basin_name(n, names):
    """The basin's file name (results and figure): ``basin`` for the default grid and plane, else with them
    (``basin_N-11``, ``basin_N-41_plane-th1-th2``), so that a coarse map never replaces a fine one."""
    name = "basin" if n == BASIN_GRID else f"basin_N-{n}"
    return name if tuple(names) == BASIN_PLANE else f"{name}_plane-{'-'.join(names)}"


def provenance(cfg, n, names):
    """What basin.npz records of its making, and a reuse must match: the run's configuration and the map's."""
    return dict(cfg.slice("all"), basin={"grid": int(n), "plane": list(names), "extent": BASIN_EXTENT,
                                         "controllers": list(BASIN_CONTROLLERS), "format": BASIN_FORMAT})


def _in_plane(d1, d2, delta):
    """The coordinates ``(a, b)`` of ``delta`` on the plane, or None when it is not on it."""
    ab, *_ = np.linalg.lstsq(np.column_stack([d1, d2]), delta, rcond=None)
    return ab if np.allclose(ab[0] * d1 + ab[1] * d2, delta, atol=1e-12) else None


PROVENANCE_KEYS = results_io.PROVENANCE_KEYS + ("status", "wall_time_s", "table")  # and main_studies' of a study


def basin_study(arrays, time_s, record, source):
    """The ``Study`` of a basin's ``arrays`` (computed, or read from its file), made with ``record``
    (``provenance``) from the nominal of fingerprint ``source``."""
    n = len(arrays["a"])
    rows = []
    for key, label in zip(BASIN_CONTROLLERS, arrays["labels"]):
        status = arrays[f"{key}_status"]
        rows.append((str(label), f"{100 * float(np.mean(status == 'settled')):.1f} %", _counts(status.ravel()),
                     float(arrays[f"{key}_time_s"])))
    names = [str(v) for v in arrays["plane"]]
    title = (f"Basin of attraction: {n} x {n} initial states x_opt(0) + a d1 + b d2 (d1 along {names[0]}, d2 "
             f"along {names[1]}, a, b from -{BASIN_EXTENT:g} to {BASIN_EXTENT:g}; cells settled/not settled/lost/"
             "diverged)")
    return Study(basin_name(n, names), title, ("controller", "settled share", "cells", "worker time [s]"), rows,
                 arrays, True,
                 time_s, timed=("worker time [s]",), provenance=(record, source))


def _basin_mismatch(data, n, names, settle_tol):
    """Why the arrays of a basin file are not a map of ``n x n`` cells on the plane ``names`` (None when they
    are): the grid and the directions recomputed, and each controller's statuses known and agreeing with its
    errors (settled below ``settle_tol``, diverged at an infinite error)."""
    a = np.linspace(-BASIN_EXTENT, BASIN_EXTENT, n)
    d1, d2 = plane(names)
    for key, want in (("a", a), ("b", a), ("d1", d1), ("d2", d2)):
        if key not in data or not (data[key].shape == want.shape and np.array_equal(data[key], want)):
            return f"{key} is not the grid's"
    for key in BASIN_CONTROLLERS:
        status, last = data.get(f"{key}_status"), data.get(f"{key}_last_window_error")
        if status is None or last is None or status.shape != (n, n) or last.shape != (n, n):
            return f"lacks the {n} x {n} statuses and errors of {key}"
        if status.dtype.kind != "U" or not np.isin(status, STATUSES).all():
            return f"{key}_status holds a status that is not one of {', '.join(STATUSES)}"
        if np.isnan(last).any() or not np.array_equal(status == "settled", last <= settle_tol) \
                or not np.array_equal(status == "diverged", np.isinf(last)):
            return f"{key}_status disagrees with {key}_last_window_error"
    return None


def read_basin(path, record, source, settle_tol):
    """``results_io.Loaded`` of the basin file ``path``: its arrays only when ``results_io.read`` proves its
    format, configuration ``record`` and source nominal, and ``_basin_mismatch`` its arrays."""
    loaded = results_io.read(path, "study", record, source_fingerprint=source)
    if loaded.data is None:
        return loaded
    basin = record["basin"]
    why = _basin_mismatch(loaded.data, basin["grid"], basin["plane"], settle_tol)
    return loaded if why is None else results_io.Loaded(None, f"{path}: {why}")


def basin(cfg, results_root, n=BASIN_GRID, names=BASIN_PLANE, pool=None, saved=None, log=print, on_cells=None):
    """The basin maps of the TV-LQR, the LTV MPC and the NMPC (RTI) on the plane ``names`` with ``n x n``
    cells, through ``pool`` (default: a fork pool of the cores) in chunks of ``BASIN_CHUNK`` cells;
    ``on_cells(k)`` is told of ``k`` more loops done. ``saved``: the path of an earlier basin.npz, reused
    when ``read_basin`` proves that it fits (else ``log`` says why it is recomputed). Returns its ``Study``."""
    t0 = time.perf_counter()
    nominal = pipeline.ensure_nominal(cfg, results_root)
    record = provenance(cfg, n, names)
    d1, d2 = plane(names)
    if saved is not None:
        loaded = read_basin(saved, record, nominal.fingerprint, cfg.tracking.settle_tol)
        if loaded.data is not None:
            log(f"reused {pipeline.relative(saved)}")
            kept = {k: v for k, v in loaded.data.items() if k not in PROVENANCE_KEYS}
            return basin_study(kept, float(loaded.data["wall_time_s"]), record, nominal.fingerprint)
        if not loaded.missing:
            log(f"recomputing the basin: {loaded.reason}")
    a, deltas = basin_cases(n, d1, d2)
    chosen = specs(cfg)
    pool = executor.pool() if pool is None else pool
    found = cells.run_many(pool, [chosen[key][1] for key in BASIN_CONTROLLERS], nominal,
                           [deltas] * len(BASIN_CONTROLLERS), BASIN_CHUNK, on_cells=on_cells)
    at = _in_plane(d1, d2, np.array(config_mod.REPORT_PERTURBATIONS["task4"]))
    arrays = {"a": a, "b": a, "d1": d1, "d2": d2, "plane": np.array(names), "statuses": np.array(STATUSES),
              "labels": np.array([chosen[key][0] for key in BASIN_CONTROLLERS]),
              "delta_ab": np.full(2, np.nan) if at is None else at, "settle_tol": np.array(cfg.tracking.settle_tol)}
    for key, o in zip(BASIN_CONTROLLERS, found):
        for name in ("status", "last_window_error", "max_error", "violation"):
            arrays[f"{key}_{name}"] = getattr(o, name).reshape(n, n)
        arrays[f"{key}_time_s"] = np.array(o.time_s)
    return basin_study(arrays, time.perf_counter() - t0, record, nominal.fingerprint)
