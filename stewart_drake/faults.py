"""Fault injection as systems of the diagram (issue 9, item 2): the scenario's ``faults:``.

Each fault is a :class:`FaultConfig` (kind, start time, duration, legs, magnitude). Two
3 ms :class:`~stewart_drake.sampled.SampledSystem` stages apply them, so a fault acts on the
held samples exactly as a broken encoder or amplifier would:

* :class:`EncoderFaults` between the :class:`~stewart_drake.sensors.LengthSensor` and what
  reads the encoders (estimator and supervisor): ``dropout`` (NaN), ``frozen`` (the reading
  held at its value before the fault), ``bias`` (+ magnitude m), ``spike`` (+ magnitude m
  for ``duration``, by default one sample), ``inconsistent`` (+m, -m, +m, ... on the listed
  legs: a set of lengths that does not close), ``noise`` (+ magnitude m times a seeded
  standard normal draw per sample).
* :class:`ForceFaults` between the supervisor and the plant: ``force_cut`` (0 N),
  ``force_scale`` (times magnitude), ``delay`` (the listed legs receive the force of
  ``magnitude`` samples earlier).

A fault is active on the samples ``t_k`` with ``start <= t_k < start + duration``;
``duration: .inf`` is permanent. Times are taken from a sample counter in the discrete
state (the step depends on the state and the inputs only, as every sampled stage here).
With no fault of their kind the stages pass their input through unchanged.
"""


import math
from dataclasses import dataclass, field

import numpy as np

from .errors import require
from .sampled import SAMPLE_PERIOD, SampledSystem

ENCODER_KINDS = ("dropout", "frozen", "bias", "spike", "inconsistent", "noise")
FORCE_KINDS = ("force_cut", "force_scale", "delay")
KINDS = ENCODER_KINDS + FORCE_KINDS
#: Allowed magnitude per kind: (lowest, highest, unit); None: the magnitude is not used.
MAGNITUDE_RANGE = {
    "dropout": None, "frozen": None, "force_cut": None,
    "bias": (-0.2, 0.2, "m"), "spike": (-0.2, 0.2, "m"), "inconsistent": (-0.2, 0.2, "m"),
    "noise": (0.0, 0.05, "m (standard deviation)"),
    "force_scale": (-2.0, 2.0, "(factor)"),
    "delay": (1, 100, "samples"),
}
#: Rows of the seeded noise table of ``noise`` faults (repeats after 196 s at 3 ms).
NOISE_ROWS = 2**16


@dataclass
class FaultConfig:
    """One injected fault (s, m, N; legs numbered 0-5 as in geometry.py)."""

    kind: str = "dropout"
    start: float = 0.5  # s
    duration: float = math.inf  # s; .inf: permanent
    legs: list[int] = field(default_factory=lambda: [0])
    magnitude: float = 0.0  # see MAGNITUDE_RANGE
    seed: int = 0  # noise faults

    def validate(self, prefix: str = "faults[0]") -> None:
        require(self.kind in KINDS, f"{prefix}.kind", self.kind, f"one of {', '.join(KINDS)}")
        require(isinstance(self.start, (int, float)) and math.isfinite(self.start)
                and self.start >= 0, f"{prefix}.start", self.start, ">= 0 s, finite")
        require(isinstance(self.duration, (int, float)) and not math.isnan(self.duration)
                and self.duration > 0, f"{prefix}.duration", self.duration,
                "> 0 s (.inf: permanent)")
        require(isinstance(self.legs, list) and 1 <= len(self.legs) <= 6
                and all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i <= 5
                        for i in self.legs) and len(set(self.legs)) == len(self.legs),
                f"{prefix}.legs", self.legs, "1 to 6 distinct leg numbers in 0-5")
        require(isinstance(self.seed, int) and not isinstance(self.seed, bool)
                and self.seed >= 0, f"{prefix}.seed", self.seed, "an integer >= 0")
        allowed = MAGNITUDE_RANGE[self.kind]
        m = self.magnitude
        finite = isinstance(m, (int, float)) and math.isfinite(m)
        if allowed is None:
            require(finite and m == 0, f"{prefix}.magnitude", m,
                    f"0 (a {self.kind} fault has no magnitude)")
            return
        lo, hi, unit = allowed
        if self.kind == "delay":
            require(finite and float(m).is_integer() and lo <= m <= hi,
                    f"{prefix}.magnitude", m, f"an integer in [{lo}, {hi}] {unit}")
        else:
            require(finite and lo <= m <= hi and m != 0 if self.kind != "force_scale"
                    else finite and lo <= m <= hi and m != 1, f"{prefix}.magnitude", m,
                    f"[{lo:g}, {hi:g}] {unit}, and not "
                    f"{'1' if self.kind == 'force_scale' else '0'} (no fault)")

    @property
    def end(self) -> float:
        return self.start + self.duration

    def active(self, t: float) -> bool:
        return self.start <= t + 1e-9 < self.end


