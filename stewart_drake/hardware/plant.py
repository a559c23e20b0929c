"""The simulated platform: MultibodyPlant + SceneGraph with closed loops, friction, end stops.

:func:`add_stewart_platform` parses the SDFormat model (docs/paper.md, "The simulated plant") into
a builder and adds the force elements that a continuous plant lacks: per-cylinder dry friction
(:mod:`.friction`; viscous friction is native joint damping) and the stroke end stops
(:mod:`.end_stops`), plus :class:`PlatformTruth`, which reads the true task pose, its velocity, the
leg lengths and the loop-closure gap off the plant state.

Two closures from the same model and geometry: ``bushing`` (default; a continuous plant,
integrate it with :func:`default_simulator_config`) and ``ball_constraint`` (Drake's SAP
ball constraints on a discrete plant).
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Cylinder
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import (
    ForceElementIndex,
    JacobianWrtVariable,
    LinearBushingRollPitchYaw,
    MultibodyForces,
    SpatialInertia,
)
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import DiagramBuilder

from stewart_drake.framework.errors import (
    ConfigurationError,
    SelfChecking,
    require,
    require_vector,
)
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.brakes import BrakeConfig, HoldingBrakeLaw
from stewart_drake.hardware.end_stops import EndStopConfig, EndStopLaw
from stewart_drake.hardware.force_elements import (
    LAW_INPUTS,
    build_leg_force_element,
    build_zero_force_element,
)
from stewart_drake.hardware.model import (
    CLOSURES,
    MODEL_NAME,
    REPO_MODEL_PATH,
    BushingParameters,
    leg_home_rotations,
    leg_joint_state,
    model_sdf,
)
from stewart_drake.hardware.plant_errors import CalibrationErrors, ModelErrors
from stewart_drake.hardware.truth import PlatformTruth
from stewart_drake.mechanism.force_laws import SumOfLaws
from stewart_drake.mechanism.friction import FrictionConfig, LuGreFriction
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics
from stewart_drake.mechanism.leg_stiffness import DEFAULT_CLOSURE
from stewart_drake.mechanism.rotations import euler_rate_matrix, rotation_matrix


@dataclass
class PlantConfig(SelfChecking):
    """How the plant is built. SI units."""

    closure: str = "bushing"  # "bushing" (continuous) or "ball_constraint" (discrete SAP)
    # The leg's axial stiffness and damping (docs/leg_stiffness.md, leg_stiffness.py) and
    # the softer spring across it (see BushingParameters).
    bushing_stiffness: float = DEFAULT_CLOSURE.stiffness  # N/m, along the leg
    bushing_lateral_stiffness: float = DEFAULT_CLOSURE.lateral_stiffness  # N/m, across
    bushing_damping: float = DEFAULT_CLOSURE.damping  # N s/m, along the leg
    bushing_lateral_damping: float = DEFAULT_CLOSURE.lateral_damping  # N s/m, across
    discrete_time_step: float = 1e-3  # s, ball_constraint only; divides 3 ms
    model_file: str = ""  # empty: the model generated from the geometry
    # A payload rigidly fixed on the plate, known to the plant only (the controllers'
    # nominal model keeps the bare plate): a solid cylinder of radius 0.12 m whose centre
    # of mass is payload_height above the plate.
    payload_mass: float = 0.0  # kg
    payload_height: float = 0.1  # m
    payload_com_offset: list[float] = field(default_factory=lambda: [0.0, 0.0])  # m, x y in U
    payload_inertia_scale: float = 1.0  # times the solid cylinder's rotational inertia
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    end_stops: EndStopConfig = field(default_factory=EndStopConfig)
    # The cylinders' holding brakes, engaged by the rig's brake_command (hardware/brakes.py).
    brakes: BrakeConfig = field(default_factory=BrakeConfig)
    # Plant-only deviations from scenario.geometry (see plant_errors.plant_geometry).
    calibration: CalibrationErrors = field(default_factory=CalibrationErrors)
    model_errors: ModelErrors = field(default_factory=ModelErrors)

    def validate(self, prefix: str = "plant") -> None:
        require(self.closure in CLOSURES, f"{prefix}.closure", self.closure, f"one of {CLOSURES}")
        require(
            1e-5 <= self.discrete_time_step <= 1e-2,
            f"{prefix}.discrete_time_step",
            self.discrete_time_step,
            "[1e-5, 1e-2] s",
        )
        if self.closure == "ball_constraint":
            steps = SAMPLE_PERIOD / self.discrete_time_step
            require(
                abs(steps - round(steps)) < 1e-9,
                f"{prefix}.discrete_time_step",
                self.discrete_time_step,
                f"{SAMPLE_PERIOD * 1e3:g} ms divided by an integer (e.g. 1e-3, 5e-4), so "
                "that the plant steps at every sample of the 3 ms loop",
            )
        self.bushing  # validates the bushing parameters
        require(
            math.isfinite(self.payload_mass) and 0.0 <= self.payload_mass <= 200.0,
            f"{prefix}.payload_mass",
            self.payload_mass,
            "[0, 200] kg",
        )
        require(
            math.isfinite(self.payload_height) and 0.01 <= self.payload_height <= 0.5,
            f"{prefix}.payload_height",
            self.payload_height,
            "[0.01, 0.5] m",
        )
        require_vector(
            self.payload_com_offset, f"{prefix}.payload_com_offset", ("x", "y"), 0.2, "m"
        )
        require(
            math.isfinite(self.payload_inertia_scale)
            and 0.1 <= self.payload_inertia_scale <= 10.0,
            f"{prefix}.payload_inertia_scale",
            self.payload_inertia_scale,
            "[0.1, 10]",
        )
        self.friction.validate(f"{prefix}.friction")
        self.end_stops.validate(f"{prefix}.end_stops")
        self.brakes.validate(f"{prefix}.brakes")
        self.calibration.validate(f"{prefix}.calibration")
        self.model_errors.validate(f"{prefix}.model_errors")

    @property
    def bushing(self) -> BushingParameters:
        return BushingParameters(
            self.bushing_stiffness,
            self.bushing_lateral_stiffness,
            self.bushing_damping,
            self.bushing_lateral_damping,
        )

    @property
    def time_step(self) -> float:
        return 0.0 if self.closure == "bushing" else self.discrete_time_step

    @property
    def sample_offset(self) -> float:
        """When the digital stages sample within each 3 ms period (s): 0 for the continuous
        (bushing) plant; for the discrete plant (step h) half a step before the grid,
        ``SAMPLE_PERIOD - h/2``. Drake runs the discrete plant's step at t_k from the
        inputs held before the updates of t_k, so stages sampling at t_k itself would act
        one plant step late; sampling at t_k - h/2 reads the plant state of t_k (held
        since t_k - h) and hands the plant step at t_k the force computed from it, as the
        continuous plant gets it. The command then evaluates q_d(t_k) (its ``lead``)."""
        if self.closure == "bushing":
            return 0.0
        return SAMPLE_PERIOD - 0.5 * self.discrete_time_step


#: Fixed step of the default integrator: 10 steps per 3 ms sample, 0.3 ms. The stiffest
#: mode, each rod (and its reflected rotor) against the plate through the leg's axial
#: stiffness (5e7 N/m, docs/leg_stiffness.md), bounds a semi-explicit Euler step: 0.375 ms
#: diverges on the four-axis command, 0.333 ms holds (benchmarks/plant_benchmark.py),
#: 0.3 ms keeps a margin. Semi-explicit Euler adds no numerical damping (it is
#: symplectic): the plant's own oscillations keep their amplitude.
DEFAULT_STEP = SAMPLE_PERIOD / 10


def default_simulator_config(config: PlantConfig = None) -> SimulatorConfig:
    """Integrator settings chosen by measurement (benchmarks/plant_benchmark.py).

    Bushing plant: fixed-step ``semi_explicit_euler`` at 0.3 ms (DEFAULT_STEP), one
    derivative evaluation per step; tests/test_plant.py holds its pose to a 10x finer
    step. Implicit schemes (radau, implicit Euler) would allow longer steps on the stiff
    closure but damp numerically what the plant itself does not, and their
    finite-difference Jacobians cost 56 derivative evaluations each. The discrete plant
    steps itself (SAP) and its friction steps with it (discrete bristle states): nothing
    is left to integrate.
    """
    config = PlantConfig() if config is None else config
    if config.closure == "bushing":
        return SimulatorConfig(
            integration_scheme="semi_explicit_euler",
            max_step_size=DEFAULT_STEP,
            use_error_control=False,
            target_realtime_rate=0.0,
            publish_every_time_step=False,
        )
    # Everything is discrete: the integrator has no state to carry.
    return SimulatorConfig(
        integration_scheme="runge_kutta2",
        max_step_size=config.discrete_time_step,
        use_error_control=False,
        target_realtime_rate=0.0,
        publish_every_time_step=False,
    )


@dataclass
class StewartPlatform:
    """Handles to the platform's systems inside a builder, and state helpers."""

    geometry: PlatformGeometry
    config: PlantConfig
    plant: object
    scene_graph: object
    truth: PlatformTruth = None
    cylinder_forces: object = None  # friction + end stops (+ brakes), cylinder_force_element
    universal_joints: list = field(default_factory=list)
    prismatic_joints: list = field(default_factory=list)
    model_source: str = ""

    # -- indices ----------------------------------------------------------------------
    @property
    def plate(self):
        return self.plant.GetBodyByName("top_plate")

    @property
    def plate_position_start(self) -> int:
        return self.plate.floating_positions_start()

    @property
    def plate_velocity_start(self) -> int:
        return self.plate.floating_velocities_start_in_v()

    @property
    def leg_position_indices(self) -> list[int]:
        return [j.position_start() for j in self.prismatic_joints]

    @property
    def leg_velocity_indices(self) -> list[int]:
        return [j.velocity_start() for j in self.prismatic_joints]

    @property
    def universal_position_indices(self) -> list[int]:
        return [j.position_start() for j in self.universal_joints]

    # -- ports ------------------------------------------------------------------------
    @property
    def force_input(self):
        """Cylinder forces (6, N) along each leg, base to plate positive."""
        return self.plant.get_actuation_input_port()

    @property
    def brake_input(self):
        """The brakes' command (1: 0 released, 1 engaged), or None for a platform built
        without it (``add_stewart_platform(..., brake_input=False)``, or brakes disabled)."""
        element = self.cylinder_forces
        return element.GetInputPort(LAW_INPUTS) if element.HasInputPort(LAW_INPUTS) else None

    # -- state ------------------------------------------------------------------------
    def check_pose(self, q, field_name="initial pose"):
        """Refuse a pose whose legs leave the stroke (ConfigurationError)."""
        q = np.asarray(q, dtype=float)
        require(
            q.shape == (6,) and np.all(np.isfinite(q)),
            field_name,
            q.tolist(),
            "6 finite numbers [x, y, z, roll, pitch, yaw] (m, rad)",
        )
        lengths = inverse_kinematics(self.geometry, q)
        lo, hi = self.geometry.stroke
        for i, ell in enumerate(lengths):
            if not lo <= ell <= hi:
                raise ConfigurationError(
                    f"{field_name} = {np.round(q, 6).tolist()} is outside the workspace: "
                    f"leg {i + 1} would be {ell:.4f} m, allowed [{lo}, {hi}] m"
                )

    def set_task_state(self, plant_context, q, qdot=None) -> None:
        """Put the plate at pose ``q`` with rates ``qdot`` and solve every leg's joint
        angles, extension and rates so that each loop is closed exactly."""
        self.check_pose(q)
        q = np.asarray(q, dtype=float)
        qdot = np.zeros(6) if qdot is None else np.asarray(qdot, dtype=float)
        require(
            qdot.shape == (6,) and np.all(np.isfinite(qdot)),
            "initial velocity",
            qdot.tolist(),
            "6 finite numbers (m/s, rad/s)",
        )
        R = rotation_matrix(q[3:])
        omega = euler_rate_matrix(q[3:]) @ qdot[3:]
        plant, g = self.plant, self.geometry
        plant.SetFreeBodyPose(
            plant_context, self.plate, RigidTransform(RollPitchYaw(q[3:]), q[:3])
        )
        plant.SetFreeBodySpatialVelocity(
            plant_context, self.plate, SpatialVelocity(omega, qdot[:3])
        )
        R0 = leg_home_rotations(g)
        for i in range(6):
            Rb = R @ g.top_points[i]
            d = q[:3] + Rb - g.base_points[i]
            ddot = qdot[:3] + np.cross(omega, Rb)
            angles, rates, length, ldot = leg_joint_state(R0[i], d, ddot)
            self.universal_joints[i].set_angles(plant_context, angles)
            self.universal_joints[i].set_angular_rates(plant_context, rates)
            self.prismatic_joints[i].set_translation(plant_context, length - g.home_length)
            self.prismatic_joints[i].set_translation_rate(plant_context, ldot)

    def closure_constraint_jacobian(self, plant_context) -> np.ndarray:
        """J_c (18 x nv): the rate of (rod tip - plate anchor) of each leg, stacked."""
        plant = self.plant
        world = plant.world_frame()
        rows = []
        for i in range(6):
            tip = plant.GetFrameByName(f"leg{i + 1}_tip")
            anchor = plant.GetFrameByName(f"top_anchor{i + 1}")
            Jt = plant.CalcJacobianTranslationalVelocity(
                plant_context, JacobianWrtVariable.kV, tip, np.zeros(3), world, world
            )
            Ja = plant.CalcJacobianTranslationalVelocity(
                plant_context, JacobianWrtVariable.kV, anchor, np.zeros(3), world, world
            )
            rows.append(Jt - Ja)
        return np.vstack(rows)

    def static_balance(self, plant_context, q, iterations: int = 10) -> np.ndarray:
        """Cylinder forces that hold the whole mechanism (legs included) at rest at ``q``.

        Newton on the plant's own inverse dynamics: the generalized force still missing
        for rest, ``r = ID(q, v = 0, vdot = 0; gravity, bushings) - B f``, is split by
        ``[B, J_c^T] [df; dlambda] = r`` into cylinder forces and loop forces (on each rod
        tip), and each bushing is stretched by ``-K^-1 dlambda`` (K: axial and lateral
        stiffness about the leg) to carry its share. The ball-constraint plant's loops are
        rigid: one split, no stretch, the legs where the inverse kinematics puts them.
        Leaves the context in that equilibrium and returns f (N).
        """
        self.set_task_state(plant_context, q)
        plant, g = self.plant, self.geometry
        rigid = self.config.closure != "bushing"
        k_axial, k_lateral = self.config.bushing_stiffness, self.config.bushing_lateral_stiffness
        B = plant.MakeActuationMatrix()
        R0 = leg_home_rotations(g)
        nv = plant.num_velocities()
        zero = np.zeros(nv)
        f = np.zeros(6)
        for _ in range(iterations):
            forces = MultibodyForces(plant)
            plant.CalcForceElementsContribution(plant_context, forces)
            residual = plant.CalcInverseDynamics(plant_context, zero, forces) - B @ f
            Jc = self.closure_constraint_jacobian(plant_context)
            step = np.linalg.solve(np.hstack([B, Jc.T]), residual)
            f = f + step[:6]
            if rigid:
                break
            dlam = step[6:].reshape(6, 3)
            x = np.concatenate([plant.GetPositions(plant_context), zero])
            tips = self.truth.rod_tips(x)
            for i in range(6):
                u = tips[i] - g.base_points[i]
                u /= np.linalg.norm(u)
                axial = (dlam[i] @ u) * u
                d = tips[i] - axial / k_axial - (dlam[i] - axial) / k_lateral - g.base_points[i]
                angles, _, length, _ = leg_joint_state(R0[i], d, np.zeros(3))
                self.universal_joints[i].set_angles(plant_context, angles)
                self.prismatic_joints[i].set_translation(plant_context, length - g.home_length)
        plant.SetVelocities(plant_context, zero)
        return f


