"""The explorer's server, beyond its routes: Origin, connections and their deadline, numerical failures,
bounded caches, Task 1 and the extra views against the command line, the vendored uPlot, the docs page, and
no Selenium in the package (the references: the scripts, the npm package's sums, docs/model.md)."""

import hashlib
import json
import pathlib
import re
import socket
import threading
import time

import numpy as np
import pytest
from served import post, request, running, solve

import main_task1
from flexlink.app import config
from flexlink.base.errors import NumericalError
from flexlink.explorer import compute, docs, fields, words
from flexlink.explorer import server as server_mod

ROOT = pathlib.Path(__file__).resolve().parents[2]
STATIC = ROOT / "flexlink" / "explorer" / "static"


@pytest.fixture(scope="module")
def explorer():
    yield from running()


def origin(srv):
    return f"http://127.0.0.1:{srv.server_port}"


def test_a_request_from_another_sites_page_is_refused_whatever_its_content_type(explorer):
    start = len(explorer.app.engine.computed)
    body = json.dumps({"stage": "task2", "settings": {"task2.T": "3.5"}}).encode()
    for kind in ("application/json", "text/plain", "application/x-www-form-urlencoded"):
        status, _, data = request(explorer, "POST", "/api/solve", body, {"Content-Type": kind,
                                                                          "Origin": "http://attacker.example"})
        assert status == 403 and "Origin" in json.loads(data)["error"]["message"], kind
    assert request(explorer, "GET", "/api/fields", None, {"Origin": "null"})[0] == 403
    assert len(explorer.app.engine.computed) == start  # nothing computed
    status, _, _ = request(explorer, "POST", "/api/plan", json.dumps({"settings": {}}).encode(),
                           {"Content-Type": "application/json", "Origin": origin(explorer)})
    assert status == 200  # the page's own origin


def _closed(sock, timeout):
    """Whether the server closes ``sock`` within ``timeout`` seconds (the read sees the end)."""
    sock.settimeout(timeout)
    try:
        data = sock.recv(4096)
        while data and not data.endswith(b"}"):  # a 503 answer, then the end
            data = sock.recv(4096)
        return data == b"" or sock.recv(1) == b""
    except (TimeoutError, socket.timeout):
        return False
    except OSError:
        return True


def test_the_server_caps_its_connections_and_closes_one_that_does_not_send_its_request():
    gen = running(max_connections=3, request_s=0.3)
    srv = next(gen)
    try:
        threads = threading.active_count()
        silent = [socket.create_connection(srv.server_address[:2]) for _ in range(3)]
        time.sleep(0.1)
        assert threading.active_count() <= threads + 3
        with socket.create_connection(srv.server_address[:2]) as extra:  # a fourth: refused at once
            extra.settimeout(5)
            assert extra.recv(200).startswith(b"HTTP/1.1 503")
        assert all(_closed(s, 3) for s in silent)  # past the deadline
        trickle = socket.create_connection(srv.server_address[:2])
        t0 = time.monotonic()
        for byte in b"GET / HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"y" * 40:  # never silent long, never done
            try:
                trickle.sendall(bytes([byte]))
            except OSError:
                break
            time.sleep(0.03)
        assert _closed(trickle, 3) and time.monotonic() - t0 < 1.5
        assert request(srv, "GET", "/api/fields")[0] == 200  # the slots came back
        for s in silent + [trickle]:
            s.close()
    finally:
        next(gen, None)


def test_a_numerical_failure_is_a_422_with_its_line_and_is_not_computed_twice(explorer):
    settings = {"task2.T": "3.5", "mpc.R": "1e-100"}  # the DARE of the MPC's weights fails
    status, body = solve(explorer, settings, "tracking")
    assert status == 422, body
    error = body["error"]
    assert error["field"] is None and error["status"] and "\n" not in error["message"]
    assert error["message"].startswith(error["status"] + ": ")
    start = len(explorer.app.engine.computed)
    assert solve(explorer, settings, "tracking") == (status, body)  # the failure is cached
    assert len(explorer.app.engine.computed) == start
    status, body = solve(explorer, {"task2.T": "3.5", "params.k": "1e308"}, "task2")  # it could only overflow
    assert status == 400 and body["error"]["field"] == "params.k" and "<= 1e+06" in body["error"]["message"]


