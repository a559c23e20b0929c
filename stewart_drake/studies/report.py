"""The report of a study (``report.md``, ``report.json``, figures) from its store.

* distributions: per controller, max and RMS translation and rotation errors (box plots
  and empirical CDFs), with p50 / p90 / p99 / max; a run that did not complete counts as
  worse than any that did (its error is +inf in the ranks and the ECDF never reaches 1);
* the paired verdict on the paper's claim (Sec. 5: RNTC < NCFFC < PIDFFC), per sample
  on the same plant, for translation and for rotation, with a Wilson 95 % interval;
* by how much: for each claimed pair, the median paired difference of each error with a
  bootstrap 95 % interval and the Wilcoxon signed-rank p;
* sensitivity: Spearman's rank correlation of every sampled parameter (and of each
  uncertain list's mean and RMS; noise seeds are not parameters) with each controller's
  error and with the paired margins, Holm-adjusted over the parameters, and scatter plots
  of the three strongest;
* the worst samples, with the commands that rerun each as one ``simulate``.

The statistics are scipy's (:mod:`.statistics`; the method: docs/statistics.md).
"""

import json
import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from stewart_drake.experiments.figure_files import (  # noqa: E402
    check_figure_format,
    plain_log_ticks,
    save_figure,
)
from stewart_drake.studies.execution import PARAMETER_PREFIX  # noqa: E402
from stewart_drake.studies.statistics import (  # noqa: E402
    holm,
    paired_difference,
    proportion_interval,
    rank_correlation,
)
from stewart_drake.studies.store import MANIFEST, RUNS  # noqa: E402

METRICS = {  # column -> (label, unit)
    "max_translation_mm": ("max translation error", "mm"),
    "max_rotation_deg": ("max rotation error", "deg"),
    "rms_translation_mm": ("RMS translation error", "mm"),
    "rms_rotation_deg": ("RMS rotation error", "deg"),
}
CLAIM = ("RNTC", "NCFFC", "PIDFFC")  # the paper's ranking, best first
QUANTILES = (50, 90, 99)
WORST = 5
SIGNIFICANCE = 0.05  # an adjusted p below it: not chance among the parameters tried
SENSITIVITY_METRICS = ("max_translation_mm", "max_rotation_deg")
#: How the report's numbers are computed (stated in report.json; docs/statistics.md).
STATISTICS = {
    "interval": "Wilson score 95 % (scipy.stats.binomtest(k, n).proportion_ci('wilson'))",
    "rank_correlation": "Spearman's rho, two-sided p (scipy.stats.spearmanr)",
    "multiple_comparisons": "Holm's step-down adjustment over the parameters of each target",
    "paired_difference": "median of b - a per sample; paired percentile bootstrap 95 % "
    "(scipy.stats.bootstrap, 9999 resamples, seed 0); Wilcoxon signed-rank two-sided p "
    "(scipy.stats.wilcoxon, zero differences left out)",
    "failed_runs": "an infinite error: ranked last; a pair where both failed is left out",
}
_GROUP = re.compile(r"\[[^\]]*\]")
#: Drawn per sample but not a property of the plant: the noise generators' seeds
#: (``uncertainty.resample_noise_seeds``) are no sensitivity parameters.
NOT_PARAMETERS = re.compile(r"(^|\.)seed$")
#: The SI unit of each uncertain field (its dotted key without indices) and of the derived
#: features; "1" for a ratio or a relative error.
PARAMETER_UNITS = {
    "plant.bushing_stiffness": "N/m",
    "plant.bushing_lateral_stiffness": "N/m",
    "plant.bushing_damping": "N s/m",
    "plant.bushing_lateral_damping": "N s/m",
    "plant.discrete_time_step": "s",
    "plant.payload_mass": "kg",
    "plant.payload_height": "m",
    "plant.payload_com_offset": "m",
    "plant.payload_inertia_scale": "1",
    "plant.friction.coulomb": "N",
    "plant.friction.viscous": "N s/m",
    "plant.friction.breakaway_ratio": "1",
    "plant.friction.stribeck_velocity": "m/s",
    "plant.friction.bristle_stiffness": "N/m",
    "plant.friction.bristle_damping": "N s/m",
    "plant.friction.micro_damping_velocity": "m/s",
    "plant.friction.max_relaxation_rate": "1/s",
    "plant.end_stops.stiffness": "N/m",
    "plant.end_stops.damping": "N s/m",
    "plant.brakes.holding_force": "N",
    "plant.brakes.stiffness": "N/m",
    "plant.brakes.damping": "N s/m",
    "plant.brakes.release_rate": "1/s",
    "plant.calibration.base_point_errors": "m",
    "plant.calibration.top_point_errors": "m",
    "plant.model_errors.plate_mass_error": "kg",
    "plant.model_errors.plate_inertia_error": "kg m^2",
    "plant.model_errors.housing_mass": "kg",
    "plant.model_errors.rod_mass": "kg",
    "plant.model_errors.rotor_inertia": "kg m^2",
    "length_sensor.period": "s",
    "length_sensor.resolution": "m",
    "length_sensor.noise_std": "m",
    "length_sensor.zero_offsets": "m",
    "length_sensor.scale_errors": "1",
    "length_sensor.biases": "m",
    "rate_gyro.period": "s",
    "rate_gyro.noise_std": "rad/s",
    "rate_gyro.full_scale": "rad/s",
    "rate_gyro.bits": "1",
    "actuators.gain_errors": "1",
    "actuators.time_constant": "s",
    "actuators.latency_samples": "3 ms samples",
    "derived.static_pose_error_mm": "mm",
    "derived.static_pose_error_deg": "deg",
}


