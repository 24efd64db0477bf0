"""The whole pipeline: Tasks 1 to 5 in order, then a summary table.

Each task runs through its own main script and reuses the results of the one
before (Task 3 and 4 track Task 2's results/task2.npz, Task 5 replays
results/task3.npz). The summary reads its numbers back from the result files.

    python run_all.py [--set 1] [--fast] [--out images] [--results results]

``--fast`` runs short horizons (for the tests): Task 1 on 6 s and 4 s, Tasks
2 to 5 on 10 s, and a small GIF.
"""

import pathlib
import sys
import time

import numpy as np

import cli
import main_task1
import main_task2
import main_task3
import main_task4
import main_task5
import results_io
from dynamics import PARAMETER_SETS
from equilibrium import equilibria


def parse(argv):
    parser = cli.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", dest="param_set", type=int, choices=sorted(PARAMETER_SETS), default=1,
                        help="parameter set of the SPEC (default 1)")
    parser.add_argument("--fast", action="store_true", help="short horizons and a small GIF (for the tests)")
    parser.add_argument("--out", default="images", help="folder of the figures (default images)")
    parser.add_argument("--results", default="results", help="folder of the result files (default results)")
    return parser.parse_args(argv)


def _trajectory_numbers(path):
    data, reason = results_io.load(path, results_io.TRAJECTORY_KEYS)
    if data is None:
        return reason
    return (f"J = {float(data['cost_history'][-1]):.6f}, {len(data['step_sizes'])} iterations, "
            f"||du|| = {float(data['descent_norm_history'][-1]):.1e}, solve {float(data['solve_time_s']):.3f} s")


def _tracking_numbers(path, keys):
    data, reason = results_io.load(path, keys)
    if data is None:
        return reason
    e = np.abs(data["x"] - data["x_opt"]).max(axis=1)
    text = f"max |e| = {e.max():.3f}, final |e| = {e[-1]:.2e}"
    if "qp_time_s" in data:
        text += (f", MPC median step {1e6 * np.median(data['qp_time_s']):.0f} us, "
                 f"fallbacks {int(data['fallbacks'])}")
    return text


def _gif_numbers(folder):
    from animation import GIF_NAME, read_playback

    gif = pathlib.Path(folder) / "Task5" / GIF_NAME
    if not gif.exists():
        return f"{gif} is missing"
    played = read_playback(gif)
    return f"GIF {gif.stat().st_size / 1e6:.2f} MB, {len(played.durations_ms)} frames, plays {played.total_s:.2f} s"


def main(argv=None):
    args = parse(argv)
    res, out = pathlib.Path(args.results), pathlib.Path(args.out)
    common = ["--set", str(args.param_set), "--out", str(out), "--results", str(res)]
    T1, T1c, T = (["--T", "6", "--T-compare", "4"], ["--T", "10"], ["--T", "10"]) if args.fast else ([], [], [])
    gif = ["--skip", "100", "--dpi", "40"] if args.fast else []
    tasks = [
        ("1", main_task1, common + T1, lambda: "T1: " + _trajectory_numbers(res / "task1.npz")
         + "; T10: " + _trajectory_numbers(res / "task1_T10.npz")),
        ("2", main_task2, common + T1c, lambda: _trajectory_numbers(res / "task2.npz")),
        ("3", main_task3, common + T, lambda: _tracking_numbers(res / "task3.npz", results_io.TRACKING_KEYS)),
        ("4", main_task4, common + T, lambda: _tracking_numbers(res / "task4.npz", results_io.MPC_KEYS)),
        ("5", main_task5, common + T + gif, lambda: _gif_numbers(out)),
    ]
    _, (x_eq2, u_eq2) = equilibria(PARAMETER_SETS[args.param_set])
    rows = [("0", "ok", f"u_eq2 = {u_eq2:.6g} N m at x_eq2 = {np.round(x_eq2, 6).tolist()}", 0.0)]
    t_all = time.perf_counter()
    for name, module, task_args, numbers in tasks:
        print(f"\n=== Task {name}: python {module.__name__}.py {' '.join(task_args)}", flush=True)
        t0 = time.perf_counter()
        try:
            code = module.main(task_args)
            status = "ok" if code == 0 else f"exit {code}"
        except (RuntimeError, ValueError) as err:
            status = f"failed: {err}"
        rows.append((name, status, numbers(), time.perf_counter() - t0))
    total = time.perf_counter() - t_all
    print(f"\n{'task':4s}  {'status':8s}  {'time [s]':>8s}  key numbers")
    for name, status, text, seconds in rows:
        print(f"{name:4s}  {status:8s}  {seconds:8.1f}  {text}")
    print(f"total {total:.1f} s")
    return 0 if all(row[1] == "ok" for row in rows) else 1


if __name__ == "__main__":
    sys.exit(cli.run(main))
