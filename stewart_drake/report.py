"""The reproduction report (SPEC section 7): the simulated errors beside the paper's, the
ranking RNTC < NCFFC < PIDFFC, and a reading of where they agree and why they differ that
is generated from the numbers (every sentence is conditional on them).

``build(...)`` gives the JSON-ready dict of ``report.json``; ``markdown(data)`` renders
``report.md`` from that dict alone.
"""

import math
from dataclasses import asdict

from .gains import ControllerConfig

#: Sec. 4.2, four-axis command (Figs. 11-13): (relation, bound) of the max errors.
PAPER_FOUR_AXIS = {
    "RNTC": {"max_translation_mm": ("<", 0.4), "max_rotation_deg": ("<", 0.3)},
    "NCFFC": {"max_translation_mm": (">", 0.5), "max_rotation_deg": (">", 0.4)},
    "PIDFFC": {"max_translation_mm": (">", 1.0), "max_rotation_deg": (">", 1.5)},
}
#: Sec. 4.1, Fig. 5: IK of the estimates vs the measured lengths, % of 435 mm.
PAPER_FIG5_LIMIT_PERCENT = 0.1
RANKED = ("RNTC", "NCFFC", "PIDFFC")
#: Ratios within this of 1 are reported as ties.
TIE = 0.05
#: RMS / max above this: the error is a nearly constant offset.
BIAS_RATIO = 0.8
MEASURES = {"max_translation_mm": ("translational", "mm"),
            "max_rotation_deg": ("rotational", "deg")}
TITLES = {"single_axis_roll": "single-axis roll (Figs. 8-10)",
          "four_axis": "four-axis (Figs. 11-13)",
          "four_axis_payload": "four-axis with an unmodelled payload (beyond the paper)",
          "four_axis_payload_integral": "the payload run, RNTC with a task-space integral "
                                        "term (beyond the paper)",
          "four_axis_legs_model": "four-axis, nominal model with the legs and rotors "
                                  "(beyond the paper)"}
#: The heave offset table: (label, experiment, controller, nominal model of the laws).
HEAVE_OFFSET_ROWS = (
    ("four-axis", "four_axis", "RNTC", "plate (paper)"),
    ("four-axis", "four_axis_legs_model", "RNTC", "plate + legs + rotors"),
    ("four-axis", "four_axis", "NCFFC", "plate (paper)"),
    ("four-axis", "four_axis_legs_model", "NCFFC", "plate + legs + rotors"),
)
#: What the simulated plant leaves out or adds compared with the hardware (SPEC 2, 3, 6).
SIMULATION_DIFFERENCES = (
    "the simulated plant has exactly the geometry the controllers use and no amplifier or "
    "motor dynamics, backlash, structural compliance or calibration error; its only model "
    "errors are the leg bodies and the cylinders' reflected rotor inertia (unknown to the "
    "nominal model) and the LuGre friction's Stribeck and presliding terms (unknown to the "
    "feed-forward)")


def paper_bounds() -> dict:
    """``{experiment: {controller: (mm, deg)}}`` of the paper's numbers, for the bar chart."""
    return {"four_axis": {c: tuple(v[m][1] for m in MEASURES)
                          for c, v in PAPER_FOUR_AXIS.items()}}


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _fmt(x, digits: int = 3) -> str:
    return f"{x:.{digits}g}" if _finite(x) else "n/a"


def _controller_entry(summary: dict) -> dict:
    tracking = summary.get("tracking", {})
    entry = {"status": summary.get("status", "failed"),
             "max_translation_mm": summary.get("max_translation_mm"),
             "max_rotation_deg": summary.get("max_rotation_deg")}
    if tracking:
        entry["rms_translation_mm"] = max(tracking[d]["rms"] for d in ("x", "y", "z"))
        entry["rms_rotation_deg"] = max(tracking[d]["rms"] for d in ("roll", "pitch", "yaw"))
        entry["per_dof"] = tracking
    for key in ("message", "estimation", "saturated_fraction", "max_force_n", "fk_failures",
                "max_closure_gap_mm", "wall_time_s", "realtime_factor", "simulated_time_s",
                "samples", "window_s", "run_dir"):
        if key in summary:
            entry[key] = summary[key]
    return entry


