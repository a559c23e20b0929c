"""The comparison of a calibration study (:mod:`.calibration`): each sample before and
after calibration, per controller (docs/calibration.md, "What calibration buys").

* the fraction of samples meeting the paper's claim for RNTC (Sec. 4.2: max errors below
  0.4 mm and 0.3 deg, :data:`~stewart_drake.experiments.bounds.PAPER_RNTC_BOUNDS`), with
  Wilson 95 % intervals, before and after;
* the paired improvement (before minus after, per sample) of the max errors: its median
  with a distribution-free 95 % interval (order statistics of the sign test), its mean
  with a t interval, the fraction of samples improved;
* the ranking RNTC < NCFFC < PIDFFC after calibration (paired, as in the study's report);
* what the calibrations did: the estimate's static pose error before and after, the
  condition number and the residuals' fit (from each sample's calibration report).

A run that did not complete counts as an infinite error (it meets no bound, improves on
nothing).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from stewart_drake.experiments.bounds import PAPER_RNTC_BOUNDS
from stewart_drake.studies.calibration import CALIBRATED, CALIBRATIONS, CalibrationRecords
from stewart_drake.studies.report import (
    CLAIM,
    METRICS,
    by_sample,
    load_table,
    sample_ids,
    verdict,
)
from stewart_drake.studies.statistics import mean_interval, median_interval, proportion_interval


def _fraction(mask: np.ndarray) -> dict:
    k, n = int(np.sum(mask)), len(mask)
    lo, hi = proportion_interval(k, n)
    return {"count": k, "samples": n, "fraction": k / n if n else math.nan, "ci95": [lo, hi]}


def meeting_bounds(rows: dict, controller: str, samples) -> dict:
    """The fractions of ``samples`` whose max errors meet the paper's bounds: translation,
    rotation, and both."""
    t, r = (by_sample(rows, controller, m, samples) for m in PAPER_RNTC_BOUNDS)
    (tb, rb) = PAPER_RNTC_BOUNDS.values()
    return {
        "translation": _fraction(t <= tb),
        "rotation": _fraction(r <= rb),
        "both": _fraction((t <= tb) & (r <= rb)),
    }


def paired_improvement(before: dict, after: dict, controller: str, metric: str, samples) -> dict:
    """Per sample, before minus after of ``metric`` (positive: calibration helped)."""
    b = by_sample(before, controller, metric, samples)
    a = by_sample(after, controller, metric, samples)
    with np.errstate(invalid="ignore"):
        difference = np.where(np.isinf(a), -np.inf, np.where(np.isinf(b), np.inf, b - a))
        ratio = np.where(
            np.isfinite(a) & np.isfinite(b) & (b > 0), a / np.where(b > 0, b, 1), np.nan
        )
    return {
        "difference": {"median": median_interval(difference), "mean": mean_interval(difference)},
        "ratio_after_to_before": median_interval(ratio[np.isfinite(ratio)]),
        "improved": _fraction(a < b),
        "before": _quantiles(b),
        "after": _quantiles(a),
    }


def _quantiles(values: np.ndarray) -> dict:
    return {f"p{q}": float(np.percentile(values, q, method="inverted_cdf")) for q in (50, 90)} | {
        "max": float(np.max(values))
    }


def calibration_quality(records: dict, samples) -> dict:
    """Medians and maxima over the samples' calibrations (from their reports)."""
    picks = {
        "static_translation_before_mm": (
            "truth",
            "static_pose_error",
            "before",
            "translation_mm",
            "max",
        ),
        "static_translation_after_mm": (
            "truth",
            "static_pose_error",
            "after",
            "translation_mm",
            "max",
        ),
        "static_rotation_before_deg": (
            "truth",
            "static_pose_error",
            "before",
            "rotation_deg",
            "max",
        ),
        "static_rotation_after_deg": (
            "truth",
            "static_pose_error",
            "after",
            "rotation_deg",
            "max",
        ),
        "condition_number": ("identification", "identifiability", "condition_number"),
        "chi_square_p_value": ("identification", "p_value"),
        "joint_error_rms_um": ("truth", "joint_error_um", "rms"),
        "residual_rms_after_um": ("identification", "residuals_um", "after", "rms"),
        "wall_time_s": ("wall_time_s",),
    }
    completed = [records[k] for k in samples if records.get(k, {}).get("status") == "completed"]
    out = {"calibrated": len(completed), "samples": len(samples)}
    for name, path in picks.items():
        values = []
        for record in completed:
            value = record["report"]
            for key in path:
                value = value[key]
            values.append(float(value))
        out[name] = (
            {
                "median": float(np.median(values)),
                "min": float(np.min(values)),
                "max": float(np.max(values)),
            }
            if values
            else {}
        )
    return out


