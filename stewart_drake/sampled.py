"""The digital stages of the 3 ms loop as Drake LeafSystems (zero-order hold).

Hardware reads the encoders at ``t_k``, estimates, computes the control and writes the D/A
within a small fraction of the 3 ms period. :class:`SampledSystem` reproduces that timing in a
Drake diagram without a chain of one-period delays: its discrete state holds what was
committed up to the previous sample, and its outputs are ``step(state, inputs)`` evaluated
on the inputs held since the last sample. Because the inputs of a stage are themselves
sample-and-hold signals (the sensor, the reference), each output is constant between
samples (a zero-order hold), is cached (prerequisites: the discrete state and the inputs,
never time or the plant's continuous state) and so is computed once per period, and the
periodic update at ``t_{k+1}`` commits the very same cached step. A chain
sensor -> estimator -> controller therefore acts on the sample taken at ``t_k`` from
``t_k`` on, as the hardware does.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

#: The paper's sampling time (Sec. 4).
SAMPLE_PERIOD = 0.003


class SampledSystem(LeafSystem):
    """Base of a discrete stage whose outputs are ``step(x_k, u_k)``, held for one period.

    A subclass declares its input ports, calls :meth:`_declare_sampled_state` once and
    :meth:`_declare_sampled_output` for each output, and implements :meth:`_step`, which
    returns ``(x_next, y)``: the state to commit at the next sample and the concatenated
    output vector. ``_step`` must depend only on the discrete state and the inputs.
    """

    def __init__(self, period: float = SAMPLE_PERIOD, offset: float = 0.0):
        super().__init__()
        self.period = float(period)
        self.offset = float(offset)
        self._output_size = 0
        self._state_index = None
        self._step_cache = None

    # -- declaration helpers ----------------------------------------------------------
    def _declare_sampled_state(self, x0) -> None:
        x0 = np.asarray(x0, dtype=float)
        self._state_index = self.DeclareDiscreteState(BasicVector(x0))
        self._step_cache = self.DeclareCacheEntry(
            description="sampled step",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(object()).Clone,
                calc=self._calc_step_cache),
            prerequisites_of_calc={self.xd_ticket(), self.all_input_ports_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.offset, self._commit)

    def _declare_sampled_output(self, name: str, size: int):
        start = self._output_size
        self._output_size += size
        stop = self._output_size

        def calc(context, output):
            output.SetFromVector(self._step_cache.Eval(context)[1][start:stop])

        return self.DeclareVectorOutputPort(
            name, size, calc, prerequisites_of_calc={self._step_cache.ticket()})

    # -- mechanism --------------------------------------------------------------------
    def _calc_step_cache(self, context, abstract_value) -> None:
        x = context.get_discrete_state(self._state_index).get_value()
        x_next, y = self._step(context, np.array(x))
        abstract_value.set_value((np.asarray(x_next, dtype=float), np.asarray(y, dtype=float)))

    def _commit(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            self._step_cache.Eval(context)[0])

    def _step(self, context, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    # -- user helpers -----------------------------------------------------------------
    def set_state(self, context, x) -> None:
        """Overwrite the committed state in this system's (sub)context."""
        context.get_mutable_discrete_state(self._state_index).SetFromVector(
            np.asarray(x, dtype=float))

    def get_state(self, context) -> np.ndarray:
        return np.array(context.get_discrete_state(self._state_index).get_value())
