"""Benchmark: the explorer in headless Chromium, against the scripts it stands for, in the same run.

Run: python -m benchmarks.bench_explorer [--repeat 15] [--screenshot docs/explorer.png]

1. The baselines: ``python main_task2.py --no-plots`` and ``python main_task4.py --no-plots`` (a fresh
   results folder each time, so that Task 4 solves Task 2 too), median wall time of ``--repeat`` runs
   after one untimed run (the compile cache warm).
2. ``python explore.py --no-browser --port 0`` is started and the page opened as soon as it prints its URL:
   the first load, from starting the command until the default results are drawn; then a reload.
3. ``--repeat`` changes of ``task2.R``: from the change until the new J and the redrawn Task 2 plots are on
   the page (the animation frame after their drawing, timed in the page with ``performance.now``).
4. ``--repeat`` changes of ``mpc.horizon`` (LTV MPC, 6,100 steps): until the new closed loop is drawn.
5. The animation for 3 s at speed 1: frames drawn per second, and simulated seconds per wall second.

Prints the table with the targets and the machine's load average before and after. Nothing is written but
the screenshot (atomically) when asked for.
"""

import argparse
import os
import pathlib
import re
import statistics
import subprocess
import sys
import tempfile
import time

from benchmarks import headless

ROOT = pathlib.Path(__file__).resolve().parents[1]
TARGETS = {"task2.R": 150.0, "mpc.horizon": 400.0, "first load": 3000.0, "fps": 30.0}
CHANGE = """const field = document.querySelector('[data-testid="' + arguments[0] + '"]');
field.value = arguments[1]; field.dispatchEvent(new Event("change")); return window.explorer.state.seq;"""


def script_time(name, repeat):
    """Median wall time [s] of ``python NAME --no-plots`` on a fresh results folder, after one untimed run."""
    times = []
    for i in range(repeat + 1):
        with tempfile.TemporaryDirectory() as results:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, name, "--no-plots", "--results", results], cwd=ROOT, check=True,
                           capture_output=True)
            if i:
                times.append(time.perf_counter() - t0)
    return statistics.median(times)


def start_explorer():
    """``(process, url, seconds until the URL was printed)`` of ``explore.py`` on a free port."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "explore.py", "--no-browser", "--port", "0"], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    line = proc.stdout.readline()
    url = re.search(r"http://\S+/", line).group(0)
    return proc, url, t0


def changes(page, key, values):
    """Milliseconds from each change of ``key`` to its drawn results: ``(task2 drawn, tracking drawn)``."""
    out = []
    for value in values:
        seq = page.driver.execute_script(CHANGE, key, value)
        page.wait(after=seq - 1)
        c = page.driver.execute_script(f"return window.explorer.state.changes[{seq}]")
        out.append((c.get("task2", float("nan")) - c["start"], c["tracking"] - c["start"]))
    return out


def animation(page, seconds=3.0):
    """``(frames per second, simulated s per wall s)`` while the arm plays for ``seconds``."""
    page.element("play").click()
    time.sleep(seconds)
    stats = page.driver.execute_script("return window.explorer.stats()")
    page.element("play").click()
    return stats["frames"] / stats["wall"], stats["sim"] / stats["wall"]


def measure(repeat, screenshot):
    with headless.chromium() as driver:  # the browser is up before the explorer starts
        proc, url, t0 = start_explorer()
        try:
            page = headless.Page(driver, url)
            page.open()
            first = 1e3 * (time.perf_counter() - t0)
            driver.get("about:blank")
            t1 = time.perf_counter()
            page.open()
            reload = 1e3 * (time.perf_counter() - t1)
            R = changes(page, "task2.R", [f"{1 + 0.05 * (i + 1):g}" for i in range(repeat)])
            H = changes(page, "mpc.horizon", [str(26 + i) for i in range(repeat)])
            fps, real = animation(page)
            if screenshot:
                write_screenshot(page, screenshot)
        finally:
            proc.terminate()
            proc.wait(30)
    return dict(first=first, reload=reload, R=R, H=H, fps=fps, real=real)


def write_screenshot(page, path):
    """The default configuration, the arm 2 s into the transition, in a window that shows every plot."""
    page.driver.set_window_size(1600, 1900)
    page.open()
    page.driver.execute_script("""const s = document.querySelector('[data-testid="scrubber"]');
        s.value = Math.round(15 / 30.5 * s.max); s.dispatchEvent(new Event("input"));""")
    page.screenshot(path)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=15, help="changes of each kind, and baseline runs")
    parser.add_argument("--screenshot", type=pathlib.Path, default=None, help="also write a PNG of the page here")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    task2 = script_time("main_task2.py", max(3, args.repeat // 3))
    task4 = script_time("main_task4.py", max(3, args.repeat // 3))
    m = measure(args.repeat, args.screenshot)
    load1 = os.getloadavg()
    R2 = statistics.median(r[0] for r in m["R"])
    H4 = statistics.median(h[1] for h in m["H"])
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} (2 cores)")
    print("| measure | explorer (median) | target | baseline, same run |")
    print("|---|---|---|---|")
    print(f"| a change of task2.R until J and the Task 2 plots are drawn ({args.repeat}) | {R2:.0f} ms "
          f"(range {min(r[0] for r in m['R']):.0f}-{max(r[0] for r in m['R']):.0f}; the MPC after it "
          f"{statistics.median(r[1] for r in m['R']):.0f} ms) | <= {TARGETS['task2.R']:.0f} ms | "
          f"`main_task2.py --no-plots` {1e3 * task2:.0f} ms |")
    print(f"| a change of mpc.horizon until the closed loop is drawn ({args.repeat}, 6,100 steps) | {H4:.0f} ms "
          f"(range {min(h[1] for h in m['H']):.0f}-{max(h[1] for h in m['H']):.0f}) | "
          f"<= {TARGETS['mpc.horizon']:.0f} ms | `main_task4.py --no-plots` {1e3 * task4:.0f} ms |")
    print(f"| first load: the page opened until the default results are drawn (the server running) | "
          f"{m['reload']:.0f} ms (from starting `explore.py`: {m['first']:.0f} ms) | "
          f"<= {TARGETS['first load']:.0f} ms | |")
    print(f"| the animation, speed 1 | {m['fps']:.1f} frames/s, {m['real']:.3f} s simulated per s | "
          f">= {TARGETS['fps']:.0f} frames/s, real time | |")
    if args.screenshot:
        print(f"wrote {args.screenshot}")


if __name__ == "__main__":
    main()
