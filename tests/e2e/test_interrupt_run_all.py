"""Ctrl-C anywhere is one line (issue 28). SIGINT to the process group of a running ``run_all.py --fast``
(every worker gets it too, as from a terminal) ends it with "interrupted", exit 130, no traceback from any
process and no temporary file left."""

import pathlib
import re

import pytest

from conftest import ctrl_c

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.parametrize("when", [r"^=== Task 4", r"^=== Studies"])  # figures drawing; the studies' workers
def test_ctrl_c_on_run_all_is_one_line_and_exit_130(tmp_path, when):
    status, text, _ = ctrl_c(["run_all.py", "--fast", "--no-gif", "--out", str(tmp_path / "images"), "--results",
                              str(tmp_path / "results"), "--no-report"], when, settle=1.0,  # into the task: its
                             limit=120)  # workers running
    assert re.search(when, text, re.M), text
    assert status == 130 and "Traceback" not in text, text[-3000:]
    assert text.rstrip().splitlines()[-1] == "run_all.py: interrupted"
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
