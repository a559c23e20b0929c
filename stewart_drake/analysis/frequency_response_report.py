"""``stewart-drake freqresp``: the closed loop's frequency responses per task axis and
controller, as JSON, CSV, a Markdown report and one Bode figure per axis
(docs/frequency_response.md).

:func:`write_frequency_response` plans the runs (:func:`.frequency_response_runs
.plan_tasks`: every check before any run), runs them on the Dask runner, reads the
metrics off each response (:func:`.frequency_response.response_metrics`) and writes into
``out_dir``:

- ``frequency_response.json``: the assumptions (operating point, amplitudes, band, lines,
  periods, coherence threshold), every run's status, every response line by line and its
  metrics; it is the folder's manifest;
- ``frequency_response.csv``: one row per axis, controller, response and line;
- ``metrics.csv``: one row per axis, controller and response;
- ``report.md``: the tables of bandwidth, resonance peak, phase at 1 Hz and low-frequency
  magnitude per axis and controller, and the assumptions;
- ``bode_<axis>.<format>``: per axis, the three responses of every controller overlaid
  (magnitude, phase, coherence).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from stewart_drake.analysis.frequency_response import (  # noqa: E402
    BANDWIDTH_LEVEL_DB,
    response_metrics,
)
from stewart_drake.analysis.frequency_response_runs import (  # noqa: E402
    REPORT_UNITS,
    TRANSFER_BY_NAME,
    TRANSFERS,
    ExcitationPlan,
    measure,
    operating_point_of,
    plan_tasks,
)
from stewart_drake.analysis.report_folder import report_folder  # noqa: E402
from stewart_drake.digital.gains import PAPER_CONTROLLERS  # noqa: E402
from stewart_drake.experiments.figure_files import (  # noqa: E402
    check_figure_format,
    plain_log_ticks,
    save_figure,
)
from stewart_drake.mechanism.geometry import AXES  # noqa: E402

#: The report's manifest (it names every file the report wrote).
MANIFEST = "frequency_response.json"
FORMAT = "stewart_drake.frequency_response/1"
#: Each controller's colour in the Bode figures (the same in every figure).
COLOURS = {"RNTC": "#1b9e77", "NCFFC": "#d95f02", "PIDFFC": "#7570b3", "PID": "#e7298a"}
#: How a compliance is drawn: SI (m/N, rad/(N m)) times this, in the unit beside it.
COMPLIANCE_SCALE = 1e6
COMPLIANCE_UNITS = ("µm/N", "µm/N", "µm/N", "µrad/(N m)", "µrad/(N m)", "µrad/(N m)")


def default_out_dir(scenario_name: str) -> Path:
    return Path("results") / f"{scenario_name}_freqresp"


def _number(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}g}"


def _bandwidth_text(bandwidth: dict | None) -> str:
    if not bandwidth or bandwidth["hz"] is None:
        return "-"
    sign = {"above": "> ", "below": "< "}.get(bandwidth["bound"], "")
    return f"{sign}{bandwidth['hz']:.3g}"


def collect(results, plan: ExcitationPlan) -> list[dict]:
    """Every response of ``results`` with its metrics, as JSON-ready rows."""
    rows = []
    for result in results:
        for name, response in result.responses.items():
            transfer = TRANSFER_BY_NAME[name]
            rows.append(
                {
                    "axis": result.axis,
                    "controller": result.controller,
                    "transfer": name,
                    "label": transfer.label,
                    "input_unit": response.input_unit,
                    "output_unit": response.output_unit,
                    "metrics": response_metrics(
                        response,
                        threshold=plan.coherence_threshold,
                        phase_frequency=plan.phase_frequency,
                        with_bandwidth=transfer.has_bandwidth,
                    ),
                    "lines": response.to_dict(),
                }
            )
    return rows


def _run_rows(results) -> list[dict]:
    return [
        {
            "axis": r.axis,
            "controller": r.controller,
            "kind": r.kind,
            "status": r.status,
            "message": r.message,
            "wall_time_s": r.wall_time_s,
            "simulated_time_s": r.simulated_time_s,
            "max_force_n": r.max_force_n,
            "saturated_share": r.saturated_share,
        }
        for r in results
    ]


def responses_csv(rows: list[dict], plan: ExcitationPlan) -> str:
    """One row per axis, controller, response and line."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        [
            "axis",
            "controller",
            "response",
            "frequency [Hz]",
            "magnitude",
            "unit",
            "magnitude [dB]",
            "phase [deg]",
            "coherence",
            "random error",
            f"reliable (coherence > {plan.coherence_threshold:g})",
        ]
    )
    for row in rows:
        lines = row["lines"]
        for k, f in enumerate(lines["frequency_hz"]):
            writer.writerow(
                [
                    row["axis"],
                    row["controller"],
                    row["transfer"],
                    repr(f),
                    repr(lines["magnitude"][k]),
                    lines["unit"],
                    repr(lines["magnitude_db"][k]),
                    repr(lines["phase_deg"][k]),
                    repr(lines["coherence"][k]),
                    repr(lines["random_error"][k]),
                    int(lines["coherence"][k] > plan.coherence_threshold),
                ]
            )
    return out.getvalue()


