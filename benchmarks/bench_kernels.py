"""Benchmark: what CasADi's code generation options change in Newton's sweeps, against the fused C loops.

Run: python -m benchmarks.bench_kernels [--repeat 40]

On an iterate of the default Task 2 problem (6099 stages), the backward sweep
of Gauss-Newton and of the exact Hessian (the costliest sweep of an
iteration), each run as:

- ``fused``: the project's C loops around CasADi's generated stages
  (``newton_kernels.Fused``), one call per sweep;
- ``mapaccum L``: the stage's ``mapaccum`` over ``L`` stages, compiled and
  called as often as needed (``fastcall.Sweep``; the project's fallback uses
  ``L`` up to 1024), for ``L`` = 64, 256, 1024 and 4096 (the inputs copied into
  the kernel's buffers, reversed; the fallback binds whole chunks in place);
- ``mapaccum 1024, base B``: CasADi's ``base`` option of ``mapaccum`` (how
  deep it nests the calls of the stage, default 10);
- ``unrolled 16``: 16 stages inlined into one SX function (straight-line
  code, no calls and no copies), ``mapaccum``-ed over 64 of them;
- ``fused -march=native``: the fused loops compiled for this processor (FMA
  contractions: the numbers change in the last bits; the difference is printed).

Times are the best of ``--repeat`` runs of each, interleaved, per stage; every
variant is checked against the default chunked kernels (bit for bit, or the
largest difference). The load average is printed before and after.
"""

import argparse
import ctypes
import os
import subprocess
import tempfile
import time

import casadi as ca
import numpy as np

import dynamics
from flexlink.app import config, optimal_trajectory
from flexlink.base import fastcall
from flexlink.solvers import newton
from flexlink.solvers import newton_kernels as nk


def _iterate(hessian):
    cost, x0, u_init = optimal_trajectory.build_problem(config.DEFAULT, "task2")
    model = dynamics.model()
    r = newton.solve(model, cost, x0, u_init, hessian=hessian, max_iter=2)
    return model, cost, r.x_history[1], r.u_history[1]


def _carry(cost, x, exact):
    return nk.end_carry(cost.QT, cost.QT @ (x[-1] - cost.x_ref[-1]), exact)


def _unrolled(fn, k):
    """``k`` stages of the accumulating stage function ``fn`` inlined into one SX function (its outputs stacked)."""
    carry = ca.SX.sym("c", fn.sparsity_in(0))
    stage_in = [[ca.SX.sym(f"i{i}_{j}", fn.sparsity_in(i)) for i in range(1, fn.n_in())] for j in range(k)]
    outs, c = [], carry
    for j in range(k):
        c, *ys = fn(c, *stage_in[j])
        outs.append(ys)
    ins = [carry] + [ca.vertcat(*[stage_in[j][i] for j in range(k)]) for i in range(fn.n_in() - 1)]
    stacked = [ca.vertcat(*[ys[i] for ys in outs]) for i in range(fn.n_out() - 1)]
    return ca.Function(f"{fn.name()}_x{k}", ins, [c, *stacked], fn.name_in(), fn.name_out())


