"""The reproduction report (docs/paper.md, "Experiments"): the simulated errors beside the paper's,
and the paper's claims as a table of criteria (``PAPER_CLAIMS``, evaluated by ``criteria.py`` into
rows of expected vs measured vs verdict), from which ``report.json``, ``report.md`` and the
README's results table are rendered; the reading is one generated sentence per row.

``build(...)`` gives the JSON-ready dict of ``report.json``; ``markdown(data)`` renders
``report.md`` and ``readme_table(data)`` the README's table from that dict alone. Adding a
claim is one more entry of ``PAPER_CLAIMS``.
"""

from dataclasses import asdict

from stewart_drake.digital.gains import ControllerConfig
from stewart_drake.experiments.bounds import PAPER_RNTC_BOUNDS
from stewart_drake.reproduction import criteria
from stewart_drake.reproduction.criteria import FAILS, HOLDS, Criterion, finite
from stewart_drake.reproduction.criteria import fmt as _fmt

#: Sec. 4.1, Fig. 5: IK of the estimates vs the measured lengths, % of 435 mm.
PAPER_FIG5_LIMIT_PERCENT = 0.1
RANKED = ("RNTC", "NCFFC", "PIDFFC")
#: Ratios within this of 1 are reported as ties.
TIE = 0.05
#: RMS / max above this: the error is a nearly constant offset.
BIAS_RATIO = 0.8
MEASURES = {
    "max_translation_mm": ("translational", "mm"),
    "max_rotation_deg": ("rotational", "deg"),
}
TITLES = {
    "single_axis_roll": "single-axis roll (Figs. 8-10)",
    "four_axis": "four-axis (Figs. 11-13)",
    "four_axis_payload": "four-axis with an unmodelled payload (beyond the paper)",
    "four_axis_payload_integral": "the payload run, RNTC with a task-space integral "
    "term (beyond the paper)",
    "four_axis_legs_model": "four-axis, nominal model with the legs and rotors (beyond the paper)",
}
#: The heave offset table: (label, experiment, controller, nominal model of the laws).
HEAVE_OFFSET_ROWS = (
    ("four-axis", "four_axis", "RNTC", "plate (paper)"),
    ("four-axis", "four_axis_legs_model", "RNTC", "plate + legs + rotors"),
    ("four-axis", "four_axis", "NCFFC", "plate (paper)"),
    ("four-axis", "four_axis_legs_model", "NCFFC", "plate + legs + rotors"),
)
#: What the simulated plant leaves out or adds compared with the hardware (docs/paper.md, "Platform
#: parameters", "The simulated plant", "Controllers").
SIMULATION_DIFFERENCES = (
    "the simulated plant has exactly the geometry the controllers use and no amplifier or "
    "motor dynamics, backlash, structural compliance or calibration error; its only model "
    "errors are the leg bodies and the cylinders' reflected rotor inertia (unknown to the "
    "nominal model) and the LuGre friction's Stribeck and presliding terms (unknown to the "
    "feed-forward)"
)
_NAME = {"max_translation_mm": "translation", "max_rotation_deg": "rotation"}
#: Sec. 4.2, four-axis command (Figs. 11-13): (comparison, bound) of each controller's max
#: errors ("RNTC stays below 0.4 mm / 0.3 deg, NCFFC exceeds 0.5 mm / 0.4 deg, ...").
_FOUR_AXIS_BOUNDS = {
    "RNTC": ("below", *PAPER_RNTC_BOUNDS.values()),
    "NCFFC": ("above", 0.5, 0.4),
    "PIDFFC": ("above", 1.0, 1.5),
}
_OFFSET_NOTE = (
    "its largest translational error is nearly constant: an offset that a "
    "PD-type task-space law without integral action keeps, e.g. from weight the "
    "nominal model leaves out (the legs)."
)