def metrics_csv(rows: list[dict]) -> str:
    """One row per axis, controller and response."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        [
            "axis",
            "controller",
            "response",
            "unit",
            "low-frequency line [Hz]",
            "low-frequency magnitude",
            "low-frequency magnitude [dB]",
            f"bandwidth ({BANDWIDTH_LEVEL_DB:g} dB) [Hz]",
            "bandwidth bound",
            "peak magnitude",
            "peak [dB]",
            "peak frequency [Hz]",
            "phase frequency [Hz]",
            "phase [deg]",
            "reliable lines",
            "lines",
        ]
    )
    for row in rows:
        m, bw = row["metrics"], row["metrics"]["bandwidth"] or {}
        writer.writerow(
            [
                row["axis"],
                row["controller"],
                row["transfer"],
                row["lines"]["unit"],
                m["low_frequency_hz"],
                m["low_frequency_magnitude"],
                m["low_frequency_db"],
                bw.get("hz"),
                bw.get("bound"),
                m["peak"]["magnitude"],
                m["peak"]["db"],
                m["peak"]["hz"],
                m["phase_frequency_hz"],
                m["phase_deg"],
                m["reliable_lines"],
                m["lines"],
            ]
        )
    return out.getvalue()


def _table(rows, transfer: str, axes, controllers, cell) -> list[str]:
    by_key = {(r["axis"], r["controller"]): r for r in rows if r["transfer"] == transfer}
    lines = [
        "| axis | " + " | ".join(controllers) + " |",
        "| --- |" + " ---: |" * len(controllers),
    ]
    for axis in axes:
        cells = [cell(by_key[(axis, c)]) if (axis, c) in by_key else "-" for c in controllers]
        lines.append(f"| {axis} | " + " | ".join(cells) + " |")
    return lines


def report_markdown(summary: dict) -> str:
    """The report's tables (Markdown)."""
    rows, a = summary["responses"], summary["assumptions"]
    axes, controllers = summary["axes"], summary["controllers"]
    point = summary["operating_point"]["offset_from_home"]
    c = a["coherence_threshold"]
    text = [
        f"# Closed-loop frequency response: {summary['scenario']}",
        "",
        "Best linear approximation at the stated amplitudes (docs/frequency_response.md). "
        f"Metrics from the lines whose coherence exceeds {c:g}.",
        "",
        f"- operating point: {summary['operating_point']['label']} (offsets from home: "
        + ", ".join(f"{name} {value:g}" for name, value in point.items())
        + ")",
        f"- reference multisine peak: {a['reference_peak']['translation_mm']:g} mm "
        f"(x, y, z), {a['reference_peak']['rotation_deg']:g} deg (roll, pitch, yaw); "
        f"plate wrench peak: {a['wrench_peak']['force_n']:g} N, "
        f"{a['wrench_peak']['torque_nm']:g} N m; {a['amplitude_spectrum']}",
        f"- band {a['band_hz'][0]:g}-{a['band_hz'][1]:g} Hz, "
        f"{len(a['excited_lines_hz'])} lines on multiples of {a['line_spacing_hz']:.4g} Hz, "
        f"{a['realizations']} realizations ({a['phases']}) x "
        f"{a['analysed_periods_per_realization']} period(s) of {a['period_s']:g} s, "
        f"{a['settle_s']:g} s settling and {a['taper_s']:g} s fade-in each",
        "",
    ]
    sections = [
        (
            "complementary_sensitivity",
            f"Bandwidth ({BANDWIDTH_LEVEL_DB:g} dB) of reference -> pose, Hz",
            lambda r: _bandwidth_text(r["metrics"]["bandwidth"]),
        ),
        (
            "complementary_sensitivity",
            "Resonance peak of reference -> pose, dB at Hz",
            lambda r: (
                f"{_number(r['metrics']['peak']['db'])} at {_number(r['metrics']['peak']['hz'])}"
            ),
        ),
        (
            "complementary_sensitivity",
            f"Phase of reference -> pose at {a['phase_frequency_hz']:g} Hz, deg",
            lambda r: _number(r["metrics"]["phase_deg"]),
        ),
        (
            "complementary_sensitivity",
            "Low-frequency magnitude of reference -> pose, dB at the lowest reliable line",
            lambda r: (
                f"{_number(r['metrics']['low_frequency_db'], 2)} at "
                f"{_number(r['metrics']['low_frequency_hz'])} Hz"
            ),
        ),
        (
            "compliance",
            "Compliance at the lowest reliable line and its peak, µm/N (x, y, z) and "
            "µrad/(N m) (roll, pitch, yaw)",
            lambda r: (
                f"{_number(_scaled(r['metrics']['low_frequency_magnitude']))}; peak "
                f"{_number(_scaled(r['metrics']['peak']['magnitude']))} at "
                f"{_number(r['metrics']['peak']['hz'])} Hz"
            ),
        ),
        (
            "estimator",
            f"Bandwidth ({BANDWIDTH_LEVEL_DB:g} dB) of true -> estimated pose, Hz; its peak, dB",
            lambda r: (
                f"{_bandwidth_text(r['metrics']['bandwidth'])}; "
                f"{_number(r['metrics']['peak']['db'], 2)}"
            ),
        ),
    ]
    for transfer, title, cell in sections:
        text += [f"## {title}", "", *_table(rows, transfer, axes, controllers, cell), ""]
    text += [
        "## Runs",
        "",
        "| axis | controller | input | status | largest cylinder force (N) | saturated samples |",
        "| --- | --- | --- | --- | ---: | ---: |",
    ]
    for run in summary["runs"]:
        share = run["saturated_share"]
        text.append(
            f"| {run['axis']} | {run['controller']} | {run['kind']} | {run['status']} | "
            f"{_number(run['max_force_n'], 4)} | "
            f"{'-' if share is None else f'{100 * share:.2f} %'} |"
        )
    return "\n".join(text) + "\n"


