"""Writing figures: the formats a report's figures may take (``--figure-format png|svg|pdf``
of ``reproduce`` and ``study``) and the one way they are saved.

Figures are laid out by matplotlib's constrained layout (``plt.subplots(...,
layout="constrained")``), which keeps titles, labels and legends from overlapping.
"""

from __future__ import annotations

from pathlib import Path

from stewart_drake.framework.errors import require

FIGURE_FORMATS = ("png", "svg", "pdf")
DPI = 110  # of the PNGs (SVG and PDF are vector graphics)


def check_figure_format(fmt: str, option: str = "--figure-format") -> str:
    """``fmt`` if it is one of :data:`FIGURE_FORMATS`, else a one-line ConfigurationError."""
    require(fmt in FIGURE_FORMATS, option, fmt, f"one of {', '.join(FIGURE_FORMATS)}")
    return fmt


def save_figure(fig, path) -> Path:
    """Save ``fig`` to ``path`` (its suffix is the format) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(path, dpi=DPI, metadata=_metadata(path.suffix))
    finally:
        plt.close(fig)
    return path


def _metadata(suffix: str) -> dict:
    """No creation date in SVG and PDF files, so that the same figure is the same file."""
    return {".svg": {"Date": None}, ".pdf": {"CreationDate": None}}.get(suffix, {})


def plain_log_ticks(axis) -> None:
    """Plain numbers at 1, 2 and 5 of each decade on a log ``axis`` (matplotlib's default
    labels, 10^-1 and 6 x 10^0, read slowly and crowd on an axis spanning under a decade)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())
