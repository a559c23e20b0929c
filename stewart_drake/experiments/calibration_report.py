"""The report of a calibration (:func:`.calibration.calibrate`): ``calibrated.yaml``,
``calibration.json``, ``calibration.md``, ``residuals.png`` (the leg-length residuals per
leg before and after) and ``design.png`` (the chosen design's singular values against a
random one's). docs/calibration.md reads one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from stewart_drake.experiments.results import write_atomically
from stewart_drake.experiments.scenarios import dump_scenario

#: What ``calibrate --out DIR`` writes, besides the calibration run's folder ``run/``.
OUTPUT_FILES = (
    "calibrated.yaml",
    "calibration.json",
    "calibration.md",
    "residuals.png",
    "design.png",
)
RUN_FOLDER = "run"

#: What every calibration assumes (written into its report).
ASSUMPTIONS = (
    "The base and top frames L and U are the instrument's: its frame registered to the "
    "base, its target's to the plate (left free, either registration is a 6-dimensional "
    "null space together with the joints, docs/calibration.md).",
    "Each encoder is homed to the geometry's home length; its zero offset and bias are one "
    "parameter (no measurement separates them); scale errors are identified only when "
    "asked (--scale-errors).",
    "The instrument's noise is Gaussian, independent per pose and axis (position, and "
    "orientation as a small rotation in its frame); the encoders' is their noise and "
    "quantisation, averaged over the samples of each hold.",
    "The plate is measured at rest: the true pose and the readings are averaged over the "
    "same samples at the end of each hold; the legs' compliance under the static load "
    "(about 1 um) is absorbed into the identified joints.",
    "The pose errors against the truth (the twin's privilege) are those of an estimator "
    "solving the forward kinematics of exact readings, at test poses drawn in the same "
    "workspace box as the candidates.",
)


def write_report(outcome, folder) -> dict:
    """Write every file of :data:`OUTPUT_FILES` into ``folder``; returns the
    report's dict (``calibration.json``)."""
    folder = Path(folder)
    report = dict(outcome.report)
    report["assumptions"] = list(ASSUMPTIONS)
    report["files"] = list(OUTPUT_FILES) + [RUN_FOLDER]
    write_scenario(
        folder / "calibrated.yaml",
        outcome.calibrated,
        f"{outcome.scenario.name!r} calibrated by `stewart-drake calibrate` "
        f"({report['design']['chosen']['poses']} poses, {report['design']['chosen']['method']}):"
        "\nthe geometry's joint corrections and the estimator's encoder calibration are the "
        "identified ones;\nplant.calibration is re-expressed so that the plant's true joints "
        "are unchanged.",
    )
    plot_residuals(outcome.result, folder / "residuals.png")
    plot_design(outcome, folder / "design.png")
    write_atomically(folder / "calibration.json", json.dumps(report, indent=2) + "\n")
    write_atomically(folder / "calibration.md", markdown(report))
    return report


def write_scenario(path: Path, scenario, header: str = "") -> None:
    """A scenario file (``dump_scenario``) with a comment ``header``."""
    text = "".join(f"# {line}\n" for line in header.splitlines()) + dump_scenario(scenario)
    write_atomically(path, text)


def plot_residuals(result, path: Path) -> None:
    """Leg-length residuals (measured minus predicted reading) per leg, before and after."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, (title, residuals) in zip(
        axes,
        (("before (known geometry)", result.residuals_before), ("after", result.residuals_after)),
    ):
        values = residuals * 1e6
        ax.boxplot([values[:, i] for i in range(values.shape[1])], whis=(0, 100))
        for i in range(values.shape[1]):
            ax.plot(np.full(len(values), i + 1) + 0.15, values[:, i], ".", ms=3, alpha=0.5)
        ax.axhline(0.0, color="k", lw=0.6)
        rms = np.sqrt(np.mean(values**2))
        ax.set_title(f"residuals {title}: RMS {rms:.3g} um")
        ax.set_xlabel("leg")
        ax.set_ylabel("measured - predicted reading (um)")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_design(outcome, path: Path) -> None:
    """Singular values of the column-scaled whitened Jacobian: chosen against random."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for d in (outcome.design, outcome.random_design):
        s = d.identifiability.singular_values
        ax.semilogy(
            np.arange(1, len(s) + 1),
            s,
            "o-",
            ms=3,
            label=f"{d.method}: condition number {d.identifiability.condition_number:.3g}",
        )
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (column-scaled, whitened)")
    ax.set_title(f"{len(outcome.design.poses)} poses: the design's singular values")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _stats_row(label: str, values: dict, digits: int = 4) -> str:
    return f"| {label} | {values['rms']:.{digits}g} | {values['max']:.{digits}g} |"