def _paper_claims() -> tuple:
    claims = []
    for e, title, source in (
        ("four_axis", "Four-axis", "Sec. 4.2, Figs. 11-13"),
        ("single_axis_roll", "Single-axis roll", "Sec. 4.2, Figs. 8-10"),
    ):
        for m, (what, _) in MEASURES.items():
            claims.append(
                Criterion(
                    f"{e}.ranking.{_NAME[m]}",
                    e,
                    RANKED,
                    m,
                    "ranking",
                    f"{title}, max {what} error: RNTC < NCFFC < PIDFFC",
                    source,
                )
            )
    for c, (comparison, mm, deg) in _FOUR_AXIS_BOUNDS.items():
        for m, bound in (("max_translation_mm", mm), ("max_rotation_deg", deg)):
            claims.append(
                Criterion(
                    f"four_axis.bound.{c}.{_NAME[m]}",
                    "four_axis",
                    (c,),
                    m,
                    comparison,
                    f"Four-axis {c}, max {MEASURES[m][0]} error",
                    "Sec. 4.2, Figs. 11-13",
                    bound=bound,
                )
            )
    for m, (what, _) in MEASURES.items():
        claims.append(
            Criterion(
                f"single_axis_roll.best.{_NAME[m]}",
                "single_axis_roll",
                RANKED,
                m,
                "best",
                f"Single-axis roll: RNTC has the smallest max {what} error",
                "Sec. 4.2, Figs. 8-10",
                paper="RNTC best overall",
            )
        )
    claims.append(
        Criterion(
            "single_axis_roll.roll_worse",
            "single_axis_roll",
            RANKED,
            "max_roll_deg",
            "not_best",
            "Single-axis roll: along roll itself RNTC is slightly worse than the best of the "
            "others",
            "Sec. 4.2, Figs. 8-10",
            notes={
                FAILS: "The paper credits PIDFFC's integral action under stick-slip for its "
                "edge along roll (Sec. 4.2); that advantage does not show here."
            },
        )
    )
    claims += [
        Criterion(
            "fig5",
            "checks",
            ("estimator_check",),
            "ik_percent",
            "below",
            "Fig. 5: the IK of the estimated pose stays near the measured lengths",
            "Sec. 4.1, Fig. 5",
            bound=PAPER_FIG5_LIMIT_PERCENT,
        ),
        Criterion(
            "fig6",
            "checks",
            ("angular_rate_check",),
            "rate_error_share_percent",
            "below",
            "Fig. 6: the estimated roll rate agrees with the rate gyro",
            "Sec. 4.1, Fig. 6",
            bound=5.0,
            partial=15.0,
            paper="agrees (plot); read as RMS < 5 % of the peak rate",
        ),
        Criterion(
            "fig7",
            "checks",
            ("pid_vs_pidffc",),
            "pid_over_pidffc_roll",
            "above",
            "Fig. 7: PID without friction feed-forward is much worse than PIDFFC",
            "Sec. 4.1, Fig. 7",
            bound=2.0,
            partial=1.0,
            paper="much worse ('drastically'); read as > 2x",
        ),
    ]
    payload = "beyond the paper (scenario four_axis_payload)"
    for m, (what, _) in MEASURES.items():
        claims.append(
            Criterion(
                f"four_axis_payload.rntc_vs_ncffc.{_NAME[m]}",
                "four_axis_payload",
                ("RNTC", "NCFFC"),
                m,
                "ranking",
                f"Unmodelled payload, max {what} error: RNTC's robust term puts it ahead of NCFFC",
                payload,
                tie=TIE,
                kind="beyond the paper",
            )
        )
    claims += [
        Criterion(
            "four_axis_payload.integral_action",
            "four_axis_payload",
            ("PIDFFC", "RNTC"),
            "max_translation_mm",
            "ranking",
            "Unmodelled payload: PIDFFC's integral action removes the static load's "
            "offset that RNTC keeps",
            payload,
            kind="beyond the paper",
            notes={
                HOLDS: "The payload's weight is a static load: the task-space laws "
                "(PD plus a robust term bounded for stability at 3 ms, "
                "docs/robust_term.md) keep a heave offset of about "
                "weight / Kp_z."
            },
        ),
        Criterion(
            "four_axis_payload_integral.improves",
            "four_axis_payload_integral",
            ("four_axis_payload_integral/RNTC", "four_axis_payload/RNTC"),
            "max_translation_mm",
            "ranking",
            "A task-space integral term brings RNTC's payload error down",
            "beyond the paper (scenario four_axis_payload_integral)",
            kind="beyond the paper",
        ),
    ]
    for c in ("RNTC", "NCFFC"):
        claims.append(
            Criterion(
                f"four_axis_legs_model.offset_removed.{c}",
                "four_axis_legs_model",
                (f"four_axis_legs_model/{c}", f"four_axis/{c}"),
                "abs_heave_offset_mm",
                "ranking",
                f"{c} with the legs and rotors in its nominal model: the heave offset shrinks",
                "beyond the paper (scenario four_axis_legs_model)",
                kind="beyond the paper",
            )
        )
    for e in TITLES:
        for c in ("RNTC", "NCFFC") if e != "four_axis_payload_integral" else ("RNTC",):
            claims.append(
                Criterion(
                    f"{e}.offset.{c}",
                    e,
                    (c,),
                    "offset_share",
                    "above",
                    f"{c}, {TITLES[e]}: the largest translational error is a constant offset",
                    "diagnosis",
                    bound=BIAS_RATIO,
                    kind="diagnosis",
                    notes={HOLDS: f"{c}, {TITLES[e]}: {_OFFSET_NOTE}"},
                )
            )
    return tuple(claims)


