"""The captions of the studies' figures in REPORT.md: what each shows and what to look for, with the numbers
read from the study's own table and arrays (so that a caption says only what its figure shows)."""

import math

import numpy as np

from flexlink.app import limits
from flexlink.present import weight_plots


def _column(study, name):
    i = study.columns.index(name)
    return [row[i] for row in study.rows]


def _list(values):
    values = [f"{v:g}" for v in values]
    return ", ".join(values) if values else "none"


def horizon(study, cfg):
    a = study.arrays
    T, J, per_s, peak = a["T"], a["J"], a["J_per_s"], a["peak_u"]
    u_max = cfg.torque_bounds()[1]
    over = T[peak > u_max]
    best = int(np.argmin(J))
    look = (f"J / T falls as the horizon grows ({per_s[0]:.4g} at T = {T[0]:g} s, {per_s[-1]:.4g} at "
            f"T = {T[-1]:g} s), while J itself is least at T = {T[best]:g} s (J = {J[best]:.5g}): a longer horizon "
            f"adds seconds at the equilibria; the peak torque passes Task 4's u_max = {u_max:g} N m at "
            f"T = {_list(over)} s")
    return [("horizon", "Task 2's optimum against the horizon T: J, J / T, the peak torque and the peak "
             "|dθ₁/dt|; the dashed line is the report's T", look)]


def hessians(study, cfg):
    solvers, iters, to_tol = _column(study, "solver"), _column(study, "iter"), _column(study, "iter to 1e-6")
    by = dict(zip(solvers, zip(iters, to_tol)))
    gn, ex = by["Newton, gauss-newton"], by["Newton, exact"]
    ip = by["IPOPT (exact Hessian)"][0]
    look = (f"the exact Hessian reaches ‖Δu‖ ≤ 1e-6 in {ex[1]} iterations, Gauss-Newton in {gn[1]} (quadratic "
            f"against linear convergence: the straight line on the log axis); IPOPT ends at the same J* after {ip} "
            "iterations, through iterates that are not trajectories of the model (its dynamics defect, right)")
    return [("hessians", "Newton's method with the Gauss-Newton and the exact Hessian against IPOPT on Task 2 "
             "(to the study's tol 1e-10): ‖Δu‖, |J - J*| and IPOPT's dynamics defect per iteration", look)]


def mpc_horizon(study, cfg):
    H, terms, statuses, last = (_column(study, c) for c in ("H", "terminal", "status", "last 5 s"))
    tol = cfg.tracking.settle_tol
    parts = []
    for term in dict.fromkeys(terms):
        cases = [(h, s, e) for h, t, s, e in zip(H, terms, statuses, last) if t == term]
        groups = []
        for status in ("settled", "not_settled", "diverged"):
            hit = [f"{h:g} ({e:.3g})" if status != "diverged" else f"{h:g}" for h, s, e in cases if s == status]
            if hit:
                groups.append(f"{status.replace('_', ' ')} at H = {', '.join(hit)}")
        parts.append(f"terminal {term}: " + "; ".join(groups))
    look = (f"the status of each horizon with its largest error over the last 5 s in brackets, against the "
            f"threshold {tol:g}: " + " | ".join(parts) + ". From the report's δ a bound is active only at the start, "
            "so the cost-to-go terminal weight (the TV-LQR's Riccati matrix) gives the same loop at every horizon "
            "(where the bounds work, the horizons differ: Task 4's horizons case); the others need a long window. "
            "The QP runs only on the steps where the window leaves the bounds")
    return [("mpc_horizon", "Task 4's MPC from the report's δ against its horizon H, per terminal weight: the "
             "largest error, the largest over the last 5 s, and the number of steps (of "
             f"{limits.samples(cfg, 'task2') - 1}) that needed the QP", look)]


def parameter_sets(study, cfg):
    a = study.arrays
    pairs = [f"Set {s}: {m:.3g} against {t:.3g}" for s, m, t in zip(a["set"], a["mpc_last"],
                                                                     a["tvlqr_mpc_weights_last"])]
    look = ("the MPC and the TV-LQR with the same weights from the same δ end at almost the same error ("
            + "; ".join(pairs) + "), because the bounds are active only for "
            + ", ".join(f"{v:.3g} s" for v in a["mpc_active_s"])
            + " at the start; Task 3's TV-LQR (hatched) has its own δ and weights")
    return [("parameter_sets", "Tasks 2 to 4 on each parameter set from the report's perturbations: the largest "
             "error over the last 5 s of the MPC (terminal " + cfg.mpc.terminal + "), of the TV-LQR with the "
             "MPC's weights and δ, and of Task 3's TV-LQR; right, how long the MPC has a bound active", look)]


