"""Benchmark: the explorer in headless Chromium, against the scripts it stands for, in the same run.

Run: python -m benchmarks.bench_explorer [--repeat 15] [--screenshots docs] [--memory 200]

1. The baselines: ``python main_task2.py --no-plots`` and ``python main_task4.py --no-plots`` (a fresh
   results folder each time, so that Task 4 solves Task 2 too), median wall time of ``--repeat`` / 3 runs
   after one untimed run (the compile cache warm).
2. ``python explore.py --no-browser --port 0`` is started and the page opened as soon as it prints its URL:
   the first load, from starting the command until the default results are drawn; then a reload.
3. ``--repeat`` changes of ``task2.R``: from the change until the new J and the redrawn Task 2 plots are on
   the page (the animation frame after their drawing, timed in the page with ``performance.now``).
4. ``--repeat`` changes of ``mpc.horizon`` (LTV MPC, 6,100 steps): until the new closed loop is drawn.
5. With a pinned run and the TV-LQR overlaid (6 series of 6,100 points in each positions panel): 60 hover
   positions across the positions plot, 10 drags that zoom every time plot (7 uPlots: the positions, the
   velocities, the error and the torque) and a double-click after each: the longest frame of each, from
   its mouse events until uPlot's redraw of the plot that took it is done (its microtask, layout included),
   and each following frame's redraw of another plot of the group; and 20 zooms in and out of one plot
   alone (uPlot's ``batch``).
6. The animation for 3 s at speed 1: frames drawn per second, and simulated seconds per wall second.
7. ``--screenshots DIR``: the page at 800x900, 1280x800, 1400x1000 and 1920x1080 (DIR/explorer-WxH.png)
   and DIR/explorer.png (1600x1000), the arm 2 s into the transition.
8. ``--memory N``: a second explorer on a compile cache of its own (a temporary folder, removed after),
   N distinct ``params.k`` values (Task 2 and the tracker each): its resident memory and threads every
   N/8 values; then 300 connections that send nothing: its threads, and how many it closed after 11 s.

Prints the table with the targets and the machine's load average before and after. Nothing is written but
the screenshots (atomically) when asked for.
"""

import argparse
import http.client
import json
import os
import pathlib
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time

from benchmarks import headless

ROOT = pathlib.Path(__file__).resolve().parents[1]
TARGETS = {"task2.R": 100.0, "mpc.horizon": 300.0, "frame": 16.0, "fps": 50.0}
SIZES = ((800, 900), (1280, 800), (1400, 1000), (1920, 1080))
CHANGE = """const field = document.querySelector('[data-testid="' + arguments[0] + '"]');
field.value = arguments[1]; field.dispatchEvent(new Event("change")); return window.explorer.state.seq;"""
# Mouse events on a panel of the positions plot, each timed until uPlot's redraw (a microtask) is done.
INTERACT = """const done = arguments[arguments.length - 1];
const u = window.explorer.plots().positions.panels[0].u, over = u.over, box = over.getBoundingClientRect();
const at = (type, f, more) => over.dispatchEvent(new MouseEvent(type, {bubbles: true, composed: true,
  clientX: box.left + f * box.width,
  clientY: box.top + box.height / 2, button: 0, buttons: type === "mouseup" ? 0 : 1, ...(more || {})}));
const frame = () => new Promise(r => requestAnimationFrame(r));
const settle = () => new Promise(r => queueMicrotask(r));
async function timed(act) {
  await frame();
  const t0 = performance.now();
  act();
  await settle();
  document.body.offsetHeight;
  return performance.now() - t0;
}
(async () => {
  at("mouseenter", 0.5, {buttons: 0});
  const hover = [], zoom = [], reset = [], zoomed = [];
  for (let i = 0; i < 60; i++) hover.push(await timed(() => at("mousemove", 0.05 + 0.9 * i / 59, {buttons: 0})));
  const frames = window.FlexPlots.frames;
  async function longest(act) {  // the longest frame of a zoom: its own, and those of the plots that follow it
    frames.length = 0;
    const own = await timed(act);
    for (let i = 0; i < 12; i++) await frame();
    return Math.max(own, ...frames);
  }
  for (let i = 0; i < 10; i++) {
    const a = 0.1 + 0.03 * i;
    const drag = () => { at("mousedown", a); at("mousemove", a + 0.4, {movementX: 5}); at("mouseup", a + 0.4); };
    zoom.push(await longest(drag));
    zoomed.push(Number(document.querySelector('[data-testid="plot-error"]').dataset.xmax));
    reset.push(await longest(() => at("dblclick", 0.5, {detail: 2})));
  }
  const one = [], x = u.data[0], T = x[x.length - 1];  // one plot alone: its redraw, zoomed in and out
  for (let i = 0; i < 20; i++) {
    await frame();
    const t0 = performance.now();
    u.batch(() => u.setScale("x", {min: (0.1 + 0.01 * i) * T, max: 0.6 * T}));
    const t1 = performance.now();
    u.batch(() => u.setScale("x", {min: x[0], max: T}));
    one.push(t1 - t0, performance.now() - t1);
  }
  const plots = Object.values(window.explorer.plots()).reduce((n, p) => n + p.panels.length, 0);
  done({hover, zoom, reset, zoomed, one, plots, series: u.series.length - 1, points: u.data[0].length});
})();"""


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