def test_the_engine_keeps_a_bounded_number_of_results_and_models(monkeypatch):
    monkeypatch.setenv("FLEXLINK_JIT", "0")  # no kernel to compile for the new models
    engine = compute.Engine(size=3, models=2)
    tracker = fields.TRACKERS[0]
    cfgs = [config.build([("task2.T", 1.0, "t"), ("params.k", k, "t")]) for k in (0.41, 0.42, 0.43)]
    first, _ = engine.solve("task2", cfgs[0], tracker)
    engine.solve("task2", cfgs[1], tracker)
    engine.solve("task2", config.build([("task2.R", 2.0, "t")], base=cfgs[1]), tracker)
    assert len(engine) == 3 and engine.released == 0
    engine.solve("task2", cfgs[2], tracker)  # a third model: the oldest goes, with its results
    assert engine.released == 1 and len(engine) == 3
    assert not engine.knows(cfgs[0]) and not engine.cached("task2", cfgs[0], tracker)
    assert engine.knows(cfgs[1]) and engine.cached("task2", cfgs[2], tracker)
    again, cached = engine.solve("task2", cfgs[0], tracker)  # computed again, after the caches were emptied
    assert not cached and again["J"] == first["J"] and again.blob == first.blob


def test_the_engine_drops_the_least_recently_used_results_past_its_count_and_bytes():
    engine = compute.Engine(size=4, max_bytes=10 * 2**20)
    for i in range(6):
        result = compute.results.Result(task=f"r{i}")
        result.blob = bytes(2**20 * (1 if i < 5 else 7))
        engine._put(("r", i), result, None)
        if i == 2:
            engine._get(("r", 0))  # used again: the most recent
        if i == 4:
            assert [key[1] for key in engine._cache] == [2, 0, 3, 4]  # 4 by count: 1 went, not 0
    assert [key[1] for key in engine._cache] == [3, 4, 5] and engine.bytes <= 10 * 2**20  # 7 MB more: 2 and 0


def test_task1_gives_main_task1s_numbers(explorer, tmp_path, capsys):
    settings = {"task1.T": "6", "task1_compare.T": "4"}
    status, head = solve(explorer, settings, "task1")
    assert status == 200
    assert main_task1.main(["--T", "6", "--T-compare", "4", "--no-plots", "--results", str(tmp_path)]) == 0
    capsys.readouterr()
    files = {p.name: np.load(p) for p in tmp_path.rglob("*.npz")}
    for case, name in zip(head["result"]["cases"], ("task1.npz", "task1_T10.npz")):
        data = files[name]
        assert case["J"] == pytest.approx(float(data["cost_history"][-1]), rel=1e-9, abs=0), name
        assert case["iterations"] == int(data["iterations"]) and case["status"] == str(data["status"])
    assert head["arrays"]["main_x0"].shape == (round(6 / 0.005),)


@pytest.mark.slow
def test_the_trials_and_the_pulse_give_main_task4s_lines(explorer, tmp_path, capsys):
    import main_task4

    settings = {"task2.T": "8", "tracking.trials": "4", "tracking.pulse": "true"}
    assert main_task4.main(["--T", "8", "--trials", "4", "--pulse", "--no-plots", "--results", str(tmp_path)]) in (0, 1)
    out = capsys.readouterr().out
    status, head = solve(explorer, settings, "trials")
    assert status == 200
    for c in head["result"]["controllers"]:
        prefix = c["line"].rsplit(", ", 1)[0]  # without its time
        assert prefix in out, (prefix, out)
    status, head = solve(explorer, settings, "pulse")
    assert status == 200
    for run in head["result"]["runs"]:
        assert f" pulse, {run['name']}:\n   {run['line']}" in out


