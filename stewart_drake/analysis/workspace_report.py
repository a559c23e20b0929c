"""``stewart-drake workspace``: the platform's reachable workspace, cond(J) and force
capability, as a JSON summary and PNG maps (docs/workspace.md).

- the range along each task axis alone from home, with the constraint that ends it, and the
  same with the stroke alone (the pure-heave range beside its closed form
  ``z = sqrt(l^2 - r^2)``, r the legs' horizontal offset at level orientation);
- x-y slices at several heights (level plate) and roll-pitch slices at several yaws (plate
  centred at home height): where each pose is reachable or which constraint it breaks,
  cond(J) and the payload the plate holds there;
- the worst cond(J) and the least payload over the slices' reachable points and over random
  reachable poses in the box of the axis ranges.

The mathematics is :mod:`stewart_drake.mechanism.workspace`; this module chooses the slices,
draws them and writes the folder.
"""

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from stewart_drake.analysis.report_folder import report_folder  # noqa: E402
from stewart_drake.framework.errors import require  # noqa: E402
from stewart_drake.mechanism.geometry import AXES, PlatformGeometry  # noqa: E402
from stewart_drake.mechanism.workspace import (  # noqa: E402
    CONSTRAINTS,
    SEVERAL,
    Slice,
    WorkspaceLimits,
    axis_ranges,
    condition_numbers,
    evaluate_poses,
    force_capability,
    slice_map,
)

#: The report's manifest (it names every file the report wrote).
MANIFEST = "workspace.json"
#: SI -> report units per task axis (mm, deg).
TO_UNITS = np.array([1e3, 1e3, 1e3, 180 / math.pi, 180 / math.pi, 180 / math.pi])
UNITS = ("mm", "mm", "mm", "deg", "deg", "deg")
#: Random poses in the box of the axis ranges for the worst cond(J) and least payload.
RANDOM_POSES = 20_000
SEED = 17
DPI = 110
#: What an unreachable pose breaks, in the figures' legend (CONSTRAINTS' order).
REGION_LABELS = (
    "leg out of its stroke",
    "universal joint angle",
    "spherical joint angle",
    "legs collide",
    "singular (cond(J) too large)",
)
#: Colours of the reachable region, of each constraint (CONSTRAINTS' order) alone, and of
#: poses that break several.
REGION_COLOURS = ("#d9f0d3", "#fdb863", "#b2abd2", "#5e3c99", "#e66101", "#404040", "#8c8c8c")


@dataclass
class WorkspaceStudy:
    """Everything the report shows (SI inside; :attr:`summary` in mm, deg, N, kg)."""

    geometry: PlatformGeometry
    limits: WorkspaceLimits
    ranges: dict
    stroke_ranges: dict
    translation: list[Slice] = field(repr=False)
    orientation: list[Slice] = field(repr=False)
    heights_mm: list[float] = field(default_factory=list)
    yaws_deg: list[float] = field(default_factory=list)
    summary: dict = field(default_factory=dict)


def _rounded(values, step: float) -> list[float]:
    return [step * round(v / step) for v in values]


