"""Benchmark: what each hand-written layer buys against CasADi's own mechanisms, measured in one run.

Run: python -m benchmarks.bench_layers [--repeat 15] [--baseline c9c6272]

The layers and what each is measured against, on a target of the project:

- ``newton_kernels.Fused`` (C loops around CasADi's generated stages) against ``Chunked`` (CasADi's
  ``mapaccum`` in chunks of 1024 stages, compiled), against one ``mapaccum`` over the whole horizon
  (a kernel per horizon), and against ``Chunked`` in CasADi's virtual machine: Newton's Task 2 solve,
  Gauss-Newton and exact Hessian (target: Gauss-Newton at most 15 ms). Each variant's optimum is checked
  against the fused one's (largest relative difference of ``x`` and ``J``).
- the C summation driver (removed): the fused loops of ``--baseline``, which summed the costs and the
  slope in C in numpy's pairwise order, against this tree's, which sum the same per-stage arrays with
  numpy; the Gauss-Newton solve in a fresh process of each tree, alternately.
- ``fastcall.compiled`` (C code compiled once into the compile cache, loaded as a CasADi ``external``)
  against CasADi's virtual machine (``FLEXLINK_JIT=0``): the NMPC (RTI, H = 25) on Task 4's closed loop,
  median step; and, for persisting a compiled kernel across processes, against CasADi's ``jit`` with
  ``Function.save(jit_serialize="embed")`` / ``Function.load`` and against ``jit`` compiling in every
  process: the time to get Newton's backward kernel (``mapaccum`` of 1024 stages) ready in a process, and
  one call of it.
- ``generated`` (the Python source of SymPy's ``lambdify`` cached, so that no start imports SymPy)
  against SymPy at every start: ``python main_task2.py --no-plots``, the whole process (target at most
  0.5 s); and against CasADi's serialization of the model's functions (``Function.save``/``load``): the
  time to build the model in a fresh process.

Every time is the best of ``--repeat`` (the NMPC's is the median step of a loop); the ratio is the
alternative's time over the layer's. The load average is printed before and after. The main output is
the table at the end, ready for ``docs/performance.md``.
"""

import argparse
import contextlib
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import casadi as ca
import numpy as np

import dynamics
from flexlink.app import config, optimal_trajectory
from flexlink.base import fastcall
from flexlink.solvers import newton
from flexlink.solvers import newton_kernels as nk

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASELINE = "c9c6272"  # the last commit with the C summation driver
MIN_GAIN = 1.5  # what a layer must buy on a target to stay (issue 23)


def load():
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


@contextlib.contextmanager
def virtual_machine():
    """Kernels built and run inside the block run in CasADi's virtual machine."""
    old = os.environ.get(fastcall.JIT_ENV)
    os.environ[fastcall.JIT_ENV] = "0"
    try:
        yield
    finally:
        if old is None:
            del os.environ[fastcall.JIT_ENV]
        else:
            os.environ[fastcall.JIT_ENV] = old


def whole_horizon(model, N, hessian):
    """``Chunked`` with one ``mapaccum`` kernel over all ``N - 1`` stages (compiled for this horizon)."""
    runner = nk.Chunked(model, N, hessian)
    for sweep in (runner.backward_sweep, runner.update, runner.first):
        sweep.chunks, sweep._lengths = (N - 1,), {}
        sweep.prepare(N - 1)
    return runner


def newton_rows(repeat):
    """Task 2's solve with each runner: ``{hessian: {variant: (best s, max relative difference)}}``."""
    cost, x0, u_init = optimal_trajectory.build_problem(config.DEFAULT, "task2")
    model = dynamics.model()
    out = {}
    for hessian in newton.HESSIANS:
        variants = {"fused": (nk.Fused, False), "chunked": (nk.Chunked, False), "whole": (whole_horizon, False),
                    "vm": (nk.Chunked, True)}
        spaces = {}
        for name, (make, vm) in variants.items():
            ws = newton.Workspace(model, cost.N, hessian)
            with virtual_machine() if vm else contextlib.nullcontext():
                ws.sweeps = make(model, cost.N, hessian)
            spaces[name] = ws
        best, results = {name: np.inf for name in spaces}, {}
        for i in range(repeat):
            for name, ws in spaces.items():
                if name == "vm" and i >= 3:  # ten times slower: three are enough
                    continue
                with virtual_machine() if variants[name][1] else contextlib.nullcontext():
                    r = newton.solve(model, cost, x0, u_init, hessian=hessian, workspace=ws)
                best[name] = min(best[name], r.solve_time_s)
                results[name] = r
        ref = results["fused"]
        out[hessian] = {name: (best[name], max(relative(r.x, ref.x), relative(r.cost, ref.cost)))
                        for name, r in results.items()}
    return out


