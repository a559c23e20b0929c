"""The reference faults of docs/supervisor.md and what the supervisor makes of them.

:data:`CASES` is the table of faults injected into the four-axis scenario (one per kind of
faults.py, plus the variants the loop absorbs); :func:`run_case` runs one under a
controller and measures it from the logs: detection time, detector, reaction, where the
plate stopped and how it ended. ``python -m stewart_drake.analysis.fault_cases`` prints the table
of docs/supervisor.md (RNTC and PIDFFC, the supervisor's defaults).
"""

import math
import sys
from dataclasses import dataclass

import numpy as np

from stewart_drake.digital.supervisor import STATES, fault_name
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.hardware.faults import FaultConfig
from stewart_drake.mechanism.rotations import rotation_matrix


@dataclass(frozen=True)
class Case:
    """One fault: kind, magnitude, duration (s), legs; ``expect``: whether the supervisor
    must detect it (False: a fault the loop absorbs within its bounds, reported as such)."""

    kind: str
    magnitude: float = 0.0
    duration: float = math.inf
    legs: tuple = (2,)
    expect: bool = True

    @property
    def label(self) -> str:
        m = "" if self.magnitude == 0 else f" {self.magnitude:g}"
        unit = {
            "bias": " m",
            "spike": " m",
            "inconsistent": " m",
            "noise": " m",
            "delay": " samples",
            "force_scale": "x",
        }.get(self.kind, "")
        d = "permanent" if math.isinf(self.duration) else f"{self.duration * 1e3:g} ms"
        legs = ",".join(map(str, self.legs))
        return f"{self.kind}{m}{unit if m else ''}, {d}, leg {legs}"


CASES = (
    Case("dropout"),
    Case("frozen"),
    Case("bias", 0.005),
    Case("spike", 0.01, 0.003),
    Case("inconsistent", 0.02, legs=(0, 1)),
    Case("noise", 0.002, 0.1),
    Case("force_cut", duration=0.5),
    Case("force_scale", -1.0),
    Case("delay", 10, legs=(0, 1, 2, 3, 4, 5)),
)
#: Smaller variants: a bias below the jump limit (the loop absorbs it, not detectable with
#: six encoders), half the force, a 9 ms delay.
VARIANTS = (
    Case("bias", 0.002, expect=False),
    Case("force_scale", 0.5),
    Case("delay", 3, legs=(0, 1, 2, 3, 4, 5)),
)


def case_scenario(
    case: Case,
    controller: str,
    start: float = 0.5,
    duration: float = 3.5,
    overrides=(),
    **supervisor,
):
    """The four-axis scenario with ``case`` injected at ``start``; ``overrides``:
    ``KEY=VALUE`` strings as ``--set`` takes them (e.g. ``plant.friction.enabled=false``);
    ``supervisor``: fields of the supervisor section to override (e.g.
    ``reaction="forces_off"``)."""
    scenario = load_paper_scenario("four_axis", overrides=overrides)
    scenario.name = f"fault_{case.kind}"
    scenario.duration = duration
    scenario.logging.metrics_start = min(start, duration / 2)
    scenario.controller.kind = controller
    scenario.faults = [
        FaultConfig(
            kind=case.kind,
            start=start,
            duration=case.duration,
            legs=list(case.legs),
            magnitude=case.magnitude,
        )
    ]
    for name, value in supervisor.items():
        setattr(scenario.supervisor, name, value)
    scenario.validate()
    return scenario


def top_points(geometry, poses) -> np.ndarray:
    """The plate's six joint centres in the base frame, (samples, 6, 3)."""
    poses = np.atleast_2d(poses)
    return np.array([q[:3] + geometry.top_points @ rotation_matrix(q[3:6]).T for q in poses])