def _chunked(fn, length, opts=None, unroll=None):
    """``fn`` over ``length`` stages in one compiled kernel, built with the given options."""
    if unroll:
        base = _unrolled(fn, unroll)
        return fastcall.compiled(base.mapaccum(f"{base.name()}_acc{length // unroll}", length // unroll, 1, {}))
    name = f"{fn.name()}_acc{length}" + ("_" + "_".join(f"{k}{v}" for k, v in opts.items()) if opts else "")
    return fastcall.compiled(fn.mapaccum(name, length, 1, opts or {}))


def _time(jobs, repeat):
    best = {name: float("inf") for name in jobs}
    for _ in range(repeat):
        for name, job in jobs.items():
            t0 = time.perf_counter()
            job()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def _native_library(model, exact):
    """The fused library compiled with ``-march=native`` (outside the cache: its numbers differ)."""
    functions = nk._fused_functions(model, exact)
    sizes = (64, 64, 64, 1024)
    carry = (nk.EXACT if exact else nk.RECURSION).size
    defines = dict(NK_ARG=64, NK_RES=64, NK_IW=64, NK_W=1024, NK_CARRY=carry)
    code = "\n".join([fastcall.c_code("newton_fused", functions)]
                     + [f"#define {k} {v}" for k, v in defines.items()]
                     + [nk._DRIVER.replace("NK_BACKWARD", functions[0].name())])
    folder = tempfile.mkdtemp(prefix="bench-kernels-")
    source, library = os.path.join(folder, "native.c"), os.path.join(folder, "native.so")
    with open(source, "w") as f:
        f.write(code)
    subprocess.run(["cc", "-O3", "-march=native", "-shared", "-fPIC", "-o", library, source], check=True)
    lib = ctypes.CDLL(library)
    P, N, D = ctypes.c_void_p, ctypes.c_longlong, ctypes.c_double
    lib.nk_sweep_backward.argtypes = [N] + [P] * 14
    lib.nk_sweep_rollout.argtypes = [N] + [P] * 8 + [D] + [P] * 7
    assert nk._check(lib, functions, sizes)
    return lib


def _variants(model, cost, x, u, exact):
    """``{name: (run, (K, sigma))}``: each variant's backward sweep at ``(x, u)``."""
    hessian = "exact" if exact else "gauss-newton"
    n = cost.N - 1
    carry = _carry(cost, x, exact)
    out = {}
    for name, native in (("fused", False), ("fused -march=native", True)):
        runner = nk.Fused(model, cost.N, hessian)
        runner.bind(cost)
        if native:
            runner.lib = _native_library(model, exact)
        K, sigma = np.empty((n, 4)), np.empty(n)
        out[name] = (lambda runner=runner, K=K, sigma=sigma: runner.backward(carry, x, u, 1.0, K, sigma), (K, sigma))
    stage = nk.kernels(model, hessian)["backward"]
    rows = [np.ascontiguousarray(a[n - 1 :: -1]) for a in (x[:-1], u, cost.x_ref[:-1], cost.u_ref[:-1])]
    specs = [(f"mapaccum {L}", L, None, None) for L in (64, 256, 1024, 4096)]
    specs += [(f"mapaccum 1024, base {b}", 1024, {"base": b}, None) for b in (2, 100)]
    specs += [("unrolled 16", 1024, None, 16)]
    for name, L, opts, unroll in specs:
        out[name] = _chunked_run(_chunked(stage, L, opts, unroll), L, carry, rows, cost, exact, n)
    return out


def _chunked_run(kernel, L, carry, stage, cost, exact, n):
    """The backward sweep through ``kernel`` (``L`` stages a call; the stage inputs copied in, as a sweep of
    the fallback does for the rows it cannot bind in place)."""
    buf = fastcall.Buffered(kernel)
    widths = [4, 1, 4, 1]
    K_out, sigma_out = np.empty((-(-n // L) * L, 4)), np.empty(-(-n // L) * L)
    buf.inputs[5].reshape(L, -1)[:] = cost.Q.ravel()
    buf.inputs[6].reshape(L, -1)[:] = cost.R.ravel()
    if exact:
        buf.inputs[7][:] = 1.0
    out = (np.empty((n, 4)), np.empty(n))

    def run():
        buf.inputs[0][:] = carry
        for start in range(0, n, L):
            m = min(L, n - start)
            for i, (a, k) in enumerate(zip(stage, widths), start=1):
                view = buf.inputs[i].reshape(L, k)
                view[:m] = a[start : start + m].reshape(m, k)
                view[m:] = 0.0
            buf.evaluate()
            K_out[start : start + m] = buf.output("K").reshape(L, -1)[:m]
            sigma_out[start : start + m] = buf.output("sigma")[:m]
            buf.inputs[0][:] = buf.outputs[0].reshape(-1, len(carry))[-1]
        out[0][:], out[1][:] = K_out[:n][::-1], sigma_out[:n][::-1]
    return run, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=40)
    args = parser.parse_args()
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}; best of {args.repeat}")
    for exact in (False, True):
        model, cost, x, u = _iterate("exact" if exact else "gauss-newton")
        variants = _variants(model, cost, x, u, exact)
        for run, _ in variants.values():
            run()
        best = _time({name: run for name, (run, _) in variants.items()}, args.repeat)
        n = cost.N - 1
        ref = variants["mapaccum 1024"][1]
        print(f"\n{'exact' if exact else 'Gauss-Newton'} backward sweep, {n} stages: per stage, against fused")
        for name, (_, outputs) in variants.items():
            diff = max(float(np.max(np.abs(a - b))) for a, b in zip(outputs, ref))
            same = "bit for bit" if diff == 0 else f"differs by {diff:.1e}"
            print(f"  {name:26s} {1e9 * best[name] / n:7.1f} ns  {best[name] / best['fused']:5.2f}x  K, sigma {same}")
    print(f"\nload average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