def _model_text(geometry: PlatformGeometry, config: PlantConfig) -> tuple[str, str]:
    """(SDFormat text, where it came from)."""
    if config.model_file:
        path = Path(config.model_file)
        if not path.is_file():
            raise ConfigurationError(
                f"plant.model_file = {config.model_file!r} is invalid: no such file"
            )
        return path.read_text(), str(path)
    text = model_sdf(geometry, config.closure, config.bushing)
    if REPO_MODEL_PATH.is_file() and REPO_MODEL_PATH.read_text() == text:
        return text, str(REPO_MODEL_PATH)
    return text, "generated from PlatformGeometry"


def add_stewart_platform(
    builder: DiagramBuilder,
    geometry: PlatformGeometry = None,
    config: PlantConfig = None,
    *,
    brake_input: bool = False,
) -> StewartPlatform:
    """Add the plant, SceneGraph, friction, end stops and truth systems to ``builder``.

    The plant's actuation input (``platform.force_input``) is left for the controller;
    with ``brake_input`` (and ``config.brakes.enabled``) the holding brakes too, and their
    command (``platform.brake_input``) is left to connect. Without, the brakes are not
    modelled (a plant with nothing to engage them: always released).
    """
    geometry = PlatformGeometry() if geometry is None else geometry
    config = PlantConfig() if config is None else config
    geometry.validate()
    config.validate()  # again: a YAML loader sets fields after __post_init__
    text, source = _model_text(geometry, config)
    plant, scene_graph = AddMultibodyPlant(
        # Live output ports: a sensor sampling between two steps of the discrete plant reads
        # its current state (with sampled ports it would read the next step's).
        MultibodyPlantConfig(
            time_step=config.time_step,
            discrete_contact_approximation="sap",
            use_sampled_output_ports=False,
        ),
        builder,
    )
    parser = Parser(plant)
    if config.model_file:
        parser.AddModels(config.model_file)
    else:
        parser.AddModelsFromString(text, "sdf")
    model = plant.GetModelInstanceByName(MODEL_NAME)
    universal = [plant.GetJointByName(f"leg{i + 1}_universal", model) for i in range(6)]
    prismatic = [plant.GetJointByName(f"leg{i + 1}_prismatic", model) for i in range(6)]
    viscous = config.friction.viscous_array
    for joint, b in zip(prismatic, viscous):
        joint.set_default_damping(float(b))
    if config.payload_mass > 0:
        _add_payload(plant, scene_graph, model, config)
    plant.Finalize()
    platform = StewartPlatform(
        geometry,
        config,
        plant,
        scene_graph,
        universal_joints=universal,
        prismatic_joints=prismatic,
        model_source=source,
    )
    _check_model_against_geometry(platform)
    platform.truth = builder.AddNamedSystem("truth", PlatformTruth(platform))
    builder.Connect(plant.get_state_output_port(), platform.truth.get_input_port(0))
    platform.cylinder_forces = builder.AddSystem(
        cylinder_force_element(platform, brakes=brake_input and config.brakes.enabled)
    )
    builder.Connect(plant.get_state_output_port(), platform.cylinder_forces.get_input_port(0))
    builder.Connect(
        platform.cylinder_forces.get_output_port(0),
        plant.get_applied_generalized_force_input_port(),
    )
    return platform