def validate_faults(faults: list, prefix: str = "faults") -> None:
    """Check every fault of a scenario's ``faults:`` list."""
    require(isinstance(faults, list), prefix, faults, "a list of faults")
    for i, fault in enumerate(faults):
        require(isinstance(fault, FaultConfig), f"{prefix}[{i}]", fault, "a fault mapping")
        fault.validate(f"{prefix}[{i}]")


class _FaultStage(SampledSystem):
    """A 6-channel pass-through stage with a sample counter in its discrete state."""

    def __init__(self, faults, kinds, input_name, output_name, extra_state: int,
                 period: float = SAMPLE_PERIOD, offset: float = 0.0):
        super().__init__(period, offset)
        self.faults = [f for f in faults if f.kind in kinds]
        for fault in self.faults:
            fault.validate()
        self._input = self.DeclareVectorInputPort(input_name, 6)
        self._declare_sampled_state(np.zeros(1 + extra_state))
        self._declare_sampled_output(output_name, 6)

    def sample_time(self, x) -> float:
        return float(x[0]) * self.period


class EncoderFaults(_FaultStage):
    """Input ``lengths`` (6, the encoder readings); output ``faulty_lengths`` (6).

    Discrete state: ``[sample counter, last output (6)]`` (the frozen value)."""

    def __init__(self, faults=(), period: float = SAMPLE_PERIOD, offset: float = 0.0):
        super().__init__(faults, ENCODER_KINDS, "lengths", "faulty_lengths", 6, period,
                         offset)
        seeds = sorted({f.seed for f in self.faults if f.kind == "noise"})
        self._noise = {s: np.random.default_rng(s).standard_normal((NOISE_ROWS, 6))
                       for s in seeds}
        self._frozen_started = False

    def set_initial_lengths(self, context, lengths) -> None:
        x = self.get_state(context)
        x[1:7] = lengths
        self.set_state(context, x)

    def _step(self, context, x):
        z = np.array(self._input.Eval(context), dtype=float)
        k = int(x[0])
        t = k * self.period
        y = z.copy()
        for fault in self.faults:
            if not fault.active(t):
                continue
            legs = fault.legs
            if fault.kind == "dropout":
                y[legs] = math.nan
            elif fault.kind == "frozen":
                y[legs] = x[1:7][legs] if t > fault.start + 1e-9 else z[legs]
            elif fault.kind in ("bias", "spike"):
                y[legs] += fault.magnitude
            elif fault.kind == "inconsistent":
                y[legs] += fault.magnitude * np.resize([1.0, -1.0], len(legs))
            elif fault.kind == "noise":
                y[legs] += fault.magnitude * self._noise[fault.seed][k % NOISE_ROWS][legs]
        x_next = np.concatenate(([k + 1.0], y))
        return x_next, y


class ForceFaults(_FaultStage):
    """Input ``force`` (6, N, what the supervisor sends); output ``faulty_force`` (6, what
    the amplifiers deliver). Discrete state: ``[sample counter, the last D forces (6 D)]``
    with ``D`` the longest ``delay`` (newest first)."""

    def __init__(self, faults=(), period: float = SAMPLE_PERIOD, offset: float = 0.0):
        depth = max([int(f.magnitude) for f in faults if f.kind == "delay"], default=0)
        super().__init__(faults, FORCE_KINDS, "force", "faulty_force", 6 * depth, period,
                         offset)
        self.depth = depth

    def _step(self, context, x):
        f = np.array(self._input.Eval(context), dtype=float)
        k = int(x[0])
        t = k * self.period
        history = x[1:].reshape(self.depth, 6)  # history[j]: the force of j + 1 samples ago
        y = f.copy()
        for fault in self.faults:
            if not fault.active(t):
                continue
            legs = fault.legs
            if fault.kind == "force_cut":
                y[legs] = 0.0
            elif fault.kind == "force_scale":
                y[legs] *= fault.magnitude
            elif fault.kind == "delay":
                y[legs] = history[int(fault.magnitude) - 1][legs]
        if self.depth:
            history = np.vstack((f, history[:-1]))
        return np.concatenate(([k + 1.0], history.ravel())), y

    def set_initial_force(self, context, force) -> None:
        """Fill the delay line with ``force`` (the force at rest at t = 0)."""
        x = self.get_state(context)
        x[1:] = np.tile(np.asarray(force, dtype=float), self.depth)
        self.set_state(context, x)