def summarize_calibration_study(out_dir) -> dict:
    """Everything :func:`write_calibration_report` shows, as a JSON-ready dict."""
    out_dir = Path(out_dir)
    manifest, before = load_table(out_dir)
    _, after = load_table(out_dir / CALIBRATED)
    samples = np.intersect1d(sample_ids(before), sample_ids(after))
    controllers = list(manifest["controllers"])
    keep = lambda rows: {k: v[np.isin(rows["sample"], samples)] for k, v in rows.items()}  # noqa: E731
    before, after = keep(before), keep(after)
    records = CalibrationRecords(out_dir / CALIBRATED / CALIBRATIONS).all()
    claim = [c for c in CLAIM if c in controllers]
    return {
        "name": manifest.get("name"),
        "seed": manifest.get("seed"),
        "samples": int(len(samples)),
        "controllers": controllers,
        "bounds": dict(PAPER_RNTC_BOUNDS),
        "meeting_bounds": {
            c: {
                "before": meeting_bounds(before, c, samples),
                "after": meeting_bounds(after, c, samples),
            }
            for c in controllers
        },
        "improvement": {
            c: {m: paired_improvement(before, after, c, m, samples) for m in PAPER_RNTC_BOUNDS}
            for c in controllers
        },
        "ranking": {
            phase: {m: verdict(rows, m, claim) for m in PAPER_RNTC_BOUNDS}
            for phase, rows in (("before", before), ("after", after))
        }
        if len(claim) >= 2
        else {},
        "calibration": calibration_quality(records, [int(s) for s in samples]),
        "settings": next(iter(records.values()), {}).get("report", {}).get("settings", {}),
    }