def relative(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


SOLVE = r"""
import sys, time
import dynamics
from flexlink.app import config, optimal_trajectory
from flexlink.solvers import newton
cost, x0, u_init = optimal_trajectory.build_problem(config.DEFAULT, "task2")
model = dynamics.model()
ws = newton.Workspace(model, cost.N)
best = min(newton.solve(model, cost, x0, u_init, workspace=ws).solve_time_s for _ in range(int(sys.argv[1])))
r = newton.solve(model, cost, x0, u_init, workspace=ws)
print(best, repr(r.cost))
"""


def summation_rows(baseline, repeat):
    """The Gauss-Newton solve with the baseline's C sums and with this tree's numpy sums, in fresh processes:
    ``(baseline s, this tree s, relative difference of J)``."""
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-layers-"))
    tree = tmp / "baseline"
    subprocess.run(["git", "worktree", "add", "--detach", str(tree), baseline], cwd=ROOT, check=True,
                   capture_output=True)
    try:
        times, costs = {"baseline": np.inf, "here": np.inf}, {}
        for _ in range(2):
            for name, cwd in (("baseline", tree), ("here", ROOT)):
                done = subprocess.run([sys.executable, "-c", SOLVE, str(repeat)], cwd=cwd, check=True,
                                      capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(cwd)})
                t, J = done.stdout.split()
                times[name], costs[name] = min(times[name], float(t)), float(J)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    return times["baseline"], times["here"], relative(costs["here"], costs["baseline"])


NMPC = r"""
import sys
import numpy as np
from flexlink.app import config, pipeline, runs
from flexlink.loop.nominal import linearize
from flexlink.loop.simulate import simulate
nominal = pipeline.ensure_nominal(config.DEFAULT, sys.argv[1], log=lambda line: None)
cfg = config.build([("mpc.horizon", 25, "bench"), ("mpc.kind", "nonlinear", "bench")])
mpc, _ = runs.build_mpc(cfg, nominal, linearize(nominal))
x0 = nominal.x[0] + np.array(config.REPORT_PERTURBATIONS["task4"])
simulate(nominal, mpc, x0)  # the first loop loads (or compiles) and warms
mpc.reset()
closed = simulate(nominal, mpc, x0)
np.save(sys.argv[2], closed.u)
print(np.median(closed.step_time_s))
"""


def nmpc_rows(results):
    """The NMPC's median step (RTI, H = 25, Task 4's closed loop), compiled and in the virtual machine, each in
    a process of its own (a process keeps the kernels it built): ``(compiled s, vm s, largest difference of
    the torques)``."""
    steps, torques = {}, {}
    for name, jit in (("compiled", "1"), ("vm", "0")):
        file = pathlib.Path(results) / f"u-{name}.npy"
        done = subprocess.run([sys.executable, "-c", NMPC, results, str(file)], cwd=ROOT, check=True,
                              capture_output=True, text=True, env={**os.environ, fastcall.JIT_ENV: jit})
        steps[name], torques[name] = float(done.stdout), np.load(file)
    return steps["compiled"], steps["vm"], float(np.max(np.abs(torques["compiled"] - torques["vm"])))


def _best(job, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        job()
        best = min(best, time.perf_counter() - t0)
    return best


def persistence_rows(repeat):
    """Newton's backward kernel (``mapaccum`` of 1024 stages) made ready in a process, and one call of it:
    from the compile cache, from ``Function.load`` of a jit with the binary embedded, by ``jit`` compiling
    anew. ``{variant: (ready s, call s)}``."""
    stage = nk.kernels(dynamics.model(), "gauss-newton")["backward"]
    swept = stage.mapaccum(1024)
    fastcall.compiled(swept)  # in the cache from now on
    opts = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O3"]}, "jit_serialize": "embed"}
    args = [ca.MX.sym(swept.name_in(i), swept.sparsity_in(i)) for i in range(swept.n_in())]

    def jitted():
        return ca.Function("backward_jit", args, swept(*args), opts)

    folder = pathlib.Path(tempfile.mkdtemp(prefix="bench-layers-jit-"))
    here = os.getcwd()
    os.chdir(folder)  # CasADi's jit and load write their libraries into the current folder
    try:
        compile_s = _best(jitted, 1)
        jitted().save(str(folder / "backward.casadi"))
        ready = {"cache": _best(lambda: fastcall.compiled(swept), repeat),
                 "load": _best(lambda: ca.Function.load(str(folder / "backward.casadi")), repeat),
                 "jit": compile_s}
        kernels = {"cache": fastcall.compiled(swept), "load": ca.Function.load(str(folder / "backward.casadi"))}
        calls = {}
        for name, fn in kernels.items():
            buf = fastcall.Buffered(fn)
            calls[name] = _best(buf.evaluate, 10 * repeat)
        del kernels, buf
    finally:
        os.chdir(here)
        shutil.rmtree(folder, ignore_errors=True)
    calls["jit"] = calls["load"]  # the same binary
    return {name: (ready[name], calls[name]) for name in ready}


NO_GENERATED = ("from flexlink.base import generated\n"
                "generated.cached = lambda key, make, namespace: make()  # SymPy at every start\n")
TASK2 = ("import runpy, sys\nsys.argv = ['main_task2.py', '--no-plots', '--out', sys.argv[1], '--results', "
         "sys.argv[2]]\ntry:\n    runpy.run_path('main_task2.py', run_name='__main__')\nexcept SystemExit:\n    pass\n")


def process_time(code, args, repeat):
    """The best wall time of a fresh ``python -c code args`` (after one run that warms the caches)."""
    cmd = [sys.executable, "-c", code, *args]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    return _best(lambda: subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True), repeat)