REAL_WORDS = {"tracking.measure": "the angles measured, not the velocities",
              "tracking.noise": "noise of {} rad on them",
              "tracking.torque_noise": "torque noise of {} N m", "tracking.mass_mismatch": "a plant {:.0%} heavier",
              "mpc.u_max": "the MPC's u_max raised to {:g} N m", "tracking.offset_free": "offset-free control"}


def real_conditions(settings):
    """The words of the real conditions' settings (``studies.REAL_CONDITIONS``), every one of them."""
    out = []
    for key, value in settings:
        value = value[0] if isinstance(value, tuple) else value
        out.append(REAL_WORDS.get(key, f"{key} = {{}}").format(value))
    return ", ".join(out)


def robustness(study, cfg):
    from flexlink.app.studies import REAL_CONDITIONS
    from flexlink.app.trials import NOISE_FACTOR

    case, name, success, aware, rms = (_column(study, c) for c in ("case", "controller", "success",
                                                                     "noise-aware success", "worst RMS last 5 s"))
    exact = [f"{n} {s}" for c, n, s in zip(case, name, success) if c == "exact state"]
    bars = [float(study.arrays[f"{i}_noise_bar"]) for i in range(len(case)) if f"{i}_noise_bar" in study.arrays]
    real = [(n, w, r) for c, n, w, r in zip(case, name, aware, rms) if c == "real conditions"]
    bar = next((b for b in bars if not math.isnan(b)), math.nan)
    ratio = max(r for _, _, r in real) / bar if real and not math.isnan(bar) else math.nan
    u_max = dict(REAL_CONDITIONS).get("mpc.u_max")
    against = f"; its violation column is measured against u_max = {u_max:g} N m" if u_max is not None else ""
    look = ("the share of trials that settle: " + ", ".join(exact) + "; under real conditions ("
            + real_conditions(REAL_CONDITIONS) + against + ") no "
            f"trial can settle below the tolerance, so the noise-aware criterion counts them (within {NOISE_FACTOR:g} "
            f"times the RMS the Kalman filter predicts, {bar:.2g}; Definitions): "
            + ", ".join(f"{n} {w}" for n, w, _ in real) + f"; the worst trial's RMS is {ratio:.2g} times that")
    out = [("robustness", "the error norm of every seeded trial, one panel per controller (the first rows with "
            "the exact state, the last under real conditions), against the tolerance and the last 5 s (shaded)",
            look)]
    return out + _scenarios(study, cfg)


def _scenario_rows(study, scenario):
    rows = [r for r in study.rows if r[0] == f"scenario: {scenario}"]
    cols = study.columns
    return [dict(zip(cols, r)) for r in rows]


def _scenarios(study, cfg):
    out = []
    text = {"pulse": ("a torque pulse of {amp:g} N m for {dur:g} s on the plant at the start of the transition, "
                      "from x_opt(0): the error, and the torque against the bounds",
                      "{pulse_look}; the inset shows where a bound is first active"),
            "mass_mismatch": ("a plant 10 % heavier than the model, with the MPC's u_max raised to 17 N m (the "
                              "dotted bounds), from x_opt(0)",
                              "a steady offset: a proportional controller cannot hold a heavier arm without one "
                              "(the offset-free option removes it); the MPC's torque stays within the drawn "
                              "bounds"),
            "noise": ("the angles measured with noise of standard deviation 1e-3 rad and a Kalman filter "
                      "estimating the state, from x_opt(0)",
                      "the error stays at the noise's level instead of falling to zero")}
    for scenario, (what, look) in text.items():
        rows = _scenario_rows(study, scenario)
        if not rows:
            continue
        numbers = "; ".join(f"{r['controller']}: {r['success']}, largest error over the last 5 s "
                            f"{r['worst last 5 s']:.3g}, violation {_violation(r['violation [N m]'])}" for r in rows)
        what = what.format(amp=cfg.tracking.pulse_amplitude, dur=cfg.tracking.pulse_duration)
        settled = all(r["success"] == "settled" for r in rows)
        look = look.format(pulse_look="every controller rejects it and settles again" if settled else
                           "not every controller settles again after it")
        out.append((f"scenario_{scenario}", "Scenario: " + what,
                    f"{look}. {numbers}{_unbounded(study, scenario)}{_twins(study, scenario, rows)}"))
    return out


