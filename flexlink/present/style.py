"""One style for every figure: units on every axis, colour-blind-safe colours, atomic files.

Colours (Okabe and Ito's palette): references and the optimum being
tracked are black and dashed, drawn on top; the optimal trajectory of Tasks
1 and 2 is blue; a closed loop is vermillion; in comparisons the MPC is blue
and the TV-LQR orange (clipped to the bounds: sky blue, dash-dotted);
bounds are purple and dotted, with the feasible band
or the intervals where a bound is active shaded. Newton iterations 0, 1, 2
and the final one have distinct colours, the final one bold.

Figures are written with ``save`` (atomically, in every requested format);
windows open only with ``show()`` after ``setup(show=True)``. The layouts
are fixed (no ``tight_layout``, which costs a second rendering per figure).
Matplotlib and pyplot are imported by ``setup`` when figures are to be drawn
(before the drawing workers fork, so that they inherit them) and otherwise
only when a figure is first made (``pyplot()``): a run without figures never
imports them.
"""

import os
import pathlib

from flexlink.base.errors import InputError
from flexlink.base.files import atomic_write

FIGURE_FORMATS = ("png", "pdf", "svg")  # of the figures and the animation's stills
# Okabe and Ito's colour-blind-safe palette (Okabe and Ito 2008, "Color Universal Design").
PALETTE = dict(black="#000000", orange="#E69F00", sky="#56B4E9", green="#009E73", yellow="#F0E442",
               blue="#0072B2", vermillion="#D55E00", purple="#CC79A7", grey="#7F7F7F")
STYLE = {
    "reference": dict(color=PALETTE["black"], linestyle="--", linewidth=1.2),
    "optimal": dict(color=PALETTE["blue"], linewidth=1.6),
    "nominal": dict(color=PALETTE["black"], linestyle="--", linewidth=1.3),  # the optimum tracked in Tasks 3, 4
    "actual": dict(color=PALETTE["vermillion"], linewidth=1.4),
    "tvlqr": dict(color=PALETTE["orange"], linewidth=1.4),
    "mpc": dict(color=PALETTE["blue"], linewidth=1.4),
    "clipped": dict(color=PALETTE["sky"], linewidth=1.4, linestyle="-."),  # the TV-LQR saturated to the bounds
    "nmpc": dict(color=PALETTE["green"], linewidth=1.4),  # the non-linear MPC (real-time iteration)
    "sqp": dict(color=PALETTE["purple"], linewidth=1.4, linestyle="--"),  # the non-linear MPC, converged SQP
    "estimate": dict(color=PALETTE["green"], linewidth=1.1),
    "bound": dict(color=PALETTE["purple"], linestyle=":", linewidth=1.3),
}
ITERATION_COLORS = (PALETTE["orange"], PALETTE["sky"], PALETTE["green"], PALETTE["purple"], PALETTE["yellow"],
                    PALETTE["grey"])  # iterations 0, 1, 2, ...; the final one is black and bold
BAND = dict(color=PALETTE["purple"], alpha=0.10, linewidth=0)  # feasible band / active-bound intervals
STATE_LABELS = ("θ₁ [rad]", "θ₂ [rad]", "dθ₁/dt [rad/s]", "dθ₂/dt [rad/s]")
ERROR_LABELS = ("Δθ₁ [rad]", "Δθ₂ [rad]", "Δ dθ₁/dt [rad/s]", "Δ dθ₂/dt [rad/s]")
TORQUE_LABEL = "τ [N m]"
TIME_LABEL = "t [s]"
ENORM_LABEL = "‖x − x_opt‖∞"
ENORM_UNITS = ENORM_LABEL + "\n[rad, rad/s]"  # the norm mixes angles and rates: both units
DPI = 110
FONT = 9

_show = [False]
_configured = [True]  # False: setup asked for a configuration that is not applied yet


def setup(show=False, plots=True):
    """Choose the backend: files only (Agg) unless ``show``. When ``plots``, ``pyplot`` is imported now, in
    this process: the workers that draw are forked from it and inherit it (importing it costs each of them a
    quarter of a second); otherwise matplotlib is imported when the first figure is made, if ever."""
    _show[0] = show
    _configured[0] = False
    if plots:
        pyplot()


