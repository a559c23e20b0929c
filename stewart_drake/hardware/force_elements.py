"""Per-cylinder force elements on the plant's applied-generalized-force input, in C++.

A force law of :mod:`stewart_drake.mechanism.force_laws`, written once over a math
namespace (``NUMPY`` for arrays, :data:`SYMBOLIC` here for Drake expressions), becomes a
``SymbolicVectorSystem`` (a C++ LeafSystem: no Python in the plant's derivative
evaluations) behind a ``MatrixGain`` that gathers the legs' ``[l, ldot]`` from the plant
state (and, for a law with inputs, appends them: input port ``law_inputs``, e.g. the brake
command); the law's output is the whole generalized force vector (the six axial forces at the
legs' velocity indices, zero elsewhere: a scattering gain after it would cost a system and
a port evaluation per derivative, 6 % of the plant alone's time). The result is a
small Diagram with named ports ``plant_state`` (in) and ``generalized_force`` (out).
"""

from types import SimpleNamespace

import numpy as np
import pydrake.symbolic as sym
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    MatrixGain,
    Multiplexer,
    SymbolicVectorSystem,
)

from stewart_drake.mechanism.force_laws import LegForceLaw
from stewart_drake.mechanism.friction import FrictionConfig, LuGreFriction

#: The law's elementwise operations on pydrake.symbolic expressions (the same names as
#: :data:`stewart_drake.mechanism.force_laws.NUMPY`).
#: The input port of a force element whose law has inputs.
LAW_INPUTS = "law_inputs"
SYMBOLIC = SimpleNamespace(exp=sym.exp, maximum=sym.max, minimum=sym.min, where=sym.if_then_else)


def build_leg_force_element(
    name: str,
    law: LegForceLaw,
    leg_position_indices,
    leg_velocity_indices,
    num_positions: int,
    num_velocities: int,
    length_offset: float = 0.0,
    time_period: float = 0.0,
):
    """Diagram ``name``: plant_state -> [l, ldot] -> law -> generalized_force (nv).

    ``l = q + length_offset`` for each leg's prismatic coordinate q; a law that does not
    use ``l`` may pass ``leg_position_indices=None``. ``time_period`` > 0 makes the law's
    states discrete, updated by ``law.next_states`` every ``time_period`` (a discrete
    plant's step, at the same instants, so the law steps exactly with the plant).
    """
    v_index = np.asarray(leg_velocity_indices, dtype=int)
    n_legs = len(v_index)
    nx = num_positions + num_velocities
    extra = law.num_inputs
    gather = np.zeros((2 * n_legs + extra, nx + extra))
    if leg_position_indices is not None:  # else the law sees l = length_offset
        gather[np.arange(n_legs), np.asarray(leg_position_indices, dtype=int)] = 1.0
    gather[n_legs + np.arange(n_legs), num_positions + v_index] = 1.0
    gather[2 * n_legs + np.arange(extra), nx + np.arange(extra)] = 1.0

    builder = DiagramBuilder()
    select = builder.AddNamedSystem("gather_legs", MatrixGain(gather))
    u = sym.MakeVectorContinuousVariable(2 * n_legs + extra, "u")
    if extra:
        law.bind_inputs([u[2 * n_legs + k] for k in range(extra)])
    ns = law.num_states
    z = sym.MakeVectorContinuousVariable(ns * n_legs, "z") if ns else np.array([])
    lengths = [u[i] + length_offset for i in range(n_legs)]
    speeds = [u[n_legs + i] for i in range(n_legs)]
    rates, forces = [], [sym.Expression(0.0)] * num_velocities
    for i in range(n_legs):
        zi = z[ns * i : ns * (i + 1)]
        if time_period > 0.0:
            rates += [
                r + sym.Expression(0.0)
                for r in law.next_states(i, zi, lengths[i], speeds[i], SYMBOLIC, time_period)
            ]
        else:
            rates += [
                r + sym.Expression(0.0) for r in law.rates(i, zi, lengths[i], speeds[i], SYMBOLIC)
            ]
        forces[v_index[i]] = law.force(i, zi, lengths[i], speeds[i], SYMBOLIC) + sym.Expression(
            0.0
        )
    if not ns:  # in a continuous diagram a stateless SymbolicVectorSystem asserts in
        # DoCalcTimeDerivatives (Drake 1.51); one constant state costs nothing
        z, rates = sym.MakeVectorContinuousVariable(1, "unused"), [sym.Expression(0.0)]
        if time_period > 0.0:
            rates = [sym.Expression(z[0])]
    core = builder.AddNamedSystem(
        "law",
        SymbolicVectorSystem(
            state=z, input=u, dynamics=rates, output=forces, time_period=float(time_period)
        ),
    )
    if extra:
        inputs = builder.AddNamedSystem("law_inputs", Multiplexer([nx, extra]))
        builder.ExportInput(inputs.get_input_port(0), "plant_state")
        builder.ExportInput(inputs.get_input_port(1), LAW_INPUTS)
        builder.Connect(inputs.get_output_port(), select.get_input_port())
    else:
        builder.ExportInput(select.get_input_port(), "plant_state")
    builder.Connect(select.get_output_port(), core.get_input_port())
    builder.ExportOutput(core.get_output_port(), "generalized_force")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


def build_zero_force_element(name: str, num_positions: int, num_velocities: int):
    """The same ports, no force: stands in for a disabled element."""
    builder = DiagramBuilder()
    select = builder.AddNamedSystem(
        "ignore_state", MatrixGain(np.zeros((1, num_positions + num_velocities)))
    )
    zero = builder.AddNamedSystem("zero", ConstantVectorSource(np.zeros(num_velocities)))
    builder.ExportInput(select.get_input_port(), "plant_state")
    builder.ExportOutput(zero.get_output_port(), "generalized_force")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


def CylinderFriction(
    config: FrictionConfig, leg_velocity_indices, num_positions: int, num_velocities: int
):
    """The six cylinders' LuGre friction as a force element (a Diagram of C++ systems).

    Input ``plant_state``; output ``generalized_force`` (``num_velocities``), nonzero at
    the prismatic joints' velocity indices. Its continuous state holds the six bristle
    deflections (zero: relaxed). The viscous part is the plant's native joint damping.
    """
    if not config.enabled or not np.any(config.coulomb_array > 0):
        return build_zero_force_element("cylinder_friction", num_positions, num_velocities)
    return build_leg_force_element(
        "cylinder_friction",
        LuGreFriction(config),
        None,
        leg_velocity_indices,
        num_positions,
        num_velocities,
    )
