"""The explorer's server: the command line's numbers and messages, caching by fingerprint, supersession,
concurrent clients, and every request bounded (the reference: the scripts run on the same configuration)."""

import concurrent.futures
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from served import post, request, running, solve

import main_task2
import main_task3
import main_task4
from flexlink.app import config, optimal_trajectory
from flexlink.base.errors import InputError
from flexlink.explorer import server as server_mod
from flexlink.explorer import service
from flexlink.explorer import worker as worker_mod

T = "10"  # 2000 steps: fast, and far from the default horizon


@pytest.fixture(scope="module")
def explorer():
    yield from running()


def command_line(main, args, results, capsys):
    """The result file of ``main`` run on ``args`` (numpy's view of the .npz)."""
    assert main([*args, "--no-plots", "--results", str(results)]) == 0
    capsys.readouterr()
    (path,) = [p for p in results.rglob("*.npz") if p.name.startswith(main.__module__.replace("main_", ""))]
    return np.load(path)


def test_task2_and_the_mpc_give_the_command_lines_numbers(explorer, tmp_path, capsys):
    settings = {"task2.T": T, "task2.R": "0.7", "mpc.horizon": "30"}
    status, head = solve(explorer, settings, "task2")
    assert status == 200 and head["result"]["status"] == "converged"
    task2 = command_line(main_task2.main, ["--T", T, "--R", "0.7"], tmp_path / "t2", capsys)
    assert head["result"]["J"] == pytest.approx(float(task2["cost_history"][-1]), rel=1e-9, abs=0)
    assert head["result"]["iterations"] == int(task2["iterations"])
    status, head = solve(explorer, settings, "tracking")
    assert status == 200
    # main_task4 takes Task 2's weights from the Task 2 flags of main_task2; a TOML file sets them here
    toml = tmp_path / "run.toml"
    toml.write_text("[task2]\nR = 0.7\n")
    task4 = command_line(main_task4.main, ["--T", T, "--horizon", "30", "--config", str(toml)], tmp_path / "t4",
                         capsys)
    r = head["result"]
    assert r["status"] == str(task4["status"])
    for name, key in (("max_error", "max_error"), ("final_error", "final_error"), ("tail_error", "last_window_error")):
        assert r[name] == pytest.approx(float(task4[key]), rel=1e-9, abs=1e-12), name
    u, lo, hi = task4["u_cmd"], float(task4["u_min"]), float(task4["u_max"])
    assert r["violation"] == pytest.approx(max(0.0, float(np.max(u - hi)), float(np.max(lo - u))), abs=1e-12)
    np.testing.assert_allclose(head["arrays"]["x0"], task4["x"][:, 0], rtol=1e-6, atol=1e-6)  # float32


def test_the_tv_lqr_gives_main_task3s_metrics(explorer, tmp_path, capsys):
    settings = {"task2.T": T, "tracker": "tvlqr", "tracking.perturbation": "0.2,0.1,0,0.3"}
    status, head = solve(explorer, settings, "tracking")
    assert status == 200
    task3 = command_line(main_task3.main, ["--T", T, "--perturbation", "0.2,0.1,0,0.3"], tmp_path, capsys)
    r = head["result"]
    assert r["status"] == str(task3["status"]) and r["violation"] == "nan"  # no bounds, as Task 3 has none
    for name, key in (("max_error", "max_error"), ("final_error", "final_error"), ("tail_error", "last_window_error")):
        assert r[name] == pytest.approx(float(task3[key]), rel=1e-9, abs=1e-12), name


def test_a_change_re_solves_only_what_it_affects_and_results_are_cached(explorer):
    engine = explorer.app.engine
    base = {"task2.T": "6"}
    assert solve(explorer, base, "tracking")[0] == 200
    start = len(engine.computed)
    status, head = solve(explorer, base, "task2")
    assert status == 200 and head["cached"] and len(engine.computed) == start
    solve(explorer, {**base, "mpc.horizon": "31"}, "task2")
    solve(explorer, {**base, "mpc.horizon": "31"}, "tracking")
    assert [key[0] for key in engine.computed[start:]] == ["task4"]  # a tracker setting: only the tracker
    solve(explorer, {**base, "mpc.horizon": "31", "task2.R": "3"}, "task2")
    solve(explorer, {**base, "mpc.horizon": "31", "task2.R": "3"}, "tracking")
    assert [key[0] for key in engine.computed[start + 1:]] == ["task2", "task4"]  # a weight of Task 2
    cfg = config.build([("task2.T", 6.0, "test"), ("mpc.horizon", 31, "test"), ("task2.R", 3.0, "test")])
    assert engine.computed[-1][:2] == ("task4", cfg.fingerprint("task4"))


def test_a_status_other_than_converged_is_said_and_the_tracker_does_not_run(explorer):
    settings = {"task2.T": "6", "newton.max_iter": "2"}
    status, head = solve(explorer, settings, "task2")
    assert status == 200 and head["result"]["status"] == "max_iter"
    status, head = solve(explorer, settings, "tracking")
    assert status == 200 and head["result"]["status"] == "not_run"
    assert head["result"]["message"].startswith("max_iter: Task 2's optimum did not converge")


