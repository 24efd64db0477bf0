"""Benchmark of the model: build time and trajectory-wide evaluation.

Run: python -m benchmarks.bench_dynamics

Prints the time to import and build the model (in a fresh interpreter), and
the time of ``step`` and ``jacobians`` on a (6100, 4) batch, against the
baseline of a per-sample Python loop over SymPy-lambdified numpy functions
(how the report's own code evaluates the model), measured in the same run.
"""

import pathlib
import subprocess
import sys
import time

import numpy as np
import sympy as sp

import dynamics

ROOT = pathlib.Path(__file__).resolve().parents[1]

N = 6100


def best_of(fn, repeat=7):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    code = (
        "import time; t0 = time.perf_counter(); import dynamics; t1 = time.perf_counter(); "
        "dynamics.model(); t2 = time.perf_counter(); print(t1 - t0, t2 - t1)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    t_import, t_build = map(float, out.stdout.split())
    print(f"import dynamics (numpy, sympy, casadi):           {t_import:.3f} s")
    print(f"SymPy derivation + CasADi model (Set 1, Euler):   {t_build:.3f} s")

    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (N, 4))
    u = rng.uniform(-10, 10, N)
    dynamics.step(x, u)
    dynamics.jacobians(x, u)
    t_step = best_of(lambda: dynamics.step(x, u))
    t_jac = best_of(lambda: dynamics.jacobians(x, u))

    sym = dynamics.symbolic_model()
    values = dict(zip(sym.p, dynamics.PARAMETER_SETS[1].as_array()))
    values[sym.dt] = dynamics.DT
    args = [list(sym.x), sym.u]
    f_np = sp.lambdify(args, sym.f_euler.subs(values), "numpy")
    A_np = sp.lambdify(args, sym.A_euler.subs(values), "numpy")
    B_np = sp.lambdify(args, sym.B_euler.subs(values), "numpy")
    t_step_loop = best_of(lambda: [f_np(list(x[i]), u[i]) for i in range(N)], repeat=3)
    t_jac_loop = best_of(lambda: [(A_np(list(x[i]), u[i]), B_np(list(x[i]), u[i])) for i in range(N)], repeat=3)
    print(f"step on ({N}, 4):      {t_step * 1e3:7.2f} ms   per-sample loop {t_step_loop * 1e3:8.1f} ms"
          f"   speed-up {t_step_loop / t_step:6.0f}x")
    print(f"jacobians on ({N}, 4): {t_jac * 1e3:7.2f} ms   per-sample loop {t_jac_loop * 1e3:8.1f} ms"
          f"   speed-up {t_jac_loop / t_jac:6.0f}x")


if __name__ == "__main__":
    main()
