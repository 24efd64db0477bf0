"""The default tracking weights of the heavier parameter sets (``cost.TRACKING_WEIGHTS``) and why: the study
that chose them, the trackers with Set 1's weights and with the set's own, and the physical limit.

- ``grid``: Task 3's TV-LQR with each candidate of ``candidates`` (``Q = diag(1, q, q / rho, 1)``, ``R``)
  from the report's two perturbations (Tasks 3 and 4) at the report's horizon: the largest error over the
  last 5 s (the worse of the two), the largest torque correction, and the slowest mode of the closed loop at
  ``x_eq2`` (the DARE's gains there). The candidate with the least error is the set's default.
- ``trackers``: Task 3's TV-LQR, the LTV MPC and the NMPC (real-time iteration) from the report's
  perturbations, with Set 1's weights (the TV-LQR's ``Q_TASK2``, ``R_TASK2``; the MPC's ``200, 200, 1, 1``
  and ``0.1``) and with the set's defaults.
- ``horizon``: with Set 1's weights, the same TV-LQR and LTV MPC at ``LONGER_T``: the horizon at which the
  slow mode has had time to decay below the tolerance.

At ``x_eq2`` link 2 hangs below joint 2 and ``M12 = M22``, so the torque on joint 1 gives link 2's absolute
angle ``th1 + th2`` no acceleration: the controller reaches link 2's swing only through the friction of
joint 2 and the geometry away from ``x_eq2``. The slowest mode's decay rate there, over every candidate, is
the limit that no weight removes (``slowest_rate``).
"""

import math
import time

import numpy as np

from cost import tracking_weights
from flexlink.app import config as config_mod
from flexlink.app import pipeline, runs
from flexlink.app.studies import Study
from flexlink.base import executor
from flexlink.loop.metrics import error_norms
from flexlink.loop.nominal import linearize, tvlqr
from flexlink.loop.simulate import gain_loop
from ltv_solver_LQR import dare

GRID_Q = (1e3, 1e4)  # the weight of th2: 10 and 100 times Set 1's
GRID_RATIO = (1.0, 2.0, 4.0, 8.0)  # the weight of dth1 is that of th2 divided by this
GRID_R = (0.1, 1.0)
SETS = (2, 3)
LONGER_T = (45.0, 60.0, 90.0)  # [s] the longer horizons of the horizon part
GRIDS = ((SETS, LONGER_T), ((2,), ()))  # (sets, longer horizons): the study's, and --quick's
COLUMNS = ("set", "part", "weights", "controller", "T [s]", "status", "last 5 s", "peak |du| [N m]",
           "slowest mode [1/s]")


def candidates():
    """``[(Q (4,), R)]`` of the grid."""
    return [((1.0, q, q / rho, 1.0), R) for q in GRID_Q for rho in GRID_RATIO for R in GRID_R]


def weights_text(Q, R):
    return "Q = diag(" + ", ".join(f"{v:g}" for v in Q) + f"), R = {R:g}"


def slowest_rate(lin, Q, R, dt):
    """The decay rate [1/s] of the slowest mode of the closed loop at ``x_eq2`` under the DARE's gains of
    ``Q``, ``R``: ``min -ln|lambda| / dt`` over the eigenvalues of ``A_end + B_end K``."""
    K = dare(lin.A_end, lin.B_end, np.diag(Q), np.array([[R]]))[1]
    eig = np.linalg.eigvals(lin.A_end + lin.B_end @ np.reshape(K, (1, -1)))
    return float(np.min(-np.log(np.abs(eig)) / dt))


def swing_rate(lin, dt):
    """The decay rate [1/s] of link 2's swing at ``x_eq2`` without control: the oscillatory mode of
    ``A_end`` (the other modes are a real pole and the neutral direction)."""
    eig = np.linalg.eigvals(lin.A_end)
    swing = eig[np.abs(eig.imag) > 1e-9]
    return float(np.min(-np.log(np.abs(swing)) / dt))


def _last(cfg, nominal, closed):
    e = error_norms(nominal, closed)
    return float(e[nominal.t >= nominal.t[-1] - cfg.tracking.settle_window].max())


