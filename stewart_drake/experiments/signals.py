"""What each logged signal is: its columns' names, units and meaning, one declarative table.

A run's ``logs.npz`` holds one array per signal of
:data:`stewart_drake.experiments.wiring.LOGGED` (samples x width) plus ``time``; the
table :data:`SIGNALS` names every column of each, with its SI unit, so that a run describes
itself (``signals.json`` beside ``logs.npz``, written by :func:`describe_signals`) and
``stewart-drake export`` writes headers such as ``pose.x [m]`` or ``force.leg3 [N]``.

Conventions (docs/paper.md, "Conventions"): a pose is ``q = [x, y, z, roll, pitch, yaw]``
of the top plate in the base frame (m, rad; Z-Y-X Euler angles), its rate ``qdot`` the
position rates and the Euler-angle rates (m/s, rad/s), not the body angular velocity (the
rate gyro's). Legs are numbered 0-5, as in a scenario's ``faults: legs:`` and the
supervisor's messages. A column's column name is ``<signal>.<field>``, except the
reference's, which are ``q_d.<axis>``, ``qdot_d.<axis>`` and ``qddot_d.<axis>``.

The sliding variable depends on the law: task space (RNTC, NCFFC: ``s = q~dot + S q~``,
per axis) or joint space (PIDFFC, PID: per leg); a controller of your own gets neutral
column names (:data:`CONTROLLER_SPACES`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from stewart_drake.digital.supervisor import FAULTS, STATES
from stewart_drake.mechanism.geometry import AXES

#: The format of a signals description (``signals.json``), bumped on an incompatible change.
FORMAT = "stewart_drake.signals/1"
SIGNALS_FILE = "signals.json"
LEGS = tuple(f"leg{i}" for i in range(6))
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
RATE_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
ACCELERATION_UNITS = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")
#: A dimensionless quantity (a flag, a count, a ratio).
ONE = "1"


@dataclass(frozen=True)
class Column:
    """One column of a logged signal."""

    name: str  # e.g. "pose.x"
    unit: str  # SI, "1" for a flag, count or code
    meaning: str
    levels: tuple[str, ...] = ()  # an enumeration: the name of each code 0, 1, ...


@dataclass(frozen=True)
class Signal:
    """One logged signal: its meaning and its columns, in order."""

    meaning: str
    columns: tuple[Column, ...]

    @property
    def width(self) -> int:
        return len(self.columns)


def per_axis(prefix: str, units, meaning: str) -> tuple[Column, ...]:
    """Six columns ``<prefix>.x`` ... ``<prefix>.yaw``."""
    return tuple(
        Column(f"{prefix}.{axis}", unit, f"{meaning}, {axis}") for axis, unit in zip(AXES, units)
    )


def per_leg(prefix: str, unit: str, meaning: str) -> tuple[Column, ...]:
    """Six columns ``<prefix>.leg0`` ... ``<prefix>.leg5``."""
    return tuple(Column(f"{prefix}.{leg}", unit, f"{meaning}, {leg}") for leg in LEGS)


TIME = Column("time", "s", "simulated time; row k holds the values in effect at time[k]")

#: Every signal of :data:`.wiring.LOGGED`, by name (the sliding variable: see
#: :data:`SLIDING_VARIABLE`).
SIGNALS: dict[str, Signal] = {
    "reference": Signal(
        "the command the controller tracks, [q_d, qdot_d, qddot_d] (digital/commands.py)",
        per_axis("q_d", POSE_UNITS, "desired pose")
        + per_axis("qdot_d", RATE_UNITS, "desired pose rate (Euler-angle rates)")
        + per_axis("qddot_d", ACCELERATION_UNITS, "desired pose acceleration"),
    ),
    "pose": Signal(
        "the plate's true pose q (plant truth)",
        per_axis("pose", POSE_UNITS, "true pose"),
    ),
    "velocity": Signal(
        "the plate's true pose rate qdot (Euler-angle rates; plant truth)",
        per_axis("velocity", RATE_UNITS, "true pose rate"),
    ),
    "leg_lengths": Signal(
        "the cylinders' true lengths, joint centre to joint centre (plant truth)",
        per_leg("leg_lengths", "m", "true cylinder length"),
    ),
    "closure_gap": Signal(
        "distance between each rod tip and its plate anchor: the closure's stretch (plant truth)",
        per_leg("closure_gap", "m", "loop-closure gap"),
    ),
    "measured_lengths": Signal(
        "the length sensor's output: quantised, noisy, sampled and held every 3 ms",
        per_leg("measured_lengths", "m", "measured cylinder length"),
    ),
    "encoder_readings": Signal(
        "the lengths the estimator reads (the measured lengths after any injected encoder fault)",
        per_leg("encoder_readings", "m", "encoder reading"),
    ),
    "gyro": Signal(
        "the rate gyro: the plate's body angular velocity in the plate frame, 12-bit",
        tuple(
            Column(f"gyro.{axis}", "rad/s", f"body angular velocity about the plate's {axis} axis")
            for axis in ("x", "y", "z")
        ),
    ),
    "lengths_hat": Signal(
        "the length trackers' estimates (paper Sec. 4, step 2)",
        per_leg("lengths_hat", "m", "estimated cylinder length"),
    ),
    "length_rates_hat": Signal(
        "the length trackers' rate estimates",
        per_leg("length_rates_hat", "m/s", "estimated cylinder length rate"),
    ),
    "q_hat": Signal(
        "the estimated pose (forward kinematics + pose tracker, paper Sec. 4)",
        per_axis("q_hat", POSE_UNITS, "estimated pose"),
    ),
    "qdot_hat": Signal(
        "the estimated pose rate (Euler-angle rates)",
        per_axis("qdot_hat", RATE_UNITS, "estimated pose rate"),
    ),
    "qddot_hat": Signal(
        "the estimated pose acceleration",
        per_axis("qddot_hat", ACCELERATION_UNITS, "estimated pose acceleration"),
    ),
    "fk_status": Signal(
        "the forward kinematics of the sample (Newton-Raphson on the tracked lengths)",
        (
            Column("fk_status.converged", ONE, "1 if FK converged, else 0 (the tracker coasts)"),
            Column("fk_status.iterations", ONE, "Newton iterations"),
            Column(
                "fk_status.residual",
                "m",
                "max |IK(q) - l| at the solution; inf when the lengths were not finite",
            ),
        ),
    ),
    "force": Signal(
        "the controller's cylinder forces, saturated at the effort limit (2670 N)",
        per_leg("force", "N", "commanded cylinder force"),
    ),
    "saturated": Signal(
        "where the controller's force was clipped at the effort limit",
        per_leg("saturated", ONE, "1 if clipped, else 0"),
    ),
    "w2_norm": Signal(
        "||w2|| = rho3 ||s|| of RNTC's robust term (Eq. 15); 0 without it",
        (
            Column(
                "w2_norm",
                "N (m/s | rad/s)",
                "rho3 (N) times the norm of s, whose entries mix m/s and rad/s",
            ),
        ),
    ),
    "supervisor_status": Signal(
        "the safety supervisor's state (docs/supervisor.md)",
        (
            Column("supervisor_status.state", ONE, "the supervisor's mode", STATES),
            Column(
                "supervisor_status.fault_code",
                ONE,
                "the first fault detected (0: none)",
                ("none", *FAULTS),
            ),
            Column(
                "supervisor_status.fault_leg", ONE, "the leg blamed for it (-1: none or not one)"
            ),
            Column("supervisor_status.fault_time", "s", "when it was detected (-1: no fault)"),
        ),
    ),
    "force_residual": Signal(
        "the supervisor's estimate of force sent minus force delivered, per cylinder",
        per_leg("force_residual", "N", "force residual"),
    ),
    "applied_force": Signal(
        "the force that reaches the plant (after the supervisor, any force fault and the "
        "actuators)",
        per_leg("applied_force", "N", "applied cylinder force"),
    ),
}

#: The sliding variable's columns, by the space of the law that computes it.
SLIDING_VARIABLE: dict[str, Signal] = {
    "task": Signal(
        "the law's sliding variable s = q~dot + S q~ (task space, Eq. 12)",
        per_axis("sliding_variable", RATE_UNITS, "sliding variable"),
    ),
    "joint": Signal(
        "the PID's sliding variable l~dot + (kp/kd) l~ per cylinder (l~ = l - l_d)",
        per_leg("sliding_variable", "m/s", "sliding variable"),
    ),
    "other": Signal(
        "the sliding variable of a controller of your own (its units are the law's)",
        tuple(
            Column(f"sliding_variable.{i}", "?", f"sliding variable, component {i}")
            for i in range(6)
        ),
    ),
}
#: The paper's controllers, by the space their law works in (any other: ``other``).
CONTROLLER_SPACES = {"RNTC": "task", "NCFFC": "task", "PIDFFC": "joint", "PID": "joint"}


def signal_table(controller: str | None = None) -> dict[str, Signal]:
    """:data:`SIGNALS` with the sliding variable of ``controller``'s law, in the order of
    the loop's loggers."""
    space = CONTROLLER_SPACES.get(controller or "", "other")
    table = dict(SIGNALS)
    table["sliding_variable"] = SLIDING_VARIABLE[space]
    return table


