"""REPORT.md's pieces shared by every section: an embedded figure with its caption, relative links, math."""

import os
import pathlib

import numpy as np


def link(report_dir, path):
    """``path`` relative to the report's folder, with forward slashes (a repository page's links)."""
    return pathlib.Path(os.path.relpath(path, report_dir)).as_posix()


def alt(text):
    """Image alt text without the brackets that would end it early."""
    return text.replace("[", "(").replace("]", ")")


def figure_md(report_dir, folder, name, number, what, look):
    """The figure ``folder/name.png`` with its caption: ``**Figure number**: what. Look for: look.`` (``number``
    "-" is an extra figure, without one of the course report)."""
    label = f"Figure {number}" if number != "-" else "Extra figure"
    path = pathlib.Path(folder) / f"{name}.png"
    return f"![{alt(label + ': ' + what)}]({link(report_dir, path)})\n\n**{label}**: {what}. Look for: {look}.\n"


def diag(W):
    """``diag(v1, v2, ...)`` of a diagonal weight ``W``, given as its matrix or its diagonal."""
    return "diag(" + ", ".join(f"{v:g}" for v in (np.diag(W) if np.ndim(W) == 2 else W)) + ")"


def math(text):
    """A display equation as GitHub renders it."""
    return f"$$\n{text}\n$$\n"
