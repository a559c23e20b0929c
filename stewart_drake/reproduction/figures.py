"""The paper's figures (Sec. 4, Figs. 5-13) drawn from a run's logs, and the bar chart of
max errors against the paper's bounds, with matplotlib's Agg backend (no display needed).
Each function takes arrays in SI units and writes one figure; its format is the path's
suffix (png, svg or pdf: :mod:`stewart_drake.experiments.figure_files`).

Units follow the paper's plots: translations in mm, rotations in deg, leg-length errors in
% of the 435 mm home length, rates in deg/s; every axis says its unit. The grey band is
the command's fade-in, left out of the metrics.
"""

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from stewart_drake.experiments.figure_files import plain_log_ticks, save_figure  # noqa: E402
from stewart_drake.experiments.metrics import TO_REPORT_UNITS  # noqa: E402
from stewart_drake.mechanism.geometry import AXES  # noqa: E402

UNITS = ("mm", "mm", "mm", "deg", "deg", "deg")
FADE_IN_LABEL = "fade-in (left out of the metrics)"
#: How the bar chart draws a paper's bound: ``below`` an upper bound ("< 0.4": the error
#: must stay under it, the triangles point down to the allowed side), ``above`` a lower
#: one ("> 0.5": the paper measured more, the triangles point up).
BOUND_STYLES = {
    "below": {
        "marker": "v",
        "linestyle": "-",
        "color": "black",
        "sign": "<",
        "label": "paper's upper bound (error < value)",
    },
    "above": {
        "marker": "^",
        "linestyle": "--",
        "color": "0.35",
        "sign": ">",
        "label": "paper's lower bound (error > value)",
    },
}


def _finish(fig, path) -> Path:
    return save_figure(fig, path)


def _mark_window(ax, metrics_start: float | None) -> bool:
    """Shade the fade-in; whether there is one."""
    if metrics_start is not None and metrics_start > 0:
        ax.axvspan(0.0, metrics_start, color="0.92", zorder=0, lw=0)
        return True
    return False


def _fade_in_legend(fig, shaded: bool, handles=()) -> None:
    """One legend for the figure, under it: the runs' lines and the fade-in band."""
    handles = list(handles)
    if shaded:
        handles.append(Patch(color="0.92", label=FADE_IN_LABEL))
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)


def six_dof_errors(
    time: np.ndarray,
    errors: dict[str, np.ndarray],
    title: str,
    path,
    metrics_start: float | None = None,
) -> Path:
    """Figs. 7-13: the tracking errors ``q - q_d`` (N, 6, SI) of one or more runs (label ->
    array) on six panels, mm for x, y, z and deg for roll, pitch, yaw. The grey band is the
    fade-in, left out of the metrics."""
    fig, axes = plt.subplots(2, 3, figsize=(11, 6.0), sharex=True, layout="constrained")
    shaded = False
    for i, ax in enumerate(axes.flat):
        lines = [
            ax.plot(time, error[:, i] * TO_REPORT_UNITS[i], lw=0.9, label=label)[0]
            for label, error in errors.items()
        ]
        shaded = _mark_window(ax, metrics_start)
        ax.set_title(f"{AXES[i]} error", fontsize=10)
        ax.set_ylabel(f"{AXES[i]} error ({UNITS[i]})")
        ax.grid(alpha=0.3)
        if i >= 3:
            ax.set_xlabel("time (s)")
    fig.suptitle(title, fontsize=11)
    _fade_in_legend(fig, shaded, lines if len(errors) > 1 else ())
    return _finish(fig, path)


def length_errors(
    time: np.ndarray,
    ik_of_estimate: np.ndarray,
    measured: np.ndarray,
    home_length: float,
    title: str,
    path,
    metrics_start: float | None = None,
    limit_percent: float = 0.1,
) -> Path:
    """Fig. 5: IK of the estimated pose minus the measured cylinder lengths, per leg (0-5, as
    in the logs and a scenario's faults), in % of the home length. The axes are scaled to
    the data (the paper's 0.1 % bound is drawn only when it is within a decade of it, and
    always quoted in the titles)."""
    percent = (ik_of_estimate - measured) / home_length * 100.0
    peak = float(np.max(np.abs(percent))) if percent.size else 0.0
    fig, axes = plt.subplots(
        3, 2, figsize=(10, 7.0), sharex=True, sharey=True, layout="constrained"
    )
    label = f"IK - measured (% of {home_length * 1e3:g} mm)"
    shaded, bound = False, []
    for leg, ax in enumerate(axes.flat):
        ax.plot(time, percent[:, leg], lw=0.8)
        if peak > 0.1 * limit_percent:
            for sign in (-1, 1):
                bound = [ax.axhline(sign * limit_percent, color="C3", ls="--", lw=0.8)]
        shaded = _mark_window(ax, metrics_start)
        ax.set_title(f"leg {leg}: max {np.max(np.abs(percent[:, leg])):.2g} %", fontsize=10)
        ax.set_ylabel(label if leg % 2 == 0 else "", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(
        f"{title}\nlargest {peak:.2g} % (paper's bound: {limit_percent:g} %)", fontsize=11
    )
    if bound:
        bound[0].set_label(f"paper's bound +/- {limit_percent:g} %")
    _fade_in_legend(fig, shaded, bound)
    return _finish(fig, path)


def rate_check(
    time: np.ndarray,
    estimated: np.ndarray,
    gyro: np.ndarray,
    title: str,
    path,
    axis: int = 0,
    metrics_start: float | None = None,
) -> Path:
    """Fig. 6: one body rate of the estimate against the rate gyro (deg/s, (N, 3) inputs in
    rad/s), and their difference."""
    est, meas = np.degrees(estimated[:, axis]), np.degrees(gyro[:, axis])
    name = ("roll", "pitch", "yaw")[axis]
    fig, (top, bottom) = plt.subplots(
        2,
        1,
        figsize=(9, 6.0),
        sharex=True,
        gridspec_kw={"height_ratios": [2, 1]},
        layout="constrained",
    )
    top.plot(time, meas, lw=1.6, color="0.55", label="rate gyro")
    top.plot(time, est, lw=0.9, color="C0", label="estimate (tracker)")
    top.set_ylabel(f"{name} rate (deg/s)")
    top.legend(fontsize=8, loc="upper right")
    bottom.plot(time, est - meas, lw=0.8, color="C3")
    bottom.set_ylabel("estimate - gyro (deg/s)")
    bottom.set_xlabel("time (s)")
    shaded = False
    for ax in (top, bottom):
        shaded = _mark_window(ax, metrics_start)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=11)
    _fade_in_legend(fig, shaded)
    return _finish(fig, path)


