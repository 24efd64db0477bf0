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

import numpy as np

from flexlink.app import config as config_mod
from flexlink.base.files import write_text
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
from flexlink.present.report_figures import figure_md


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


def report_path(cfg, out_root):
    """``REPORT.md`` beside the figures' root for the default configuration, else ``REPORT-<hash>.md``."""
    parent = pathlib.Path(out_root).resolve().parent
    default = cfg.tag("all") == "" and cfg.tag("task5") == ""
    return parent / ("REPORT.md" if default else f"REPORT-{config_mod.fingerprint(cfg.to_dict())[:8]}.md")


def _header(cfg, summary_table):
    return ["# Flexible link: the results of `python run_all.py`\n",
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


def write(cfg, out_root, runs, summary_table, study_results=(), study_out=None, keep_studies=False, wrong=None):
    """Write the report; ``runs`` maps ``task1``, ``task2``, ``task3``, ``task4``, ``task5`` to what
    ``run_all`` got (``[TrajectoryRun, TrajectoryRun]``, ``TrajectoryRun``, ``TrackingRun``, ``TrackingRun``,
    ``animation.Rendered``); missing tasks are left out. With ``keep_studies`` and no ``study_results``, the
    Studies section of the report already there is kept as it is. ``wrong``: ``(peaks, text)`` of
    ``benchmarks.wrong_m11`` for the comparison with the course report. Returns the path."""
    path = report_path(cfg, out_root)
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