def study_workspace(
    geometry: PlatformGeometry,
    *,
    points: int = 81,
    heights_mm=None,
    yaws_deg=None,
    limits: WorkspaceLimits | None = None,
) -> WorkspaceStudy:
    """Compute the report's numbers and slices. ``heights_mm``: the x-y slices' heights as
    offsets from home (default: five across 80 % of the heave range); ``yaws_deg``: the
    roll-pitch slices' yaws (default: -1/2, 0, +1/2 of the yaw range); ``points`` per side
    of each slice's grid."""
    require(isinstance(points, int) and points >= 11, "--points", points, "an integer >= 11")
    limits = WorkspaceLimits.of(geometry) if limits is None else limits
    home = geometry.home_pose
    ranges = axis_ranges(geometry, limits)
    stroke_ranges = axis_ranges(geometry, WorkspaceLimits.stroke_only(geometry))
    z_lo, z_hi = ranges["z"][0], ranges["z"][1]
    if heights_mm is None:
        heights_mm = _rounded(
            np.array([0.8 * z_lo, 0.4 * z_lo, 0, 0.4 * z_hi, 0.8 * z_hi]) * 1e3, 1.0
        )
    if yaws_deg is None:
        yaw = math.degrees(min(-ranges["yaw"][0], ranges["yaw"][1]))
        yaws_deg = _rounded([-yaw / 2, 0.0, yaw / 2], 1.0)
    xy = 1.15 * max(abs(v) for axis in ("x", "y") for v in stroke_ranges[axis][:2])
    rp = 1.15 * max(abs(v) for axis in ("roll", "pitch") for v in stroke_ranges[axis][:2])
    translation = []
    for h in heights_mm:
        center = home + np.array([0, 0, h * 1e-3, 0, 0, 0])
        translation.append(slice_map(geometry, limits, center, (0, 1), (xy, xy), points))
    orientation = []
    for yaw in yaws_deg:
        center = home + np.array([0, 0, 0, 0, 0, math.radians(yaw)])
        orientation.append(slice_map(geometry, limits, center, (3, 4), (rp, rp), points))
    study = WorkspaceStudy(
        geometry,
        limits,
        ranges,
        stroke_ranges,
        translation,
        orientation,
        [float(h) for h in heights_mm],
        [float(y) for y in yaws_deg],
    )
    study.summary = _summary(study)
    return study


def _range_entry(found, k: int) -> dict:
    minus, plus, why_minus, why_plus = found
    return {
        "minus": float(minus * TO_UNITS[k]),
        "plus": float(plus * TO_UNITS[k]),
        "unit": UNITS[k],
        "limited_by": {"minus": why_minus, "plus": why_plus},
    }


def _random_poses(study: WorkspaceStudy) -> np.ndarray:
    rng = np.random.default_rng(SEED)
    lo = np.array([study.ranges[a][0] for a in AXES])
    hi = np.array([study.ranges[a][1] for a in AXES])
    return study.geometry.home_pose + rng.uniform(lo, hi, size=(RANDOM_POSES, 6))


def _worst(study: WorkspaceStudy) -> dict:
    """The worst cond(J) and least payload over the slices' reachable points and over
    random reachable poses, with the pose where each is found."""
    g, lim = study.geometry, study.limits
    poses, conditions, payloads = [], [], []
    for s in study.translation + study.orientation:
        ok = s.evaluation.reachable
        poses.append(s.poses.reshape(-1, 6)[ok])
        conditions.append(s.evaluation.condition[ok])
        payloads.append(s.capability.payload[ok])
    sample = _random_poses(study)
    ok = evaluate_poses(g, sample, lim).reachable
    sample = sample[ok]
    poses.append(sample)
    conditions.append(condition_numbers(g, sample))
    payloads.append(force_capability(g, sample, lim.force_limit).payload)
    poses, conditions, payloads = map(np.concatenate, (poses, conditions, payloads))

    def at(k) -> list[float]:
        return [float(v) for v in (poses[k] - g.home_pose) * TO_UNITS]

    kc, kp = int(np.argmax(conditions)), int(np.argmin(payloads))
    return {
        "reachable_random_poses": int(ok.sum()),
        "random_poses": RANDOM_POSES,
        "worst_condition_number": {"value": float(conditions[kc]), "offset_from_home": at(kc)},
        "least_payload_kg": {"value": float(payloads[kp]), "offset_from_home": at(kp)},
    }