def ranking(experiment: dict) -> dict:
    """Per measure: the simulated order of RNTC, NCFFC, PIDFFC, whether it is the paper's,
    and the ratios NCFFC/RNTC and PIDFFC/NCFFC."""
    out = {}
    for measure in MEASURES:
        values = {c: experiment.get(c, {}).get(measure) for c in RANKED}
        if not all(_finite(v) for v in values.values()):
            out[measure] = {"order": None, "reproduces": None}
            continue
        order = sorted(RANKED, key=lambda c: values[c])
        out[measure] = {
            "order": order, "reproduces": order == list(RANKED),
            "NCFFC_over_RNTC": values["NCFFC"] / values["RNTC"] if values["RNTC"] else None,
            "PIDFFC_over_NCFFC": (values["PIDFFC"] / values["NCFFC"]
                                  if values["NCFFC"] else None)}
    return out


def _paper_comparison(four_axis: dict) -> dict:
    out = {}
    for c, bounds in PAPER_FOUR_AXIS.items():
        out[c] = {}
        for measure, (relation, bound) in bounds.items():
            value = four_axis.get(c, {}).get(measure)
            holds = None
            if _finite(value):
                holds = value < bound if relation == "<" else value > bound
            out[c][measure] = {"paper": f"{relation} {bound}", "simulated": value,
                               "satisfies_paper_statement": holds}
    return out


def _gains_note(configs: dict[str, ControllerConfig]) -> dict:
    """What the controllers ran with, against the paper's values (the defaults)."""
    default = ControllerConfig()
    rntc = configs.get("RNTC", default)
    pid = configs.get("PIDFFC", default)
    return {"task_space_gains_are_papers":
            asdict(rntc.task_space) == asdict(default.task_space),
            "pid_gains_are_papers": asdict(pid.pid) == asdict(default.pid),
            "robust_term": asdict(rntc.robust),
            "pid": asdict(pid.pid)}


def build(summaries: dict, checks: dict, controller_configs: dict, settings: dict,
          figures: list[str]) -> dict:
    """``report.json``: ``summaries[experiment][controller]`` are the runs' summary.json
    dicts (with ``status``); ``checks`` the Fig. 5-7 numbers."""
    experiments = {e: {c: _controller_entry(s) for c, s in runs.items()}
                   for e, runs in summaries.items()}
    failed = [f"{e}/{c}" for e, runs in experiments.items() for c, r in runs.items()
              if r["status"] != "completed"]
    data = {
        "experiments": experiments,
        "ranking": {e: ranking(runs) for e, runs in experiments.items()},
        "paper": {"four_axis": {c: {m: f"{r} {b}" for m, (r, b) in v.items()}
                                for c, v in PAPER_FOUR_AXIS.items()},
                  "single_axis_roll": "RNTC best over all 6 DOF, slightly worse along roll",
                  "estimator_check_percent": f"< {PAPER_FIG5_LIMIT_PERCENT}",
                  "pid_vs_pidffc": "PID without friction feed-forward is much worse"},
        "checks": checks,
        "controllers": _gains_note(controller_configs),
        "settings": settings,
        "figures": figures,
        "all_completed": not failed,
        "failed_runs": failed,
    }
    if "four_axis" in experiments:
        data["paper_comparison"] = {"four_axis": _paper_comparison(experiments["four_axis"])}
    data["heave_offset"] = heave_offsets(experiments)
    data["reading"] = reading(data)
    return data


