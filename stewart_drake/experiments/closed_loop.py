"""The whole loop (paper Sec. 4) as the composition of two diagrams wired by ports: the
rig (:mod:`.rig`: plant, drives, encoders, gyro, fault stages) and the controller stack
(:mod:`.controller_stack`: command, estimator, controller, supervisor), plus one
``LogVectorOutput`` logger on every signal worth plotting and, when asked, a Meshcat
visualizer::

    controller_stack.force_command -> rig.force_command
    controller_stack.brake_command -> rig.brake_command   (when the plant has brakes)
    rig.measured_lengths           -> controller_stack.measured_lengths

This is the one place that joins the simulated rig (:mod:`stewart_drake.hardware`) and the
3 ms computer (:mod:`stewart_drake.digital`): what the controller and the supervisor know
that is derived from the plant (the legs' model, the legs' terms of the supervisor's
thresholds) is computed here and passed in.

``build_closed_loop(scenario)`` assembles it; ``ClosedLoop.initialize(context)`` puts the
plant at the command's initial pose in static balance and every stage at rest there.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from stewart_drake.digital.commands import trajectory
from stewart_drake.digital.supervisor import SupervisorLimits, supervisor_limits
from stewart_drake.experiments import controller_stack as stack_ports
from stewart_drake.experiments import rig as rig_ports
from stewart_drake.experiments.controller_registry import ControllerSite
from stewart_drake.experiments.controller_stack import ControllerStack, build_controller_stack
from stewart_drake.experiments.rig import Rig, build_rig
from stewart_drake.experiments.scenarios import Scenario
from stewart_drake.experiments.visualization import add_visualizer
from stewart_drake.experiments.wiring import add_logger, aligned_logs


@dataclass
class ClosedLoop:
    """The built diagram (the rig and the controller stack wired, the logger) and handles
    to its parts."""

    scenario: Scenario
    diagram: object
    rig: Rig
    stack: ControllerStack
    trajectory: object
    loggers: dict = field(default_factory=dict)
    log_columns: dict = field(default_factory=dict)  # logged signal -> (start, stop) in the log
    visualizer: object = None  # MeshcatVisualizer, when built with a Meshcat
    meshcat: object = None
    continuous_parts: tuple = ("truth",)  # logged parts whose outputs are not held samples
    sample_offset: float = 0.0  # s, PlantConfig.sample_offset

    # The parts by name, wherever they live.
    platform = property(lambda self: self.rig.platform)
    truth = property(lambda self: self.rig.truth)
    sensor = property(lambda self: self.rig.sensor)
    gyro = property(lambda self: self.rig.gyro)
    encoder_faults = property(lambda self: self.rig.encoder_faults)
    force_faults = property(lambda self: self.rig.force_faults)
    actuators = property(lambda self: self.rig.actuators)
    command = property(lambda self: self.stack.command)
    estimator = property(lambda self: self.stack.estimator)
    controller = property(lambda self: self.stack.controller)
    supervisor = property(lambda self: self.stack.supervisor)

    def initial_pose(self) -> np.ndarray:
        return self.trajectory.evaluate(0.0)[0]

    def initialize(self, root_context) -> None:
        """Plant at the command's pose at t = 0 (in static balance when it starts at rest,
        the actuators, if any, already delivering it) and the estimator and the supervisor
        at rest there; the sensor reads the initial lengths itself at
        ``Simulator.Initialize``."""
        q0, qdot0, _ = self.trajectory.evaluate(0.0)
        self.rig.set_initial_state(root_context, q0, qdot0)
        self.stack.set_initial_pose(root_context, q0)

    def logs(self, root_context) -> dict[str, np.ndarray]:
        """Every logged signal as an array (samples x size), plus ``time``
        (:func:`.wiring.aligned_logs`)."""
        return aligned_logs(
            self.loggers["all"].FindLog(root_context),
            self.log_columns,
            continuous_parts=self.continuous_parts,
            sample_offset=self.sample_offset,
        )


def build_closed_loop(
    scenario: Scenario, *, meshcat=None, controller=None, plate_wrench: bool = False
) -> ClosedLoop:
    """Assemble the diagram of ``scenario`` (validated first). ``meshcat``: a
    ``pydrake.geometry.Meshcat`` to draw the platform in (illustration geometry, at
    :data:`.visualization.REPLAY_FPS`; see :func:`.visualization.add_visualizer`).

    ``controller``: a system to use instead of ``scenario.controller`` (e.g. your own
    :class:`~stewart_drake.digital.controllers.ForceController`): it must have the input
    ``reference`` and any of the estimator's outputs of
    :data:`~stewart_drake.digital.controllers.MEASUREMENTS`, and the outputs of
    :data:`~stewart_drake.digital.controllers.OUTPUTS` (``force``, ``saturated``, ...).

    ``plate_wrench``: the loop's diagram gets the rig's ``plate_wrench`` input (an
    external wrench on the plate, :func:`.rig.build_rig`), for a source to drive."""
    scenario.validate()
    traj = trajectory(scenario.command, scenario.geometry)
    q0 = traj.evaluate(0.0)[0]
    rig = build_rig(scenario, initial_pose=q0, live=meshcat is not None, plate_wrench=plate_wrench)
    site = controller_site_for(scenario)  # what the controller knows, the supervisor too
    stack = build_controller_stack(
        scenario,
        initial_pose=q0,
        trajectory=traj,
        site=site,
        supervisor_limits=supervisor_limits_for(scenario, site),
        controller=controller,
    )
    builder = DiagramBuilder()
    wire_rig_and_stack(builder, rig, stack)
    if plate_wrench:
        builder.ExportInput(
            rig.diagram.GetInputPort(rig_ports.PLATE_WRENCH), rig_ports.PLATE_WRENCH
        )
    logger, log_columns = add_logger(builder, log_sources_of(rig, stack), scenario.logging.period)
    visualizer = None
    if meshcat is not None:
        visualizer = add_visualizer(
            builder, rig.diagram.GetOutputPort(rig_ports.QUERY_OBJECT), meshcat
        )
    diagram = builder.Build()
    diagram.set_name(f"stewart_closed_loop_{stack.controller.get_name()}")
    continuous = ("truth", "applied") if scenario.actuators.is_continuous else ("truth",)
    return ClosedLoop(
        scenario,
        diagram,
        rig,
        stack,
        traj,
        loggers={"all": logger},
        log_columns=log_columns,
        visualizer=visualizer,
        meshcat=meshcat,
        continuous_parts=continuous,
        sample_offset=scenario.plant.sample_offset,
    )


def wire_rig_and_stack(builder: DiagramBuilder, rig: Rig, stack: ControllerStack) -> None:
    """Add both diagrams to ``builder`` and wire them: the stack's ``force_command`` to the
    rig's, the rig's ``measured_lengths`` to the stack's, and the supervisor's
    ``brake_command`` to the rig's holding brakes where the plant has them."""
    builder.AddSystem(rig.diagram)
    builder.AddSystem(stack.diagram)
    builder.Connect(
        stack.diagram.GetOutputPort(stack_ports.FORCE_COMMAND),
        rig.diagram.GetInputPort(rig_ports.FORCE_COMMAND),
    )
    builder.Connect(
        rig.diagram.GetOutputPort(rig_ports.MEASURED_LENGTHS),
        stack.diagram.GetInputPort(stack_ports.MEASURED_LENGTHS),
    )
    if rig.diagram.HasInputPort(rig_ports.BRAKE_COMMAND):  # plant.brakes.enabled
        builder.Connect(
            stack.diagram.GetOutputPort(stack_ports.BRAKE_COMMAND),
            rig.diagram.GetInputPort(rig_ports.BRAKE_COMMAND),
        )