def measure(result, start: float) -> dict:
    """Detection, reaction and final state of a faulted run, from its logs (m, s)."""
    logs, scenario = result.logs, result.scenario
    g = scenario.geometry
    t, status = logs["time"], logs["supervisor_status"]
    tripped = np.flatnonzero(status[:, 0] != 0)
    k0 = int(np.searchsorted(t, start - 1e-9))
    row = {"status": result.status, "detected": bool(len(tripped))}
    nan = sorted(k for k, v in logs.items() if k != "encoder_readings" and np.isnan(v).any())
    row["nan_logs"] = nan
    speed = np.linalg.norm(logs["velocity"][-1, :3])
    lengths = logs["leg_lengths"][-1]
    row.update(
        final_speed_mm_s=float(speed * 1e3),
        final_rate_deg_s=float(np.degrees(np.abs(logs["velocity"][-1, 3:]).max())),
        final_lengths_mm=[float(lengths.min() * 1e3), float(lengths.max() * 1e3)],
        final_state=STATES[int(status[-1, 0])],
    )
    if not len(tripped):
        error = np.abs(logs["pose"][k0:] - logs["reference"][k0:, :6])
        row.update(
            max_error_after_fault_mm=float(error[:, :3].max() * 1e3),
            max_error_after_fault_deg=float(np.degrees(error[:, 3:].max())),
        )
        return row
    first = status[tripped[0]]
    row.update(
        fault=fault_name(first[1]),
        leg=int(first[2]),
        time_s=float(first[3]),
        detection_ms=float((first[3] - start) * 1e3),
        reaction=result.summary["supervisor"]["reaction"],
    )
    hold = np.flatnonzero(status[:, 0] == 1)
    points = top_points(g, logs["pose"])
    if len(hold):  # where the controlled stop held the plate, against where the fault began
        end = hold[-1]
        row["hold_offset_mm"] = float(np.linalg.norm(points[end] - points[k0], axis=1).max() * 1e3)
        row["hold_speed_mm_s"] = float(np.linalg.norm(logs["velocity"][end, :3]) * 1e3)
        row["max_offset_in_hold_mm"] = float(
            np.linalg.norm(points[hold] - points[k0], axis=2).max() * 1e3
        )
    return row


def run_case(
    case: Case,
    controller: str,
    start: float = 0.5,
    duration: float = 3.5,
    out_dir=None,
    overrides=(),
    **supervisor,
) -> dict:
    scenario = case_scenario(case, controller, start, duration, overrides, **supervisor)
    result = run_scenario(scenario, out_dir)
    row = measure(result, start)
    row.update(case=case.label, controller=controller, wall_time_s=result.wall_time)
    return row


def table(rows) -> str:
    """The markdown table of docs/supervisor.md."""
    lines = [
        "| fault | controller | detected by | leg | after (ms) | reaction | plate held "
        "within (mm) | final state | final legs (mm) | run status |",
        "| --- | --- | --- | ---: | ---: | --- | ---: | --- | --- | --- |",
    ]
    for r in rows:
        if r["detected"]:
            held = f"{r['hold_offset_mm']:.2f}" if "hold_offset_mm" in r else "-"
            lines.append(
                f"| {r['case']} | {r['controller']} | {r['fault']} | "
                f"{r['leg'] if r['leg'] >= 0 else '-'} | {r['detection_ms']:.0f} | "
                f"{r['reaction']} | {held} | {r['final_state']}, "
                f"{r['final_speed_mm_s']:.2f} mm/s | {r['final_lengths_mm'][0]:.1f}-"
                f"{r['final_lengths_mm'][1]:.1f} | {r['status']} |"
            )
        else:
            lines.append(
                f"| {r['case']} | {r['controller']} | not detected (error after the fault "
                f"{r['max_error_after_fault_mm']:.2f} mm, {r['max_error_after_fault_deg']:.2f}"
                f" deg) | - | - | - | - | tracking | - | {r['status']} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    import json

    rows = []
    for case in CASES + VARIANTS:
        for controller in ("RNTC", "PIDFFC"):
            rows.append(run_case(case, controller))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    for controller in ("RNTC", "PIDFFC"):
        for case, fields, note in (
            (CASES[1], dict(reaction="forces_off"), "forces_off"),
            (
                CASES[6],
                dict(actuator_reaction="controlled_stop"),
                "actuator_reaction: controlled_stop",
            ),
        ):
            row = run_case(case, controller, **fields)
            row["case"] += f" ({note})"
            rows.append(row)
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