def _scaled(value):
    return None if value is None else value * COMPLIANCE_SCALE


def _row(rows, axis: str, controller: str, transfer: str) -> dict | None:
    return next(
        (
            r
            for r in rows
            if (r["axis"], r["controller"], r["transfer"]) == (axis, controller, transfer)
        ),
        None,
    )


def _draw_response(panels, row: dict, colour, threshold: float) -> float:
    """One controller's response on a column of panels (magnitude, phase, coherence);
    returns its lowest coherence."""
    lines = row["lines"]
    f = np.asarray(lines["frequency_hz"])
    if row["transfer"] == "compliance":
        magnitude = np.asarray(lines["magnitude"]) * COMPLIANCE_SCALE
    else:
        magnitude = np.asarray(lines["magnitude_db"])
    coherence = np.asarray(lines["coherence"])
    good = coherence > threshold
    for ax, y in zip(panels, (magnitude, np.asarray(lines["phase_deg"]), coherence)):
        ax.plot(f, y, "-", color=colour, lw=1.2)
        ax.plot(f[good], y[good], "o", color=colour, ms=3.5)
        ax.plot(f[~good], y[~good], "o", mfc="white", color=colour, ms=3.5)
    bandwidth = row["metrics"]["bandwidth"]
    if bandwidth and bandwidth["bound"] == "within":
        panels[0].axvline(bandwidth["hz"], color=colour, lw=0.8, ls=":")
    return float(np.min(coherence)) if coherence.size else 1.0