#: The paper's claims (and a few beyond it), one entry each.
PAPER_CLAIMS = _paper_claims()

#: Why a ranking can come out inverted: (faster, slower) pair -> the explanation added to
#: the reading when a failed ranking row measures ``faster`` below ``slower``.
EXPLANATIONS = {
    ("PIDFFC", "NCFFC"): "Where PIDFFC beats a task-space controller, a likely cause is its "
    "integral action, which removes the friction-induced length errors "
    "that the PD-type NCFFC/RNTC leave (the paper notes the same effect "
    "at low velocity, Sec. 4.2).",
    ("NCFFC", "RNTC"): "Where NCFFC is below RNTC: RNTC's robust term adds at most r0 / (1 - "
    "k3) = {robust_bound} (task-space N, N m) to NCFFC's law, so the two "
    "differ only a little, and where they do it is from the term's "
    "boundary layer, a gain of rho3^2 / ((1 - k3) eps2) = {robust_gain} on "
    "the sliding variable s, not from its size.",
}
EXPLANATIONS[("PIDFFC", "RNTC")] = EXPLANATIONS[("PIDFFC", "NCFFC")]

#: Kept for the notebooks: ``{controller: {measure: (relation, bound)}}`` of Sec. 4.2.
PAPER_FOUR_AXIS = {
    c: {
        "max_translation_mm": ("<" if k == "below" else ">", mm),
        "max_rotation_deg": ("<" if k == "below" else ">", deg),
    }
    for c, (k, mm, deg) in _FOUR_AXIS_BOUNDS.items()
}


def paper_bounds() -> dict:
    """``{experiment: {controller: ((mm, comparison), (deg, comparison))}}`` of the paper's
    numbers, for the bar chart: ``below`` an upper bound ("< 0.4"), ``above`` a lower one
    ("> 0.5"); ``(None, None)`` where the paper gives none."""
    out = {}
    for c in PAPER_CLAIMS:
        if c.kind == "paper" and c.comparison in ("below", "above") and c.quantity in MEASURES:
            pair = out.setdefault(c.experiment, {}).setdefault(
                c.controllers[0], [(None, None), (None, None)]
            )
            pair[list(MEASURES).index(c.quantity)] = (c.bound, c.comparison)
    return {e: {k: tuple(v) for k, v in runs.items()} for e, runs in out.items()}


