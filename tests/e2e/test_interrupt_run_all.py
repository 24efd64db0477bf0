"""Ctrl-C anywhere is one line (issue 28). SIGINT to the process group of a running ``run_all.py --fast``
(every worker gets it too, as from a terminal) ends it with "interrupted", exit 130, no traceback from any
process and no temporary file left."""

import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.parametrize("when", [r"^=== Task 4", r"^=== Studies"])  # figures drawing; the studies' workers
def test_ctrl_c_on_run_all_is_one_line_and_exit_130(tmp_path, when):
    proc = subprocess.Popen([sys.executable, "run_all.py", "--fast", "--no-gif", "--out", str(tmp_path / "images"),
                             "--results", str(tmp_path / "results"), "--no-report"], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    lines, t0 = [], time.monotonic()
    try:
        while time.monotonic() - t0 < 120:
            line = proc.stdout.readline()
            lines.append(line)
            if not line or re.search(when, line):
                break
        time.sleep(1.0)  # into the task: its workers running
        os.killpg(proc.pid, signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = "".join(lines) + rest
    assert re.search(when, text, re.M), text
    assert proc.returncode == 130 and "Traceback" not in text, text[-3000:]
    assert text.rstrip().splitlines()[-1] == "run_all.py: interrupted"
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
