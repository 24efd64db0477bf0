"""Presentation: the figures, the animation, REPORT.md and what the scripts print.

Matplotlib keeps a cache folder; where the default one cannot be written (a read-only HOME), it would warn
on every run. ``MPLCONFIGDIR`` then points to a folder of this user's in the system's temporary folder.
"""

import os
import pathlib
import tempfile


def _matplotlib_config_folder():
    if os.environ.get("MPLCONFIGDIR"):
        return
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    folder = pathlib.Path(base) / "matplotlib"
    probe = folder if folder.exists() else next((p for p in folder.parents if p.exists()), None)
    if probe is not None and os.access(probe, os.W_OK | os.X_OK):
        return
    uid = os.getuid() if hasattr(os, "getuid") else 0
    fallback = pathlib.Path(tempfile.gettempdir()) / f"flexlink-matplotlib-{uid}"
    try:
        fallback.mkdir(mode=0o700, exist_ok=True)
    except OSError:
        return
    os.environ["MPLCONFIGDIR"] = str(fallback)


_matplotlib_config_folder()
