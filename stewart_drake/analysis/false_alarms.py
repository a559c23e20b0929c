"""The supervisor's false-alarm matrix (docs/supervisor.md): every scenario of the library
(``diagrams/scenarios.yaml``) under the four controllers, on plants whose friction is as
identified, off in the plant and the feed-forward, off in the plant only, or 25 % above or
below the identified values, carrying no payload or an unknown 12 kg one (declared to the
supervisor as within the scenario's bounds, ``supervisor.unknown_payload_mass``): no run
may raise a fault but one the plant really has.

Cells whose scenarios are identical once the fields their controller never reads are set
aside (the library's checks share the experiments' commands; a joint-space PID reads no
task-space gains) are one run, counted for each cell (:func:`matrix_cells`). The runs go to
the Dask runner (:mod:`stewart_drake.experiments.batch`). ``python -m
stewart_drake.analysis.false_alarms`` prints the counts.

A fault raised in a run without injected faults is a false alarm unless the loop itself
fails: the same run with the supervisor off (its reference) ends outside the scenario's
``bounds:`` or does not complete. That is the joint-space PID on a plant without friction
and without a payload: the paper's derivative gain at 3 ms grows the light leg modes into a
limit cycle that saturates the drives on and off (docs/hold_oscillation.md; a reference
integration, Drake's RK3 at 1e-7, shows it too, docs/supervisor.md), which the supervisor
stops, as ``force_chattering`` or, where the identified friction is zero, as
``cylinder_not_following`` (the residual's rigid-body model does not hold in a 90 Hz cycle).
"""

from __future__ import annotations

import copy
import hashlib
import sys
import uuid
from dataclasses import dataclass, field

import numpy as np

from stewart_drake.digital.gains import PAPER_CONTROLLERS, TaskSpaceGains
from stewart_drake.experiments.batch import StopRequest, dask_client, run_tasks
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import (
    Scenario,
    dump_scenario,
    load_paper_scenario,
    load_scenario,
    paper_scenarios,
)
from stewart_drake.framework.sampled import SAMPLE_PERIOD

#: Friction of the plant and of the controllers' feed-forward, by case: (the plant's
#: friction as a multiple of the identified values or None for none, the feed-forward's
#: friction on).
FRICTION_CASES = {
    "as identified": (1.0, True),
    "off in plant and feed-forward": (None, False),
    "off in the plant only": (None, True),
    "+25 %": (1.25, True),
    "-25 %": (0.75, True),
}
PAYLOADS = (0.0, 12.0)  # kg, the four_axis_payload experiment's
#: Run length: the 1 s fade-in and a second at full amplitude (a half period of the slow
#: 0.5 Hz components: their peak speed and their peak excursion), the metrics after it.
DURATION = 2.0


@dataclass
class Cell:
    """One cell of the matrix and the scenario it runs."""

    scenario_name: str
    controller: str
    friction: str
    payload: float
    scenario: Scenario = field(repr=False)


def cell_scenario(
    name: str, controller: str, friction: str, payload: float, duration: float, base=None
):
    """The library's scenario ``name`` (``base``: it, already loaded) under ``controller``
    on the plant of the case."""
    scenario = copy.deepcopy(base) if base is not None else load_paper_scenario(name)
    scenario.duration = duration
    scenario.logging.metrics_start = min(scenario.logging.metrics_start, duration / 2)
    scenario.controller.kind = controller
    scale, feed_forward = FRICTION_CASES[friction]
    plant = scenario.plant.friction
    if scale is None:
        plant.enabled = False
    else:
        plant.coulomb = [scale * v for v in plant.coulomb]
        plant.viscous = [scale * v for v in plant.viscous]
    scenario.controller.feed_forward.friction.enabled = feed_forward
    scenario.plant.payload_mass = payload
    scenario.supervisor.unknown_payload_mass = max(
        scenario.supervisor.unknown_payload_mass, payload
    )
    scenario.validate()
    return scenario


def behaviour_key(scenario: Scenario) -> str:
    """Identical for two scenarios that run identically: the name and description set
    aside, and for a joint-space PID the task-space fields it never reads."""
    joint_space = scenario.controller.kind in ("PIDFFC", "PID")
    kept = (scenario.name, scenario.description)
    kept_controller = (scenario.controller.task_space, scenario.controller.nominal_model)
    try:  # set aside in place (a copy would cost a YAML round trip), then restored
        scenario.name, scenario.description = "cell", ""
        if joint_space:
            scenario.controller.task_space = TaskSpaceGains()
            scenario.controller.nominal_model = "plate"
        return hashlib.sha1(dump_scenario(scenario).encode()).hexdigest()
    finally:
        scenario.name, scenario.description = kept
        scenario.controller.task_space, scenario.controller.nominal_model = kept_controller