def generic_signal(name: str, width: int) -> Signal:
    """A signal the table does not describe (or not at this width): neutral column names,
    unit unknown."""
    return Signal(
        "not described by this version's table",
        tuple(Column(f"{name}.{i}", "?", "unknown") for i in range(width)),
    )


def describe_signals(widths: dict[str, int], controller: str | None = None) -> dict:
    """The JSON-ready description of a run's signals: ``widths`` maps each logged name
    (``time`` aside) to its number of columns. A signal the table does not know, or knows at
    another width, gets neutral names (:func:`generic_signal`) and is listed under
    ``undescribed``."""
    table = signal_table(controller)
    signals, undescribed = {}, []
    for name, width in widths.items():
        if name == TIME.name:
            continue
        signal = table.get(name)
        if signal is None or signal.width != width:
            undescribed.append(name)
            signal = generic_signal(name, width)
        signals[name] = {
            "meaning": signal.meaning,
            "columns": [
                {"name": c.name, "unit": c.unit, "meaning": c.meaning}
                | ({"levels": list(c.levels)} if c.levels else {})
                for c in signal.columns
            ],
        }
    return {
        "format": FORMAT,
        "controller": controller,
        "time": {"name": TIME.name, "unit": TIME.unit, "meaning": TIME.meaning},
        "signals": signals,
        "undescribed": undescribed,
    }


def widths_of(logs: dict) -> dict[str, int]:
    """``{signal: number of columns}`` of a logs dict (samples x width arrays)."""
    return {
        name: (1 if getattr(values, "ndim", 1) == 1 else int(values.shape[1]))
        for name, values in logs.items()
    }


def signals_json(logs: dict, controller: str | None = None) -> str:
    """``signals.json``'s text for a run's logs (written beside ``logs.npz``)."""
    return json.dumps(describe_signals(widths_of(logs), controller), indent=1) + "\n"