def parameter_unit(name: str) -> str:
    """The unit of a parameter column (``plant.friction.coulomb[3]``, ``...[rms]``):
    :data:`PARAMETER_UNITS` of its key; ``?`` for a field the table does not know."""
    return PARAMETER_UNITS.get(_GROUP.sub("", name), "?")


def parameter_label(name: str) -> str:
    """An axis label: the parameter and its unit (``-`` for a dimensionless one)."""
    unit = parameter_unit(name)
    return f"{name} ({'-' if unit == '1' else unit})"


# -- data -------------------------------------------------------------------------------
def load_table(out_dir, complete_only: bool = True):
    """``(manifest, rows)``: the study's ``study.json`` and its runs as ``{column: numpy
    array}`` (each (sample, controller) pair once; with ``complete_only``, only the
    samples run under every controller, so that a study still running or interrupted
    compares pairs only)."""
    out_dir = Path(out_dir)
    manifest = json.loads((out_dir / MANIFEST).read_text())
    parts = sorted((out_dir / RUNS).glob("part-*.parquet"))
    import pyarrow as pa

    table = pa.concat_tables([pq.read_table(p) for p in parts], promote_options="permissive")
    rows = _columns(table)
    if complete_only:
        counts = {}
        for sample in rows["sample"]:
            counts[int(sample)] = counts.get(int(sample), 0) + 1
        need = len(manifest["controllers"])
        keep = np.array([counts[int(s)] == need for s in rows["sample"]], dtype=bool)
        rows = {k: v[keep] for k, v in rows.items()}
    return manifest, rows


def _columns(table) -> dict:
    out = {}
    seen, keep = set(), []
    samples = table.column("sample").to_pylist()
    controllers = table.column("controller").to_pylist()
    for i, key in enumerate(zip(samples, controllers)):
        if key not in seen:
            seen.add(key)
            keep.append(i)
    for name in table.column_names:
        values = table.column(name).to_pylist()
        values = [values[i] for i in keep]
        out[name] = np.array(
            values, dtype=object if isinstance(values[0] if values else 0.0, str) else float
        )
    out["sample"] = out["sample"].astype(int)
    return out


def by_sample(rows: dict, controller: str, metric: str, samples: np.ndarray) -> np.ndarray:
    """``metric`` of ``controller`` for each of ``samples``; +inf where the run did not
    complete (or is missing)."""
    value = {
        int(s): (v if st == "completed" and math.isfinite(v) else math.inf)
        for s, c, st, v in zip(
            rows["sample"],
            rows["controller"],
            rows["status"],
            rows.get(metric, np.full(len(rows["sample"]), np.nan)),
        )
        if c == controller
    }
    return np.array([value.get(int(s), math.inf) for s in samples])