def test_a_tracking_reason_is_the_command_lines_line(tmp_path, capsys):
    import main_task4
    from flexlink import cli

    engine = compute.Engine()
    cfg, tracker = fields.configure({"task2.T": "6", "tracking.settle_tol": "1e-9"})
    result, _ = engine.solve("tracking", cfg, tracker)
    assert result["status"] == "not_settled"
    status = cli.run(main_task4.main, ["--T", "6", "--settle-tol", "1e-9", "--no-plots", "--results", str(tmp_path)])
    assert status == 0 and f"Task 4: not settled: {result['reason']}" in capsys.readouterr().out
    cfg, tracker = fields.configure({"task2.T": "4", "tracking.settle_tol": "1e-9"})
    result, _ = engine.solve("tracking", cfg, tracker)  # what the command line leaves implicit, said
    assert result["reason"].endswith("; the 5 s settle window covers the whole run of T = 4 s")


def test_the_vendored_uplot_is_the_npm_packages_files_named_in_vendor_txt():
    text = (STATIC / "VENDOR.txt").read_text()
    version = re.match(r"uPlot (1\.6\.\d+) ", text).group(1)
    sums = dict(re.findall(r"^  (\S+)\s+=.*sha256 ([0-9a-f]{64})$", text, re.M))
    assert set(sums) == {"uPlot.iife.min.js", "uPlot.min.css"}
    for name, digest in sums.items():
        assert hashlib.sha256((STATIC / name).read_bytes()).hexdigest() == digest, name
    assert (STATIC / "uPlot.iife.min.js").read_text().startswith(f"/*! https://github.com/leeoniya/uPlot (v{version})")
    assert "MIT License" in (STATIC / "uPlot.LICENSE").read_text()
    assert not (STATIC / "chart.js").exists()


def test_every_fields_help_links_to_a_section_of_the_model_page(explorer):
    status, headers, page = request(explorer, "GET", docs.ROUTE)
    assert status == 200 and headers["Content-Type"].startswith("text/html")
    ids = set(re.findall(rb'<h\d id="([^"]+)"', page))
    sections = {words.anchor(h) for _, h in docs.headings((ROOT / words.MODEL_DOC).read_text())}
    for field in fields.FIELDS.values():
        assert field.anchor.encode() in ids and field.anchor in sections, field.key
        assert field.help and (field.help.endswith(".") or field.help.endswith(")")), field.key
    assert b"<script" not in page  # the Markdown is text, never markup


def test_any_json_body_gets_an_answer_that_is_not_a_500(explorer):
    bodies = [{"stage": ["task2"]}, {"stage": {"a": 1}}, {"stage": "task2", "settings": {"task2.T": ["1"]}},
              {"stage": "task2", "seq": 1e300}, {"stage": "trials"}, {"stage": "pulse", "settings": {}},
              {"stage": "task2", "settings": {"params.k": "1e308", "task2.T": "3.5"}},
              {"stage": "task2", "settings": {"task2.R": "1e308", "task2.T": "3.5"}},
              {"stage": "tracking", "settings": {"tracking.trials": "100000"}}, {"stages": "x"}, {"stages": [[1]]}]
    for body in bodies:
        for path in ("/api/solve", "/api/plan", "/api/toml"):
            status, _, data = post(explorer, path, body)
            assert status < 500 and (status == 200 or json.loads(data)["error"]["message"]), (path, body, data)


def test_nothing_under_flexlink_imports_selenium():
    pattern = re.compile(r"^\s*(import|from)\s+selenium\b|import_module\(.selenium|__import__\(.selenium", re.M)
    files = list((ROOT / "flexlink").rglob("*.py"))
    assert len(files) > 30 and pattern.search("    from selenium import webdriver")  # the pattern can find one
    assert [p for p in files if pattern.search(p.read_text())] == []