def _grid(cfg, nominal, lin):
    """The rows and arrays of the grid part of one set."""
    rows, errors, peaks, rates = [], [], [], []
    for Q, R in candidates():
        K = tvlqr(lin, np.diag(Q), np.array([[R]]), np.diag(Q)).K
        loops = [gain_loop(nominal, K, nominal.x[0] + cfg.tracking.delta(task)) for task in ("task3", "task4")]
        worst = max(_last(cfg, nominal, c) for c in loops)
        peak = max(float(np.nanmax(np.abs(c.u - nominal.u))) for c in loops)
        rate = slowest_rate(lin, Q, R, cfg.dt)
        status = "settled" if worst <= cfg.tracking.settle_tol else "not_settled"
        rows.append((cfg.param_set, "grid", weights_text(Q, R), "TV-LQR (Task 3)", cfg.task2.T, status, worst, peak,
                     rate))
        errors.append(worst)
        peaks.append(peak)
        rates.append(rate)
    return rows, {"grid_last": np.array(errors), "grid_peak": np.array(peaks), "grid_rate": np.array(rates)}


def _with(cfg, weights):
    """``cfg`` with the tracking and MPC weights ``{"tvlqr": (Q, R), "mpc": (Q, R)}``."""
    settings = [(f"{section}.{key}", value, "weight study") for section, tracker in (("tracking", "tvlqr"),
                                                                                      ("mpc", "mpc"))
                for key, value in zip(("Q", "R"), weights[tracker])]
    return config_mod.build(settings, base=cfg)


def _trackers(c, nominal, lin, kinds=("ltv", "nonlinear")):
    """``[(controller, Metrics)]``: Task 3's TV-LQR and Task 4's MPCs of ``kinds`` under ``c``."""
    out = [("TV-LQR (Task 3)", runs.run_task3(c, nominal, lin).metrics)]
    compared = runs.baselines(c, nominal, lin)  # the same TV-LQR loops for every kind of MPC
    for kind in kinds:
        k = config_mod.build([("mpc.kind", kind, "weight study")], base=c)
        out.append((k.mpc.label, runs.run_task4(k, nominal, lin, compared).metrics))
    return out


def _set_part(cfg, results_root, s, longer=LONGER_T):
    """The rows and arrays of set ``s``: the grid, the trackers with both weights, the longer horizons."""
    c = config_mod.build([("set", s, "weight study")], base=cfg)
    nominal = pipeline.ensure_nominal(c, results_root, log=lambda line: None)
    lin = linearize(nominal)
    rows, arrays = _grid(c, nominal, lin)
    set1 = {tracker: tracking_weights(1, tracker) for tracker in ("tvlqr", "mpc")}
    for label, weights in (("Set 1's", set1), ("the set's", None)):
        w = c if weights is None else _with(c, weights)
        for name, m in _trackers(w, nominal, lin):
            section = w.tracking if name.startswith("TV-LQR") else w.mpc
            Q, R = section.Q, section.R
            rows.append((s, "trackers", f"{label}: {weights_text(Q, R)}", name, c.task2.T, m.status,
                         m.last_window_error, math.nan, slowest_rate(lin, Q, R, c.dt)))
    for T in longer:
        w = _with(config_mod.build([("task2.T", T, "weight study")], base=c), set1)
        nom_T = pipeline.ensure_nominal(w, results_root, log=lambda line: None)
        for name, m in _trackers(w, nom_T, linearize(nom_T), kinds=("ltv",)):
            rows.append((s, "horizon", "Set 1's", name, T, m.status, m.last_window_error, math.nan, math.nan))
    arrays["open_rate"] = np.array(swing_rate(lin, c.dt))
    return rows, {f"set{s}_{k}": v for k, v in arrays.items()}


def weights(cfg, results_root, sets=SETS, longer=LONGER_T, jobs=None):
    """The weight study on ``sets``, with Set 1's weights also on the horizons ``longer`` (split over ``jobs``
    processes). Returns a ``studies.Study``."""
    t0 = time.perf_counter()
    parts = executor.split_map(lambda chunk: [_set_part(cfg, results_root, s, longer) for s in chunk], list(sets),
                               jobs or executor.cores())
    done = [one for part in parts for one in part]
    rows = [row for set_rows, _ in done for row in set_rows]
    arrays = {"sets": np.array(sets), "grid_Q": np.array([Q for Q, _ in candidates()]),
              "grid_R": np.array([R for _, R in candidates()]), "longer_T": np.array(longer)}
    for _, a in done:
        arrays.update(a)
    return Study("weights", "The tracking weights of Sets 2 and 3: the study that chose them, the trackers with Set "
                 "1's weights and with the set's, and the horizon that Set 1's weights need", COLUMNS, rows, arrays,
                 True, time.perf_counter() - t0)