MODEL = ("import time, sys, numpy, casadi as ca, dynamics\nt0 = time.perf_counter()\n{body}\n"
         "print(time.perf_counter() - t0)\n")
FROM_SOURCE = "m = dynamics.Model(dynamics.PARAMETER_SETS[1], dynamics.DT, 'euler')"
FROM_FILES = "fns = [ca.Function.load(p) for p in sys.argv[1:]]"
MODEL_FUNCTIONS = ("f_ct", "step", "jac", "hess", "closed_loop_step")


def generated_rows(repeat):
    """``(main_task2 with generated, without, model from generated source, model by Function.load)``."""
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-layers-gen-"))
    try:
        out = [str(tmp / "img"), str(tmp / "res")]
        with_source = process_time(TASK2, out, repeat)
        without = process_time(NO_GENERATED + TASK2, out, repeat)
        model = dynamics.Model(dynamics.PARAMETER_SETS[1], dynamics.DT, "euler")
        files = []
        for name in MODEL_FUNCTIONS:
            files.append(str(tmp / f"{name}.casadi"))
            getattr(model, name).save(files[-1])
        runs_ = {}
        for label, body, args in (("source", FROM_SOURCE, []), ("files", FROM_FILES, files)):
            code = MODEL.format(body=body)
            times = [float(subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, check=True,
                                          capture_output=True, text=True).stdout) for _ in range(repeat + 1)]
            runs_[label] = min(times[1:])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return with_source, without, runs_["source"], runs_["files"]


def ms(s):
    return f"{1e3 * s:.1f} ms" if s >= 1e-3 else f"{1e6 * s:.1f} us"


def table(newton_, sums, nmpc, persist, gen):
    """The rows ``(layer, target, with the layer, the alternative, alternative / layer, decision)``."""
    rows = []
    for hessian, label in (("gauss-newton", "Gauss-Newton"), ("exact", "exact Hessian")):
        r = newton_[hessian]
        fused = r["fused"][0]
        for name, text in (("chunked", "`mapaccum`, chunks of 1024"), ("whole", "one `mapaccum` of N-1 stages"),
                           ("vm", "`mapaccum`, virtual machine")):
            rows.append((f"`Fused` C loops vs {text}", f"Task 2 solve, {label}", ms(fused),
                         f"{ms(r[name][0])} (x, J to {r[name][1]:.0e})", r[name][0] / fused))
    rows.append(("C pairwise sums vs numpy's sums", "Task 2 solve, Gauss-Newton", ms(sums[0]),
                 f"{ms(sums[1])} (J to {sums[2]:.0e})", sums[1] / sums[0]))
    rows.append(("`fastcall.compiled` vs the virtual machine", "NMPC (RTI, H = 25), median step", ms(nmpc[0]),
                 f"{ms(nmpc[1])} (u to {nmpc[2]:.0e} N m)", nmpc[1] / nmpc[0]))
    for name, text in (("load", "`jit` + `Function.save(embed)`/`load`"), ("jit", "`jit` compiling in each process")):
        rows.append((f"compile cache vs {text}", "a kernel ready (one call)",
                     f"{ms(persist['cache'][0])} ({ms(persist['cache'][1])})",
                     f"{ms(persist[name][0])} ({ms(persist[name][1])})", persist[name][0] / persist["cache"][0]))
    rows.append(("`generated` vs SymPy at each start", "`main_task2.py --no-plots`, whole", ms(gen[0]), ms(gen[1]),
                 gen[1] / gen[0]))
    rows.append(("`generated` vs `Function.load` of the model", "the model built in a process", ms(gen[2]),
                 ms(gen[3]), gen[3] / gen[2]))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--baseline", default=BASELINE)
    args = parser.parse_args()
    before = load()
    with tempfile.TemporaryDirectory(prefix="bench-layers-res-") as results:
        parts = (newton_rows(args.repeat), summation_rows(args.baseline, args.repeat), nmpc_rows(results),
                 persistence_rows(args.repeat), generated_rows(max(3, args.repeat // 3)))
    print(f"What each layer buys (best of {args.repeat}; load average before {before}, after {load()}; "
          f"the ratio is the alternative's time over the layer's)\n")
    print("| layer vs alternative | target | with the layer | alternative | ratio |")
    print("|---|---|---|---|---|")
    for layer, target, mine, other, ratio in table(*parts):
        print(f"| {layer} | {target} | {mine} | {other} | {ratio:.2f}x |")


if __name__ == "__main__":
    main()