def log_sources_of(rig: Rig, stack: ControllerStack) -> list:
    """The logged signals of both, the rig's first (without drives or force faults the
    applied force is the stack's command itself), for :func:`.wiring.add_logger`."""
    return [(rig.diagram, rig.log_sources), (stack.diagram, stack.log_sources)]


def controller_site_for(scenario: Scenario) -> ControllerSite:
    """What the controller's builder is given: the nominal geometry, the plant's sample
    offset, and the legs' model derived from the plant's model of the nominal geometry."""
    return ControllerSite(scenario.geometry, offset=scenario.plant.sample_offset)


def supervisor_limits_for(
    scenario: Scenario, site: ControllerSite | None = None
) -> SupervisorLimits:
    """The supervisor's thresholds for ``scenario``
    (:func:`~stewart_drake.digital.supervisor.supervisor_limits`), from what the controller
    knows and nothing of the plant: the nominal geometry, encoders and end stops, the
    controller's identified friction (its feed-forward's, enabled or not: the PID's too),
    and the legs' inertia and weight at home from the model ``site`` offers the controller
    (:func:`controller_site_for`: the nominal geometry's legs). What the controller's model
    leaves out (the friction's range, an unknown payload) is the supervisor's
    configuration's to allow for (docs/supervisor.md)."""
    g = scenario.geometry
    site = controller_site_for(scenario) if site is None else site
    legs_inertia, legs_gravity = site.legs_model()(g.home_pose)
    feed_forward = getattr(scenario.controller, "feed_forward", None)
    return supervisor_limits(
        g,
        scenario.supervisor,
        legs_inertia=legs_inertia,
        legs_gravity=legs_gravity,
        sensor_resolution=scenario.length_sensor.resolution,
        sensor_noise_std=scenario.length_sensor.noise_std,
        end_stop_stiffness=scenario.plant.end_stops.stiffness,
        friction=None if feed_forward is None else feed_forward.friction,
        period=scenario.estimator.period,
        sign_velocity=1e-3 if feed_forward is None else feed_forward.sign_velocity,
    )