def test_a_bad_value_gets_400_and_the_command_line_message_and_nothing_is_solved(explorer):
    engine = explorer.app.engine
    start = len(engine.computed)
    status, body = solve(explorer, {"task2.T": "-1"}, "task2")
    assert status == 400
    assert body["error"] == {"field": "task2.T", "message": "--T: task2.T must be > 0, got -1.0"}
    available, explorer.app.available = explorer.app.available, 2**28  # 256 MiB: Task 2 fits, not this MPC
    try:
        status, body = solve(explorer, {"mpc.horizon": "400"}, "tracking")  # the memory check of main_task4
    finally:
        explorer.app.available = available
    assert status == 400 and body["error"]["field"] == "mpc.horizon"
    assert body["error"]["message"].startswith("--horizon: the MPC's 6099 windows of H = 400 steps needs about")
    assert len(engine.computed) == start


BAD = [  # (method, path, body, headers) -> status
    ("POST", "/api/solve", b"{not json", {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b"[1, 2]", {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2", "settings": [1]}', {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task5"}', {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2", "seq": true}', {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2", "seq": -1}', {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2", "client": ""}', {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2", "settings": {"task2.T": null}}',
     {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2", "settings": {"task2.T": "1e999"}}',
     {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2", "settings": {"dt": "nan"}}', {"Content-Type": "application/json"},
     400),
    ("POST", "/api/solve", b'{"stage": "task2", "settings": {"task2.T": "0.01"}}',  # refused by the reference
     {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b"[" * 5000 + b"]" * 5000, {"Content-Type": "application/json"}, 400),
    ("POST", "/api/solve", b'{"stage": "task2"}', {"Content-Type": "text/plain"}, 415),
    ("POST", "/api/solve", b"x" * (server_mod.MAX_BODY + 1), {"Content-Type": "application/json"}, 413),
    ("POST", "/api/solve", b"{}", {"Content-Type": "application/json", "Content-Length": "-5"}, 413),
    ("POST", "/api/toml", b'{"settings": {"mpc.horizon": "0"}}', {"Content-Type": "application/json"}, 400),
    ("POST", "/api/elsewhere", b"{}", {"Content-Type": "application/json"}, 404),
    ("PUT", "/api/solve", b"{}", {"Content-Type": "application/json"}, 501),
    ("DELETE", "/", None, {}, 501),
    ("GET", "/api/solve", None, {}, 404),
    ("GET", "/static/server.py", None, {}, 404),
    ("GET", "/static/../server.py", None, {}, 404),
    ("GET", "/../../etc/passwd", None, {}, 404),
    ("GET", "/%2e%2e/%2e%2e/etc/passwd", None, {}, 404),
    ("GET", "/static/%2e%2e/%2e%2e/%2e%2e/etc/passwd", None, {}, 404),
    ("GET", "//etc/passwd", None, {}, 404),
    ("GET", "/", None, {"Host": "attacker.example:8050"}, 403),
]


@pytest.mark.parametrize("method, path, body, headers, expected", BAD, ids=[f"{b[0]} {b[1]} {b[4]}" for b in BAD])
def test_no_request_gets_a_500_or_stops_the_server(explorer, method, path, body, headers, expected):
    status, _, data = request(explorer, method, path, body, headers)
    assert status == expected, data[:200]
    if path.startswith("/api") and status < 500:
        assert json.loads(data)["error"]["message"]
    assert request(explorer, "GET", "/api/fields")[0] == 200  # still serving


def test_a_request_without_a_length_gets_411(explorer):
    import socket

    host = f"127.0.0.1:{explorer.server_address[1]}".encode()
    with socket.create_connection(explorer.server_address[:2], timeout=10) as sock:
        sock.sendall(b"POST /api/solve HTTP/1.1\r\nHost: " + host + b"\r\nContent-Type: application/json\r\n\r\n")
        assert sock.recv(200).startswith(b"HTTP/1.1 411")


def test_the_page_and_its_files_come_from_the_repository_and_name_no_other_host(explorer):
    status, headers, page = request(explorer, "GET", "/")
    assert status == 200 and b'data-testid="J"' in page
    assert "default-src 'self'" in headers["Content-Security-Policy"]
    for route in service.STATIC:
        status, _, data = request(explorer, "GET", route)
        banner = b"/*! https://github.com/leeoniya/uPlot (v"  # uPlot's first line names its source, as vendored
        urls = data.replace(banner, b"", 1) if data.startswith(banner) else data
        assert status == 200 and b"http://" not in urls and b"https://" not in urls, route
    status, _, data = request(explorer, "GET", "/api/fields")
    meta = json.loads(data)
    keys = {f["key"] for f in meta["fields"]}
    assert {"set", "params.k", "task2.T", "task2.R", "task2.Q", "mpc.horizon", "mpc.terminal",
            "tracking.perturbation", "tracker"} <= keys
    assert not any(word in data.decode() for word in ("/work", "/home", "/tmp", ".npz", ".py"))


def test_the_toml_export_is_a_file_for_config(explorer, tmp_path):
    settings = {"task2.T": T, "mpc.terminal": "dare", "params.k": "0.7"}
    status, headers, data = post(explorer, "/api/toml", {"settings": settings})
    assert status == 200 and headers["Content-Disposition"].startswith("attachment; filename=\"flexlink-task4-")
    path = tmp_path / "export.toml"
    path.write_bytes(data)
    cfg = config.build([("task2.T", 10.0, "t"), ("mpc.terminal", "dare", "t"), ("params.k", 0.7, "t")])
    assert config.build(toml=path).fingerprint("task4") == cfg.fingerprint("task4")


def test_concurrent_clients_get_their_own_numbers(explorer):
    values = ["0.5", "1.5", "2", "2.5", "3", "4"]

    def one(i, R):
        return solve(explorer, {"task2.T": "5", "task2.R": R}, "task2", client=f"tab{i}", seq=1)

    with concurrent.futures.ThreadPoolExecutor(len(values)) as pool:
        answers = list(pool.map(one, range(len(values)), values))
    for (status, head), R in zip(answers, values):
        cfg = config.build([("task2.T", 5.0, "t"), ("task2.R", float(R), "t")])
        assert status == 200
        assert head["result"]["J"] == optimal_trajectory.solve(cfg, "task2").result.cost  # the same function


def test_a_superseded_request_is_not_computed_and_says_so(explorer):
    gate = threading.Event()
    blocker = explorer.app.worker.submit(None, 0, gate.wait)  # holds the worker

    def ask(seq, R):
        return solve(explorer, {"task2.T": "5", "task2.R": R}, "task2", client="tab-s", seq=seq)

    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        old = pool.submit(ask, 1, "0.25")
        time.sleep(0.3)  # the older change is queued first
        new = pool.submit(ask, 2, "0.35")
        time.sleep(0.3)
        gate.set()
        (s1, h1), (s2, h2) = old.result(60), new.result(60)
    blocker.result(10)
    assert s1 == 409 and h1 == {"seq": 1, "stage": "task2", "superseded": True}
    assert s2 == 200 and h2["seq"] == 2
    computed = [key[0] for key in explorer.app.engine.computed]
    cfg_old = config.build([("task2.T", 5.0, "t"), ("task2.R", 0.25, "t")])
    assert ("task2", cfg_old.fingerprint("task2")) not in explorer.app.engine.computed and computed


def test_the_worker_drops_superseded_jobs_and_survives_failing_ones():
    worker = worker_mod.Worker()
    try:
        gate = threading.Event()
        worker.submit("a", 0, gate.wait)
        jobs = [worker.submit("a", seq, lambda seq=seq: seq) for seq in (1, 2, 3)]
        late = worker.submit("a", 2, lambda: "late")  # older than 3, submitted after it
        other = worker.submit("b", 1, lambda: "b")
        failing = worker.submit(None, 0, lambda: 1 / 0)
        gate.set()
        for job in jobs[:2] + [late]:
            with pytest.raises(worker_mod.Superseded):
                job.result(10)
        assert jobs[2].result(10) == 3 and other.result(10) == "b"
        with pytest.raises(ZeroDivisionError):
            failing.result(10)
        assert worker.submit(None, 0, lambda: "alive").result(10) == "alive"
    finally:
        worker.close()


def test_the_server_listens_on_loopback_only_unless_told(explorer):
    assert explorer.server_address[0] == "127.0.0.1" and server_mod.HOST == "127.0.0.1"
    assert server_mod.is_loopback("::1") and server_mod.is_loopback("localhost")
    assert not server_mod.is_loopback("0.0.0.0") and not server_mod.is_loopback("example.org")
    with pytest.raises(InputError, match="--host: 0.0.0.0 is not a loopback address"):
        server_mod.start("0.0.0.0", 0)
    with pytest.raises(InputError, match="--port: cannot listen on 127.0.0.1"):
        server_mod.start("127.0.0.1", explorer.server_address[1])  # taken
    assert explorer.allowed_hosts == {f"{name}:{explorer.server_port}" for name in
                                      ("127.0.0.1", "localhost", "[::1]")}
    told = server_mod.start("127.0.0.1", 0, allow_remote=True)  # --allow-remote: any Host header
    try:
        assert told.allowed_hosts is None
    finally:
        told.server_close()
        told.app.close()


def test_explore_py_serves_prints_its_url_and_stops_on_ctrl_c(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "explore.py", "--no-browser", "--port", "0"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("explorer: http://127.0.0.1:") and "Ctrl-C" in line, line
        port = int(re.search(r"127.0.0.1:(\d+)/", line).group(1))
        import http.client

        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        conn.request("GET", "/")
        assert conn.getresponse().status == 200
        conn.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0 and "explorer: stopped" in out and "Traceback" not in err, err


def test_explore_py_refuses_a_remote_host_in_one_line(capsys):
    import explore
    from flexlink import cli

    assert cli.run(explore.main, ["--host", "0.0.0.0", "--no-browser"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--host: 0.0.0.0 is not a loopback address" in err[0] and "--allow-remote" in err[0]