def boundary_shares(s: Slice) -> dict:
    """For the unreachable grid points next to a reachable one (4-neighbours): the share
    of them that breaks each constraint (a point may break several)."""
    ok = s.grid(s.evaluation.reachable)
    near = np.zeros_like(ok)
    near[1:, :] |= ok[:-1, :]
    near[:-1, :] |= ok[1:, :]
    near[:, 1:] |= ok[:, :-1]
    near[:, :-1] |= ok[:, 1:]
    edge = (near & ~ok).reshape(-1)
    if not edge.any():
        return {name: 0.0 for name in CONSTRAINTS}
    broken = s.evaluation.violations[edge]
    return {name: float(broken[:, k].mean()) for k, name in enumerate(CONSTRAINTS)}


def _slice_summary(s: Slice, label: str, value: float) -> dict:
    ok = s.evaluation.reachable
    i, j = s.axes
    inside_u = s.u[s.grid(ok).any(axis=0)] * TO_UNITS[i]
    inside_v = s.v[s.grid(ok).any(axis=1)] * TO_UNITS[j]
    cell = (s.u[1] - s.u[0]) * (s.v[1] - s.v[0]) * TO_UNITS[i] * TO_UNITS[j]

    def span(values):
        return [float(values.min()), float(values.max())] if ok.any() else None

    return {
        label: value,
        f"{AXES[i]}_{UNITS[i]}": span(inside_u),
        f"{AXES[j]}_{UNITS[j]}": span(inside_v),
        f"area_{UNITS[i]}2": float(ok.sum() * cell),
        "worst_condition_number": float(s.evaluation.condition[ok].max()) if ok.any() else None,
        "least_payload_kg": float(s.capability.payload[ok].min()) if ok.any() else None,
        "boundary_broken_by": boundary_shares(s),
    }


def _summary(study: WorkspaceStudy) -> dict:
    g, lim = study.geometry, study.limits
    home = g.home_pose
    capability = force_capability(g, home, lim.force_limit)
    offset = float(np.linalg.norm(g.top_points[0, :2] - g.base_points[0, :2]))
    closed = [
        (math.sqrt(length**2 - offset**2) - g.home_height) * 1e3
        for length in (g.stroke_min, g.stroke_max)
    ]
    stroke_z = study.stroke_ranges["z"]
    return {
        "assumptions": [
            "translations at the level orientation, rotations about U's origin at the home "
            "position; roll, pitch, yaw are the Euler angles of docs/paper.md",
            "the joints' angle limits are catalogue values (docs/workspace.md), not the "
            "paper's; the legs are capsules of the cylinders' housing and rod",
            "cond(J) in the task coordinates' m and rad (docs/paper.md, 'Kinematics')",
            "payload: held level with its centre of mass at U's origin, the legs' weight left out",
        ],
        "limits": lim.describe(),
        "home": {
            "height_mm": g.home_height * 1e3,
            "condition_number": float(condition_numbers(g, home)[0]),
            "condition_number_rotations_as_arc_length": float(
                condition_numbers(g, home, length_scale=g.top_radius)[0]
            ),
            "force_capability": {
                **{
                    f"{a}_{'n' if k < 3 else 'nm'}": float(capability.per_axis[0, k])
                    for k, a in enumerate(AXES)
                },
                "force_in_every_direction_n": float(capability.force[0]),
                "moment_in_every_direction_nm": float(capability.moment[0]),
            },
            "payload_kg": float(capability.payload[0]),
        },
        "axis_ranges": {a: _range_entry(study.ranges[a], k) for k, a in enumerate(AXES)},
        "axis_ranges_stroke_only": {
            a: _range_entry(study.stroke_ranges[a], k) for k, a in enumerate(AXES)
        },
        "pure_heave_stroke_only_mm": {
            "computed": [stroke_z[0] * 1e3, stroke_z[1] * 1e3],
            "closed_form": closed,
        },
        "translation_slices": [
            _slice_summary(s, "z_offset_mm", h)
            for s, h in zip(study.translation, study.heights_mm)
        ],
        "orientation_slices": [
            _slice_summary(s, "yaw_deg", y) for s, y in zip(study.orientation, study.yaws_deg)
        ],
        **_worst(study),
    }


