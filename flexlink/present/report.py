"""REPORT.md: the whole run as one document, written by ``run_all.py``.

One section per task in the report's order, each with a *Method* written from the code, its figures with
captions read from their own numbers, and a *Discussion* written from the run's; the definitions, the course
report's numbers beside this run's, the studies, the conclusions, the configuration and the versions of the
software. Plain Markdown with relative links and GitHub's display math, so that it renders on a repository's
web page. The sections are written by ``report_model`` (Task 0), ``report_compare`` (definitions, the course
report's numbers), ``report_trajectory`` (Tasks 1 and 2), ``report_tracking`` (Tasks 3 and 5), ``report_mpc``
(Task 4) and ``report_conclusions``.
"""

import json
import os
import pathlib
import platform
import sys
import tempfile

import numpy as np

from flexlink.app import config as config_mod
from flexlink.base.errors import InputError
from flexlink.base.files import reason, write_text
from flexlink.present import (
    report_compare,
    report_conclusions,
    report_model,
    report_mpc,
    report_tracking,
    report_trajectory,
    study_captions,
)
from flexlink.present.console import config_line
from flexlink.present.report_figures import figure_md, link


def _version(package):
    """The installed version of ``package``, without importing it (a run with a warm cache imports no SymPy)."""
    import importlib.metadata

    module = sys.modules.get(package)
    if module is not None and hasattr(module, "__version__"):
        return module.__version__
    return importlib.metadata.version(package)


