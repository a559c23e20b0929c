"""stewart_drake: a Drake digital twin of a 6-DOF Stewart platform with task-space control.

The public API is re-exported here; see the README for the pipeline.
"""

from .errors import ConfigurationError
from .geometry import CylinderParameters, PlatformGeometry
from .kinematics import (
                         FKBatchResult,
                         FKResult,
                         FKStatus,
                         euler_rate_matrix,
                         forward_kinematics,
                         forward_kinematics_batch,
                         inverse_kinematics,
                         jacobian,
                         rotation_matrix,
)

__all__ = [
    "ConfigurationError", "CylinderParameters", "PlatformGeometry", "FKBatchResult",
    "FKResult", "FKStatus", "euler_rate_matrix", "forward_kinematics",
    "forward_kinematics_batch", "inverse_kinematics", "jacobian", "rotation_matrix",
]