def heave_offsets(experiments: dict) -> list[dict]:
    """HEAVE_OFFSET_ROWS with each run's mean heave error (the offset) and max errors."""
    rows = []
    for label, e, c, model in HEAVE_OFFSET_ROWS:
        run = experiments.get(e, {}).get(c)
        if run is None:
            continue
        z = run.get("per_dof", {}).get("z", {})
        rows.append({"command": label, "experiment": e, "controller": c,
                     "nominal_model": model, "heave_offset_mm": z.get("mean"),
                     "heave_rms_mm": z.get("rms"),
                     "max_translation_mm": run.get("max_translation_mm"),
                     "max_rotation_deg": run.get("max_rotation_deg")})
    return rows


def heave_offset_table(data: dict) -> str:
    lines = ["| command | controller | nominal model | heave offset (mm) | heave RMS (mm) "
             "| max transl. (mm) | max rot. (deg) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: |"]
    for r in data.get("heave_offset", []):
        lines.append(f"| {r['command']} | {r['controller']} | {r['nominal_model']} "
                     f"| {_fmt(r['heave_offset_mm'])} | {_fmt(r['heave_rms_mm'])} "
                     f"| {_fmt(r['max_translation_mm'])} | {_fmt(r['max_rotation_deg'])} |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# The reading: sentences chosen by the numbers
# ------------------------------------------------------------------------------------------
def _ranking_sentence(title: str, runs: dict, measure: str, rank: dict) -> str:
    what, unit = MEASURES[measure]
    values = ", ".join(f"{c} {_fmt(runs[c][measure])} {unit}" for c in RANKED)
    if rank.get("order") is None:
        return f"{title}, max {what} error: no ranking (a run has no result): {values}."
    ratios = (f"NCFFC/RNTC = {_fmt(rank['NCFFC_over_RNTC'], 2)}x, "
              f"PIDFFC/NCFFC = {_fmt(rank['PIDFFC_over_NCFFC'], 2)}x")
    if rank["reproduces"]:
        return (f"{title}, max {what} error: the simulation reproduces the paper's ranking "
                f"RNTC < NCFFC < PIDFFC ({values}; {ratios}).")
    return (f"{title}, max {what} error: the simulation does NOT reproduce the ranking "
            f"RNTC < NCFFC < PIDFFC; its order is {' < '.join(rank['order'])} "
            f"({values}; {ratios}).")


def _inversion_reasons(data: dict) -> list[str]:
    out = []
    for e, runs in data["experiments"].items():
        for measure, rank in data["ranking"][e].items():
            order = rank.get("order")
            if not order or rank["reproduces"]:
                continue
            if order.index("PIDFFC") < max(order.index("RNTC"), order.index("NCFFC")):
                out.append(
                    f"Where PIDFFC beats a task-space controller ({TITLES[e]}, "
                    f"{MEASURES[measure][0]}), a likely cause is its integral action, which "
                    "removes the friction-induced length errors that the PD-type NCFFC/RNTC "
                    "leave (the paper notes the same effect at low velocity, Sec. 4.2).")
            if order.index("NCFFC") < order.index("RNTC"):
                robust = data["controllers"]["robust_term"]
                ratio = rank.get("NCFFC_over_RNTC")
                bound = robust["r0"] / (1.0 - robust["k3"])
                force = runs["RNTC"].get("max_force_n")
                tie = ratio is not None and ratio > 1.0 - TIE
                out.append(
                    f"NCFFC below RNTC ({TITLES[e]}, {MEASURES[measure][0]}"
                    + (f", a tie within {TIE:.0%}" if tie else f", by {_fmt(1 / ratio, 2)}x")
                    + f"): RNTC's robust term adds at most r0 / (1 - k3) = {_fmt(bound)} "
                    f"(task-space N, N m) to NCFFC's law, against peak cylinder forces of "
                    f"{_fmt(force)} N"
                    + (", so the two can differ only a little." if tie else
                       "; the difference comes from the term's boundary layer, where it acts "
                       f"as a gain of rho3^2 / ((1 - k3) eps2) = "
                       f"{_fmt(robust['r0'] ** 2 / ((1 - robust['k3']) * robust['eps2']))} "
                       "on the sliding variable s, not from its size."))
    return list(dict.fromkeys(out))


def _paper_size_sentences(data: dict) -> list[str]:
    comparison = data.get("paper_comparison", {}).get("four_axis")
    if not comparison:
        return []
    out, smaller, larger = [], [], []
    for c, measures in comparison.items():
        for measure, entry in measures.items():
            value, (relation, bound) = entry["simulated"], PAPER_FOUR_AXIS[c][measure]
            if not _finite(value):
                continue
            unit = MEASURES[measure][1]
            (smaller if value < bound else larger).append(
                f"{c} {_fmt(value)} {unit} (paper {relation} {bound} {unit})")
    rntc = comparison["RNTC"]
    held = [m for m in MEASURES if rntc[m]["satisfies_paper_statement"]]
    if len(held) == len(MEASURES):
        out.append("Four-axis RNTC meets the paper's bounds (< 0.4 mm, < 0.3 deg): "
                   f"{_fmt(rntc['max_translation_mm']['simulated'])} mm, "
                   f"{_fmt(rntc['max_rotation_deg']['simulated'])} deg.")
    elif any(rntc[m]["simulated"] is not None for m in MEASURES):
        missed = [MEASURES[m][0] for m in MEASURES if rntc[m]["satisfies_paper_statement"]
                  is False]
        out.append(f"Four-axis RNTC misses the paper's bound on the {' and '.join(missed)} "
                   "error: " + ", ".join(f"{_fmt(rntc[m]['simulated'])} {MEASURES[m][1]}"
                                          for m in MEASURES) + " against < 0.4 mm, < 0.3 deg.")
    if smaller:
        out.append("Below the paper's hardware values: " + "; ".join(smaller) + ".")
    if larger:
        out.append("At or above the paper's values: " + "; ".join(larger) + ".")
    if len(smaller) > len(larger):
        out.append("Most simulated errors are smaller than the hardware's, which is expected: "
                   f"{SIMULATION_DIFFERENCES}. The ranking, not the size, is what the "
                   "simulation can confirm.")
    elif larger:
        out.append("Errors at or above the hardware's point at effects the simulation "
                   f"exaggerates or the controllers were not tuned for: {SIMULATION_DIFFERENCES}"
                   "; the friction (LuGre with stick-slip) and the 3 ms loop with the "
                   "tracker's lag are the main sources left.")
    return out


def _single_axis_sentences(runs: dict) -> list[str]:
    if not all(_finite(runs.get(c, {}).get("max_translation_mm")) for c in RANKED):
        return []
    out = []
    best = {m: min(RANKED, key=lambda c: runs[c][m]) for m in MEASURES}
    if best["max_translation_mm"] == best["max_rotation_deg"] == "RNTC":
        out.append("Single-axis roll: RNTC has the smallest max error over all 6 DOF on both "
                   "measures, as in the paper (Figs. 8-10).")
    else:
        out.append("Single-axis roll: unlike the paper, RNTC is not best over all 6 DOF "
                   f"(smallest translational error: {best['max_translation_mm']}, smallest "
                   f"rotational error: {best['max_rotation_deg']}).")
    roll = {c: runs[c]["per_dof"]["roll"]["max"] for c in RANKED}
    off = {c: max(runs[c]["per_dof"][d]["max"] for d in ("pitch", "yaw")) for c in RANKED}
    rest = min(roll[c] for c in RANKED if c != "RNTC")
    if roll["RNTC"] > rest:
        out.append(f"Along roll itself RNTC ({_fmt(roll['RNTC'])} deg) is worse than the best "
                   f"of the others ({_fmt(rest)} deg), which matches the paper's 'slightly "
                   "worse along the command direction'"
                   + (f"; the gap is {_fmt(roll['RNTC'] / rest, 2)}x."
                      if rest > 0 else "."))
    else:
        out.append(f"Along roll itself RNTC ({_fmt(roll['RNTC'])} deg) is also the best "
                   f"(others from {_fmt(rest)} deg), unlike the paper, which found it "
                   "slightly worse there and credits PIDFFC's integral action under "
                   "stick-slip (Sec. 4.2); that advantage does not show in this simulation.")
    out.append("Off-axis rotation errors (pitch, yaw) under the roll command: "
               + ", ".join(f"{c} {_fmt(off[c])} deg" for c in RANKED) + ".")
    return out


def _bias_sentences(data: dict) -> list[str]:
    """A max error that is nearly its RMS is a constant offset, not a tracking lag."""
    out = []
    for e, runs in data["experiments"].items():
        for c in ("RNTC", "NCFFC"):
            per_dof = runs.get(c, {}).get("per_dof")
            if not per_dof:
                continue
            d = max(("x", "y", "z"), key=lambda k: per_dof[k]["max"])
            peak, rms = per_dof[d]["max"], per_dof[d]["rms"]
            if peak > 0 and rms / peak > BIAS_RATIO:
                out.append(f"{c}, {TITLES[e]}: its largest translational error (along {d}, "
                           f"{_fmt(peak)} mm) is nearly constant (RMS {_fmt(rms)} mm): an "
                           "offset that a PD-type task-space law without integral action "
                           "keeps, e.g. from weight the nominal model leaves out (the legs).")
    return out


def _check_sentences(checks: dict) -> list[str]:
    out = []
    fig5 = checks.get("estimator_check")
    if fig5:
        p = fig5["max_percent_of_home_length"]
        verdict = "reproduces" if p < PAPER_FIG5_LIMIT_PERCENT else "does NOT reproduce"
        out.append(f"Fig. 5: the IK of the estimated pose stays within {_fmt(p)} % of 435 mm "
                   f"({_fmt(fig5['max_mm'])} mm) of the measured lengths; the simulation "
                   f"{verdict} the paper's < 0.1 %.")
    fig6 = checks.get("angular_rate_check")
    if fig6:
        roll = fig6["error_deg_s"]["roll"]
        peak = fig6["peak_gyro_roll_rate_deg_s"]
        share = roll["rms"] / peak * 100 if peak > 0 else math.nan
        quality = "agrees closely with" if share < 5 else (
            "follows" if share < 15 else "departs noticeably from")
        out.append(f"Fig. 6: the estimated roll rate {quality} the rate gyro: error RMS "
                   f"{_fmt(roll['rms'])} deg/s, max {_fmt(roll['max'])} deg/s, against a "
                   f"peak rate of {_fmt(peak)} deg/s (RMS {_fmt(share, 2)} % of the peak).")
    fig7 = checks.get("pid_vs_pidffc")
    if fig7:
        pid, ffc = fig7["PID"]["max_roll_deg"], fig7["PIDFFC"]["max_roll_deg"]
        ratio = pid / ffc if ffc > 0 else math.inf
        if ratio >= 2:
            verdict = "much worse, as in the paper"
        elif ratio > 1:
            verdict = "worse, but by less than the paper's 'drastically'"
        else:
            verdict = "not worse, unlike the paper"
        out.append(f"Fig. 7: PID without friction feed-forward is {verdict}: max roll error "
                   f"{_fmt(pid)} deg against PIDFFC's {_fmt(ffc)} deg ({_fmt(ratio, 2)}x).")
    return out


def _payload_sentences(data: dict) -> list[str]:
    """Beyond the paper: how much each controller degrades under the unmodelled payload."""
    base = data["experiments"].get("four_axis", {})
    loaded = data["experiments"].get("four_axis_payload", {})
    measures = ("max_translation_mm", "max_rotation_deg")
    usable = [c for c in loaded if c in base
              and all(_finite(run.get(m)) and run.get(m) > 0
                      for run in (base[c], loaded[c]) for m in measures)]
    if not usable:
        return []
    mass = data["settings"].get("payload_mass_kg")
    parts = [f"{c} {_fmt(loaded[c][measures[0]])} mm / {_fmt(loaded[c][measures[1]])} deg "
             f"({_fmt(loaded[c][measures[0]] / base[c][measures[0]], 2)}x / "
             f"{_fmt(loaded[c][measures[1]] / base[c][measures[1]], 2)}x of its unloaded "
             "errors)" for c in usable]
    out = [f"Beyond the paper, a {_fmt(mass)} kg payload that only the plant knows: "
           + "; ".join(parts) + "."]
    if "RNTC" in usable and "NCFFC" in usable:
        verdicts = []
        for measure, name in zip(measures, ("translation", "rotation")):
            ratio = loaded["NCFFC"][measure] / loaded["RNTC"][measure]
            verdicts.append(f"{name}: " + ("RNTC ahead" if ratio > 1.05 else
                                           "NCFFC ahead" if ratio < 1 / 1.05 else "a tie")
                            + f" (NCFFC/RNTC = {_fmt(ratio, 2)}x)")
        out.append("Under the payload, RNTC against NCFFC, " + "; ".join(verdicts) + ".")
    if "PIDFFC" in usable and "RNTC" in usable and (
            loaded["PIDFFC"][measures[0]] < loaded["RNTC"][measures[0]]):
        out.append("The payload's weight is a static load: PIDFFC's integral action removes "
                   "its offset, while the task-space laws (PD plus a robust term bounded for "
                   "stability at 3 ms, docs/robust_term.md) keep a heave offset of about "
                   "weight / Kp_z.")
    integral = data["experiments"].get("four_axis_payload_integral", {}).get("RNTC", {})
    if "RNTC" in usable and all(_finite(integral.get(m)) for m in measures):
        before, after = loaded["RNTC"], integral
        out.append(f"With a task-space integral term added to RNTC (diagrams/"
                   f"four_axis_payload_integral.yaml), the payload run's errors go from "
                   f"{_fmt(before[measures[0]])} mm / {_fmt(before[measures[1]])} deg to "
                   f"{_fmt(after[measures[0]])} mm / {_fmt(after[measures[1]])} deg.")
    return out


def reading(data: dict) -> list[str]:
    """The report's reading, one sentence per finding, from ``data`` alone."""
    out = []
    for e in ("four_axis", "single_axis_roll"):
        if e in data["experiments"]:
            for measure, rank in data["ranking"][e].items():
                title = TITLES[e][0].upper() + TITLES[e][1:]
                out.append(_ranking_sentence(title, data["experiments"][e], measure, rank))
    out += _paper_size_sentences(data)
    if "single_axis_roll" in data["experiments"]:
        out += _single_axis_sentences(data["experiments"]["single_axis_roll"])
    out += _inversion_reasons(data)
    out += _bias_sentences(data)
    out += _check_sentences(data["checks"])
    out += _payload_sentences(data)
    if data["failed_runs"]:
        out.append("Runs that did not complete (their numbers cover only what was logged): "
                   + ", ".join(data["failed_runs"]) + ".")
    return out


# ------------------------------------------------------------------------------------------
# report.md
# ------------------------------------------------------------------------------------------
def _paper_cell(experiment: str, controller: str, measure: str) -> str:
    if experiment == "four_axis" and controller in PAPER_FOUR_AXIS:
        relation, bound = PAPER_FOUR_AXIS[controller][measure]
        return f"{relation} {bound}"
    if experiment == "single_axis_roll" and controller == "RNTC":
        return "best overall"
    return "-"


def results_table(data: dict) -> str:
    """The Markdown table of max errors per experiment and controller, beside the paper."""
    lines = ["| experiment | controller | status | max transl. (mm) | paper (mm) "
             "| max rot. (deg) | paper (deg) | RMS transl. (mm) | RMS rot. (deg) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for e, runs in data["experiments"].items():
        for c, r in runs.items():
            lines.append(
                f"| {e} | {c} | {r['status']} | {_fmt(r['max_translation_mm'])} "
                f"| {_paper_cell(e, c, 'max_translation_mm')} "
                f"| {_fmt(r['max_rotation_deg'])} | {_paper_cell(e, c, 'max_rotation_deg')} "
                f"| {_fmt(r.get('rms_translation_mm'))} | {_fmt(r.get('rms_rotation_deg'))} |")
    return "\n".join(lines)


def _checks_table(checks: dict) -> str:
    lines = ["| check | simulated | paper |", "| --- | --- | --- |"]
    if fig5 := checks.get("estimator_check"):
        lines.append(f"| Fig. 5: max IK(estimate) - measured length | "
                     f"{_fmt(fig5['max_percent_of_home_length'])} % of 435 mm "
                     f"({_fmt(fig5['max_mm'])} mm) | < 0.1 % |")
    if fig6 := checks.get("angular_rate_check"):
        roll = fig6["error_deg_s"]["roll"]
        lines.append(f"| Fig. 6: roll rate estimate - gyro | RMS {_fmt(roll['rms'])} deg/s, "
                     f"max {_fmt(roll['max'])} deg/s (peak rate "
                     f"{_fmt(fig6['peak_gyro_roll_rate_deg_s'])} deg/s) | agrees (plot) |")
    if fig7 := checks.get("pid_vs_pidffc"):
        lines.append(f"| Fig. 7: max roll error PID / PIDFFC | "
                     f"{_fmt(fig7['PID']['max_roll_deg'])} / "
                     f"{_fmt(fig7['PIDFFC']['max_roll_deg'])} deg | PID much worse |")
    return "\n".join(lines)


def markdown(data: dict) -> str:
    """``report.md`` from the dict of ``report.json``."""
    gains = data["controllers"]
    robust = gains["robust_term"]
    tuned = [("RNTC/NCFFC Kp2, Kv2, S2: " + ("the paper's (Sec. 4.2)"
                                              if gains["task_space_gains_are_papers"]
                                              else "changed from the paper's")),
             ("PIDFFC/PID: " + ("the paper's 100, 800, 20" if gains["pid_gains_are_papers"]
                                else "kp {kp}, ki {ki}, kd {kd}".format(**gains["pid"]))),
             ("RNTC robust term (not given by the paper, docs/robust_term.md): "
              + ", ".join(f"{k} = {_fmt(v)}" for k, v in robust.items()))]
    durations = sorted(set(data["settings"]["duration_s"].values()))
    starts = sorted(set(data["settings"]["metrics_start_s"].values()))
    parts = [
        "# Reproduction of the paper's experiments (Sec. 4)", "",
        f"Simulated runs of {', '.join(map(_fmt, durations))} s, errors measured from "
        f"{', '.join(map(_fmt, starts))} s on (after the command's fade-in); "
        f"{'all runs completed' if data['all_completed'] else 'NOT all runs completed'}; "
        f"runs took {_fmt(data['settings']['runs_wall_time_s'])} s of wall time on "
        f"{data['settings']['jobs']} process(es).", "",
        "## Maximum tracking errors", "", results_table(data), "",
        "## Estimation and PID checks", "", _checks_table(data["checks"]), "",
        "## Heave offset: the paper's plate-only nominal model and one with the legs "
        "(beyond the paper)", "", heave_offset_table(data), "",
        "## Reading", "", *[f"- {s}" for s in data["reading"]], "",
        "## Controller settings", "", *[f"- {t}" for t in tuned], "",
        "## Figures", "", *[f"- [{name}]({name})" for name in data["figures"]],
    ]
    if "html_replay" in data:
        parts += ["", f"Meshcat replay of the four-axis RNTC run: [{data['html_replay']}]"
                      f"({data['html_replay']})"]
    return "\n".join(parts) + "\n"