def _controller_entry(summary: dict) -> dict:
    tracking = summary.get("tracking", {})
    entry = {
        "status": summary.get("status", "failed"),
        "max_translation_mm": summary.get("max_translation_mm"),
        "max_rotation_deg": summary.get("max_rotation_deg"),
    }
    if tracking:
        entry["rms_translation_mm"] = max(tracking[d]["rms"] for d in ("x", "y", "z"))
        entry["rms_rotation_deg"] = max(tracking[d]["rms"] for d in ("roll", "pitch", "yaw"))
        entry["per_dof"] = tracking
    for key in (
        "message",
        "estimation",
        "saturated_fraction",
        "max_force_n",
        "fk_failures",
        "max_closure_gap_mm",
        "wall_time_s",
        "realtime_factor",
        "simulated_time_s",
        "samples",
        "window_s",
        "run_dir",
    ):
        if key in summary:
            entry[key] = summary[key]
    return entry


def ranking(experiment: dict) -> dict:
    """Per measure: the simulated order of RNTC, NCFFC, PIDFFC, whether it is the paper's,
    and the ratios NCFFC/RNTC and PIDFFC/NCFFC."""
    out = {}
    for measure in MEASURES:
        values = {c: experiment.get(c, {}).get(measure) for c in RANKED}
        if not all(finite(v) for v in values.values()):
            out[measure] = {"order": None, "reproduces": None}
            continue
        order = sorted(RANKED, key=lambda c: values[c])
        out[measure] = {
            "order": order,
            "reproduces": order == list(RANKED),
            "NCFFC_over_RNTC": values["NCFFC"] / values["RNTC"] if values["RNTC"] else None,
            "PIDFFC_over_NCFFC": (values["PIDFFC"] / values["NCFFC"] if values["NCFFC"] else None),
        }
    return out


def _gains_note(configs: dict[str, ControllerConfig]) -> dict:
    """What the controllers ran with, against the paper's values (the defaults)."""
    default = ControllerConfig()
    rntc = configs.get("RNTC", default)
    pid = configs.get("PIDFFC", default)
    return {
        "task_space_gains_are_papers": asdict(rntc.task_space) == asdict(default.task_space),
        "pid_gains_are_papers": asdict(pid.pid) == asdict(default.pid),
        "robust_term": asdict(rntc.robust),
        "pid": asdict(pid.pid),
    }


def evaluate_claims(data: dict, claims=PAPER_CLAIMS) -> list:
    """The claims' rows on ``data``'s experiments and checks."""
    return criteria.evaluate(claims, {**data["experiments"], "checks": data["checks"]})


def build(
    summaries: dict,
    checks: dict,
    controller_configs: dict,
    settings: dict,
    figures: list[str],
    claims=PAPER_CLAIMS,
) -> dict:
    """``report.json``: ``summaries[experiment][controller]`` are the runs' summary.json
    dicts (with ``status``); ``checks`` the Fig. 5-7 numbers; ``claims`` the criteria."""
    experiments = {
        e: {c: _controller_entry(s) for c, s in runs.items()} for e, runs in summaries.items()
    }
    failed = [
        f"{e}/{c}"
        for e, runs in experiments.items()
        for c, r in runs.items()
        if r["status"] != "completed"
    ]
    data = {
        "experiments": experiments,
        "ranking": {e: ranking(runs) for e, runs in experiments.items()},
        "checks": checks,
        "controllers": _gains_note(controller_configs),
        "settings": settings,
        "figures": figures,
        "all_completed": not failed,
        "failed_runs": failed,
    }
    data["heave_offset"] = heave_offsets(experiments)
    rows = evaluate_claims(data, claims)
    data["claims"] = [row.as_dict() for row in rows]
    data["reading"] = reading(data, rows)
    return data