def plot_paired(before: dict, after: dict, controllers, samples, path: Path) -> None:
    """Per controller, each sample's max error after calibration against before, with the
    paper's bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        2, len(controllers), figsize=(4.2 * len(controllers), 7.5), squeeze=False
    )
    for col, c in enumerate(controllers):
        for row, (metric, bound) in enumerate(PAPER_RNTC_BOUNDS.items()):
            ax = axes[row][col]
            b, a = by_sample(before, c, metric, samples), by_sample(after, c, metric, samples)
            ok = np.isfinite(a) & np.isfinite(b)
            ax.scatter(b[ok], a[ok], s=14, alpha=0.7)
            top = (
                max(float(np.max(b[ok], initial=bound)), float(np.max(a[ok], initial=bound))) * 1.1
            )
            ax.plot([0, top], [0, top], "k--", lw=0.7, label="no change")
            ax.axhline(bound, color="tab:red", lw=0.8, label=f"paper's bound {bound:g}")
            ax.axvline(bound, color="tab:red", lw=0.8, ls=":")
            ax.set_xlim(0, top)
            ax.set_ylim(0, top)
            label, unit = METRICS[metric]
            ax.set_xlabel(f"before calibration ({unit})")
            ax.set_ylabel(f"after ({unit})")
            ax.set_title(f"{c}: {label}", fontsize=10)
            ax.grid(alpha=0.3)
            if row == col == 0:
                ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_calibration_report(out_dir) -> dict:
    """Write ``calibration.json``, ``calibration.md`` and ``calibration_paired.png``."""
    out_dir = Path(out_dir)
    report = summarize_calibration_study(out_dir)
    _, before = load_table(out_dir)
    _, after = load_table(out_dir / CALIBRATED)
    samples = np.intersect1d(sample_ids(before), sample_ids(after))
    plot_paired(before, after, report["controllers"], samples, out_dir / "calibration_paired.png")
    report["figures"] = ["calibration_paired.png"]
    (out_dir / "calibration.json").write_text(json.dumps(report, indent=2) + "\n")
    (out_dir / "calibration.md").write_text(markdown(report))
    return report


def _pct(f: dict) -> str:
    lo, hi = f["ci95"]
    share = f"{100 * f['fraction']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
    return f"{share} ({f['count']}/{f['samples']})"


def _interval(x: dict, key: str, digits: int = 3) -> str:
    lo, hi = x["ci95"]
    return f"{x[key]:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]"


def markdown(report: dict) -> str:
    """``calibration.md``: the comparison for a reader."""
    tb, rb = report["bounds"].values()
    q = report["calibration"]
    lines = [
        f"# Study `{report['name']}`: before and after kinematic calibration",
        "",
        f"{report['samples']} samples (seed {report['seed']}), each run under "
        f"{', '.join(report['controllers'])} on its own plant, then calibrated in the twin "
        f"({report['settings'].get('poses', '?')} poses, {report['settings'].get('design', '?')}) "
        "and run again with what the calibration found (the same plant). "
        f"{q['calibrated']} of {q['samples']} samples calibrated. Intervals: 95 %.",
        "",
        f"## Meeting the paper's bounds (max errors <= {tb:g} mm and <= {rb:g} deg)",
        "",
        "| controller | translation before | after | rotation before | after "
        "| both before | after |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for c, m in report["meeting_bounds"].items():
        cells = [
            _pct(m[phase][kind])
            for kind in ("translation", "rotation", "both")
            for phase in ("before", "after")
        ]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Paired improvement (before minus after, per sample)",
        "",
        "| controller | metric | median before -> after | median improvement [CI] | mean [CI] "
        "| median ratio after/before [CI] | samples improved |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for c, metrics in report["improvement"].items():
        for metric, x in metrics.items():
            label, unit = METRICS[metric]
            lines.append(
                f"| {c} | {label} ({unit}) | "
                f"{x['before']['p50']:.3g} -> {x['after']['p50']:.3g} | "
                f"{_interval(x['difference']['median'], 'median')} | "
                f"{_interval(x['difference']['mean'], 'mean')} | "
                f"{_interval(x['ratio_after_to_before'], 'median')} | {_pct(x['improved'])} |"
            )
    if report["ranking"]:
        first = report["ranking"]["after"]["max_translation_mm"]
        lines += [
            "",
            f"## The ranking {first['order']}, paired per sample",
            "",
            "| metric | before | after |",
            "| --- | ---: | ---: |",
        ]
        for metric in report["ranking"]["after"]:
            lines.append(
                f"| {METRICS[metric][0]} | {_pct(report['ranking']['before'][metric])} | "
                f"{_pct(report['ranking']['after'][metric])} |"
            )
    lines += [
        "",
        "![paired](calibration_paired.png)",
        "",
        "## The calibrations (median, range over the samples)",
        "",
        "| quantity | median | min | max |",
        "| --- | ---: | ---: | ---: |",
    ]
    for name, v in q.items():
        if isinstance(v, dict) and v:
            lines.append(f"| {name} | {v['median']:.4g} | {v['min']:.4g} | {v['max']:.4g} |")
    lines += [
        "",
        "The static pose errors are the twin's: the estimate's error at rest, over test poses, "
        "with exact readings of the plant (docs/calibration.md). The study's own report "
        "(`report.md`) and the report after calibration (`calibrated/report.md`) give the "
        "full distributions.",
        "",
    ]
    return "\n".join(lines)


def console_summary(report: dict) -> str:
    """A few lines for the terminal: per controller the share meeting both bounds and the
    median max translation error, before and after."""
    lines = []
    for c in report["controllers"]:
        both = report["meeting_bounds"][c]
        x = report["improvement"][c]["max_translation_mm"]
        lines.append(
            f"  {c}: meets {report['bounds']['max_translation_mm']:g} mm / "
            f"{report['bounds']['max_rotation_deg']:g} deg in {_pct(both['before']['both'])} "
            f"-> {_pct(both['after']['both'])} of samples; median max translation "
            f"{x['before']['p50']:.3g} -> {x['after']['p50']:.3g} mm"
        )
    return "\n".join(lines)