def markdown(report: dict) -> str:
    """``calibration.md``: the report for a reader."""
    d, ident = report["design"], report["identification"]
    truth, run = report["truth"], report["run"]
    static, predicted = truth["static_pose_error"], report["predicted_pose_std"]
    lines = [
        f"# Kinematic calibration of `{report['scenario']}`",
        "",
        f"{d['chosen']['poses']} poses ({d['chosen']['method']} design), identified: "
        f"{', '.join(report['free'])} ({ident['identifiability']['parameters']} parameters). "
        f"The calibration run: {run['simulated_time_s']:.1f} s simulated in "
        f"{run['wall_time_s']:.1f} s; {run['samples_per_pose']} samples averaged per pose, the "
        f"plate moving at most {run['max_motion_in_window_um']:.2g} um / "
        f"{run['max_rotation_in_window_arcsec']:.2g} arcsec within a window. "
        f"Whole calibration {report['wall_time_s']:.1f} s.",
        "",
        "## Design (singular values of the column-scaled, whitened identification Jacobian)",
        "",
        "| design | condition number | smallest singular value | log det | joint std RMS (um) "
        "| offset std RMS (um) | predicted pose std max (mm / deg) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name in ("chosen", "random"):
        x = d[name]
        lines.append(
            f"| {x['method']} | {x['condition_number']:.4g} | "
            f"{x['smallest_singular_value']:.3g} | {x['log_det']:.1f} | "
            f"{x['predicted_std']['joint_um']['rms']:.3g} | "
            f"{x['predicted_std']['offset_um']['rms']:.3g} | "
            f"{x['predicted_pose_std']['translation_mm']['max']:.3g} / "
            f"{x['predicted_pose_std']['rotation_deg']['max']:.3g} |"
        )
    weakest = ident["identifiability"]["weakest_directions"]
    null = ident["identifiability"]["null_directions"]
    lines += [
        "",
        "![design](design.png)",
        "",
        "## Identification",
        "",
        f"Condition number at the solution {ident['identifiability']['condition_number']:.4g}; "
        f"unidentifiable directions: {', '.join(n['name'] for n in null) or 'none'}. "
        "The weakest determined directions (parameter components, singular value):",
        "",
        *[f"- `{w['name']}` ({w['singular_value']:.3g})" for w in weakest],
        "",
        f"Whitened residuals: chi-square {ident['chi_square']:.1f} on {ident['dof']} degrees of "
        f"freedom (p = {ident['p_value']:.3g}): "
        + (
            "consistent with the noise model."
            if ident["p_value"] > 0.001
            else "**larger than the noise model explains.**"
        ),
        "",
        "| residuals (um) | RMS | max |",
        "| --- | ---: | ---: |",
        _stats_row("before (known geometry and encoders)", ident["residuals_um"]["before"]),
        _stats_row("after", ident["residuals_um"]["after"]),
        "",
        "![residuals](residuals.png)",
        "",
        "## Against the truth (the twin knows it)",
        "",
        "| quantity | RMS | max |",
        "| --- | ---: | ---: |",
        _stats_row("joint coordinates: identified - true (um)", truth["joint_error_um"]),
        _stats_row("zero offsets: identified - true (um)", truth["offset_error_um"]),
        _stats_row("predicted std of the joints (um)", report["predicted_std"]["joint_um"]),
        *[
            _stats_row(
                f"static pose error {when}, {kind} ({unit})", static[when][f"{kind}_{unit}"]
            )
            for kind, unit in (("translation", "mm"), ("rotation", "deg"))
            for when in ("before", "after")
        ],
        _stats_row("predicted pose std after, translation (mm)", predicted["translation_mm"]),
        "",
        f"Over {truth['test_poses']} test poses. Normalised parameter error "
        f"(theta^ - theta)^T C^-1 (theta^ - theta) = {truth['normalised_error']:.1f} for "
        f"{truth['parameters']} parameters (a chi-square with that many degrees of freedom "
        "if the covariance is right).",
        "",
        "## Assumptions",
        "",
        *[f"- {a}" for a in report["assumptions"]],
        "",
    ]
    return "\n".join(lines)


def console_summary(report: dict) -> str:
    """Two lines for the terminal: the design and residuals, the pose error before/after."""
    d, ident = report["design"], report["identification"]
    static = report["truth"]["static_pose_error"]
    residuals = ident["residuals_um"]
    return (
        f"{report['scenario']}: {d['chosen']['poses']} poses ({d['chosen']['method']}), "
        f"condition number {ident['identifiability']['condition_number']:.4g} (random poses: "
        f"{d['random']['condition_number']:.4g}); residuals RMS "
        f"{residuals['before']['rms']:.3g} -> {residuals['after']['rms']:.3g} um, "
        f"chi-square {ident['chi_square']:.1f} / {ident['dof']} dof\n"
        f"  static pose error (max over {report['truth']['test_poses']} test poses): "
        f"{static['before']['translation_mm']['max']:.3g} -> "
        f"{static['after']['translation_mm']['max']:.3g} mm, "
        f"{static['before']['rotation_deg']['max']:.3g} -> "
        f"{static['after']['rotation_deg']['max']:.3g} deg"
    )
