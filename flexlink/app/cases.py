"""Task 4's cases beyond its closed loop: both torque bounds at work, the MPC's horizon where they are, and
the non-linear MPC against the linear trackers (docs/model.md, "Task 4's cases").

- ``push``: from the report's Task 4 perturbation, the plant receives a push of ``PUSH`` (6 N m for 0.5 s)
  as the transition starts. The controller must brake below ``u_min`` while ``u_opt`` is near 0, then
  catch up above ``u_max`` late in the transition, where ``u_opt`` sits just under it: each bound is
  active for more than 0.5 s. The run's MPC, the TV-LQR with the MPC's weights clipped to its bounds,
  and the unbounded TV-LQR, on the run's plant and sensing.
- ``horizons``: the same push, the run's MPC with ``HORIZONS`` (5, 25, 100 steps).
- ``nmpc_1``, ``nmpc_4``: from ``NMPC_SCALES`` (1 and 4) times the report's Task 4 perturbation, no push:
  the non-linear MPC by real-time iteration (the run's SQP iterations when the run's MPC is the NMPC),
  the LTV MPC and the clipped TV-LQR.

Each case is a ``trials.Scenario``; ``save`` writes them into one result file (a ``study`` kind, with the
Task 4 slice of the configuration and the nominal's fingerprint) and ``read`` rebuilds them from it.
"""

from typing import NamedTuple

import numpy as np

from flexlink.app import config as config_mod
from flexlink.app import results_io, trials
from flexlink.app.runs import metrics_of, plant_of, sensing_of
from flexlink.loop.simulate import Closed, closed_from, simulate_bank, torque_pulse

PUSH = (6.0, 0.5)  # [N m], [s]: the push on the plant from the start of the transition
HORIZONS = (5, 25, 100)  # [steps] of the horizons case
NMPC_SCALES = (1.0, 4.0)  # the non-linear MPC's cases: these multiples of the report's Task 4 perturbation
FILE = "task4_cases.npz"


class Cases(NamedTuple):
    """Task 4's cases and what their figures need besides the loops."""

    scenarios: list  # [trials.Scenario]: push, horizons, nmpc_1, nmpc_4 (those computed)
    push: np.ndarray  # (N-1,) the push's torque on the plant [N m]
    bounds: tuple  # (u_min, u_max) [N m]
    delta: np.ndarray  # (4,) the report's Task 4 perturbation (of the configuration)


def _variant(config, *settings):
    return config_mod.build([(path, value, "Task 4's cases") for path, value in settings], base=config)


def push_torque(config, nominal):
    """The push ``w (N-1,)``: ``PUSH`` from the start of Task 2's transition window."""
    return torque_pulse(nominal, config.task2.transition[0], PUSH[1], PUSH[0])


def _run(config, nominal, item, x0, w=None, name=None):
    if item.mpc is not None:
        item.mpc.reset()
    closed = item.simulate(x0, w)
    return trials.ScenarioRun(name or item.name, item.style, closed, metrics_of(config, nominal, closed, item.bounds),
                              item.bounds)


def push_case(config, nominal, lin, items=None):
    """The ``push`` case: the MPC, the clipped TV-LQR and the unbounded TV-LQR (``trials.Scenario``);
    ``items``: the run's ``trials.controllers``, when the caller has them."""
    w = push_torque(config, nominal)
    x0 = nominal.x[0] + config.tracking.delta("task4")
    tvlqr, mpc, clipped = trials.controllers(config, "task4", nominal, lin) if items is None else items
    runs = [_run(config, nominal, item, x0, w) for item in (mpc, clipped, tvlqr)]
    start = config.task2.transition[0]
    label = (f"the report's δ and a push of {PUSH[0]:g} N m on the plant on [{start:.2f}, {start + PUSH[1]:.2f}) s, "
             "as the transition starts")
    return trials.Scenario(label, "push", runs)


def horizon_case(config, nominal, lin, push=None):
    """The ``horizons`` case: the run's MPC with each of ``HORIZONS`` on the push (stepped together when the
    controller sees the exact state); the run's own horizon is taken from the ``push`` case when given."""
    w = push_torque(config, nominal)
    x0 = nominal.x[0] + config.tracking.delta("task4")
    configs = [_variant(config, ("mpc.horizon", H)) for H in HORIZONS]
    names = [f"{c.mpc.label}, H = {c.mpc.horizon}" for c in configs]
    known = {config.mpc.horizon: push.runs[0]} if push is not None else {}
    todo = [k for k, H in enumerate(HORIZONS) if H not in known]
    items = {k: trials.controllers(configs[k], "task4", nominal, lin)[1] for k in todo}
    if sensing_of(config, nominal, lin) is None and config.mpc.kind == "ltv":
        loops = simulate_bank(nominal, [items[k].mpc for k in todo], np.tile(x0, (len(todo), 1)),
                              plant_of(config, nominal.params), w)
        for k, closed in zip(todo, loops):
            known[HORIZONS[k]] = trials.ScenarioRun(names[k], "mpc", closed, metrics_of(
                configs[k], nominal, closed, items[k].bounds), items[k].bounds)
    else:
        known.update({HORIZONS[k]: _run(configs[k], nominal, items[k], x0, w, names[k]) for k in todo})
    runs = [known[H]._replace(name=n) for H, n in zip(HORIZONS, names)]
    return trials.Scenario("the push of the bounds case, the MPC with H = " + ", ".join(map(str, HORIZONS)) + " steps",
                           "horizons", runs)


