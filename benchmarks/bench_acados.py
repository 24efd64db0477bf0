"""Benchmark: the NMPC by real-time iteration against acados SQP_RTI on the same window problem, in one run.

Run, in a virtual environment with the benchmarks' extra (never the runtime's: ``requirements-bench.txt``)::

    python -m venv .venv-bench && .venv-bench/bin/pip install -r requirements.txt -r requirements-bench.txt
    .venv-bench/bin/python -m benchmarks.bench_acados [--horizons 25,100,400] [--steps 6099]

Without acados it says so and exits 0. The same window problem on both sides: Task 4's nominal (Set 1, the
default configuration), the same Euler model (``dynamics.Model.step`` as acados' discrete dynamics), the
weights ``Q``, ``R``, the terminal weight ``P_t`` of each window (the cost-to-go, set per step), the reference
continued past the nominal's end, the torque bounds, one Gauss-Newton SQP iteration a step initialized by the
previous solution shifted exactly as ``nmpc`` shifts it (its last input the tail gain's move). acados runs
with HPIPM (its default, and partial condensing to N/5 blocks in mode SPEED_ABS) and with qpOASES (full
condensing, an exact active-set solver: the closed loops should then agree to rounding).

For each horizon and side, the closed loop from the report's perturbation: the median and p90 of the step
time (ours: the whole controller call, preparation and feedback; acados: its own ``time_tot`` of the solve,
without the Python that sets its references), the ratio acados / ours of the medians, and the largest
torque difference of the loops [N m]. The generated code goes to a temporary folder.

acados' Python interface needs ``TERA_PATH`` (its template renderer), ``ACADOS_SOURCE_DIR`` (a tree with
``include``, ``lib``, ``bin``, ``interfaces/acados_template``) and ``LD_LIBRARY_PATH``; the wheel ships them
under ``site-packages/acados/install``: this script lays out the tree in its temporary folder and restarts
itself once with the environment set. With a discrete model ``tf = N``: acados multiplies every stage cost,
not the terminal one, by ``tf / N``.
"""

import argparse
import contextlib
import os
import pathlib
import sys
import tempfile
import time

import casadi as ca
import numpy as np

from dynamics import NX
from flexlink.app import config, pipeline, runs
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import simulate

ROOT = pathlib.Path(__file__).resolve().parents[1]
DELTA = np.array(config.REPORT_PERTURBATIONS["task4"])
SIDES = {  # acados' QP solver options
    "acados HPIPM": {"qp_solver": "PARTIAL_CONDENSING_HPIPM"},
    "acados HPIPM N/5": {"qp_solver": "PARTIAL_CONDENSING_HPIPM", "cond": 5, "hpipm_mode": "SPEED_ABS"},
    "acados qpOASES": {"qp_solver": "FULL_CONDENSING_QPOASES"},
}
TARGET = 3.0  # issue 24: the NMPC's median step at least 3x faster than acados with HPIPM


def acados_environment(folder):
    """Lay out ``ACADOS_SOURCE_DIR`` in ``folder`` and set the environment; ``False`` when acados is absent."""
    try:
        import acados
    except ImportError:
        return False
    tree = pathlib.Path(folder) / "acados"
    (tree / "interfaces" / "acados_template").mkdir(parents=True, exist_ok=True)
    for name, target in (("include", acados.INCLUDE_DIR), ("lib", acados.LIB_DIR), ("bin", acados.BIN_DIR),
                         ("interfaces/acados_template/acados_template", acados.TEMPLATE_DIR)):
        if not (tree / name).exists():
            (tree / name).symlink_to(target)
    os.environ.update(ACADOS_SOURCE_DIR=str(tree), TERA_PATH=acados.TERA_PATH)
    return acados.LIB_DIR


def restart_with_libraries(lib):
    """The dynamic loader reads ``LD_LIBRARY_PATH`` at start: restart this script once with it set."""
    paths = os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep)
    if lib not in paths:
        os.environ["LD_LIBRARY_PATH"] = os.pathsep.join([lib] + [p for p in paths if p])
        os.execv(sys.executable, [sys.executable, "-m", "benchmarks.bench_acados"] + sys.argv[1:])