def versions():
    """The versions that made the run."""
    return {"Python": platform.python_version(), "NumPy": np.__version__, "CasADi": _version("casadi"),
            "SymPy": _version("sympy"), "SciPy": _version("scipy"), "Matplotlib": _version("matplotlib"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores"}


MARKER = "# Flexible link: the results of `python run_all.py`"  # the first line of every report written here
DEFAULT_OUT = pathlib.Path("images")  # the figures' root of a default run: its report sits beside it


def report_path(cfg, out_root, report=None):
    """Where the report goes: ``report`` when given; else, for the default figures' root ``images``, beside it
    (the repository's ``REPORT.md``), and for any other root inside it, beside the figures it links (never
    in a folder the user did not name). Named ``REPORT.md`` for the default configuration, else
    ``REPORT-<hash>.md``."""
    if report is not None:
        return pathlib.Path(report)
    default = cfg.tag("all") == "" and cfg.tag("task5") == ""
    name = "REPORT.md" if default else f"REPORT-{config_mod.fingerprint(cfg.to_dict())[:8]}.md"
    out_root = pathlib.Path(out_root)
    return (out_root.parent if out_root == DEFAULT_OUT else out_root) / name


def check_report_path(path, flag):
    """Refuse, before anything is computed, a report ``path`` that cannot be written or that holds a file this
    code did not write (its first line is not ``MARKER``): ``InputError`` naming ``flag``."""
    path = pathlib.Path(path)
    try:
        if path.is_dir():
            raise InputError(f"{flag}: {path} is a folder, not a file")
        if path.exists():
            with open(path, encoding="utf-8", errors="replace") as fh:
                first = fh.readline().rstrip("\n")
            if first != MARKER:
                raise InputError(f"{flag}: {path} exists and was not written by run_all.py (its first line is not "
                                 f"{MARKER!r}); it is not overwritten: choose another path or remove it")
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".write-check."):
            pass
    except OSError as err:
        raise InputError(f"{flag}: cannot write {path} ({reason(err)})") from None
    return path


def _header(cfg, summary_table):
    return [MARKER + "\n",
            "Written by `run_all.py`; the same code and configuration write the same file, but for the one "
            f"sentence of measured step times in Task 4. Configuration {cfg.fingerprint('all')[:8]}: "
            f"{config_line(cfg, 'all').split(': ', 1)[1]}. [docs/model.md](docs/model.md) states the model and the "
            "methods at length; each section here opens with the method of its task and ends with a discussion, and "
            "each figure's caption gives the number of the corresponding figure of the course report.\n",
            "## Summary\n", "```\n" + summary_table + "\n```\n"]


def _studies(cfg, here, study_results, study_out):
    out = [STUDIES, "`python main_studies.py` (run by `run_all.py` unless `--no-studies`); each study's table "
           "(without its times, which change from run to run: the console prints them) and its figures.\n"]
    folder = cfg.folder(study_out, "all", "Studies")
    number = 0
    for study in study_results:
        out += [f"### {study.title}\n", study.markdown() + "\n"]
        if study.name == "attraction":
            out.append("A loop is `lost` when its largest error over the last 5 s and its final error are at least "
                       "half its initial error (Definitions); the cells of the random directions count "
                       "settled/not settled/lost/diverged.\n")
        if study.name.startswith("basin"):
            fine = folder / "basin.png"  # the default 41 x 41 map, when main_studies.py --only basin drew it
            fine_link = f" ([the fine map]({link(here, fine)}))" if study.name != "basin" and fine.exists() else ""
            out.append("Each cell is one closed loop, its status as in Definitions; `run_all.py` draws a coarse map, "
                       f"`python main_studies.py --only basin` the fine one of 41 × 41{fine_link} (docs/scaling.md: "
                       "on a cluster with `--executor dask`).\n")
        for name, what, look in study_captions.captions(study, cfg):
            number += 1
            out.append(figure_md(here, folder, name, f"7.{number}", what, look))
    return out


STUDIES = "## Studies\n"


def _kept_studies(path):
    """The Studies section of the report already at ``path`` (up to the next section), or ``[]``."""
    try:
        text = path.read_text()
    except OSError:
        return []
    if STUDIES not in text:
        return []
    section = text.split(STUDIES, 1)[1]
    end = section.find("\n## ")
    return [STUDIES + (section if end < 0 else section[: end + 1]).rstrip("\n") + "\n"]


def write(cfg, out_root, runs, summary_table, study_results=(), study_out=None, keep_studies=False, wrong=None,
          path=None):
    """Write the report; ``runs`` maps ``task1``, ``task2``, ``task3``, ``task4``, ``task5`` to what
    ``run_all`` got (``[TrajectoryRun, TrajectoryRun]``, ``TrajectoryRun``, ``TrackingRun``, ``TrackingRun``,
    ``animation.Rendered``); missing tasks are left out. With ``keep_studies`` and no ``study_results``, the
    Studies section of the report already there is kept as it is. ``wrong``: ``(peaks, text)`` of
    ``benchmarks.wrong_m11`` for the comparison with the course report. ``path``: where (default
    ``report_path``). Returns the path."""
    path = report_path(cfg, out_root) if path is None else pathlib.Path(path)
    here = path.parent
    studies = {s.name: s for s in study_results}
    out = _header(cfg, summary_table) + report_model.section(cfg) + report_compare.definitions(cfg)
    out += report_compare.compared(cfg, runs, *(wrong or (None, None)))
    if "task1" in runs:
        settling = runs["task3"].metrics.settling_time if "task3" in runs else None
        out += report_trajectory.task1_section(cfg, out_root, here, runs["task1"], runs.get("task2"), settling,
                                               studies.get("horizon"))
    if "task2" in runs:
        step = runs["task1"][0] if "task1" in runs and cfg.task1.T == cfg.task2.T else None
        out += report_trajectory.task2_section(cfg, out_root, here, runs["task2"], step)
    if "task3" in runs:
        out += report_tracking.task3_section(cfg, out_root, here, runs["task3"])
    if "task4" in runs:
        out += report_mpc.section(cfg, out_root, here, runs["task4"])
    if "task5" in runs:
        source = runs.get("task3" if cfg.animation.source == "task3" else "task4")
        out += report_tracking.task5_section(cfg, here, runs["task5"], source)
    if study_results:
        out += _studies(cfg, here, study_results, study_out)
    elif keep_studies:
        out += _kept_studies(path)
    out += report_conclusions.conclusions(cfg, runs, studies)
    out += ["## Configuration\n", "The configuration of the run, as `--config FILE.toml` would give it (JSON):\n",
            "```json\n" + json.dumps(cfg.to_dict(), indent=1) + "\n```\n", "## Versions\n",
            "\n".join(f"- {k}: {v}" for k, v in versions().items()) + "\n"]
    write_text(path, "\n".join(out))
    return path