def test_a_first_answer_computed_before_the_page_asked_is_not_said_to_be_cached():
    gen = running()
    srv = next(gen)
    try:
        cfg, tracker = srv.app.configure({"task2.T": "3.5"})
        srv.app.engine.solve("tracking", cfg, tracker, warm=True)
        assert solve(srv, {"task2.T": "3.5"}, "task2")[1]["cached"] is False  # warmed, not asked before
        assert solve(srv, {"task2.T": "3.5"}, "task2")[1]["cached"] is True
        assert solve(srv, {"task2.T": "3.5"}, "tracking")[1]["cached"] is False
    finally:
        next(gen, None)
    with pytest.raises(NumericalError):
        compute.Engine().solve("tracking", *fields.configure({"task2.T": "3.5", "mpc.R": "1e-100"}))
    assert server_mod.MAX_CONNECTIONS >= 8 and server_mod.REQUEST_S == 10.0


def test_a_tracker_can_be_another_loop_of_its_tasks_run():
    """``Tracker.part``: a loop that the task's run computes beside its controller is one more line of
    ``fields.TRACKERS`` (the TV-LQR with the MPC's weights here, the clipped TV-LQR once Task 4 has it)."""
    engine = compute.Engine()
    cfg, tracker = fields.configure({"task2.T": "3.5"})
    main, _ = engine.solve("tracking", cfg, tracker)
    other = fields.Tracker("cmp", "TV-LQR, the MPC's weights (Task 4)", "task4", "tvlqr", part="comparison")
    shown, _ = engine.solve("tracking", cfg, other)
    for key in ("status", "max_error", "tail_error", "line"):
        assert shown[key] == main["comparison"][key], key
    assert shown["label"] == other.label and shown.blob != main.blob


def test_the_clipped_tv_lqr_is_a_tracker_with_the_numbers_of_task4s_run(tmp_path):
    from flexlink.app import pipeline, runs

    cfg, _ = fields.configure({"task2.T": "3.5"})
    clipped = next(t for t in fields.TRACKERS if t.name == "clipped")
    shown, _ = compute.Engine().solve("tracking", cfg, clipped)
    m = runs.run_task4(cfg, pipeline.ensure_nominal(cfg, tmp_path, log=lambda line: None)).clipped_metrics
    assert (shown["status"], shown["max_error"], shown["tail_error"]) == (m.status, m.max_error,
                                                                          m.last_window_error)


def test_a_new_horizon_runs_only_the_mpcs_loop_and_gives_the_command_lines_numbers(monkeypatch, tmp_path):
    """The TV-LQR baselines of Task 4 (``runs.Baselines``) are kept across changes of the MPC's horizon and
    terminal weight, and recomputed for a new weight; each answer equals a ``run_task4`` of its own."""
    from flexlink.app import pipeline, runs

    made = []
    original = runs.baselines
    monkeypatch.setattr(runs, "baselines", lambda *a: made.append(1) or original(*a))
    engine = compute.Engine()
    for settings, new in (({}, 1), ({"mpc.horizon": "31"}, 0), ({"mpc.terminal": "Q"}, 0), ({"mpc.R": "0.2"}, 1)):
        cfg, tracker = fields.configure({"task2.T": "3.5", **settings})
        before = len(made)
        shown, _ = engine.solve("tracking", cfg, tracker)
        assert len(made) - before == new, settings
        run = runs.run_task4(cfg, pipeline.ensure_nominal(cfg, tmp_path, log=lambda line: None))
        assert (shown["status"], shown["max_error"], shown["tail_error"]) == (
            run.metrics.status, run.metrics.max_error, run.metrics.last_window_error), settings
        assert shown["comparison"]["max_error"] == run.comparison_metrics.max_error, settings
        assert (shown["horizon"], shown["terminal"]) == (cfg.mpc.horizon, cfg.mpc.terminal)
    assert len(engine._baselines) == 2
    engine.max_models, before = 1, len(made)  # a new model drops the old one's baselines with its results
    engine.solve("tracking", *fields.configure({"task2.T": "3.5", "params.k": "0.7"}))
    assert len(engine._baselines) == 1 and len(made) - before == 1