def parameter_columns(rows: dict) -> dict:
    """Sampled parameters (name -> per-sample array over ``samples(rows)``), with the mean
    and RMS of each uncertain list (``key[mean]``, ``key[rms]``); constant ones and the
    noise seeds (:data:`NOT_PARAMETERS`) left out."""
    samples = sample_ids(rows)
    first = {}
    for i, s in enumerate(rows["sample"]):
        first.setdefault(int(s), i)
    index = np.array([first[int(s)] for s in samples])
    params = {
        name[len(PARAMETER_PREFIX) :]: np.asarray(rows[name][index], dtype=float)
        for name in rows
        if name.startswith(PARAMETER_PREFIX)
        and not NOT_PARAMETERS.search(name[len(PARAMETER_PREFIX) :])
    }
    groups = {}
    for name, values in params.items():
        base = _GROUP.sub("", name) if "[" in name else None
        if base:
            groups.setdefault(base, []).append(values)
    out = {
        k: v
        for k, v in params.items()
        if np.isfinite(v).sum() > 1 and np.ptp(v[np.isfinite(v)]) > 0
    }
    for base, members in groups.items():
        if len(members) > 1:
            stack = np.vstack(members)
            out[f"{base}[mean]"] = stack.mean(axis=0)
            out[f"{base}[rms]"] = np.sqrt((stack**2).mean(axis=0))
    return out


def static_pose_errors(manifest: dict, samples) -> dict:
    """Per sample, what the calibration and encoder errors do to the estimate at rest:
    the pose error of forward kinematics (nominal geometry) of the encoders' readings
    of the plant at the command's initial pose, in mm (translation norm) and deg
    (rotation norm). No controller can see it; it sets a floor under every error. None
    ({}) for the runs after calibration (the calibration report gives theirs)."""
    from stewart_drake.digital.commands import trajectory
    from stewart_drake.mechanism.kinematics import forward_kinematics, inverse_kinematics
    from stewart_drake.studies.sampling import draw_sample
    from stewart_drake.studies.spec import load_study

    source = manifest.get("source") or ""
    if manifest.get("variant"):
        return {}
    try:
        study = (
            load_study(source)
            if source and Path(source).is_file()
            else load_study(text=manifest.get("study_file", ""))
        )
    except Exception:  # noqa: BLE001 - the study file moved: no derived feature
        return {}
    g = study.scenario.geometry
    q0 = trajectory(study.scenario.command, g).evaluate(0.0)[0]
    translation, rotation = [], []
    for k in samples:
        sc = draw_sample(study, int(k)).scenario
        c = sc.length_sensor
        true = inverse_kinematics(sc.plant_geometry, q0)
        ref = g.home_length
        read = (
            ref
            + (1 + np.asarray(c.scale_errors)) * (true - ref)
            + np.asarray(c.zero_offsets)
            + np.asarray(c.biases)
        )
        error = forward_kinematics(g, read, q0, tol=1e-12).pose - q0
        translation.append(float(np.linalg.norm(error[:3]) * 1e3))
        rotation.append(float(np.degrees(np.linalg.norm(error[3:]))))
    return {
        "derived.static_pose_error_mm": np.array(translation),
        "derived.static_pose_error_deg": np.array(rotation),
    }


def sample_ids(rows: dict) -> np.ndarray:
    return np.unique(rows["sample"])


def verdict(rows: dict, metric: str, order=CLAIM) -> dict:
    """The fraction of samples in which ``order[0] < order[1] < ...`` on ``metric``, its
    Wilson 95 % interval, and the fraction of each adjacent pair."""
    samples = sample_ids(rows)
    values = [by_sample(rows, c, metric, samples) for c in order]
    holds = np.ones(len(samples), dtype=bool)
    pairs = {}
    for a, b, va, vb in zip(order, order[1:], values, values[1:]):
        less = va < vb
        holds &= less
        pairs[f"{a} < {b}"] = _fraction(int(less.sum()), len(samples))
    pairs[f"{order[0]} < {order[-1]}"] = _fraction(
        int((values[0] < values[-1]).sum()), len(samples)
    )
    return {
        "metric": metric,
        "order": " < ".join(order),
        **_fraction(int(holds.sum()), len(samples)),
        "pairs": pairs,
    }