# ------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------
def _slices_figure(slices: list[Slice], title: str, titles: list[str]) -> plt.Figure:
    """Three rows per slice: what limits each pose, cond(J) and the payload (kg); one
    colour scale per row, shared by the slices; the reachable region's edge in black."""
    n = len(slices)
    fig = plt.figure(figsize=(3.0 * n + 1.0, 10.0), layout="constrained")
    grid = fig.add_gridspec(3, n + 1, width_ratios=[1.0] * n + [0.07])
    axes = np.array([[fig.add_subplot(grid[r, c]) for c in range(n)] for r in range(3)])
    reachable = [s.evaluation.reachable for s in slices]
    conds = np.concatenate([s.evaluation.condition[ok] for s, ok in zip(slices, reachable)])
    loads = np.concatenate([s.capability.payload[ok] for s, ok in zip(slices, reachable)])
    rows = (
        ("what limits the pose", ListedColormap(REGION_COLOURS), (-0.5, SEVERAL + 1.5)),
        ("cond(J)", "viridis", (conds.min(), conds.max()) if conds.size else (0, 1)),
        ("payload (kg)", "magma", (loads.min(), loads.max()) if loads.size else (0, 1)),
    )
    images = []
    for col, (s, ok, panel_title) in enumerate(zip(slices, reachable, titles)):
        i, j = s.axes
        u, v = s.u * TO_UNITS[i], s.v * TO_UNITS[j]
        values = (
            s.grid(s.evaluation.limited_by + 1),
            np.ma.masked_where(~s.grid(ok), s.grid(s.evaluation.condition)),
            np.ma.masked_where(~s.grid(ok), s.grid(s.capability.payload)),
        )
        images = []
        for row, (ax, value, (_, cmap, (lo, hi))) in enumerate(zip(axes[:, col], values, rows)):
            images.append(
                ax.imshow(
                    value,
                    origin="lower",
                    extent=[u[0], u[-1], v[0], v[-1]],
                    cmap=cmap,
                    vmin=lo,
                    vmax=hi,
                    interpolation="nearest",
                )
            )
            ax.set_facecolor("0.85")
            if ok.any() and not ok.all():
                ax.contour(u, v, s.grid(ok).astype(float), [0.5], colors="k", linewidths=0.8)
            ax.plot(0, 0, "k+", ms=9, mew=1.5)
            ax.set_title(panel_title, fontsize=9)
            ax.set_xlabel(f"{AXES[i]} ({UNITS[i]})", fontsize=9)
            if col == 0:
                ax.set_ylabel(f"{rows[row][0]}\n{AXES[j]} ({UNITS[j]})", fontsize=9)
            ax.tick_params(labelsize=8)
    fig.add_subplot(grid[0, n]).axis("off")
    labels = ["reachable", *REGION_LABELS, "several of these"]
    fig.legend(
        handles=[Patch(color=c, label=t) for c, t in zip(REGION_COLOURS, labels)],
        loc="outside lower center",
        ncol=len(labels),
        fontsize=8,
        frameon=False,
    )
    for row in (1, 2):
        fig.colorbar(images[row], cax=fig.add_subplot(grid[row, n]), label=rows[row][0])
    fig.suptitle(title, fontsize=11)
    return fig