def _label_panels(panels, transfer, axis: int, threshold: float, lowest: float) -> None:
    magnitude, phase, coherence = panels
    if transfer.name == "compliance":
        magnitude.set_yscale("log")
        plain_log_ticks(magnitude.yaxis)
        magnitude.set_ylabel(f"|compliance| ({COMPLIANCE_UNITS[axis]})")
    else:
        magnitude.axhline(BANDWIDTH_LEVEL_DB, color="0.4", lw=0.8, ls="--")
        magnitude.axhline(0.0, color="0.7", lw=0.8)
        magnitude.set_ylabel("magnitude (dB)")
    magnitude.set_title(transfer.label, fontsize=10)
    phase.set_ylabel("phase (deg)")
    coherence.axhline(threshold, color="0.4", lw=0.8, ls="--")
    coherence.set_ylabel("coherence")
    coherence.set_ylim(max(0.0, min(threshold - 0.05, lowest - 0.02)), 1.005)
    coherence.set_xlabel("frequency (Hz)")
    for ax in panels:
        ax.set_xscale("log")
        ax.grid(alpha=0.3, which="both")
    plain_log_ticks(coherence.xaxis)


def bode_figure(rows: list[dict], axis: str, controllers, plan: ExcitationPlan, title: str):
    """The three responses of ``axis`` for every controller: magnitude, phase and
    coherence against frequency; unreliable lines as open markers."""
    fig, panels = plt.subplots(
        3,
        len(TRANSFERS),
        figsize=(13, 8.4),
        sharex=True,
        layout="constrained",
        gridspec_kw={"height_ratios": [3, 2, 1.2]},
    )
    threshold = plan.coherence_threshold
    for j, transfer in enumerate(TRANSFERS):
        lowest = 1.0
        for controller in controllers:
            row = _row(rows, axis, controller, transfer.name)
            if row is not None:
                colour = COLOURS.get(controller)
                lowest = min(lowest, _draw_response(panels[:, j], row, colour, threshold))
        _label_panels(panels[:, j], transfer, AXES.index(axis), threshold, lowest)
    handles = [Line2D([], [], color=COLOURS.get(c), marker="o", label=c) for c in controllers]
    handles += [
        Line2D(
            [],
            [],
            color="0.3",
            marker="o",
            mfc="white",
            ls="",
            label=f"coherence below {threshold:g} (left out of the metrics)",
        ),
        Line2D([], [], color="0.4", ls="--", label=f"{BANDWIDTH_LEVEL_DB:g} dB; threshold"),
        Line2D([], [], color="0.4", ls=":", label="bandwidth"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)
    fig.suptitle(title, fontsize=11)
    return fig


def _figure_title(axis: str, summary: dict) -> str:
    a, i = summary["assumptions"], AXES.index(axis)
    peak = (
        f"{a['reference_peak']['translation_mm']:g} mm"
        if i < 3
        else f"{a['reference_peak']['rotation_deg']:g} deg"
    )
    wrench = (
        f"{a['wrench_peak']['force_n']:g} N" if i < 3 else f"{a['wrench_peak']['torque_nm']:g} N m"
    )
    return (
        f"{summary['scenario']}, {axis}: closed-loop frequency response at "
        f"{summary['operating_point']['label']} (multisine peak {peak} on the reference, "
        f"{wrench} on the plate)"
    )


def write_frequency_response(
    scenario,
    out_dir,
    *,
    plan: ExcitationPlan | None = None,
    axes=AXES,
    controllers=PAPER_CONTROLLERS,
    operating_point=None,
    workers: int | None = None,
    scheduler: str | None = None,
    in_process: bool = False,
    figure_format: str = "png",
    on_done=None,
) -> dict:
    """Measure the frequency responses of ``scenario`` (:mod:`.frequency_response_runs`)
    and write the report into ``out_dir`` (module docstring); returns the summary."""
    plan = ExcitationPlan() if plan is None else plan
    check_figure_format(figure_format)
    axes, controllers = list(axes), list(controllers)
    point = operating_point_of(scenario) if operating_point is None else list(operating_point)
    tasks = plan_tasks(scenario, plan, axes, controllers, point)  # every check first
    out_dir = Path(out_dir)
    with report_folder(out_dir, MANIFEST) as write:
        results = measure(
            tasks, workers=workers, scheduler=scheduler, in_process=in_process, on_done=on_done
        )
        rows = collect(results, plan)
        names = ", ".join(
            f"{axis} {v:+g} {unit}" for axis, v, unit in zip(AXES, point, REPORT_UNITS) if v
        )
        assumptions = plan.describe()
        assumptions["line_amplitudes"] = {
            axis: {
                kind: plan.multisines(axis, plan.peak(AXES.index(axis), kind))[0].amplitude
                for kind in ("reference", "wrench")
            }
            for axis in axes
        }
        assumptions["line_amplitude_units"] = "reference: mm or deg; wrench: N or N m"
        assumptions["estimates"] = {
            "complementary_sensitivity": "H1 = S_uy / S_uu, u = q_d (the logged reference), "
            "y = q (the plant's true pose)",
            "compliance": "H1, u = the wrench held on the plate, y = q",
            "estimator": "S_r,q_hat / S_r,q: the reference as the instrument",
            "spectra": "scipy.signal.welch and csd, one period per segment, rectangular "
            "window, no overlap, pooled over the realizations",
        }
        summary = {
            "format": FORMAT,
            "scenario": scenario.name,
            "axes": axes,
            "controllers": controllers,
            "operating_point": {
                "offset_from_home": dict(
                    zip([f"{a} [{u}]" for a, u in zip(AXES, REPORT_UNITS)], point)
                ),
                "label": f"home {names}" if names else "home",
            },
            "assumptions": assumptions,
            "transfers": {
                t.name: {"label": t.label, "run": t.kind, "has_bandwidth": t.has_bandwidth}
                for t in TRANSFERS
            },
            "runs": _run_rows(results),
            "responses": rows,
        }
        files = [
            write("frequency_response.csv", responses_csv(rows, plan)).name,
            write("metrics.csv", metrics_csv(rows)).name,
        ]
        summary["files"] = files
        write("report.md", report_markdown(summary))
        files.append("report.md")
        for axis in axes:
            name = f"bode_{axis}.{figure_format}"
            save_figure(
                bode_figure(rows, axis, controllers, plan, _figure_title(axis, summary)),
                out_dir / name,
            )
            files.append(name)
        write(MANIFEST, json.dumps(_finite(summary), indent=2) + "\n")
    return summary


def _finite(value):
    """``value`` with non-finite floats as None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def summary_table(summary: dict) -> str:
    """The bandwidth table and the low-frequency magnitudes, for the terminal."""
    rows, axes, controllers = summary["responses"], summary["axes"], summary["controllers"]
    lines = [f"bandwidth ({BANDWIDTH_LEVEL_DB:g} dB) of reference -> pose, Hz:"]
    lines += _table(
        rows,
        "complementary_sensitivity",
        axes,
        controllers,
        lambda r: _bandwidth_text(r["metrics"]["bandwidth"]),
    )
    lines += ["", "low-frequency magnitude of reference -> pose, dB (lowest reliable line):"]
    lines += _table(
        rows,
        "complementary_sensitivity",
        axes,
        controllers,
        lambda r: _number(r["metrics"]["low_frequency_db"], 2),
    )
    return "\n".join(lines)