def start_explorer(env=None):
    """``(process, url, t0)`` of ``explore.py`` on a free port (``t0``: when it was started)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "explore.py", "--no-browser", "--port", "0"], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})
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
        nan = float("nan")
        out.append((c.get("task2", nan) - c["start"], c["tracking"] - c["start"], c.get("task2_in", nan) - c["start"],
                    c["tracking_in"] - c["start"]))
    return out


def interactions(page):
    """Hover and zoom times [ms] with 6 series in each positions panel (a pinned run, the TV-LQR overlaid)."""
    page.element("pin").click()
    page.type("task2.R", "1.5")
    page.element("overlay-tvlqr").click()
    page.wait_for("return !!window.explorer.state.changes[window.explorer.state.seq].done")
    page.driver.set_script_timeout(120)
    out = page.driver.execute_async_script(INTERACT)
    T = page.driver.execute_script("const r = window.explorer.state.view.task2.r; return (r.N - 1) * r.dt")
    assert all(x < 0.9 * T for x in out["zoomed"]), f"a drag did not zoom the error plot: {out['zoomed']}"
    return out


def animation(page, seconds=3.0):
    """``(frames per second, simulated s per wall s)`` while the arm plays for ``seconds``."""
    page.element("play").click()
    time.sleep(seconds)
    stats = page.driver.execute_script("return window.explorer.stats()")
    page.element("play").click()
    return stats["frames"] / stats["wall"], stats["sim"] / stats["wall"]


def measure(repeat, screenshots):
    with headless.chromium((1920, 1200)) as driver:  # the browser is up before the explorer starts
        headless.viewport(driver, 1600, 1000)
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
            mouse = interactions(page)
            if screenshots:
                write_screenshots(page, screenshots)
        finally:
            proc.terminate()
            proc.wait(30)
    return dict(first=first, reload=reload, R=R, H=H, fps=fps, real=real, mouse=mouse)


def write_screenshots(page, folder):
    """The default configuration, the arm 2 s into the transition, at every size of ``SIZES`` and at
    1600x1000 (explorer.png), the introduction closed."""
    folder.mkdir(parents=True, exist_ok=True)
    page.open()
    page.driver.execute_script("localStorage.setItem('flexlink.intro', 'closed')")
    for (width, height), name in [(s, f"explorer-{s[0]}x{s[1]}.png") for s in SIZES] + [((1600, 1000), "explorer.png")]:
        headless.viewport(page.driver, width, height)
        page.open()
        page.driver.execute_script("""const s = document.querySelector('[data-testid="scrubber"]');
            s.value = Math.round(15 / 30.5 * s.max); s.dispatchEvent(new Event("input"));
            return new Promise(r => setTimeout(r, 200));""")
        page.screenshot(folder / name)
        print(f"wrote {folder / name}")


def _status(pid):
    text = pathlib.Path(f"/proc/{pid}/status").read_text()
    return (int(re.search(r"VmRSS:\s+(\d+)", text).group(1)) / 1024, int(re.search(r"Threads:\s+(\d+)", text).group(1)))


def _post(port, body):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=600)
    try:
        conn.request("POST", "/api/solve", json.dumps(body), {"Content-Type": "application/json"})
        response = conn.getresponse()
        response.read()
        return response.status
    finally:
        conn.close()


def memory(n):
    """The explorer's RSS [MB] and threads over ``n`` distinct ``params.k`` values, then with 300 silent
    connections. Returns ``(rows, silent)``."""
    cache = tempfile.mkdtemp(prefix="flexlink-bench-cache-")
    proc, url, _ = start_explorer({"FLEXLINK_CACHE": cache})
    port = int(url.rsplit(":", 1)[1].strip("/"))
    rows = []
    try:
        for stage in ("task2", "tracking"):
            _post(port, dict(settings={}, stage=stage))
        rows.append((0, *_status(proc.pid)))
        for i in range(n):
            settings = {"params.k": f"{0.3 + 0.001 * (i + 1):.4f}"}
            for stage in ("task2", "tracking"):
                _post(port, dict(settings=settings, stage=stage))
            if (i + 1) % max(1, n // 8) == 0 or i + 1 == n:
                rows.append((i + 1, *_status(proc.pid)))
                print(f"  {i + 1} values: {rows[-1][1]:.1f} MB, {rows[-1][2]} threads", flush=True)
        socks = [socket.create_connection(("127.0.0.1", port)) for _ in range(300)]
        time.sleep(1.0)
        opened = _status(proc.pid)
        time.sleep(10.0)
        closed = sum(_closed(s) for s in socks)
        for s in socks:
            s.close()
        return rows, dict(threads=opened[1], closed=closed, after=_status(proc.pid)[1])
    finally:
        proc.terminate()
        proc.wait(30)
        shutil.rmtree(cache, ignore_errors=True)


def _closed(sock):
    sock.settimeout(0.01)
    try:
        data = sock.recv(4096)  # the end, or a 503 answer and then the end
        return data == b"" or data.startswith(b"HTTP/1.1 503")
    except OSError as err:
        return not isinstance(err, (TimeoutError, socket.timeout))


def report(args, task2, task4, m, load0, load1):
    R2 = statistics.median(r[0] for r in m["R"])
    H4 = statistics.median(h[1] for h in m["H"])
    mouse = m["mouse"]
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} (2 cores)")
    print("| measure | explorer (median) | target | baseline, same run |")
    print("|---|---|---|---|")
    print(f"| a change of `task2.R`, until J and the Task 2 plots are drawn ({args.repeat}) | {R2:.0f} ms "
          f"(range {min(r[0] for r in m['R']):.0f}-{max(r[0] for r in m['R']):.0f}; the answer in at "
          f"{statistics.median(r[2] for r in m['R']):.0f} ms; the MPC drawn at "
          f"{statistics.median(r[1] for r in m['R']):.0f} ms) | at most {TARGETS['task2.R']:.0f} ms | "
          f"`main_task2.py --no-plots` {1e3 * task2:.0f} ms |")
    print(f"| a change of `mpc.horizon`, until the closed loop is drawn ({args.repeat}, 6,100 steps) | {H4:.0f} ms "
          f"(range {min(h[1] for h in m['H']):.0f}-{max(h[1] for h in m['H']):.0f}; the answer in at "
          f"{statistics.median(h[3] for h in m['H']):.0f} ms) | "
          f"at most {TARGETS['mpc.horizon']:.0f} ms | `main_task4.py --no-plots` {1e3 * task4:.0f} ms |")
    for name, what in (("hover", "a hover read-out (60 positions), every time plot"),
                       ("one", "a zoom in or out of one plot (20 each)"),
                       ("zoom", "a zoom of every time plot by a drag (10)"),
                       ("reset", "a double-click reset of every time plot (10)")):
        values = mouse[name]
        print(f"| {what}, {mouse['series']} series of {mouse['points']} points | {statistics.median(values):.1f} ms "
              f"(max {max(values):.1f}) | at most {TARGETS['frame']:.0f} ms a frame | |")
    print(f"| the animation, speed 1 | {m['fps']:.1f} frames/s, {m['real']:.3f} s simulated per s | "
          f"at least {TARGETS['fps']:.0f} frames/s, real time | |")
    print(f"| first load: the page opened until the default results are drawn (the server running) | "
          f"{m['reload']:.0f} ms (from starting `explore.py`: {m['first']:.0f} ms) | | |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=15, help="changes of each kind, and baseline runs")
    parser.add_argument("--screenshots", type=pathlib.Path, default=None, help="also write PNGs of the page here")
    parser.add_argument("--memory", type=int, default=0, help="also measure memory over this many new values")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    task2 = script_time("main_task2.py", max(3, args.repeat // 3))
    task4 = script_time("main_task4.py", max(3, args.repeat // 3))
    m = measure(args.repeat, args.screenshots)
    load1 = os.getloadavg()
    report(args, task2, task4, m, load0, load1)
    if args.memory:
        rows, silent = memory(args.memory)
        print(f"memory over {args.memory} distinct params.k values (load average {os.getloadavg()[0]:.2f}):")
        print("| values | RSS [MB] | threads |\n|---|---|---|")
        for n, rss, threads in rows:
            print(f"| {n} | {rss:.1f} | {threads} |")
        print(f"300 connections that send nothing: {silent['threads']} threads; after 11 s {silent['closed']} closed "
              f"by the server, {silent['after']} threads")


if __name__ == "__main__":
    main()
