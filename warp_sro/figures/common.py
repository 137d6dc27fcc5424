"""What every figure module shares: the Agg backend (selected before pyplot is imported), map axes,
the one legend under the panels, a wrapped title, the mean and standard error band of per-seed
curves (from warp_sro.analysis.stats), and ``save``, which writes a figure atomically and closes it."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from warp_sro.analysis import bootstrap, stats
from warp_sro.analysis.stats import mean_band  # noqa: E402
from warp_sro.base.palette import PALETTE  # noqa: E402
from warp_sro.runs import files  # noqa: E402

__all__ = ["plt", "save", "map_axes", "legend_below", "figure_title", "mean_band", "band", "line_colour"]


def save(fig, path, dpi: int = 120, **kwargs) -> Path:
    """Write ``fig`` to ``path`` through ``files.save_figure`` (a temporary file renamed into place:
    a failed write leaves the old file or none, never a partial one) and close it, also when the
    write fails. The format comes from the suffix; a PNG is compressed at zlib level 1 (a fifth
    larger than matplotlib's default, written in about three quarters of the time)."""
    if str(path).endswith(".png"):
        kwargs.setdefault("pil_kwargs", {"compress_level": 1})
    try:
        return files.save_figure(fig, path, dpi=dpi, **kwargs)
    finally:
        plt.close(fig)


def map_axes(ax, world, title, fontsize=10):
    """A grid map's axes: the title, no ticks, one cell per unit with row 0 at the top."""
    ax.set_title(title, fontsize=fontsize)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, world.shape[1] - 0.5)
    ax.set_ylim(world.shape[0] - 0.5, -0.5)


def line_colour(i: int) -> np.ndarray:
    """The RGB colour (0..1) of line ``i``: the palette's, cycled."""
    return PALETTE[i % len(PALETTE)] / 255


def legend_below(fig, handles, labels) -> float:
    """One legend for the whole figure, under the panels, in as many columns as its width holds;
    returns the height it takes (figure fraction)."""
    longest = max(len(str(lab)) for lab in labels)
    ncol = max(1, min(len(labels), int(fig.get_size_inches()[0] / (0.4 + 0.065 * longest))))
    nrow = -(-len(labels) // ncol)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    return (0.15 + 0.2 * nrow) / fig.get_size_inches()[1]


def figure_title(fig, text: str):
    """The figure's title, wrapped to its width (about 13 characters an inch); none for ''."""
    if text:
        fig.suptitle(textwrap.fill(text, int(fig.get_size_inches()[0] * 13)), fontsize=10)


def each_panel(axes, panels):
    """(axis, panel) for each panel in reading order (``panels``: a dict, whose items are the
    panels, or a list); the axes left over are hidden."""
    entries = list(panels.items()) if isinstance(panels, dict) else list(panels)
    for i, ax in enumerate(axes.flat):
        if i < len(entries):
            yield ax, entries[i]
        else:
            ax.set_visible(False)


def interval_band(y, stat: str = "mean", ci: str = "t"):
    """Per-seed curves y (seeds, n) -> (the statistic (n,), low (n,), high (n,)) at each point: the
    mean with its Student-t interval (ci "t"), or the mean or IQM with its bootstrap interval (ci
    "bootstrap"); low and high None with one seed."""
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    if ci == "t":
        if stat != "mean":
            raise ValueError("a t interval is an interval of a mean; use the bootstrap for the IQM")
        cis = [stats.t_interval(y[:, t]) for t in range(y.shape[1])]
        point = y.mean(axis=0)
    else:
        est = [bootstrap.estimate(y[:, t], stat) for t in range(y.shape[1])]
        point, cis = np.array([e.point for e in est]), [e.ci for e in est]
    if any(c is None for c in cis):
        return point, None, None
    return point, np.array([c[0] for c in cis]), np.array([c[1] for c in cis])


def band(ax, x, y, colour, interval: tuple[str, str] | None = None, **line):
    """The mean of per-seed curves y (seeds, n) as a line with a +-1 s.e. band (``interval`` (stat,
    ci): the statistic with its 95 % interval, ``interval_band``); no band with one seed; returns the
    line."""
    if interval is None:
        mean, err = mean_band(y)
        lo, hi = (None, None) if err is None else (mean - err, mean + err)
    else:
        mean, lo, hi = interval_band(y, *interval)
    (h,) = ax.plot(x, mean, color=colour, **line)
    if lo is not None:
        ax.fill_between(x, lo, hi, color=colour, alpha=0.2, lw=0)
    return h