def heave_offsets(experiments: dict) -> list[dict]:
    """HEAVE_OFFSET_ROWS with each run's mean heave error (the offset) and max errors."""
    rows = []
    for label, e, c, model in HEAVE_OFFSET_ROWS:
        run = experiments.get(e, {}).get(c)
        if run is None:
            continue
        z = run.get("per_dof", {}).get("z", {})
        rows.append(
            {
                "command": label,
                "experiment": e,
                "controller": c,
                "nominal_model": model,
                "heave_offset_mm": z.get("mean"),
                "heave_rms_mm": z.get("rms"),
                "max_translation_mm": run.get("max_translation_mm"),
                "max_rotation_deg": run.get("max_rotation_deg"),
            }
        )
    return rows


def heave_offset_table(data: dict) -> str:
    lines = [
        "| command | controller | nominal model | heave offset (mm) | heave RMS (mm) "
        "| max transl. (mm) | max rot. (deg) |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for r in data.get("heave_offset", []):
        lines.append(
            f"| {r['command']} | {r['controller']} | {r['nominal_model']} "
            f"| {_fmt(r['heave_offset_mm'])} | {_fmt(r['heave_rms_mm'])} "
            f"| {_fmt(r['max_translation_mm'])} | {_fmt(r['max_rotation_deg'])} |"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# The reading: one sentence per claim, by its verdict
# ------------------------------------------------------------------------------------------
def _context(data: dict) -> dict:
    robust = data["controllers"]["robust_term"]
    return {
        "robust_bound": _fmt(robust["r0"] / (1.0 - robust["k3"])),
        "robust_gain": _fmt(robust["r0"] ** 2 / ((1 - robust["k3"]) * robust["eps2"])),
    }


def _explanations(rows, context: dict) -> list[str]:
    out = []
    for row in rows:
        if row.criterion.comparison != "ranking" or row.verdict != FAILS:
            continue
        for (fast, slow), text in EXPLANATIONS.items():
            v = row.values
            if fast in v and slow in v and v[fast] < v[slow]:
                out.append(text.format(**context))
    return out


def _size_note(rows) -> list[str]:
    """Whether the simulated errors are smaller than the hardware's (Sec. 4.2's bounds)."""
    bounds = [
        r
        for r in rows
        if r.criterion.id.startswith("four_axis.bound.") and r.verdict in (HOLDS, FAILS)
    ]
    smaller = sum(r.values[r.criterion.controllers[0]] < r.criterion.bound for r in bounds)
    if not bounds:
        return []
    if smaller > len(bounds) - smaller:
        return [
            f"{smaller} of {len(bounds)} simulated four-axis errors are smaller than the "
            f"paper's hardware values, which is expected: {SIMULATION_DIFFERENCES}. The "
            "ranking, not the size, is what the simulation can confirm."
        ]
    return [
        f"{len(bounds) - smaller} of {len(bounds)} simulated four-axis errors are at or "
        "above the paper's hardware values, pointing at effects the simulation "
        f"exaggerates or the controllers were not tuned for: {SIMULATION_DIFFERENCES}; "
        "the friction (LuGre with stick-slip) and the 3 ms loop with the tracker's lag "
        "are the main sources left."
    ]


def reading(data: dict, rows=None) -> list[str]:
    """The report's reading from ``data`` alone: one sentence per claim (its note, if any),
    the explanations of inverted rankings, the size of the errors, the failed runs."""
    rows = evaluate_claims(data) if rows is None else rows
    context = _context(data)
    shown = [r for r in rows if r.criterion.kind != "diagnosis" or r.verdict == HOLDS]
    out = [
        s for r in shown for s in criteria.sentence(r, context) if r.criterion.kind != "diagnosis"
    ] + [r.criterion.notes[HOLDS] for r in shown if r.criterion.kind == "diagnosis"]
    out += list(dict.fromkeys(_explanations(rows, context)))
    out += _size_note(rows)
    if "payload_mass_kg" in data["settings"]:
        out.append(
            f"The payload runs carry {_fmt(data['settings']['payload_mass_kg'])} kg "
            "that only the plant knows."
        )
    if data["failed_runs"]:
        out.append(
            "Runs that did not complete (their numbers cover only what was logged): "
            + ", ".join(data["failed_runs"])
            + "."
        )
    return out


# ------------------------------------------------------------------------------------------
# report.md
# ------------------------------------------------------------------------------------------
def _paper_cell(experiment: str, controller: str, measure: str, claims=PAPER_CLAIMS) -> str:
    """The paper's value of one table cell, from the claims: a bound or 'best overall'."""
    for c in claims:
        if (c.kind, c.experiment, c.quantity, c.controllers[0]) != (
            "paper",
            experiment,
            measure,
            controller,
        ):
            continue
        if c.comparison in ("below", "above"):
            return f"{'<' if c.comparison == 'below' else '>'} {c.bound}"
        if c.comparison == "best":
            return "best overall"
    return "-"


def results_table(data: dict) -> str:
    """The Markdown table of max errors per experiment and controller, beside the paper."""
    lines = [
        "| experiment | controller | status | max transl. (mm) | paper (mm) "
        "| max rot. (deg) | paper (deg) | RMS transl. (mm) | RMS rot. (deg) |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for e, runs in data["experiments"].items():
        for c, r in runs.items():
            lines.append(
                f"| {e} | {c} | {r['status']} | {_fmt(r['max_translation_mm'])} "
                f"| {_paper_cell(e, c, 'max_translation_mm')} "
                f"| {_fmt(r['max_rotation_deg'])} | {_paper_cell(e, c, 'max_rotation_deg')} "
                f"| {_fmt(r.get('rms_translation_mm'))} | {_fmt(r.get('rms_rotation_deg'))} |"
            )
    return "\n".join(lines)


def _checks_table(checks: dict) -> str:
    lines = ["| check | simulated | paper |", "| --- | --- | --- |"]
    if fig5 := checks.get("estimator_check"):
        lines.append(
            f"| Fig. 5: max IK(estimate) - measured length | "
            f"{_fmt(fig5['max_percent_of_home_length'])} % of 435 mm "
            f"({_fmt(fig5['max_mm'])} mm) | < 0.1 % |"
        )
    if fig6 := checks.get("angular_rate_check"):
        roll = fig6["error_deg_s"]["roll"]
        lines.append(
            f"| Fig. 6: roll rate estimate - gyro | RMS {_fmt(roll['rms'])} deg/s, "
            f"max {_fmt(roll['max'])} deg/s (peak rate "
            f"{_fmt(fig6['peak_gyro_roll_rate_deg_s'])} deg/s) | agrees (plot) |"
        )
    if fig7 := checks.get("pid_vs_pidffc"):
        lines.append(
            f"| Fig. 7: max roll error PID / PIDFFC | "
            f"{_fmt(fig7['PID']['max_roll_deg'])} / "
            f"{_fmt(fig7['PIDFFC']['max_roll_deg'])} deg | PID much worse |"
        )
    return "\n".join(lines)


def markdown(data: dict) -> str:
    """``report.md`` from the dict of ``report.json``."""
    gains = data["controllers"]
    robust = gains["robust_term"]
    tuned = [
        (
            "RNTC/NCFFC Kp2, Kv2, S2: "
            + (
                "the paper's (Sec. 4.2)"
                if gains["task_space_gains_are_papers"]
                else "changed from the paper's"
            )
        ),
        (
            "PIDFFC/PID: "
            + (
                "the paper's 100, 800, 20"
                if gains["pid_gains_are_papers"]
                else "kp {kp}, ki {ki}, kd {kd}".format(**gains["pid"])
            )
        ),
        (
            "RNTC robust term (not given by the paper, docs/robust_term.md): "
            + ", ".join(f"{k} = {_fmt(v)}" for k, v in robust.items())
        ),
    ]
    durations = sorted(set(data["settings"]["duration_s"].values()))
    starts = sorted(set(data["settings"]["metrics_start_s"].values()))
    parts = [
        "# Reproduction of the paper's experiments (Sec. 4)",
        "",
        f"Simulated runs of {', '.join(map(_fmt, durations))} s, errors measured from "
        f"{', '.join(map(_fmt, starts))} s on (after the command's fade-in); "
        f"{'all runs completed' if data['all_completed'] else 'NOT all runs completed'}; "
        f"runs took {_fmt(data['settings']['runs_wall_time_s'])} s of wall time on "
        f"{data['settings']['jobs']} process(es).",
        "",
        "## Maximum tracking errors",
        "",
        results_table(data),
        "",
        "## Estimation and PID checks",
        "",
        _checks_table(data["checks"]),
        "",
        "## The paper's claims",
        "",
        claims_table(data),
        "",
        "## Heave offset: the paper's plate-only nominal model and one with the legs "
        "(beyond the paper)",
        "",
        heave_offset_table(data),
        "",
        "## Reading",
        "",
        *[f"- {s}" for s in data["reading"]],
        "",
        "## Controller settings",
        "",
        *[f"- {t}" for t in tuned],
        "",
        "## Figures",
        "",
        *[f"- [{name}]({name})" for name in data["figures"]],
    ]
    if "html_replay" in data:
        parts += [
            "",
            f"Meshcat replay of the four-axis RNTC run: [{data['html_replay']}]"
            f"({data['html_replay']})",
        ]
    return "\n".join(parts) + "\n"


def claims_table(data: dict) -> str:
    """The claims' rows of ``data`` (report.json's ``claims``) as a Markdown table."""
    lines = [
        "| claim | expected | measured | verdict | source |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in data["claims"]:
        verdict = f"**{row['verdict']}**" if row["verdict"] == FAILS else row["verdict"]
        lines.append(
            f"| {row['id']} | {row['paper']} | {row['measured']} | {verdict} | {row['source']} |"
        )
    return "\n".join(lines)


README_TITLES = {
    "four_axis": "four-axis (Figs. 11-13)",
    "single_axis_roll": "single-axis roll (Figs. 8-10)",
    "four_axis_payload": "four-axis + unmodelled {mass} kg payload (beyond the paper)",
    "four_axis_payload_integral": "the same, RNTC + a task-space integral term (beyond the paper)",
    "four_axis_legs_model": "four-axis, nominal model with the legs and rotors (beyond the paper)",
}


def readme_table(data: dict) -> str:
    """The README's results table (max errors beside the paper's values), from ``data``."""
    lines = [
        "| experiment | controller | max transl. (mm) | paper | max rot. (deg) | paper |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    mass = _fmt(data["settings"].get("payload_mass_kg"))
    for e in README_TITLES:
        for i, (c, r) in enumerate(data["experiments"].get(e, {}).items()):
            cells = [README_TITLES[e].format(mass=mass) if i == 0 else "", c]
            for m in MEASURES:
                paper = _paper_cell(e, c, m)
                cells += [_fmt(r[m]), {"-": "", "best overall": "best"}.get(paper, paper)]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


README_BEGIN = "<!-- results table: generated by `python -m stewart_drake.reproduction.report` -->"
README_END = "<!-- end of the results table -->"


def update_readme(readme_path, report_json_path) -> None:
    """Replace the README's results table with ``readme_table`` of a ``report.json``."""
    import json
    from pathlib import Path

    readme = Path(readme_path).read_text()
    data = json.loads(Path(report_json_path).read_text())
    head, rest = readme.split(README_BEGIN)
    _, tail = rest.split(README_END)
    Path(readme_path).write_text(f"{head}{README_BEGIN}\n{readme_table(data)}\n{README_END}{tail}")


if __name__ == "__main__":  # python -m stewart_drake.reproduction.report README.md report.json
    import sys

    update_readme(*sys.argv[1:3])
