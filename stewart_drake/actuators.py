"""The cylinders' drives between the controller's force command and the plant (paper
Sec. 4.2: a +/-10 V D/A, current amplifiers of 267 N/V and the motors).

The paper's controllers assume the commanded force is the force applied. The real chain
differs by: a gain error of each amplifier (its N/V off by a fraction), the current loop's
lag (a first-order force response with time constant ``time_constant``) and the control
computer's output latency (the command of sample k reaches the D/A ``latency_samples``
samples of 3 ms later)::

    applied = LowPass_tau( (1 + gain_errors) * command(t - latency_samples * 3 ms) )

:class:`Actuators` is that chain as a small Diagram of Drake primitives
(``ZeroOrderHold`` + ``DiscreteTimeDelay`` -> ``Gain`` -> :class:`ForceLag`, each added only
when it does something), with the input ``commanded_force`` and the output
``applied_force`` (6, N).
The default config is the identity (a ``PassThrough``): the paper's assumption.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    DiscreteTimeDelay,
    Gain,
    PassThrough,
    ZeroOrderHold,
)

from .errors import require
from .sampled import SAMPLE_PERIOD

MAX_LATENCY_SAMPLES = 20  # 60 ms: far past what a 3 ms loop survives


@dataclass
class ActuatorConfig:
    """The force path of the six drives; the identity by default."""

    gain_errors: list[float] = field(default_factory=lambda: [0.0] * 6)  # relative, per leg
    time_constant: float = 0.0  # s, first-order force lag (0: none)
    latency_samples: int = 0  # whole 3 ms samples between command and D/A output

    def __post_init__(self):
        self.validate()

    def validate(self, prefix: str = "actuators") -> None:
        require(len(self.gain_errors) == 6, f"{prefix}.gain_errors", self.gain_errors,
                "a list of 6 values")
        for i, value in enumerate(self.gain_errors):
            require(math.isfinite(value) and -1.0 <= value <= 1.0,
                    f"{prefix}.gain_errors[{i}]", value, "[-1, 1] (relative; -1: a dead drive)")
        require(math.isfinite(self.time_constant) and 0.0 <= self.time_constant <= 0.1,
                f"{prefix}.time_constant", self.time_constant, "[0, 0.1] s")
        require(isinstance(self.latency_samples, int) and not isinstance(
            self.latency_samples, bool) and 0 <= self.latency_samples <= MAX_LATENCY_SAMPLES,
            f"{prefix}.latency_samples", self.latency_samples,
            f"an integer in [0, {MAX_LATENCY_SAMPLES}] (samples of {SAMPLE_PERIOD * 1e3:g} ms)")

    @property
    def is_identity(self) -> bool:
        return (self.latency_samples == 0 and self.time_constant == 0.0
                and not np.any(self.gain_errors))

    @property
    def is_continuous(self) -> bool:
        """True when the output is a continuous state (the lag), not a held sample."""
        return self.time_constant > 0.0


class Actuators(Diagram):
    """Commanded -> applied cylinder forces (see the module docstring). Input
    ``commanded_force`` (6, N), output ``applied_force`` (6, N). ``integrator_step``: the
    plant's fixed integration step, if it has one (see :class:`ForceLag`)."""

    def __init__(self, config: ActuatorConfig | None = None, integrator_step: float = 0.0):
        super().__init__()
        self.config = ActuatorConfig() if config is None else config
        self.config.validate()
        c = self.config
        builder = DiagramBuilder()
        self._gain = 1.0 + np.asarray(c.gain_errors, dtype=float)
        self._delays, self._lag = [], None
        stages = []
        if c.latency_samples > 0:
            # A stage sampling at t_k takes the command held before t_k's updates, the one
            # of t_{k-1}: a hold is one sample of latency; DiscreteTimeDelay(n) holds
            # n + 1 samples (its own sampling included).
            self._delays.append(builder.AddNamedSystem(
                "latency", ZeroOrderHold(SAMPLE_PERIOD, 6) if c.latency_samples == 1 else
                DiscreteTimeDelay(SAMPLE_PERIOD, c.latency_samples - 1, 6)))
            stages += self._delays
        if np.any(c.gain_errors):
            stages.append(builder.AddNamedSystem("amplifier_gain", Gain(self._gain)))
        if c.time_constant > 0.0:
            self._lag = builder.AddNamedSystem("force_lag",
                                               ForceLag(c.time_constant, integrator_step))
            stages.append(self._lag)
        if not stages:
            stages.append(builder.AddNamedSystem("identity", PassThrough(6)))
        for upstream, downstream in zip(stages, stages[1:]):
            builder.Connect(upstream.get_output_port(0), downstream.get_input_port(0))
        builder.ExportInput(stages[0].get_input_port(0), "commanded_force")
        builder.ExportOutput(stages[-1].get_output_port(0), "applied_force")
        builder.BuildInto(self)
        self.set_name("actuators")

    def set_initial_force(self, context, applied_force) -> None:
        """Start in steady state: the latency buffer holds the command that gives
        ``applied_force`` (6, N) and the lag outputs it (``context``: this diagram's)."""
        applied = np.asarray(applied_force, dtype=float)
        for delay in self._delays:
            sub = self.GetMutableSubsystemContext(delay, context)
            copies = sub.get_discrete_state_vector().size() // 6
            sub.SetDiscreteState(np.tile(applied / self._gain, copies))
        if self._lag is not None:
            sub = self.GetMutableSubsystemContext(self._lag, context)
            self._lag.set_initial_output(sub, applied)


