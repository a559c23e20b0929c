"""The simulated rig as its own diagram: what a controller would find on the other side of
its cables (the manner of a hardware station, e.g. the ``manipulation`` course's
``MakeHardwareStation``).

``build_rig(scenario)`` makes a Diagram named ``rig`` of the plant (closures, friction and
end-stop force elements, truth), the drives (:mod:`stewart_drake.hardware.actuators`), the
cylinder-length encoders, the rate gyro and the fault stages the scenario injects:

=====================  ======================================================================
port                   what
=====================  ======================================================================
``force_command``      input, 6, N: the cylinder forces the controller commands
``plate_wrench``       input, 6, N and N m, only when built with ``plate_wrench=True``: an
                       external wrench on the plate, ``[fx, fy, fz, tx, ty, tz]`` in the
                       world frame at the plate's origin
                       (:mod:`stewart_drake.hardware.plate_wrench`)
``brake_command``      input, 1: the cylinders' holding brakes, 0 released, 1 engaged
                       (:mod:`stewart_drake.hardware.brakes`; absent when
                       ``plant.brakes.enabled`` is false)
``measured_lengths``   output, 6, m: the encoders as the controller reads them (faults in)
``angular_velocity``   output, 3, rad/s: the rate gyro
``query_object``       output: SceneGraph's query object, for a ``MeshcatVisualizer``
``<stage>.<port>``     outputs for logging only (the truth, the sensor, the drives): see
                       :attr:`Rig.log_sources`; a controller never reads them
=====================  ======================================================================

Force path inside: ``force_command`` -> ForceFaults (when the scenario has force faults)
-> Actuators (unless the identity) -> the plant. Sensor path: truth ``leg_lengths`` ->
LengthSensor -> EncoderFaults (when the scenario has encoder faults) -> ``measured_lengths``.
A stage that would be an identity is left out: it would still cost a Python call per sample
and the simulator's bookkeeping of one more system per integrator step (docs/performance.md).
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from stewart_drake.experiments.scenarios import Scenario
from stewart_drake.experiments.wiring import OutputRouter, export_log_sources
from stewart_drake.hardware.actuators import Actuators, timing_for_scenario
from stewart_drake.hardware.faults import ENCODER_KINDS, FORCE_KINDS, EncoderFaults, ForceFaults
from stewart_drake.hardware.plant import StewartPlatform, add_stewart_platform
from stewart_drake.hardware.plate_wrench import PlateWrench
from stewart_drake.hardware.sensors import LengthSensor, RateGyro
from stewart_drake.mechanism.kinematics import inverse_kinematics

#: The rig's ports a controller uses (the rest are for logging).
FORCE_COMMAND = "force_command"
PLATE_WRENCH = "plate_wrench"
BRAKE_COMMAND = "brake_command"
MEASURED_LENGTHS = "measured_lengths"
ANGULAR_VELOCITY = "angular_velocity"
QUERY_OBJECT = "query_object"


@dataclass
class Rig:
    """The built rig and handles to its parts (each inside :attr:`diagram`)."""

    scenario: Scenario
    diagram: object
    platform: StewartPlatform
    sensor: LengthSensor
    gyro: RateGyro
    encoder_faults: EncoderFaults = None
    force_faults: ForceFaults = None
    actuators: Actuators = None
    #: logged signal -> where the rig outputs it (:func:`.wiring.export_log_sources`); the
    #: applied force is missing when nothing stands between the command and the plant
    #: (it is then the command itself).
    log_sources: dict = field(default_factory=dict)

    @property
    def truth(self):
        return self.platform.truth

    def set_initial_state(self, root_context, q0, qdot0) -> None:
        """The plant at pose ``q0`` moving at ``qdot0``: in static balance when at rest,
        the drives, if any, already delivering that force."""
        plant_context = self.platform.plant.GetMyMutableContextFromRoot(root_context)
        if not np.any(qdot0):
            force = self.platform.static_balance(plant_context, q0)
            if self.actuators is not None:
                self.actuators.set_initial_force(
                    self.actuators.GetMyMutableContextFromRoot(root_context), force
                )
        else:
            self.platform.set_task_state(plant_context, q0, qdot0)


def has_faults(scenario: Scenario, kinds) -> bool:
    """Whether ``scenario`` injects a fault of one of ``kinds``."""
    return any(fault.kind in kinds for fault in scenario.faults)


def build_rig(
    scenario: Scenario, *, initial_pose, live: bool = False, plate_wrench: bool = False
) -> Rig:
    """The rig of ``scenario`` (validated by the caller): its plant built from the plant's
    geometry (:attr:`.scenarios.Scenario.plant_geometry`, the calibration and model errors
    in), its encoders started at the lengths of ``initial_pose``. ``live``: a visualizer
    will publish off the integrator's grid (:func:`.actuators.timing_for_scenario`).
    ``plate_wrench``: add the ``plate_wrench`` input (an external wrench on the plate);
    without it the rig has neither the input nor the system behind it."""
    offset = scenario.plant.sample_offset
    builder = DiagramBuilder()
    router = OutputRouter(builder)
    platform = add_stewart_platform(
        builder, scenario.plant_geometry, scenario.plant, brake_input=True
    )
    if platform.brake_input is not None:
        builder.ExportInput(platform.brake_input, BRAKE_COMMAND)
    sensor = builder.AddNamedSystem(
        "length_sensor",
        LengthSensor(
            scenario.length_sensor,
            inverse_kinematics(platform.geometry, initial_pose),
            reference_length=scenario.geometry.home_length,
            offset=offset,
        ),
    )
    gyro = builder.AddNamedSystem("rate_gyro", RateGyro(scenario.rate_gyro, offset=offset))
    truth = platform.truth
    router.connect(truth, "leg_lengths", sensor.GetInputPort("true_lengths"))
    router.connect(truth, "task_pose", gyro.GetInputPort("task_pose"))
    router.connect(truth, "task_velocity", gyro.GetInputPort("task_velocity"))
    encoder_faults, readings = None, sensor.GetOutputPort("measured_lengths")
    if has_faults(scenario, ENCODER_KINDS):
        encoder_faults = builder.AddNamedSystem(
            "encoder_faults", EncoderFaults(scenario.faults, offset=offset)
        )
        builder.Connect(readings, encoder_faults.GetInputPort("lengths"))
        readings = encoder_faults.GetOutputPort("faulty_lengths")
    builder.ExportOutput(readings, MEASURED_LENGTHS)
    builder.ExportOutput(gyro.GetOutputPort("angular_velocity"), ANGULAR_VELOCITY)
    builder.ExportOutput(platform.scene_graph.get_query_output_port(), QUERY_OBJECT)

    actuators, applied, plant_input = None, None, platform.force_input
    if not scenario.actuators.is_identity:
        actuators = builder.AddSystem(
            Actuators(scenario.actuators, timing_for_scenario(scenario, live=live))
        )
        builder.Connect(actuators.GetOutputPort("applied_force"), plant_input)
        plant_input = actuators.GetInputPort("commanded_force")
        applied = (actuators, "applied_force")
    force_faults = None
    if has_faults(scenario, FORCE_KINDS):
        force_faults = builder.AddNamedSystem(
            "force_faults", ForceFaults(scenario.faults, offset=offset)
        )
        router.connect(force_faults, "faulty_force", plant_input)
        plant_input = force_faults.GetInputPort("force")
        applied = applied or (force_faults, "faulty_force")
    builder.ExportInput(plant_input, FORCE_COMMAND)
    if plate_wrench:
        wrench = builder.AddNamedSystem("plate_wrench", PlateWrench(platform.plate.index()))
        builder.Connect(
            wrench.get_output_port(), platform.plant.get_applied_spatial_force_input_port()
        )
        builder.ExportInput(wrench.get_input_port(), PLATE_WRENCH)
    router.build()

    named = {"readings": (readings.get_system(), readings.get_name())}
    if applied is not None:
        named["applied"] = applied
    log_sources = export_log_sources(
        builder, {"truth": truth, "sensor": sensor, "gyro": gyro}, named
    )
    diagram = builder.Build()
    diagram.set_name("rig")
    return Rig(
        scenario,
        diagram,
        platform,
        sensor,
        gyro,
        encoder_faults=encoder_faults,
        force_faults=force_faults,
        actuators=actuators,
        log_sources=log_sources,
    )
