"""Benchmark: one MPC step with a bound active, against the horizon, for both MPCs and every window-QP path.

Run: python -m benchmarks.bench_mpc_scaling [--horizons 25,100,400,1600,4000] [--steps 60]
                                            [--baseline-max 400] [--kinds ltv,nonlinear] [--no-hpipm]
                                            [--compile 25,4000]

On Task 2's optimum over T = 5 s (Set 1, 1000 steps, the configuration of ``main_task4.py --T 5``), for
each horizon H, each MPC (the LTV MPC and the NMPC by real-time iteration) and each path of the window's
QP (``solver_MPC.QP_PATHS``: the condensed QP by DAQP, today's path and the baseline, and the others of this
tree), the closed loop from the report's perturbation runs for its first ``--steps`` steps (the transient,
where the bounds are active). Printed per line: the steps whose window needed the QP, their median (wall and
processor time, ``time.thread_time``: the wall time also counts the waits for a core on a loaded machine) and
p90 [us] (the whole controller call: for the NMPC preparation and feedback; for the LTV MPC the condensing
of a block of windows where a bound is first active), the ratio of the baseline's median processor time to
this path's, and the largest torque difference to the baseline's loop [N m]. The baseline runs up to
``--baseline-max`` (above, a step takes seconds to minutes: 58 s at H = 1600 for the LTV MPC). The set-up
of each MPC is printed (its kernels' compile included the first time, a hit of the compile cache otherwise),
and the NMPC's first compile from an empty cache at the ``--compile`` horizons, with their ratio.

HPIPM (``casadi.conic``'s ``hpipm`` plugin, given the stage sizes) solves the LTV MPC's window QP of the
same steps, as a stage-wise QP in the states and inputs; its median time and its largest difference of
the first move to the LTV MPC's are printed beside. The summary gives the growth of each path's median
from H = 400 to the largest horizon, as an exponent of H.
"""

import argparse
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import casadi as ca
import numpy as np

from flexlink.app import config, pipeline, runs
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import simulate
from solver_MPC import PATH_QP, QP_SOLVERS, _extended

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASELINE = "daqp"  # today's path: the condensed QP by DAQP
PATHS = tuple(p for p in (BASELINE, "riccati") if p in QP_SOLVERS)  # the baseline first: the others' ratios
KINDS = ("ltv", "nonlinear")
DELTA = np.array(config.REPORT_PERTURBATIONS["task4"])
HPIPM = {"mode": "speed_abs"}  # its fastest mode here (tolerance about 1e-8)


class Timed:
    """The controller ``mpc`` with the processor time of each call (``time.thread_time``) beside the wall time
    that ``simulate`` records: on a shared machine the wall time also counts the waits for a core."""

    def __init__(self, mpc, steps):
        self.mpc, self.cpu_s = mpc, np.zeros(steps)

    def __call__(self, t, dx, shift=None):
        c0 = time.thread_time()
        out = self.mpc(t, dx, shift)
        self.cpu_s[t] = time.thread_time() - c0
        return out


def bound_active_steps(nominal, mpc, steps):
    """The closed loop's first ``steps`` steps: the loop, its QP steps, and the controller's wall and processor
    times of those steps [us]."""
    timed = Timed(mpc, steps)
    closed = simulate(nominal.head(steps), timed, nominal.x[0] + DELTA)
    qp = np.flatnonzero(mpc.paths[:steps] == PATH_QP)
    return closed, qp, closed.step_time_s[qp] * 1e6, timed.cpu_s[qp] * 1e6


def window_qp_data(mpc, t):
    """The LTV MPC's window ``t`` as a stage-wise QP in ``[x_0, u_0, x_1, ..., x_H]``: the sparse Hessian,
    dynamics and bounds (the initial state as a bound on ``x_0``)."""
    A, B, u_nom, Q, R, u_pad = mpc._problem
    A_ext, B_ext, _ = _extended(A, B, u_nom, mpc.horizon, mpc.A_pad, mpc.B_pad, u_pad)
    H, n = mpc.horizon, 5 * mpc.horizon + 4
    Hm = ca.DM(n, n)
    Aeq = ca.DM(4 * H, n)
    for i in range(H):
        Hm[5 * i : 5 * i + 4, 5 * i : 5 * i + 4] = Q
        Hm[5 * i + 4, 5 * i + 4] = R
        rows = slice(4 * i, 4 * i + 4)
        Aeq[rows, 5 * i : 5 * i + 4] = -A_ext[t + i]
        Aeq[rows, 5 * i + 4] = -B_ext[t + i]
        Aeq[rows, 5 * i + 5 : 5 * i + 9] = ca.DM.eye(4)
    Hm[5 * H :, 5 * H :] = mpc.QT[t]
    lbx, ubx = -np.inf * np.ones(n), np.inf * np.ones(n)
    lbx[4 : 5 * H : 5], ubx[4 : 5 * H : 5] = mpc.lb[t], mpc.ub[t]
    return ca.sparsify(Hm), ca.sparsify(Aeq), lbx, ubx