def _ranges_figure(study: WorkspaceStudy) -> plt.Figure:
    """The range along each axis from home (all limits, and the stroke alone behind)."""
    fig, panels = plt.subplots(1, 2, figsize=(12, 4.4), layout="constrained")
    for panel, axes_k, unit in ((panels[0], (0, 1, 2), "mm"), (panels[1], (3, 4, 5), "deg")):
        for row, k in enumerate(axes_k):
            a, y = AXES[k], 1.5 * row
            s_lo, s_hi = (v * TO_UNITS[k] for v in study.stroke_ranges[a][:2])
            lo, hi, why_lo, why_hi = study.ranges[a]
            lo, hi = lo * TO_UNITS[k], hi * TO_UNITS[k]
            panel.barh(y, s_hi - s_lo, left=s_lo, color="0.85", height=0.6)
            panel.barh(y, hi - lo, left=lo, color="#4c72b0", height=0.35)
            for x, why, side in ((lo, why_lo, "right"), (hi, why_hi, "left")):
                panel.annotate(
                    f"{x:+.1f} {unit}\n({why})",
                    (x, y + 0.3),
                    xytext=(0, 2),
                    textcoords="offset points",
                    ha=side,
                    va="bottom",
                    fontsize=7,
                )
        panel.set_yticks([0.0, 1.5, 3.0], [AXES[k] for k in axes_k])
        panel.axvline(0, color="k", lw=0.8)
        panel.set_xlabel(f"offset from home ({unit})")
        panel.set_ylim(-0.6, 4.1)
        panel.margins(x=0.3)
        panel.grid(axis="x", alpha=0.3)
    handles = [
        Patch(color="#4c72b0", label="every limit"),
        Patch(color="0.85", label="stroke alone"),
    ]
    panels[1].legend(handles=handles, loc="lower right", fontsize=8)
    fig.suptitle("Range along each axis alone from home", fontsize=11)
    return fig


def _save(fig, write, name: str) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    write(name, buffer.getvalue())
    return name


def write_workspace_report(
    geometry: PlatformGeometry, out_dir, *, scenario_name: str = "", **options
) -> dict:
    """Compute (:func:`study_workspace`) and write ``workspace.json`` and the PNGs into
    ``out_dir``; returns the summary (with ``files``)."""
    study = study_workspace(geometry, **options)
    home_z = geometry.home_height * 1e3
    with report_folder(out_dir, MANIFEST) as write:
        files = [
            _save(
                _slices_figure(
                    study.translation,
                    "Translational workspace at level orientation (x-y slices)",
                    [f"z = home {h:+.0f} mm ({home_z + h:.0f} mm)" for h in study.heights_mm],
                ),
                write,
                "translational_workspace.png",
            ),
            _save(
                _slices_figure(
                    study.orientation,
                    "Orientation workspace at the home position (roll-pitch slices)",
                    [f"yaw = {y:+.0f} deg" for y in study.yaws_deg],
                ),
                write,
                "orientation_workspace.png",
            ),
            _save(_ranges_figure(study), write, "axis_ranges.png"),
        ]
        summary = {"scenario": scenario_name, **study.summary, "files": files}
        write(MANIFEST, json.dumps(summary, indent=2) + "\n")
    return summary


def summary_table(summary: dict) -> str:
    """The headline numbers as a short Markdown table."""
    lines = ["| axis | minus | plus | limited by (minus / plus) |", "| --- | ---: | ---: | --- |"]
    for a, r in summary["axis_ranges"].items():
        lines.append(
            f"| {a} ({r['unit']}) | {r['minus']:.1f} | {r['plus']:.1f} | "
            f"{r['limited_by']['minus']} / {r['limited_by']['plus']} |"
        )
    heave = summary["pure_heave_stroke_only_mm"]
    home = summary["home"]
    lines += [
        "",
        f"pure heave, stroke alone: {heave['computed'][0]:.4f} / +{heave['computed'][1]:.4f} mm "
        f"(closed form {heave['closed_form'][0]:.4f} / +{heave['closed_form'][1]:.4f} mm)",
        f"cond(J) at home {home['condition_number']:.2f}; worst in the workspace "
        f"{summary['worst_condition_number']['value']:.2f}",
        f"payload at home {home['payload_kg']:.0f} kg; least in the workspace "
        f"{summary['least_payload_kg']['value']:.0f} kg",
    ]
    return "\n".join(lines)


def default_out_dir(scenario_name: str) -> Path:
    return Path("results") / f"{scenario_name}_workspace"