def _fraction(k: int, n: int) -> dict:
    lo, hi = proportion_interval(k, n)
    return {"count": k, "samples": n, "fraction": k / n if n else math.nan, "ci95": [lo, hi]}


def paired_effects(rows: dict, metric: str, order=CLAIM) -> dict:
    """For each adjacent pair ``a < b`` of ``order``: by how much ``a`` leads ``b`` on
    ``metric`` (:func:`.statistics.paired_difference` of b's error minus a's, per sample;
    positive: a's error is smaller), in the metric's unit."""
    samples = sample_ids(rows)
    values = {c: by_sample(rows, c, metric, samples) for c in order}
    return {
        f"{a} < {b}": {"unit": METRICS[metric][1], **paired_difference(values[a], values[b])}
        for a, b in zip(order, order[1:])
    }


def sensitivity(rows: dict, controllers, metric: str, derived: dict | None = None) -> dict:
    """``{target: [(parameter, rho, p), ...] strongest first}``: each controller's
    ``metric`` and each adjacent pair's margin ``log(metric_b / metric_a)`` (positive: a
    is better); ``p`` is Holm-adjusted over the parameters of the target (p < 0.05: not
    chance among the parameters tried)."""
    samples = sample_ids(rows)
    params = {**parameter_columns(rows), **(derived or {})}
    out = {}
    for target, y in _targets(rows, controllers, metric, samples).items():
        tested = [(name, *rank_correlation(x, y)) for name, x in params.items()]
        tested = [(name, rho, p) for name, rho, p in tested if math.isfinite(rho)]
        adjusted = holm([p for _, _, p in tested]) if tested else []
        ranked = [(name, rho, float(q)) for (name, rho, _), q in zip(tested, adjusted)]
        out[target] = sorted(ranked, key=lambda r: -abs(r[1]))
    return out


def _targets(rows: dict, controllers, metric: str, samples) -> dict:
    """Each controller's ``metric`` per sample and each claimed pair's margin
    ``margin b/a`` = log(b's / a's) (+inf: only b failed; -inf: only a; nan: both)."""
    targets = {c: by_sample(rows, c, metric, samples) for c in controllers}
    claim = [c for c in CLAIM if c in controllers]
    for a, b in zip(claim, claim[1:]):
        with np.errstate(divide="ignore", invalid="ignore"):
            targets[f"margin {b}/{a}"] = np.log(targets[b] / targets[a])
    return targets


def quantiles(values: np.ndarray) -> dict:
    done = values[np.isfinite(values)]
    out = {
        f"p{q}": float(np.percentile(values, q, method="inverted_cdf"))
        if len(values)
        else math.nan
        for q in QUANTILES
    }
    out["max"] = float(np.max(values)) if len(values) else math.nan
    out["completed"] = int(len(done))
    return out


# -- figures ----------------------------------------------------------------------------
def _save(fig, path: Path) -> str:
    return save_figure(fig, path).name


def _unit(unit: str) -> str:
    return "-" if unit == "1" else unit