def hpipm_case(mpc, closed, qp, nominal, repeats=3):
    """HPIPM on the LTV MPC's windows of the steps ``qp`` (at most 5): median wall and processor time [us], the
    largest difference of the first move to the MPC's torque [N m], and its statuses."""
    H = mpc.horizon
    times, cpu, worst, statuses = [], [], 0.0, set()
    solver = None
    for t in qp[:5]:
        Hm, Aeq, lbx, ubx = window_qp_data(mpc, t)
        if solver is None:
            solver = ca.conic("hpipm_window", "hpipm", {"h": Hm.sparsity(), "a": Aeq.sparsity()},
                              {"N": H, "nx": [4] * (H + 1), "nu": [1] * H + [0], "ng": [0] * (H + 1),
                               "hpipm": HPIPM, "error_on_fail": False})
        dx = closed.x[t] - nominal.x[t]
        lbx[:4] = ubx[:4] = dx
        b = np.zeros(4 * H)
        args = dict(h=Hm, a=Aeq, g=np.zeros(5 * H + 4), lba=b, uba=b, lbx=lbx, ubx=ubx)
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.thread_time()
            sol = solver(**args)
            times.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
        statuses.add(solver.stats()["return_status"])
        u = min(max(nominal.u[t] + float(sol["x"][4]), mpc.u_min), mpc.u_max)
        worst = max(worst, abs(u - closed.u[t]))
    return 1e6 * np.median(times), 1e6 * np.median(cpu), worst, statuses


def build(cfg, nominal, lin):
    t0 = time.perf_counter()
    mpc, _ = runs.build_mpc(cfg, nominal, lin)
    return mpc, time.perf_counter() - t0


def horizon_case(base, nominal, lin, H, args):
    """Every MPC and path at horizon ``H``: one line each; returns ``{(kind, path): median}``."""
    medians = {}
    for kind in args.kinds.split(","):
        loops = {}
        for path in PATHS:
            if path == BASELINE and H > args.baseline_max:
                print(f"  H = {H:5d} {kind:9s} {path:8s} skipped (--baseline-max {args.baseline_max})")
                continue
            cfg = config.build([("mpc.horizon", H, "bench"), ("mpc.kind", kind, "bench"),
                                ("mpc.solver", path, "bench")], base=base)
            mpc, setup = build(cfg, nominal, lin)
            steps = args.steps if path != BASELINE or H <= 400 else min(args.steps, args.baseline_steps)
            closed, qp, us, cpu = bound_active_steps(nominal, mpc, steps)
            loops[path] = (closed, steps)
            medians[kind, path] = np.median(cpu) if len(cpu) else math.nan
            ref = loops.get(BASELINE)
            line = (f"  H = {H:5d} {kind:9s} {path:8s} {len(qp):3d} QP steps of {steps}: median {np.median(us):9.1f} "
                    f"us (processor {np.median(cpu):9.1f} us), p90 {np.percentile(us, 90):9.1f} us; set-up "
                    f"{setup:5.2f} s")
            if ref is not None and path != BASELINE:
                n = min(steps, ref[1])
                diff = np.abs(closed.u[:n] - ref[0].u[:n]).max()
                line += f"; {medians[kind, BASELINE] / medians[kind, path]:6.1f}x the baseline, |du| {diff:.1e} N m"
            print(line, flush=True)
            if kind == "ltv" and path == PATHS[-1] and not args.no_hpipm:
                hp_us, hp_cpu, worst, statuses = hpipm_case(mpc, closed, qp, nominal)
                medians[kind, "hpipm"] = hp_cpu
                print(f"  H = {H:5d} {'':9s} {'hpipm':8s} the same windows' QP: median {hp_us:9.1f} us (processor "
                      f"{hp_cpu:9.1f} us), first move "
                      f"within {worst:.1e} N m of the LTV MPC's, statuses {sorted(statuses)}", flush=True)
    return medians


