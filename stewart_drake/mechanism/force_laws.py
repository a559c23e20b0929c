"""Force laws acting on each rod along its leg, written once over a math namespace.

A law is evaluated on numpy arrays (:data:`NUMPY`: tests, analyses, engines outside
Drake's diagram) or on Drake's symbolic expressions, which the plant's force elements
(:mod:`stewart_drake.hardware.force_elements`) compile into a C++ system. The cylinders'
friction (:mod:`.friction`) and the end stops (:mod:`stewart_drake.hardware.end_stops`)
are such laws.
"""

from types import SimpleNamespace

import numpy as np

#: Elementwise math on numpy arrays.
NUMPY = SimpleNamespace(exp=np.exp, maximum=np.maximum, minimum=np.minimum, where=np.where)


class LegForceLaw:
    """Interface of a law acting on each rod along its leg.

    ``num_states`` continuous states per leg (0 for a memoryless law);
    ``rates(i, z, l, v, m)`` -> list of state rates of leg i; ``force(i, z, l, v, m)`` ->
    axial force on rod i (N, positive extends). ``l`` is the cylinder length. A law with
    ``num_inputs`` > 0 reads that many signals shared by the legs (e.g. a brake command),
    given to it by :meth:`bind_inputs` before it is evaluated.
    """

    num_states = 0
    num_inputs = 0

    def bind_inputs(self, inputs) -> None:
        """The law's inputs (symbolic variables in a force element, numbers in numpy)."""

    def rates(self, i, z, l, v, m):
        return []

    def next_states(self, i, z, l, v, m, h):
        """The states after one step ``h`` of a discrete plant, velocity held (default:
        explicit Euler on :meth:`rates`)."""
        return [zk + h * r for zk, r in zip(z, self.rates(i, z, l, v, m))]

    def force(self, i, z, l, v, m):
        raise NotImplementedError


class SumOfLaws(LegForceLaw):
    """Several laws acting on the same rods, evaluated in one system (their states
    concatenated per leg)."""

    def __init__(self, laws):
        self.laws = list(laws)
        self.num_states = sum(law.num_states for law in self.laws)
        self.num_inputs = sum(law.num_inputs for law in self.laws)

    def bind_inputs(self, inputs) -> None:
        start = 0
        for law in self.laws:
            law.bind_inputs(inputs[start : start + law.num_inputs])
            start += law.num_inputs

    def _split(self, z):
        start = 0
        for law in self.laws:
            yield law, z[start : start + law.num_states]
            start += law.num_states

    def rates(self, i, z, l, v, m):
        return [r for law, zi in self._split(z) for r in law.rates(i, zi, l, v, m)]

    def next_states(self, i, z, l, v, m, h):
        return [r for law, zi in self._split(z) for r in law.next_states(i, zi, l, v, m, h)]

    def force(self, i, z, l, v, m):
        return sum(law.force(i, zi, l, v, m) for law, zi in self._split(z))