def plot_distributions(rows: dict, controllers, out_dir: Path, fmt: str = "png") -> list[str]:
    """Box plots and empirical CDFs of the four error metrics (one figure each kind)."""
    samples = sample_ids(rows)
    names = []
    fig, axes = plt.subplots(1, 4, figsize=(15, 4.0), layout="constrained")
    for ax, (metric, (label, unit)) in zip(axes, METRICS.items()):
        data = [by_sample(rows, c, metric, samples) for c in controllers]
        ax.boxplot(
            [d[np.isfinite(d)] for d in data],
            tick_labels=controllers,
            whis=(1, 99),
            showfliers=True,
        )
        ax.set_yscale("log")
        plain_log_ticks(ax.yaxis)
        ax.set_title(label)
        ax.set_ylabel(f"{label} ({unit})")
        ax.set_xlabel("controller")
        ax.grid(alpha=0.3)
    fig.suptitle("Completed runs; whiskers at p1 and p99", fontsize=10)
    names.append(_save(fig, out_dir / f"distributions_box.{fmt}"))
    fig, axes = plt.subplots(1, 4, figsize=(15, 4.0), layout="constrained")
    for ax, (metric, (label, unit)) in zip(axes, METRICS.items()):
        for c in controllers:
            d = np.sort(by_sample(rows, c, metric, samples))
            ax.step(
                d[np.isfinite(d)],
                np.arange(1, np.isfinite(d).sum() + 1) / len(d),
                where="post",
                label=c,
            )
        ax.set_xscale("log")
        plain_log_ticks(ax.xaxis)
        ax.set_title(f"ECDF: {label}")
        ax.set_xlabel(f"{label} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of samples (-)")
    axes[0].legend(fontsize=8)
    fig.suptitle("A run that did not complete never reaches its curve's top", fontsize=10)
    names.append(_save(fig, out_dir / f"distributions_ecdf.{fmt}"))
    return names


def plot_paired(rows: dict, controllers, out_dir: Path, fmt: str = "png") -> list[str]:
    """Per sample, each claimed pair's errors against each other (translation and
    rotation): a point below the diagonal is a sample where the first is better."""
    samples = sample_ids(rows)
    claim = [c for c in CLAIM if c in controllers]
    pairs = list(zip(claim, claim[1:]))
    if not pairs:
        return []
    fig, axes = plt.subplots(
        len(pairs), 2, figsize=(9, 4.0 * len(pairs)), squeeze=False, layout="constrained"
    )
    for row_axes, (a, b) in zip(axes, pairs):
        for ax, metric in zip(row_axes, ("max_translation_mm", "max_rotation_deg")):
            x, y = by_sample(rows, b, metric, samples), by_sample(rows, a, metric, samples)
            ok = np.isfinite(x) & np.isfinite(y)
            ax.scatter(x[ok], y[ok], s=10, alpha=0.6)
            if ok.any():
                lo, hi = min(x[ok].min(), y[ok].min()), max(x[ok].max(), y[ok].max())
                ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
            if ok.any() and min(x[ok].min(), y[ok].min()) > 0:
                ax.set_xscale("log")
                ax.set_yscale("log")
                plain_log_ticks(ax.xaxis)
                plain_log_ticks(ax.yaxis)
            label, unit = METRICS[metric]
            ax.set_xlabel(f"{b}: {label} ({unit})")
            ax.set_ylabel(f"{a}: {label} ({unit})")
            below = int(np.sum(y[ok] < x[ok]))
            ax.set_title(f"{a} better in {below}/{len(samples)} samples", fontsize=10)
            ax.grid(alpha=0.3)
    return [_save(fig, out_dir / f"paired.{fmt}")]


def _target_values(rows: dict, target: str, metric: str, samples) -> tuple[np.ndarray, str]:
    """A sensitivity target's values per sample and its axis label (with the unit)."""
    if target.startswith("margin "):
        b, a = target[len("margin ") :].split("/")
        with np.errstate(divide="ignore", invalid="ignore"):
            y = np.log(by_sample(rows, b, metric, samples) / by_sample(rows, a, metric, samples))
        return y, f"log({b}/{a}) of the {METRICS[metric][0]} (-)"
    return by_sample(rows, target, metric, samples), f"{target}: {' ('.join(METRICS[metric])})"


