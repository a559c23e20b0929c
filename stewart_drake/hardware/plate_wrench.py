"""An external wrench on the top plate: the disturbance a tool or a payload's contact puts on
it, for the platform's compliance (docs/frequency_response.md).

:class:`PlateWrench` turns a 6-vector ``[fx, fy, fz, tx, ty, tz]`` (N, N m), expressed in
the base frame L (the world) and applied at the plate's origin (the origin of U, which is
also the plate body's centre of mass; docs/paper.md, "Conventions"), into the
``ExternallyAppliedSpatialForce`` list that the plant's
``get_applied_spatial_force_input_port()`` takes. The order is that of the task
coordinates: a force along x, y, z drives x, y, z and, at a level plate, a torque about
x, y, z drives roll, pitch and yaw.

Its output depends on its input only (not on time or the plant's state): fed by a sampled
source it is recomputed once per sample, not at every integrator step.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

#: The wrench's components, in the order of the input vector, with their units.
WRENCH_COMPONENTS = (
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("tx", "N m"),
    ("ty", "N m"),
    ("tz", "N m"),
)


class PlateWrench(LeafSystem):
    """Input ``wrench`` (6: force in N, torque in N m, world frame, at the plate's origin);
    output ``spatial_forces`` (a list of one ``ExternallyAppliedSpatialForce`` on
    ``body_index``, the plate)."""

    def __init__(self, body_index):
        super().__init__()
        self._body_index = body_index
        self._wrench = self.DeclareVectorInputPort("wrench", len(WRENCH_COMPONENTS))
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc,
            prerequisites_of_calc={self.input_port_ticket(self._wrench.get_index())},
        )

    def _calc(self, context, output) -> None:
        w = self._wrench.Eval(context)
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = np.zeros(3)
        force.F_Bq_W = SpatialForce(tau=np.asarray(w[3:6]), f=np.asarray(w[0:3]))
        output.set_value([force])