def cylinder_force_element(platform, brakes: bool = False):
    """Friction (LuGre), end stops and (with ``brakes``) the holding brakes of the six
    cylinders in ONE C++ force element, so the plant's derivative evaluations run no
    Python (see :mod:`.force_elements`)."""
    config, g = platform.config, platform.geometry
    laws = []
    if config.friction.enabled and np.any(config.friction.coulomb_array > 0):
        laws.append(LuGreFriction(config.friction))
    if config.end_stops.enabled:
        laws.append(EndStopLaw(config.end_stops, g.stroke))
    if brakes:
        laws.append(HoldingBrakeLaw(config.brakes))
    nq, nv = platform.plant.num_positions(), platform.plant.num_velocities()
    if not laws:
        return build_zero_force_element("cylinder_forces", nq, nv)
    return build_leg_force_element(
        "cylinder_forces",
        SumOfLaws(laws),
        platform.leg_position_indices,
        platform.leg_velocity_indices,
        nq,
        nv,
        length_offset=g.home_length,
        time_period=config.time_step,
    )


PAYLOAD_RADIUS = 0.12  # m


def _add_payload(plant, scene_graph, model, config: PlantConfig) -> None:
    """Weld the payload (see PlantConfig) onto the top plate, with illustration geometry."""
    height = 2.0 * config.payload_height
    inertia = SpatialInertia.SolidCylinderWithMass(
        config.payload_mass, PAYLOAD_RADIUS, height, [0.0, 0.0, 1.0]
    )
    if config.payload_inertia_scale != 1.0:
        inertia = SpatialInertia.MakeFromCentralInertia(
            config.payload_mass,
            np.zeros(3),
            inertia.CalcRotationalInertia() * config.payload_inertia_scale,
        )
    payload = plant.AddRigidBody("payload", model, inertia)
    plate = plant.GetBodyByName("top_plate", model)
    x, y = config.payload_com_offset
    plant.WeldFrames(
        plate.body_frame(), payload.body_frame(), RigidTransform([x, y, config.payload_height])
    )
    plant.RegisterVisualGeometry(
        payload,
        RigidTransform(),
        Cylinder(PAYLOAD_RADIUS, height),
        "payload",
        [0.3, 0.6, 0.3, 1.0],
    )