def plot_sensitivity(
    rows: dict,
    sens: dict,
    metric: str,
    out_dir: Path,
    targets=None,
    derived: dict | None = None,
    fmt: str = "png",
) -> list[str]:
    """For each target, the three strongest parameters against it (one figure per
    metric), each axis with its unit."""
    samples = sample_ids(rows)
    params = {**parameter_columns(rows), **(derived or {})}
    targets = list(sens) if targets is None else targets
    fig, axes = plt.subplots(
        len(targets), 3, figsize=(13, 3.1 * len(targets)), squeeze=False, layout="constrained"
    )
    for row_axes, target in zip(axes, targets):
        y, ylabel = _target_values(rows, target, metric, samples)
        ok = np.isfinite(y)
        for column, (ax, (name, rho, p)) in enumerate(
            zip(row_axes, sens[target][:3] + [("", math.nan, 1)] * 3)
        ):
            if not name:
                ax.axis("off")
                continue
            ax.scatter(params[name][ok], y[ok], s=8, alpha=0.6)
            ax.set_xlabel(parameter_label(name), fontsize=8)
            ax.set_ylabel(ylabel if column == 0 else "", fontsize=8)
            ax.set_title(f"rho = {rho:+.2f}, Holm-adjusted p = {p:.2g}", fontsize=9)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
    fig.suptitle(f"Sensitivity of the {METRICS[metric][0]}: the three strongest parameters")
    return [_save(fig, out_dir / f"sensitivity_{metric}.{fmt}")]


# -- the report -------------------------------------------------------------------------
def rerun_commands(manifest: dict, out_dir: Path, sample: int, controller: str) -> list[str]:
    study = manifest.get("source") or "STUDY.yaml"
    path = out_dir / "samples" / f"sample_{sample:05d}.yaml"
    return [
        f"stewart-drake study {study} --out {out_dir} --write-sample {sample}",
        f"stewart-drake simulate {path} --controller {controller}",
    ]


def summarize_study(out_dir, study=None) -> dict:
    """Everything the report shows, as a JSON-ready dict."""
    out_dir = Path(out_dir)
    manifest, rows = load_table(out_dir)
    controllers = list(manifest["controllers"])
    samples = sample_ids(rows)
    statuses = _statuses(rows)
    distributions = {
        c: {m: quantiles(by_sample(rows, c, m, samples)) for m in METRICS} for c in controllers
    }
    claim = [c for c in CLAIM if c in controllers]
    verdicts, effects = {}, {}
    if len(claim) >= 2:
        for m in METRICS:
            verdicts[m] = verdict(rows, m, claim)
            effects[m] = paired_effects(rows, m, claim)
    derived = static_pose_errors(manifest, samples)
    sens = {m: sensitivity(rows, controllers, m, derived) for m in SENSITIVITY_METRICS}
    worst = {c: _worst(rows, manifest, out_dir, c) for c in controllers}
    return {
        "name": manifest.get("name"),
        "fingerprint": manifest.get("fingerprint"),
        "base": manifest.get("base"),
        "seed": manifest.get("seed"),
        "controllers": controllers,
        "samples": int(len(samples)),
        "runs": int(len(rows["sample"])),
        "statuses": statuses,
        "runs_in_store": _count_rows(out_dir),
        "distributions": distributions,
        "verdict": verdicts,
        "paired_effects": effects,
        "sensitivity": {
            m: {t: [[n, r, p] for n, r, p in ranked[:10]] for t, ranked in s.items()}
            for m, s in sens.items()
        },
        "sensitivity_tested": {
            m: {t: len(ranked) for t, ranked in s.items()} for m, s in sens.items()
        },
        "statistics": STATISTICS,
        "worst": worst,
        "wall_time_s": _stats(rows.get("wall_time_s")),
        "task_wall_time_s": _stats(rows.get("task_wall_time_s")),
    }


def _statuses(rows: dict) -> dict:
    """``{controller: {status: count}}``."""
    statuses = {}
    for c, st in zip(rows["controller"], rows["status"]):
        statuses.setdefault(c, {}).setdefault(st, 0)
        statuses[c][st] += 1
    return statuses


def _worst(rows: dict, manifest: dict, out_dir: Path, controller: str) -> list[dict]:
    """The :data:`WORST` samples of ``controller`` by max translation error."""
    samples = sample_ids(rows)
    values = by_sample(rows, controller, "max_translation_mm", samples)
    rotation = by_sample(rows, controller, "max_rotation_deg", samples)
    order = np.argsort(-np.where(np.isfinite(values), values, 1e300))[:WORST]
    return [
        {
            "sample": int(samples[i]),
            "max_translation_mm": float(values[i]),
            "max_rotation_deg": float(rotation[i]),
            "commands": rerun_commands(manifest, out_dir, int(samples[i]), controller),
        }
        for i in order
    ]


