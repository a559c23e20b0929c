"""The 6-DOF pose estimator of paper Sec. 4: lengths -> trackers -> Newton-Raphson FK.

The paper's five steps (docs/paper.md, "Sensing and estimation"), every 3 ms:

1. read the six cylinder lengths (input ``measured_lengths``), corrected by what is known of
   the encoders' calibration (``EstimatorConfig.encoder_calibration``; none by default,
   identified by kinematic calibration, docs/calibration.md);
2. an alpha-beta-gamma tracker on each length (:mod:`stewart_drake.digital.tracker`);
3. forward kinematics by Newton-Raphson on the *tracked* lengths, warm-started from the
   pose tracker's prediction (then, if that fails, from the last converged solution);
4. an alpha-beta-gamma tracker on each task coordinate -> ``q_hat, qdot_hat, qddot_hat``;
5. (the controller uses these estimates).

A sample whose lengths are not all finite, or whose FK does not converge, is reported on
``fk_status`` and does not update the pose tracker, which coasts on its prediction; a
non-finite length also leaves that length's tracker on its prediction. No output is NaN.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from stewart_drake.digital.estimator_kernel import (
    ESTIMATOR_OUTPUTS,
    ESTIMATOR_PARAMETERS,
    ESTIMATOR_STATE,
    estimator_step,
)
from stewart_drake.digital.tracker import AlphaBetaGammaTracker, TrackerConfig
from stewart_drake.framework.errors import require, require_vector
from stewart_drake.framework.sampled import SAMPLE_PERIOD, SampledSystem
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics

#: Output ports, in the order of the step's output vector, with their sizes.
OUTPUTS = ESTIMATOR_OUTPUTS
#: Largest known zero offset (m; the sensor's zero offset and bias together) and scale error.
MAX_ENCODER_OFFSET, MAX_ENCODER_SCALE_ERROR = 0.01, 0.1


@dataclass
class EncoderCalibration:
    """What the estimator knows of each encoder's calibration: the inverse of the length
    sensor's reading model (``LengthSensorConfig``). A reading ``z`` is taken as the length
    ``l = L0 + (z - L0 - zero_offsets) / (1 + scale_errors)``, ``L0`` being the geometry's
    ``home_length`` (the length the encoders are homed to). ``zero_offsets`` (m) stand for
    the sensor's zero offset and bias together (no measurement tells them apart). Zero, the
    default: the readings are taken as the lengths."""

    zero_offsets: list[float] = field(default_factory=lambda: [0.0] * 6)  # m
    scale_errors: list[float] = field(default_factory=lambda: [0.0] * 6)  # relative

    def validate(self, prefix: str = "estimator.encoder_calibration") -> None:
        legs = tuple(f"leg {i}" for i in range(6))
        for name, limit, unit in (
            ("zero_offsets", MAX_ENCODER_OFFSET, "m"),
            ("scale_errors", MAX_ENCODER_SCALE_ERROR, "relative"),
        ):
            require_vector(getattr(self, name), f"{prefix}.{name}", legs, limit, unit)

    def lengths(self, readings, reference_length: float) -> np.ndarray:
        """The lengths that ``readings`` (..., 6) stand for (m)."""
        readings = np.asarray(readings, dtype=float)
        return reference_length + (
            readings - reference_length - np.asarray(self.zero_offsets, dtype=float)
        ) / (1.0 + np.asarray(self.scale_errors, dtype=float))


@dataclass
class EstimatorConfig:
    """Tuning of :class:`PoseEstimator` (defaults: paper Sec. 4 and docs/tracker.md)."""

    length_tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(theta=0.2))
    pose_tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(theta=0.2))
    fk_tolerance: float = 1e-7  # m, max |IK(q) - l| (paper Sec. 4.1)
    fk_max_iterations: int = 20
    period: float = SAMPLE_PERIOD  # s
    encoder_calibration: EncoderCalibration = field(default_factory=EncoderCalibration)

    def __post_init__(self):
        self.validate()

    def validate(self, prefix: str = "estimator") -> None:
        """Check every field (again after a YAML loader has set them)."""
        for name in ("length_tracker", "pose_tracker"):
            tracker = getattr(self, name)
            require(
                isinstance(tracker, TrackerConfig), f"{prefix}.{name}", tracker, "a TrackerConfig"
            )
            tracker.validate(f"{prefix}.{name}")
        require(
            math.isfinite(self.fk_tolerance) and 0.0 < self.fk_tolerance <= 1e-3,
            f"{prefix}.fk_tolerance",
            self.fk_tolerance,
            "(0, 1e-3] m",
        )
        require(
            isinstance(self.fk_max_iterations, int) and 1 <= self.fk_max_iterations <= 100,
            f"{prefix}.fk_max_iterations",
            self.fk_max_iterations,
            "an int in [1, 100]",
        )
        require(
            math.isfinite(self.period) and 0.0 < self.period <= 0.1,
            f"{prefix}.period",
            self.period,
            "(0, 0.1] s",
        )
        require(
            isinstance(self.encoder_calibration, EncoderCalibration),
            f"{prefix}.encoder_calibration",
            self.encoder_calibration,
            "an EncoderCalibration",
        )
        self.encoder_calibration.validate(f"{prefix}.encoder_calibration")


class PoseEstimator(SampledSystem):
    """Paper Sec. 4's estimator as a 3 ms :class:`SampledSystem`.

    Input ``measured_lengths`` (6, m). Outputs ``lengths_hat`` (6), ``length_rates_hat`` (6),
    ``q_hat`` (6), ``qdot_hat`` (6, Euler-angle rates), ``qddot_hat`` (6) and ``fk_status``
    (3: ``[converged 1/0, Newton iterations, residual max |IK(q) - l| in m]``; the residual
    is ``inf`` when the lengths were not finite and FK was not attempted).

    Discrete state (:data:`.estimator_kernel.ESTIMATOR_STATE`, 42): the length tracker
    ``[x; v; a]`` (3 x 6, row-major), the pose tracker (3 x 6) and the last converged FK
    pose (6). ``config=None`` means
    ``EstimatorConfig()``; ``initial_pose=None`` means ``geometry.home_pose``. On noise-free
    lengths the estimate is exact only to FK's tolerance (docs/tracker.md).
    """

    def __init__(
        self,
        geometry: PlatformGeometry,
        config: EstimatorConfig | None = None,
        *,
        initial_pose=None,
        offset: float = 0.0,
    ):
        config = EstimatorConfig() if config is None else config
        config.validate()  # again: a YAML loader sets fields after __post_init__
        super().__init__(period=config.period, offset=offset)
        self.geometry = geometry
        self.config = config
        self.length_tracker = AlphaBetaGammaTracker(config.length_tracker.gains(), self.period)
        self.pose_tracker = AlphaBetaGammaTracker(config.pose_tracker.gains(), self.period)
        self._lengths_port = self.DeclareVectorInputPort("measured_lengths", 6)
        # The compiled step's constant parameters, packed once.
        self._parameters = ESTIMATOR_PARAMETERS.pack(
            length_transition=self.length_tracker.transition,
            length_gain=self.length_tracker.gain,
            pose_transition=self.pose_tracker.transition,
            pose_gain=self.pose_tracker.gain,
            a=geometry.base_points,
            b=geometry.top_points,
            home=geometry.home_pose,
            fk_tolerance=config.fk_tolerance,
            fk_max_iterations=config.fk_max_iterations,
            encoder_reference=geometry.home_length,
            encoder_offsets=config.encoder_calibration.zero_offsets,
            encoder_inverse_gains=1.0
            / (1.0 + np.asarray(config.encoder_calibration.scale_errors)),
        )
        self.declare_sampled_state(
            self.rest_state(geometry.home_pose if initial_pose is None else initial_pose)
        )
        self.declare_sampled_outputs(OUTPUTS)

    # -- state --------------------------------------------------------------------------
    def rest_state(self, q0) -> np.ndarray:
        """Both trackers at rest at ``q0`` (lengths ``IK(q0)``), as a state vector (42)."""
        q0 = np.asarray(q0, dtype=float)
        require(
            q0.shape == (6,) and bool(np.all(np.isfinite(q0))),
            "initial pose",
            q0,
            "6 finite numbers [x, y, z, roll, pitch, yaw]",
        )
        return ESTIMATOR_STATE.pack(
            length_tracker=self.length_tracker.rest_state(inverse_kinematics(self.geometry, q0)),
            pose_tracker=self.pose_tracker.rest_state(q0),
            last_converged=q0,
        )

    def set_initial_pose(self, context, q0) -> None:
        """Put both trackers at rest at ``q0`` in this system's (sub)context."""
        self.set_state(context, self.rest_state(q0))

    # -- the 3 ms step ------------------------------------------------------------------
    def write_step(self, context, x, out):
        """One sample in a single compiled call (:func:`.estimator_kernel.estimator_step`):
        ``out = [y, x_next]``."""
        estimator_step(x, self._lengths_port.Eval(context), self._parameters, out)