def matrix_cells(duration: float = DURATION, scenarios=None) -> dict[str, list[Cell]]:
    """Every cell, grouped by :func:`behaviour_key` (one run per group)."""
    groups: dict[str, list[Cell]] = {}
    for name in scenarios or paper_scenarios():
        base = load_paper_scenario(name)
        for controller in PAPER_CONTROLLERS:
            for friction in FRICTION_CASES:
                for payload in PAYLOADS:
                    scenario = cell_scenario(
                        name, controller, friction, payload, duration, base=base
                    )
                    cell = Cell(name, controller, friction, payload, scenario)
                    groups.setdefault(behaviour_key(scenario), []).append(cell)
    return groups


def run_cell(text: str, stop: StopRequest | None = None) -> dict | None:
    """Run one scenario (its YAML ``text``): its status, first fault, and for a run that
    raised one, its reference's verdict (see the module docstring). None: the job was
    stopped before it started."""
    stop = StopRequest(None) if stop is None else stop
    if stop.requested():
        return None
    scenario = load_scenario(text=text)
    result = run_scenario(scenario, progress=stop.check)
    first = result.summary.get("supervisor", {}).get("first_fault")
    row = {
        "status": result.status,
        "message": result.message,
        "fault": None,
        "true_alarm": False,
        "nan_logs": sorted(k for k, v in result.logs.items() if not np.isfinite(v).all()),
        "samples": int(round(result.simulated_time / SAMPLE_PERIOD)),
        "final_at_rest": result.summary.get("final", {}).get("at_rest"),
    }
    if first is not None:
        scenario.supervisor.enabled = False
        reference = run_scenario(scenario, progress=stop.check)
        row.update(
            fault=first["fault"],
            time_s=first["time_s"],
            leg=first["leg"],
            reference_status=reference.status,
            reference_message=reference.message,
            true_alarm=not reference.ok,
        )
    return row


def false_alarm_matrix(
    duration: float = DURATION, workers: int | None = None, scenarios=None, progress=None
):
    """Run the matrix on a LocalCluster of ``workers``; returns one row per cell (the cell's
    fields and its group's verdict). ``progress(done, total)``: called as runs finish."""
    groups = matrix_cells(duration, scenarios)
    verdicts: dict[str, dict] = {}

    def report():
        if progress is not None:
            progress(len(verdicts), len(groups))

    def done(args, row):
        if row is not None:
            verdicts[args[0]] = row
        report()

    def failed(args, error):
        verdicts[args[0]] = {"status": "failed", "fault": None, "message": repr(error)}
        report()

    tasks = [(key, (key, dump_scenario(cells[0].scenario))) for key, cells in groups.items()]
    with dask_client(workers=workers) as client:
        run_tasks(
            client,
            _run_group,
            tasks,
            done,
            failed,
            f"false-alarms-{uuid.uuid4().hex[:8]}",
        )
    rows = []
    for key, cells in groups.items():
        for cell in cells:
            rows.append(
                dict(
                    scenario=cell.scenario_name,
                    controller=cell.controller,
                    friction=cell.friction,
                    payload_kg=cell.payload,
                    group=key[:12],
                    **verdicts.get(key, {"status": "missing", "fault": None}),
                )
            )
    return rows


def _run_group(key: str, text: str, stop: StopRequest | None = None):
    return run_cell(text, stop)


def counts(rows) -> dict:
    """Cells, runs, faults raised, false and true alarms."""
    faulted = [r for r in rows if r.get("fault")]
    return {
        "cells": len(rows),
        "runs": len({r["group"] for r in rows}),
        "completed": sum(r["status"] == "completed" for r in rows),
        "faults_raised": len(faulted),
        "false_alarms": sum(not r.get("true_alarm") for r in faulted),
        "true_alarms": sum(bool(r.get("true_alarm")) for r in faulted),
        "other_status": sum(r["status"] not in ("completed", "faulted") for r in rows),
    }


def table(rows) -> str:
    """Markdown: per controller and friction case, the cells and the faults raised."""
    lines = [
        "| controller | friction | cells | faults raised | of which true alarms |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for controller in PAPER_CONTROLLERS:
        for friction in FRICTION_CASES:
            these = [
                r for r in rows if r["controller"] == controller and r["friction"] == friction
            ]
            faults = [r for r in these if r.get("fault")]
            true = sum(bool(r.get("true_alarm")) for r in faults)
            lines.append(f"| {controller} | {friction} | {len(these)} | {len(faults)} | {true} |")
    return "\n".join(lines)


def write_report(rows, out_dir) -> dict:
    """``false_alarms.json`` (the counts and one row per cell) and ``false_alarms.md`` (the
    counts and :func:`table`) into ``out_dir``; returns the counts."""
    import json
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    total = counts(rows)
    (out / "false_alarms.json").write_text(
        json.dumps({"counts": total, "rows": rows}, indent=1, default=str) + "\n"
    )
    text = "\n".join(f"- {k}: {v}" for k, v in total.items())
    (out / "false_alarms.md").write_text(f"{text}\n\n{table(rows)}\n")
    return total


def main(argv=None) -> int:
    import json

    rows = false_alarm_matrix()
    print(json.dumps(counts(rows)), file=sys.stderr)
    print(table(rows))
    return 0 if counts(rows)["false_alarms"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