def nmpc_cases(config, nominal, lin, scales=NMPC_SCALES, items=None, run=None):
    """The ``nmpc_<scale>`` cases: the NMPC, the LTV MPC and the clipped TV-LQR from ``scale`` times the
    report's Task 4 perturbation. ``items``: the run's ``trials.controllers`` (those of its own kind of MPC are
    not built again); ``run``: Task 4's ``TrackingRun`` of ``config``, whose MPC and clipped loops are those
    of the case at scale 1 (not run again)."""
    kind, sqp = config.mpc.kind, config.mpc.sqp_iterations if config.mpc.kind == "nonlinear" else 1
    own = items if items is not None and (kind == "nonlinear" or config.mpc.sqp_iterations == 1) else None
    ltv = own if own is not None and kind == "ltv" else trials.controllers(
        _variant(config, ("mpc.kind", "ltv"), ("mpc.sqp_iterations", 1)), "task4", nominal, lin)
    nmpc = own[1] if own is not None and kind == "nonlinear" else trials.controllers(
        _variant(config, ("mpc.kind", "nonlinear"), ("mpc.sqp_iterations", sqp)), "task4", nominal, lin)[1]
    reused = {}
    if run is not None:  # Task 4's own loops from the report's δ: its MPC's and the clipped TV-LQR's
        mine = nmpc if kind == "nonlinear" else ltv[1]
        reused = {kind: trials.ScenarioRun(mine.name, mine.style, run.closed, run.metrics, mine.bounds),
                  "clipped": trials.ScenarioRun(ltv[2].name, ltv[2].style, run.clipped, run.clipped_metrics,
                                                ltv[2].bounds)}
    out = []
    for scale in scales:
        x0 = nominal.x[0] + scale * config.tracking.delta("task4")
        done = reused if scale == 1.0 else {}
        runs = [(done.get("nonlinear") or _run(config, nominal, nmpc, x0))._replace(style="nmpc")]
        runs += [done.get(key) or _run(config, nominal, item, x0) for key, item in (("ltv", ltv[1]),
                                                                                   ("clipped", ltv[2]))]
        out.append(trials.Scenario(f"{scale:g} × the report's δ", f"nmpc_{scale:g}", runs))
    return out


def compute(config, nominal, lin, log=print, run=None):
    """Every case of Task 4 (``Cases``), one line each through ``log``. ``run``: Task 4's ``TrackingRun`` of
    ``config``, whose loops from the report's δ the ``nmpc_1`` case reuses."""
    items = trials.controllers(config, "task4", nominal, lin)
    push = push_case(config, nominal, lin, items)
    scenarios = [push, horizon_case(config, nominal, lin, push)]
    scenarios += nmpc_cases(config, nominal, lin, items=items, run=run)
    for s in scenarios:
        log(f"  {s.name}:")
        for r in s.runs:
            m = r.metrics
            log(f"    {r.name}: {m.status}, max |e| {m.max_error:.3g}, last {m.window_s:g} s {m.last_window_error:.1e}")
    return Cases(scenarios, push_torque(config, nominal), config.torque_bounds(), config.tracking.delta("task4"))


def arrays(cases):
    """The result file's arrays of ``cases``: per case its label and run names, and per run its states, applied
    and commanded torques, controller step times and style."""
    out = {"push": cases.push, "bounds": np.array(cases.bounds, dtype=float), "delta": cases.delta,
           "cases": np.array([s.name for s in cases.scenarios])}
    for s in cases.scenarios:
        out[f"{s.name}_label"] = np.array(s.label)
        out[f"{s.name}_names"] = np.array([r.name for r in s.runs])
        out[f"{s.name}_styles"] = np.array([r.style for r in s.runs])
        out[f"{s.name}_bounded"] = np.array([r.bounds[0] is not None for r in s.runs])
        for j, r in enumerate(s.runs):
            c = r.closed
            out.update({f"{s.name}_{j}_x": c.x, f"{s.name}_{j}_u": c.u, f"{s.name}_{j}_u_cmd": c.commanded,
                        f"{s.name}_{j}_step_time_s": c.step_time_s})
    return out


def path(config, results_root):
    """Where the cases of ``config`` are saved: beside Task 4's result file."""
    return config.folder(results_root, "task4") / FILE


def save(config, results_root, nominal, cases):
    """Write ``cases`` beside Task 4's result file. Returns the path."""
    return results_io.save(path(config, results_root), "study", config.slice("task4"),
                           dict(arrays(cases), status="ok", wall_time_s=0.0), source_fingerprint=nominal.fingerprint)


def from_arrays(config, nominal, data):
    """``Cases`` rebuilt from a result file's arrays (its loops with their metrics, recomputed)."""
    bounds = tuple(float(b) for b in data["bounds"])
    scenarios = []
    for name in data["cases"]:
        runs = []
        for j, (run, style, bounded) in enumerate(zip(data[f"{name}_names"], data[f"{name}_styles"],
                                                      data[f"{name}_bounded"])):
            closed = closed_from(nominal, data[f"{name}_{j}_x"], data[f"{name}_{j}_u"], data[f"{name}_{j}_u_cmd"])
            closed = Closed(*closed[:2], data[f"{name}_{j}_step_time_s"], *closed[3:])
            b = bounds if bounded else (None, None)
            runs.append(trials.ScenarioRun(str(run), str(style), closed, metrics_of(config, nominal, closed, b), b))
        scenarios.append(trials.Scenario(str(data[f"{name}_label"]), str(name), runs))
    return Cases(scenarios, data["push"], bounds, data["delta"])


def read(config, results_root, nominal):
    """The saved ``Cases`` of ``config`` when the file fits (its slice and nominal), else ``None``."""
    loaded = results_io.read(path(config, results_root), "study", config.slice("task4"), nominal.fingerprint)
    return None if loaded.data is None else from_arrays(config, nominal, loaded.data)
