"""``stewart-drake trajectory``: a scenario's command before any run: the reference ``q_d``,
``qdot_d``, ``qddot_d`` per axis, the leg lengths against the stroke, the cylinder forces
the plate's nominal dynamics needs against the force limit, and the margins of
:mod:`stewart_drake.experiments.margins` (docs/trajectories.md).

The table's peaks are taken every 1 ms over the whole command (the workspace check's
step), a chunk at a time; the figure shows at most :data:`PLOT_SAMPLES` samples.
"""

import io
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stewart_drake.analysis.report_folder import report_folder  # noqa: E402
from stewart_drake.digital.commands import (  # noqa: E402
    WORKSPACE_CHECK_STEP,
    command_chunks,
    trajectory,
)
from stewart_drake.experiments.margins import margins_table, scenario_margins  # noqa: E402
from stewart_drake.mechanism.geometry import AXES  # noqa: E402
from stewart_drake.mechanism.kinematics import inverse_kinematics  # noqa: E402
from stewart_drake.mechanism.workspace import required_forces  # noqa: E402

#: The preview's manifest (it names every file it wrote).
MANIFEST = "trajectory.json"
#: Samples drawn at most (a longer command is drawn more coarsely).
PLOT_SAMPLES = 20_000
TO_UNITS = np.array([1e3, 1e3, 1e3, 180 / math.pi, 180 / math.pi, 180 / math.pi])
DPI = 110


def command_statistics(scenario) -> dict:
    """Per axis the range of the offset from home and the peak rate and acceleration (mm,
    deg, per s, s^2), per leg the shortest and longest length (mm), every 1 ms."""
    g = scenario.geometry
    traj = trajectory(scenario.command, g)
    lo, hi = np.full(6, np.inf), np.full(6, -np.inf)
    rate, accel = np.zeros(6), np.zeros(6)
    short, long_ = np.full(6, np.inf), np.full(6, -np.inf)
    for _, q, qd, qdd in command_chunks(traj, scenario.duration, WORKSPACE_CHECK_STEP):
        offset = q - g.home_pose
        lo, hi = np.minimum(lo, offset.min(axis=0)), np.maximum(hi, offset.max(axis=0))
        rate = np.maximum(rate, np.abs(qd).max(axis=0))
        accel = np.maximum(accel, np.abs(qdd).max(axis=0))
        lengths = inverse_kinematics(g, q)
        short, long_ = np.minimum(short, lengths.min(axis=0)), np.maximum(long_, lengths.max(0))
    units = ("mm", "mm", "mm", "deg", "deg", "deg")
    return {
        "axes": {
            a: {
                "unit": units[k],
                "min": float(lo[k] * TO_UNITS[k]),
                "max": float(hi[k] * TO_UNITS[k]),
                "peak_rate": float(rate[k] * TO_UNITS[k]),
                "peak_acceleration": float(accel[k] * TO_UNITS[k]),
            }
            for k, a in enumerate(AXES)
        },
        "legs_mm": {
            "shortest": [float(v * 1e3) for v in short],
            "longest": [float(v * 1e3) for v in long_],
            "stroke": [g.stroke_min * 1e3, g.stroke_max * 1e3],
        },
    }