COMPILE = """
import sys, time
import dynamics
from flexlink.base.fastcall import Sweep
from flexlink.solvers import nmpc, nmpc_kernels
from ltv_solver_LQR import BoxPass
H, model = int(sys.argv[1]), dynamics.model(dynamics.PARAMETER_SETS[1], dynamics.DT, "euler")
t0 = time.perf_counter()
nmpc_kernels.compiled_kernels(model, H)
BoxPass(dynamics.NX, H)
for chunk in nmpc.BATCH_CHUNKS:
    Sweep(nmpc_kernels.kernels(model, H).prepare, constant=(1, 2), chunks=(chunk,)).prepare(chunk)
print(time.perf_counter() - t0)
"""


def first_compile(H):
    """The first compile of the NMPC's kernels at ``H`` (what ``NonlinearMPC`` builds: the single-loop kernels,
    the Riccati pass and the batch kernels) from an empty cache, in a fresh process: building the CasADi
    functions, generating their C code and compiling it [s]."""
    with tempfile.TemporaryDirectory() as folder:
        env = dict(os.environ, FLEXLINK_CACHE=os.path.join(folder, "cache"))
        done = subprocess.run([sys.executable, "-c", COMPILE, str(H)], cwd=ROOT, env=env, capture_output=True,
                              text=True, check=True)
        return float(done.stdout.split()[-1])


def growth(table, horizons, key):
    """The exponent of H from 400 (or the smallest horizon above it) to the largest horizon measured."""
    hs = [h for h in horizons if h >= 400 and not math.isnan(table.get((h,) + key, math.nan))]
    if len(hs) < 2:
        return math.nan
    return math.log(table[(hs[-1],) + key] / table[(hs[0],) + key]) / math.log(hs[-1] / hs[0])


def main():
    parser = argparse.ArgumentParser(description="One bound-active MPC step against the horizon")
    parser.add_argument("--horizons", default="25,100,400,1600,4000")
    parser.add_argument("--steps", type=int, default=60, help="closed-loop steps per case (the transient)")
    parser.add_argument("--baseline-max", type=int, default=400, help="the largest H of the baseline")
    parser.add_argument("--baseline-steps", type=int, default=4, help="steps of the baseline above H = 400")
    parser.add_argument("--kinds", default=",".join(KINDS), help="ltv, nonlinear or both")
    parser.add_argument("--no-hpipm", action="store_true")
    parser.add_argument("--compile", default="25,4000", help="horizons of the first-compile measurement ('' for none)")
    args = parser.parse_args()
    horizons = [int(h) for h in args.horizons.split(",")]
    base = config.build([("task2.T", 5.0, "bench")])
    with tempfile.TemporaryDirectory() as folder:
        nominal = pipeline.ensure_nominal(base, folder, log=lambda line: None)
    lin = linearize(nominal)
    print(f"one bound-active step (Set 1, T = 5 s, {nominal.steps} steps, from the report's delta); paths "
          f"{', '.join(PATHS)}, baseline {BASELINE}")
    table = {}
    for H in horizons:
        for key, value in horizon_case(base, nominal, lin, H, args).items():
            table[(H,) + key] = value
    if args.compile:
        hs = [int(h) for h in args.compile.split(",")]
        seconds = {H: first_compile(H) for H in hs}
        print("\nthe NMPC's first compile (its kernels from an empty cache, fresh process): "
              + ", ".join(f"H = {H}: {seconds[H]:.1f} s" for H in hs)
              + f"; ratio {seconds[hs[-1]] / seconds[hs[0]]:.2f} (target <= 2)")
    print("\ngrowth of the median bound-active step (processor time) from H = 400 to the largest H (as H^k):")
    for kind in KINDS:
        for path in PATHS + (("hpipm",) if kind == "ltv" else ()):
            k = growth(table, horizons, (kind, path))
            if not math.isnan(k):
                print(f"  {kind:9s} {path:8s} H^{k:.2f}")


if __name__ == "__main__":
    main()