def _check_model_against_geometry(platform: StewartPlatform) -> None:
    """The parsed model must agree with the one source of truth (ConfigurationError)."""
    plant, g = platform.plant, platform.geometry
    context = plant.CreateDefaultContext()
    errors = []
    for i in range(6):
        X_WA = plant.GetFrameByName(f"base_anchor{i + 1}").CalcPoseInWorld(context)
        if not np.allclose(X_WA.translation(), g.base_points[i], atol=1e-9):
            errors.append(f"base point {i + 1}")
        X_PB = plant.GetFrameByName(f"top_anchor{i + 1}").GetFixedPoseInBodyFrame()
        if not np.allclose(X_PB.translation(), g.top_points[i], atol=1e-9):
            errors.append(f"top point {i + 1}")
        lo = platform.prismatic_joints[i].position_lower_limits()[0] + g.home_length
        hi = platform.prismatic_joints[i].position_upper_limits()[0] + g.home_length
        if not np.allclose([lo, hi], g.stroke, atol=1e-9):
            errors.append(f"stroke of leg {i + 1}")
    if not math.isclose(platform.plate.default_mass(), g.plate_mass, rel_tol=1e-9):
        errors.append("plate mass")
    bushings = sum(
        isinstance(plant.get_force_element(ForceElementIndex(k)), LinearBushingRollPitchYaw)
        for k in range(plant.num_force_elements())
    )
    expected = (6, 0) if platform.config.closure == "bushing" else (0, 6)
    if (bushings, plant.num_constraints()) != expected:
        errors.append(
            f"the closure ({bushings} bushings and {plant.num_constraints()} "
            f"constraints for plant.closure = {platform.config.closure!r})"
        )
    if errors:
        raise ConfigurationError(
            f"plant.model_file = {platform.model_source!r} is invalid: it disagrees with "
            f"the geometry on {', '.join(errors)}"
        )


def build_platform_diagram(geometry: PlatformGeometry = None, config: PlantConfig = None):
    """A Diagram of the platform alone, with exported ports ``cylinder_forces`` (in) and
    ``plant_state``, ``task_pose``, ``task_velocity``, ``leg_lengths``, ``leg_velocities``,
    ``closure_gap`` (out). Returns (diagram, platform)."""
    builder = DiagramBuilder()
    platform = add_stewart_platform(builder, geometry, config)
    builder.ExportInput(platform.force_input, "cylinder_forces")
    builder.ExportOutput(platform.plant.get_state_output_port(), "plant_state")
    for name in ("task_pose", "task_velocity", "leg_lengths", "leg_velocities", "closure_gap"):
        builder.ExportOutput(platform.truth.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("stewart_platform")
    return diagram, platform