def max_error_bars(
    table: dict[str, dict[str, tuple[float, float]]],
    path,
    paper_bounds: dict | None = None,
    titles: dict[str, str] | None = None,
    pair: tuple[str, str] = ("RNTC", "NCFFC"),
) -> Path:
    """Max translational (mm) and rotational (deg) error per controller, one row per
    experiment: ``table[experiment][controller] = (mm, deg)`` (NaN: no result), on log
    axes so that the small errors stay readable beside PID's, each bar with its value.
    ``paper_bounds[experiment][controller] = ((mm, comparison), (deg, comparison))``:
    the paper's bounds, an upper bound (``below``) and a lower one (``above``) drawn
    differently (:data:`BOUND_STYLES`) and quoted under the controller's name. Each
    panel's title gives the difference of ``pair`` (the paper's point: RNTC vs NCFFC)."""
    paper_bounds = paper_bounds or {}
    titles = titles or {}
    experiments = list(table)
    fig, axes = plt.subplots(
        len(experiments),
        2,
        figsize=(11, 3.6 * len(experiments) + 0.6),
        squeeze=False,
        layout="constrained",
    )
    used = set()
    for row, experiment in enumerate(experiments):
        for col, (what, unit) in enumerate((("translational", "mm"), ("rotational", "deg"))):
            bounds = {
                c: b[col]
                for c, b in paper_bounds.get(experiment, {}).items()
                if b[col][0] is not None
            }
            used |= {comparison for _, comparison in bounds.values()}
            values = {c: table[experiment][c][col] for c in table[experiment]}
            title = f"{titles.get(experiment, experiment)}\nmax {what} error"
            _bar_panel(
                axes[row, col], values, bounds, unit, title + _difference(values, pair, unit)
            )
    if used:
        handles = [
            Line2D(
                [],
                [],
                color=BOUND_STYLES[k]["color"],
                linestyle=BOUND_STYLES[k]["linestyle"],
                marker=BOUND_STYLES[k]["marker"],
                label=BOUND_STYLES[k]["label"],
            )
            for k in BOUND_STYLES
            if k in used
        ]
        fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=9)
    fig.suptitle("Max errors per controller, simulated against the paper (log axes)", fontsize=11)
    return _finish(fig, path)


def _difference(values: dict, pair: tuple[str, str], unit: str) -> str:
    """`` (RNTC - NCFFC: +0.004 mm, +2 %)`` when both are known, else ``""``."""
    a, b = (values.get(c, math.nan) for c in pair)
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return ""
    return f" ({pair[0]} - {pair[1]}: {a - b:+.2g} {unit}, {100 * (a - b) / b:+.2g} %)"


def _bar_panel(ax, values: dict, bounds: dict, unit: str, title: str) -> None:
    """One panel of :func:`max_error_bars`."""
    controllers = list(values)
    x = np.arange(len(controllers))
    heights = np.array([values[c] for c in controllers], dtype=float)
    finite = np.isfinite(heights) & (heights > 0)
    marks = [b for b, _ in bounds.values()]
    shown = np.concatenate([heights[finite], marks]) if finite.any() or marks else np.ones(1)
    low, high = shown.min() / 3, shown.max() * 3
    ax.set_yscale("log")
    plain_log_ticks(ax.yaxis)
    ax.set_ylim(low, high)
    bars = ax.bar(
        x[finite],
        heights[finite] - low,
        bottom=low,
        color=[f"C{i}" for i in x[finite]],
        width=0.7,
    )
    ax.bar_label(bars, labels=[f"{h:.3g}" for h in heights[finite]], padding=2, fontsize=8)
    for i in x[~finite]:
        ax.text(i, low * 1.15, "no result", ha="center", fontsize=8, color="0.4")
    for c, (bound, comparison) in bounds.items():
        style = BOUND_STYLES[comparison]
        i = controllers.index(c)
        ax.plot(
            [i - 0.42, i + 0.42],
            [bound, bound],
            color=style["color"],
            linestyle=style["linestyle"],
            lw=1.6,
        )
        ax.plot(
            [i - 0.42, i + 0.42],
            [bound, bound],
            linestyle="none",
            marker=style["marker"],
            markersize=7,
            color=style["color"],
        )
    ticks = [
        c
        + (f"\npaper {BOUND_STYLES[bounds[c][1]]['sign']} {bounds[c][0]:g}" if c in bounds else "")
        for c in controllers
    ]
    ax.set_xticks(x, ticks, fontsize=9)
    ax.set_xlim(-0.6, len(controllers) - 0.4)
    ax.set_xlabel("controller")
    ax.set_ylabel(f"max error ({unit})")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="y", which="both")