@contextlib.contextmanager
def quiet():
    """Standard output off (file descriptor 1: acados' generator prints a note about CasADi's version and its
    library one about OpenMP at each build)."""
    sys.stdout.flush()
    saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def ocp_solver(nmpc, Q, R, bounds, side, folder):
    """acados' SQP_RTI solver of ``nmpc``'s window problem (horizon ``H``), generated and built in ``folder``."""
    from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver

    H, model = nmpc.horizon, AcadosModel()
    model.name = f"flexlink_{H}_{abs(hash(side)) % 1000}"
    model.x, model.u = ca.SX.sym("x", NX), ca.SX.sym("u")
    model.disc_dyn_expr = nmpc.model.step(model.x, model.u)
    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = H
    ocp.solver_options.tf = float(H)  # stage costs are multiplied by tf / N
    ocp.cost.cost_type, ocp.cost.cost_type_e = "LINEAR_LS", "LINEAR_LS"
    ocp.cost.W = np.diag(np.r_[np.diag(Q), R]) if np.allclose(Q, np.diag(np.diag(Q))) else np.block(
        [[Q, np.zeros((NX, 1))], [np.zeros((1, NX)), [[R]]]])
    ocp.cost.W_e = np.asarray(nmpc.reference(0)[2])
    ocp.cost.Vx, ocp.cost.Vu = np.vstack([np.eye(NX), np.zeros((1, NX))]), np.r_[np.zeros((NX, 1)), [[1.0]]]
    ocp.cost.Vx_e, ocp.cost.yref, ocp.cost.yref_e = np.eye(NX), np.zeros(NX + 1), np.zeros(NX)
    ocp.constraints.lbu, ocp.constraints.ubu, ocp.constraints.idxbu = np.array([bounds[0]]), np.array(
        [bounds[1]]), np.array([0])
    ocp.constraints.x0 = np.zeros(NX)
    opts = SIDES[side]
    ocp.solver_options.integrator_type, ocp.solver_options.nlp_solver_type = "DISCRETE", "SQP_RTI"
    ocp.solver_options.hessian_approx, ocp.solver_options.qp_solver = "GAUSS_NEWTON", opts["qp_solver"]
    if "cond" in opts:
        ocp.solver_options.qp_solver_cond_N = max(1, H // opts["cond"])
    if "hpipm_mode" in opts:
        ocp.solver_options.hpipm_mode = opts["hpipm_mode"]
    ocp.code_export_directory = str(pathlib.Path(folder) / f"code_{model.name}")
    with quiet():
        return AcadosOcpSolver(ocp, json_file=str(pathlib.Path(folder) / f"{model.name}.json"), verbose=False)


class AcadosController:
    """``controller(t, dx) -> (u, status)`` by one acados SQP_RTI step, warm-started as ``nmpc`` is: the previous
    solution shifted, its last input the tail gain's move ``ur + K (x_H - xr)`` (the nominal's window at a
    loop's first step). ``solve_s`` holds acados' own time of each solve."""

    def __init__(self, solver, nmpc, nominal):
        self.solver, self.nmpc, self.nominal = solver, nmpc, nominal
        self.solve_s, self.last = np.zeros(nominal.steps), None

    def __call__(self, t, dx, shift=None):
        s, nmpc, H = self.solver, self.nmpc, self.nmpc.horizon
        x_ref, u_ref, P = nmpc.reference(t)
        guess_x, guess_u = (x_ref, u_ref) if self.last is None else self.shifted(t, *self.last)
        for i in range(H):
            s.cost_set(i, "yref", np.r_[x_ref[i], u_ref[i]])
            s.set(i, "x", guess_x[i])
            s.set(i, "u", guess_u[i : i + 1])
        s.cost_set(H, "yref", x_ref[H])
        s.cost_set(H, "W", P)
        s.set(H, "x", guess_x[H])
        x0 = self.nominal.x[t] + dx
        s.set(0, "lbx", x0)
        s.set(0, "ubx", x0)
        status = s.solve()
        self.solve_s[t] = float(np.ravel(s.get_stats("time_tot"))[0])
        self.last = (np.array([s.get(i, "x") for i in range(H + 1)]), np.array([s.get(i, "u")[0] for i in range(H)]))
        return float(self.last[1][0]), int(status)

    def shifted(self, t, x, u):
        """``nmpc``'s shift of the window ``(x (H+1, 4), u (H,))`` into step ``t``'s."""
        x_ref, u_ref, _ = self.nmpc.reference(t)
        K = self.nmpc._ref.view(self.nmpc.refs[t])["K"]
        u_tail = u_ref[-1] + K @ (x[-1] - x_ref[-2])
        x_tail = np.asarray(self.nmpc.model.step(x[-1], u_tail)).ravel()
        return np.vstack([x[1:], x_tail]), np.r_[u[1:], u_tail]


def horizon_case(nominal, H, steps, folder):
    """Both sides at horizon ``H``: one line each; returns ``{side: (median ours, median acados)}``."""
    cfg = config.build([("mpc.horizon", H, "bench"), ("mpc.kind", "nonlinear", "bench")])
    lin, head = linearize(nominal), nominal.head(steps)
    Q, R, _ = cfg.mpc.matrices()
    nmpc, _ = runs.build_mpc(cfg, nominal, lin)
    x0 = nominal.x[0] + DELTA
    simulate(head, nmpc, x0)  # the kernels built and warm
    nmpc.reset()
    ours = simulate(head, nmpc, x0)
    us = 1e6 * ours.step_time_s
    print(f"\nH = {H}: NMPC RTI ({nmpc.solver_name}) median {np.median(us):8.1f} us, p90 {np.percentile(us, 90):8.1f} "
          f"us, {nmpc.steps_qp} QP steps of {steps}", flush=True)
    ratios = {}
    for side in SIDES:
        t0 = time.perf_counter()
        controller = AcadosController(ocp_solver(nmpc, Q, float(R[0, 0]), cfg.torque_bounds(), side, folder), nmpc,
                                      head)
        built = time.perf_counter() - t0
        theirs = simulate(head, controller, x0)
        acados_us = 1e6 * controller.solve_s[:steps]
        diff = np.nanmax(np.abs(theirs.u - ours.u))
        ratios[side] = np.median(acados_us) / np.median(us)
        print(f"  {side:17s} median {np.median(acados_us):8.1f} us, p90 {np.percentile(acados_us, 90):8.1f} us: "
              f"{ratios[side]:5.1f}x ours; loops within {diff:.1e} N m; built in {built:.0f} s", flush=True)
    return ratios


def main():
    parser = argparse.ArgumentParser(description="The NMPC against acados SQP_RTI, same window problem")
    parser.add_argument("--horizons", default="25,100,400")
    parser.add_argument("--steps", type=int, default=None, help="closed-loop steps (default: all)")
    args = parser.parse_args()
    folder = os.environ.get("FLEXLINK_ACADOS_TMP") or tempfile.mkdtemp(prefix="flexlink-acados-")
    os.environ["FLEXLINK_ACADOS_TMP"] = folder  # the restart keeps the folder
    lib = acados_environment(folder)
    if not lib:
        print("acados is not installed: pip install -r requirements-bench.txt (in a separate virtual environment)")
        return
    restart_with_libraries(lib)
    with tempfile.TemporaryDirectory() as results:
        nominal = pipeline.ensure_nominal(config.DEFAULT, results, log=lambda line: None)
    steps = nominal.steps if args.steps is None else min(args.steps, nominal.steps)
    print(f"the NMPC against acados SQP_RTI, Set 1, {steps} steps from the report's delta; load {os.getloadavg()}")
    checks = []
    for H in (int(h) for h in args.horizons.split(",")):
        ratios = horizon_case(nominal, H, steps, folder)
        for side in ("acados HPIPM", "acados HPIPM N/5"):
            checks.append((H, side, ratios[side]))
    print("\ntargets (the NMPC's median step at least 3x faster than acados with HPIPM):")
    for H, side, ratio in checks:
        print(f"  {'PASS' if ratio >= TARGET else 'MISS'}  H = {H}, {side}: {ratio:.1f}x")


if __name__ == "__main__":
    try:
        main()
    finally:
        tmp = os.environ.get("FLEXLINK_ACADOS_TMP", "")
        if tmp.startswith(tempfile.gettempdir()) and "flexlink-acados-" in tmp:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