def _twins(study, scenario, rows):
    """A sentence when the controllers of ``scenario`` gave the same loop (the figure draws the later dashed)."""
    errors = [study.arrays.get(f"scenario_{scenario}_{r['controller']}_error") for r in rows]
    if len(rows) < 2 or any(e is None for e in errors):
        return ""
    if not all(e.shape == errors[0].shape and np.allclose(e, errors[0], rtol=0, atol=1e-9) for e in errors[1:]):
        return ""
    return (". The controllers give the same loop (the MPC's bounds are never active): the "
            f"{rows[-1]['controller']} is drawn dashed over the {rows[0]['controller']}")


def _unbounded(study, scenario):
    """A sentence on the controllers without bounds whose torque leaves the MPC's bounds in ``scenario``."""
    a = study.arrays
    if f"scenario_{scenario}_bounds" not in a:
        return ""
    lo, hi = a[f"scenario_{scenario}_bounds"]
    out = []
    for r in _scenario_rows(study, scenario):
        key = f"scenario_{scenario}_{r['controller']}_u_range"
        if key not in a or not _violation(r["violation [N m]"]) == "-":
            continue
        u_lo, u_hi = a[key]
        if u_lo < lo - 1e-9:
            out.append(f"{r['controller']} (no bounds) reaches {u_lo:.3g} N m, below u_min = {lo:g}")
        elif u_hi > hi + 1e-9:
            out.append(f"{r['controller']} (no bounds) reaches {u_hi:.3g} N m, above u_max = {hi:g}")
    return "; the " + "; the ".join(out) if out else ""


def _violation(v):
    return "-" if isinstance(v, str) or (isinstance(v, float) and math.isnan(v)) else f"{v:.3g} N m"


def attraction(study, cfg):
    a = study.arrays
    n = len(a["scales"])
    labels = list(a["labels"])
    keys = [k for k in ("tvlqr", "ltv", "rti", "sqp") if f"{k}_status" in a]
    largest = []
    for key, label in zip(keys, labels):
        settled = a["scales"][a[f"{key}_status"][:n] == "settled"]
        largest.append(f"{label} up to {settled.max():g}x" if settled.size else f"{label} at no scale")
    example = float(a["example_scale"])
    at = int(np.argmin(np.abs(a["scales"] - example)))
    ends = ", ".join(f"{label} {a[f'{key}_status'][at]}" for key, label in zip(keys, labels) if key != "sqp")
    look = ("along the report's δ, the largest scale from which each settles: " + ", ".join(largest)
            + f"; below, the loops from {example:g}x: " + ends + " (a lost loop ends far from the trajectory, at "
            "another equilibrium or still moving)")
    return [("attraction", "The region of attraction: the largest error over the last 5 s against the scale of "
             "the report's Task 4 δ, the share of random directions that settle against the radius, and the loops "
             f"from {example:g} × δ", look)]


def basin(study, cfg):
    a = study.arrays
    keys = [k for k in ("tvlqr", "ltv", "rti") if f"{k}_status" in a]
    labels = dict(zip(keys, (str(v) for v in a["labels"])))
    settled = {k: a[f"{k}_status"] == "settled" for k in keys}
    n, names = len(a["a"]), [str(v) for v in a["plane"]]
    shares = ", ".join(f"{labels[k]} {100 * settled[k].mean():.1f} %" for k in keys)
    look = f"the share of the plane from which each settles: {shares}"
    if "rti" in settled and len(keys) == 3:
        only = int(np.count_nonzero(settled["rti"] & ~settled["tvlqr"] & ~settled["ltv"]))
        lost = int(np.count_nonzero(~settled["rti"] & (settled["tvlqr"] | settled["ltv"])))
        look += (f"; the NMPC settles from {only} of the {n * n} cells from which neither linear tracker does, "
                 f"and fails in {lost} from which one of them settles")
    what = (f"The basin of attraction on the plane of d1 ({names[0]}) and d2 ({names[1]}), |d1| = |d2| = |δ|₂: "
            f"{n} × {n} closed loops a controller from x_opt(0) + a d1 + b d2, each cell coloured by its status; "
            "every controller's basin (its settled cells) outlined on each panel (its own solid, the others "
            "dashed), with the report's δ (circle) and 4 δ (square) where they lie on the plane")
    return [(study.name, what, look)]


CAPTIONS = {"horizon": horizon, "hessians": hessians, "mpc_horizon": mpc_horizon, "parameter_sets": parameter_sets,
            "weights": weight_plots.caption, "robustness": robustness, "attraction": attraction, "basin": basin}


def captions(study, cfg):
    """``[(figure name, what, look for)]`` of ``study``'s figures."""
    return CAPTIONS["basin" if study.name.startswith("basin") else study.name](study, cfg)