def _count_rows(out_dir: Path) -> int:
    return sum(
        pq.ParquetFile(p).metadata.num_rows
        for p in sorted((out_dir / RUNS).glob("part-*.parquet"))
    )


def _stats(values) -> dict:
    if values is None:
        return {}
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return {"mean": float(v.mean()), "total": float(v.sum())} if len(v) else {}


def write_report(out_dir, study=None, figure_format: str = "png") -> dict:
    """Write ``report.json``, ``report.md`` and the figures (``figure_format``: png, svg
    or pdf) into the study's folder; returns the report's dict."""
    fmt = check_figure_format(figure_format)
    out_dir = Path(out_dir)
    report = summarize_study(out_dir, study)
    manifest, rows = load_table(out_dir)
    controllers = report["controllers"]
    figures = plot_distributions(rows, controllers, out_dir, fmt)
    figures += plot_paired(rows, controllers, out_dir, fmt)
    derived = static_pose_errors(manifest, sample_ids(rows))
    for metric in SENSITIVITY_METRICS:
        sens = sensitivity(rows, controllers, metric, derived)
        figures += plot_sensitivity(rows, sens, metric, out_dir, derived=derived, fmt=fmt)
    report["figures"] = figures
    (out_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out_dir / "report.md").write_text(markdown(report))
    return report


def _pct(f: dict) -> str:
    lo, hi = f["ci95"]
    return (
        f"{100 * f['fraction']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] ({f['count']}/"
        f"{f['samples']})"
    )


def _md_header(report: dict) -> list[str]:
    return [
        f"# Study `{report['name']}`",
        "",
        f"Base scenario `{report['base']}`, {report['samples']} samples x "
        f"{len(report['controllers'])} controllers = {report['runs']} runs, seed "
        f"{report['seed']} (fingerprint `{report['fingerprint']}`). Each sample's plant "
        "is drawn once and run under every controller (paired)."
        + (
            f" The store holds {report['runs_in_store']} runs; only the samples run "
            "under every controller are reported."
            if report["runs_in_store"] != report["runs"]
            else ""
        ),
        "",
    ]


def _md_statuses(report: dict) -> list[str]:
    names = sorted({s for v in report["statuses"].values() for s in v})
    lines = [
        "## Run status",
        "",
        "| controller | " + " | ".join(names) + " |",
        "| --- |" + " ---: |" * len(names),
    ]
    for c in report["controllers"]:
        lines.append(
            f"| {c} | "
            + " | ".join(str(report["statuses"].get(c, {}).get(s, 0)) for s in names)
            + " |"
        )
    return lines


def _md_distributions(report: dict) -> list[str]:
    lines = [
        "",
        "## Errors per controller (p50 / p90 / p99 / max; a run that did not "
        "complete counts as infinite)",
        "",
    ]
    lines.append("| controller | metric | p50 | p90 | p99 | max |")
    lines.append("| --- | --- | ---: | ---: | ---: | ---: |")
    for c in report["controllers"]:
        for m, (label, unit) in METRICS.items():
            q = report["distributions"][c][m]
            lines.append(
                f"| {c} | {label} ({unit}) | "
                + " | ".join(f"{q[k]:.4g}" for k in ("p50", "p90", "p99", "max"))
                + " |"
            )
    return lines + [
        "",
        *_figure(report, "distributions_box"),
        *_figure(report, "distributions_ecdf"),
    ]


def _figure(report: dict, stem: str) -> list[str]:
    """The Markdown image of the report's figure ``stem`` (in the format it was drawn in)."""
    names = [n for n in report.get("figures", ()) if Path(n).stem == stem]
    return [f"![{stem}]({names[0]})", ""] if names else []