class ForceLag(LeafSystem):
    """A first-order lag ``tau y' = u - y`` (6 channels), solved exactly for an input held
    between the 3 ms samples (the D/A's zero-order hold):
    ``y(t) = u_k + (y(t_k) - u_k) exp(-(t - t_k) / tau)`` on ``[t_k, t_{k+1})``.

    Exact at any time constant, where a continuous state integrated by the plant's
    fixed-step explicit integrator (0.5 ms) would be unstable below 0.25 ms, and a servo
    amplifier's current loop is faster than that. The output is the mean of ``y`` over
    ``[t, t + step]``, ``step`` being the fixed integrator step that will hold it (0: the
    value at ``t``, for error-controlled integrators): the plant then receives the exact
    impulse of the lag, and a lag of 1 us gives the run without a lag. The discrete state
    holds ``y(t_k)`` and ``t_k``. Input ``u`` (6), output ``y`` (6).
    """

    def __init__(self, time_constant: float, step: float = 0.0,
                 period: float = SAMPLE_PERIOD):
        super().__init__()
        require(math.isfinite(time_constant) and time_constant > 0, "actuators.time_constant",
                time_constant, "> 0 s")
        self.time_constant = tau = float(time_constant)
        self._mean_factor = tau / step * -math.expm1(-step / tau) if step > 0 else 1.0
        self._u = self.DeclareVectorInputPort("u", 6)
        self._state = self.DeclareDiscreteState(7)  # y(t_k) (6), t_k
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("y", 6, self._output, prerequisites_of_calc={
            self.time_ticket(), self.xd_ticket(), self._u.ticket()})

    def _value(self, context, t: float, mean_factor: float = 1.0) -> np.ndarray:
        x = context.get_discrete_state(self._state).get_value()
        u = self._u.Eval(context)
        decay = math.exp(-max(0.0, t - x[6]) / self.time_constant) * mean_factor
        return u + (x[:6] - u) * decay

    def _update(self, context, discrete_state) -> None:
        t = context.get_time()
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.append(self._value(context, t), t))

    def _output(self, context, output) -> None:
        output.SetFromVector(self._value(context, context.get_time(), self._mean_factor))

    def set_initial_output(self, context, y) -> None:
        context.SetDiscreteState(np.append(np.asarray(y, dtype=float), context.get_time()))