def statistics_table(stats: dict) -> str:
    """The statistics as a short Markdown table."""
    lines = [
        "| axis | min | max | peak rate (/s) | peak acceleration (/s^2) |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for a, r in stats["axes"].items():
        lines.append(
            f"| {a} ({r['unit']}) | {r['min']:.3f} | {r['max']:.3f} | {r['peak_rate']:.3f} | "
            f"{r['peak_acceleration']:.2f} |"
        )
    legs = stats["legs_mm"]
    lines.append("")
    lines.append(
        "legs (mm): shortest "
        + " ".join(f"{v:.1f}" for v in legs["shortest"])
        + "; longest "
        + " ".join(f"{v:.1f}" for v in legs["longest"])
        + f"; stroke {legs['stroke'][0]:g}-{legs['stroke'][1]:g}"
    )
    return "\n".join(lines)


def _figure(scenario, margins: dict) -> plt.Figure:
    g = scenario.geometry
    traj = trajectory(scenario.command, g)
    step = max(WORKSPACE_CHECK_STEP, scenario.duration / PLOT_SAMPLES)
    t = np.append(np.arange(0.0, scenario.duration, step), scenario.duration)
    q, qd, qdd = traj.evaluate(t)
    friction = scenario.plant.friction
    forces = required_forces(
        g,
        q,
        qd,
        qdd,
        friction.coulomb if friction.enabled else None,
        friction.viscous if friction.enabled else None,
    )
    lengths = inverse_kinematics(g, q) * 1e3
    fig, axes = plt.subplots(4, 2, figsize=(12, 11), sharex=True, layout="constrained")
    rows = (
        ((q - g.home_pose) * TO_UNITS, "offset from home", ("mm", "deg")),
        (qd * TO_UNITS, "rate", ("mm/s", "deg/s")),
        (qdd * TO_UNITS, "acceleration", ("mm/s^2", "deg/s^2")),
    )
    for row, (values, what, units) in enumerate(rows):
        for col, (first, unit) in enumerate(zip((0, 3), units)):
            ax = axes[row, col]
            for k in range(first, first + 3):
                ax.plot(t, values[:, k], lw=0.9, label=AXES[k])
            ax.set_ylabel(f"{what} ({unit})")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
    axes[0, 0].set_title("command: translations", fontsize=10)
    axes[0, 1].set_title("command: rotations", fontsize=10)
    ax = axes[3, 0]
    for i in range(6):
        ax.plot(t, lengths[:, i], lw=0.9, label=f"leg {i + 1}")
    for bound in g.stroke:
        ax.axhline(bound * 1e3, color="r", ls="--", lw=1)
    least = margins["stroke_margin_mm"]["least"]
    ax.set_title(f"leg lengths, the stroke dashed\n(least margin {least:.1f} mm)", fontsize=9)
    ax.set_ylabel("length (mm)")
    ax.legend(fontsize=7, ncol=3, loc="upper right")
    ax = axes[3, 1]
    for i in range(6):
        ax.plot(t, forces[:, i], lw=0.9, label=f"leg {i + 1}")
    limit = g.cylinder.effort_limit
    peak = float(np.nanmax(np.abs(forces))) if np.isfinite(forces).any() else limit
    if 1.3 * peak >= limit:
        for bound in (-limit, limit):
            ax.axhline(bound, color="r", ls="--", lw=1)
        ax.set_ylim(-1.1 * limit, 1.1 * limit)
    headroom = margins["force_headroom_n"]["least"]
    ax.set_title(
        f"cylinder forces: the plate's nominal dynamics + friction\n"
        f"(limit +/-{limit:g} N, least headroom {headroom:.0f} N)",
        fontsize=9,
    )
    ax.set_ylabel("force (N)")
    for ax in axes[3]:
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{scenario.name}: the command before any run", fontsize=11)
    return fig


def preview_command(scenario, out_dir=None) -> dict:
    """The statistics and margins of ``scenario``'s command (and, with ``out_dir``, the
    figure ``trajectory.png`` and ``trajectory.json`` written there); returns the preview
    with ``text``, its table."""
    stats = command_statistics(scenario)
    margins = scenario_margins(scenario)
    preview = {"scenario": scenario.name, **stats, "command_margins": margins}
    text = statistics_table(stats) + "\n" + margins_table(margins)
    if out_dir is not None:
        with report_folder(out_dir, MANIFEST) as write:
            buffer = io.BytesIO()
            fig = _figure(scenario, margins)
            fig.savefig(buffer, format="png", dpi=DPI)
            plt.close(fig)
            write("trajectory.png", buffer.getvalue())
            preview["files"] = ["trajectory.png"]
            write(MANIFEST, json.dumps(preview, indent=2) + "\n")
    return {**preview, "text": text}