def _md_verdict(report: dict) -> list[str]:
    if not report["verdict"]:
        return []
    first = next(iter(report["verdict"].values()))
    lines = [
        "## The paper's claim, paired per sample",
        "",
        "Fraction of samples in which the ranking holds, with its Wilson 95 % score interval:",
        "",
        "| metric | " + " | ".join([first["order"]] + list(first["pairs"])) + " |",
        "| --- |" + " ---: |" * (1 + len(first["pairs"])),
    ]
    for m, v in report["verdict"].items():
        lines.append(
            f"| {METRICS[m][0]} | {_pct(v)} | "
            + " | ".join(_pct(p) for p in v["pairs"].values())
            + " |"
        )
    return lines + ["", *_figure(report, "paired")]


def _md_paired_effects(report: dict) -> list[str]:
    effects = report.get("paired_effects") or {}
    note = report.get("paired_effects_note")
    if not effects and not note:
        return []
    lines = [
        "## By how much, paired per sample",
        "",
        "Per sample, B's error minus A's for each claim `A < B` (positive: A leads): its "
        "median with a paired bootstrap 95 % interval, and the two-sided Wilcoxon "
        "signed-rank p of the differences (below 0.05: the lead is not chance). A run "
        "that did not complete counts as an infinite error.",
        "",
    ]
    if not effects:
        return lines + [note, ""]
    lines += [
        "| metric | claim | median lead | 95 % interval | Wilcoxon p | samples |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for m, pairs in effects.items():
        for claim, e in pairs.items():
            lo, hi = e["ci95"]
            lines.append(
                f"| {METRICS[m][0]} | {claim} | {e['median']:+.3g} {e['unit']} | "
                f"[{lo:+.3g}, {hi:+.3g}] | {e['wilcoxon_p']:.2g} | {e['samples']} |"
            )
    return lines + [""]


def _md_sensitivity(report: dict) -> list[str]:
    tested = sorted(
        {n for targets in report.get("sensitivity_tested", {}).values() for n in targets.values()}
    )
    family = f"the {' or '.join(map(str, tested))} parameters" if tested else "the parameters"
    lines = [
        "## Sensitivity (Spearman's rank correlation, the strongest five)",
        "",
        "`margin B/A` is log(B's error / A's) per sample: a positive rho means the "
        "parameter widens A's lead. `[mean]`, `[rms]`: over an uncertain list's "
        "elements; the noise seeds are not parameters. Bold: Holm-adjusted p < "
        f"{SIGNIFICANCE:g} (not chance among {family} tried for each target).",
        "",
    ]
    for m, targets in report["sensitivity"].items():
        lines += [f"**{METRICS[m][0]}**", "", "| target | parameters (rho) |", "| --- | --- |"]
        for target, ranked in targets.items():
            lines.append(
                f"| {target} | "
                + ", ".join(
                    (f"**`{n}` {r:+.2f}**" if p < SIGNIFICANCE else f"`{n}` {r:+.2f}")
                    for n, r, p in ranked[:5]
                )
                + " |"
            )
        lines += ["", *_figure(report, f"sensitivity_{m}")]
    return lines


def _md_worst(report: dict) -> list[str]:
    lines = ["## Worst samples (by max translation error)", ""]
    for c, worst in report["worst"].items():
        lines.append(
            f"**{c}**: "
            + ", ".join(
                f"sample {w['sample']} ({w['max_translation_mm']:.3g} mm, "
                f"{w['max_rotation_deg']:.3g} deg)"
                for w in worst
            )
        )
        lines.append("")
    if any(report["worst"].values()):
        c, worst = next((c, w) for c, w in report["worst"].items() if w)
        lines += [
            "Rerun one as a single simulation (the first command writes its scenario file):",
            "",
            "```bash",
            *worst[0]["commands"],
            "```",
            "",
        ]
    return lines


#: The sections of ``report.md``, in order.
MARKDOWN_SECTIONS = (
    _md_header,
    _md_statuses,
    _md_distributions,
    _md_verdict,
    _md_paired_effects,
    _md_sensitivity,
    _md_worst,
)


def markdown(report: dict) -> str:
    return "\n".join(line for section in MARKDOWN_SECTIONS for line in section(report))