def _matplotlib():
    """Matplotlib, configured as ``setup`` asked (once; as it is without ``setup``). Figures for files are
    drawn with Agg whatever ``MPLBACKEND`` says; for windows (``--show``) a backend that matplotlib does not
    know is refused, naming the variable."""
    if not _show[0]:
        os.environ.pop("MPLBACKEND", None)  # Agg follows; a bad value would fail matplotlib's import
    try:
        import matplotlib
    except ValueError as err:  # matplotlib's import validates MPLBACKEND
        raise InputError(f"MPLBACKEND={os.environ.get('MPLBACKEND')!r}: {str(err).split(': ', 1)[-1]}",
                         source="MPLBACKEND") from None

    if not _configured[0]:
        _configured[0] = True
        if not _show[0]:
            matplotlib.use("Agg")
        matplotlib.rcParams.update({"font.size": FONT, "axes.titlesize": FONT + 1, "legend.fontsize": FONT - 1,
                                    "axes.grid": True, "grid.alpha": 0.3, "axes.formatter.useoffset": False})
    return matplotlib


def pyplot():
    """``matplotlib.pyplot``, after the configuration of ``setup``."""
    _matplotlib()
    import matplotlib.pyplot as plt

    return plt


_plt = pyplot


def figure(rows, title, height=2.1, width=9.0, sharex=True, cols=1, titled=False):
    """A figure with ``rows`` x ``cols`` axes, a title, and fixed margins (room for the axes' own titles too
    when ``titled``)."""
    plt = _plt()
    top = 0.95 if titled else 0.62  # [in] above the first row
    total = top + 0.13 + height * rows
    fig, axes = plt.subplots(rows, cols, figsize=(width, total), sharex=sharex, squeeze=False)
    fig.suptitle(title, fontsize=FONT + 2)
    fig.subplots_adjust(left=min(0.16, 0.95 / width), right=0.98, top=1 - top / total, bottom=0.42 / total,
                        hspace=0.45 if titled else 0.28, wspace=0.28)
    return fig, list(axes.ravel())


def savefig_options(fmt, dpi=DPI):
    """The ``savefig`` keywords of one format: fast PNG encoding, and no dates in PDF and SVG, so that
    the same figure gives the same bytes."""
    options = dict(format=fmt, dpi=dpi)
    if fmt == "png":
        options["pil_kwargs"] = {"compress_level": 1}  # 3x faster to encode than the default 6
    elif fmt == "pdf":
        options["metadata"] = {"CreationDate": None}
    elif fmt == "svg":
        options["metadata"] = {"Date": None}
    return options


def write_figure(fig, path, fmt, dpi=DPI):
    """Write ``fig`` to ``path`` in ``fmt``, atomically (the figure stays open). Returns the path."""
    def write(fh):
        with _matplotlib().rc_context({"svg.hashsalt": "flexlink"}):  # SVG ids from a fixed salt, not random
            fig.savefig(fh, **savefig_options(fmt, dpi))

    return atomic_write(path, write)


def save(fig, folder, name, formats=("png",), dpi=DPI):
    """Write ``fig`` to ``folder/name.<format>`` for each format, atomically; close it unless windows
    were asked for. Returns the paths."""
    folder = pathlib.Path(folder)
    paths = [write_figure(fig, folder / f"{name}.{fmt}", fmt, dpi) for fmt in formats]
    if not _show[0]:
        _plt().close(fig)
    return paths


def show():
    """Open the windows of all figures that are still open (only after ``setup(show=True)``)."""
    if _show[0]:
        _plt().show()


class Writer:
    """Saves figures into one folder with the run's formats and resolution, and lists what it wrote."""

    def __init__(self, folder, formats=("png",), dpi=DPI):
        self.folder, self.formats, self.dpi = pathlib.Path(folder), tuple(formats), dpi
        self.paths = []

    def __call__(self, fig, name):
        self.paths += save(fig, self.folder, name, self.formats, self.dpi)


def legend(ax, **kw):
    ax.legend(loc=kw.pop("loc", "best"), framealpha=0.9, **kw)
