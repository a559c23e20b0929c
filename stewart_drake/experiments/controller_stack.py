"""The 3 ms computer as its own diagram: command, estimator, controller and supervisor,
reading only what a real controller reads (the encoders) and commanding the cylinder forces.

``build_controller_stack(scenario, ...)`` makes a Diagram named ``controller_stack``:

=====================  ======================================================================
port                   what
=====================  ======================================================================
``measured_lengths``   input, 6, m: the encoders (the rig's output of the same name)
``reference``          input, 18, ``[q_d, qdot_d, qddot_d]`` (m, rad; per s, per s^2): only
                       with ``external_reference=True`` (e.g. a person's pose, filtered);
                       otherwise the scenario's command inside the stack makes it
``force_command``      output, 6, N: the supervisor's force (the controller's, or the stop's)
``brake_command``      output, 1: the supervisor's command of the cylinders' holding brakes
                       (1 while it sends no force: forces off, or stopped)
``supervisor_status``  output, 4: ``[state, fault code, leg, time]`` (docs/supervisor.md)
``<stage>.<port>``     outputs for logging: see :attr:`ControllerStack.log_sources`
=====================  ======================================================================

Everything the stack knows about the machine comes from the scenario's nominal side
(``scenario.geometry``, the controller's and the supervisor's configuration) and from what
the loop's assembly passes in (``site``: the legs' model a controller may ask for;
``supervisor_limits``): it never looks at the plant (docs/paper.md, "Sensing and estimation").
"""

import math
from dataclasses import dataclass, field

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import PassThrough

from stewart_drake.digital.commands import TaskSpaceCommand, Trajectory
from stewart_drake.digital.controllers import MEASUREMENTS
from stewart_drake.digital.estimator import PoseEstimator
from stewart_drake.digital.supervisor import Supervisor, SupervisorLimits
from stewart_drake.experiments.controller_registry import ControllerSite, build_controller
from stewart_drake.experiments.scenarios import Scenario
from stewart_drake.experiments.wiring import OutputRouter, export_log_sources
from stewart_drake.framework.errors import require
from stewart_drake.framework.sampled import SAMPLE_PERIOD

#: The stack's ports (the rest are for logging).
MEASURED_LENGTHS = "measured_lengths"
REFERENCE = "reference"
FORCE_COMMAND = "force_command"
BRAKE_COMMAND = "brake_command"
SUPERVISOR_STATUS = "supervisor_status"
REFERENCE_SIZE = 18


@dataclass
class ControllerStack:
    """The built controller stack and handles to its parts (each inside :attr:`diagram`).
    ``command`` is None when the reference comes in through the ``reference`` input."""

    scenario: Scenario
    diagram: object
    command: TaskSpaceCommand
    estimator: PoseEstimator
    controller: object
    supervisor: Supervisor
    #: logged signal -> where the stack outputs it (:func:`.wiring.export_log_sources`)
    log_sources: dict = field(default_factory=dict)

    def set_initial_pose(self, root_context, q0) -> None:
        """The estimator and the supervisor at rest at pose ``q0``."""
        self.estimator.set_initial_pose(
            self.estimator.GetMyMutableContextFromRoot(root_context), q0
        )
        self.supervisor.set_initial_pose(
            self.supervisor.GetMyMutableContextFromRoot(root_context), q0
        )


def build_controller_stack(
    scenario: Scenario,
    *,
    initial_pose,
    supervisor_limits: SupervisorLimits,
    trajectory: Trajectory | None = None,
    site: ControllerSite | None = None,
    controller=None,
) -> ControllerStack:
    """The controller stack of ``scenario`` (validated by the caller), started at rest at
    ``initial_pose``.

    ``trajectory``: the command the stack samples (:func:`.commands.trajectory` of the
    scenario's command); None: the stack has the ``reference`` input instead. ``site``:
    what the loop's assembly gives the controller's builder (default: the nominal geometry
    and the plant's sample offset, no legs' model); ``controller``: a system to use
    instead of ``scenario.controller`` (see :func:`.closed_loop.build_closed_loop`);
    ``supervisor_limits``: the supervisor's thresholds
    (:func:`.closed_loop.supervisor_limits_for`).
    """
    g = scenario.geometry  # the nominal geometry: what the controllers know
    offset = scenario.plant.sample_offset
    site = ControllerSite(g, offset=offset) if site is None else site
    builder = DiagramBuilder()
    router = OutputRouter(builder)
    if trajectory is None:
        command = None
        reference_source = builder.AddNamedSystem("reference_input", PassThrough(REFERENCE_SIZE))
        builder.ExportInput(reference_source.get_input_port(), REFERENCE)
        reference = reference_source.get_output_port()
    else:
        command = builder.AddNamedSystem(
            "command",
            TaskSpaceCommand(
                trajectory, offset=offset, lead=(SAMPLE_PERIOD - offset) % SAMPLE_PERIOD
            ),
        )
        reference = command.GetOutputPort("reference")
    estimator = builder.AddNamedSystem(
        "estimator",
        PoseEstimator(g, scenario.estimator, initial_pose=initial_pose, offset=offset),
    )
    if controller is not None:
        require(
            math.isclose(getattr(controller, "offset", 0.0), offset, abs_tol=1e-12),
            "controller offset",
            getattr(controller, "offset", 0.0),
            f"{offset:g} s for plant.closure = {scenario.plant.closure!r} (construct it "
            "with offset=scenario.plant.sample_offset)",
        )
    controller = builder.AddSystem(
        build_controller(scenario.controller, site) if controller is None else controller
    )
    supervisor = builder.AddNamedSystem(
        "supervisor",
        Supervisor(
            g,
            scenario.supervisor,
            limits=supervisor_limits,
            initial_pose=initial_pose,
            offset=offset,
        ),
    )
    builder.ExportInput(estimator.GetInputPort("measured_lengths"), MEASURED_LENGTHS)
    builder.ConnectInput(MEASURED_LENGTHS, supervisor.GetInputPort("measured_lengths"))
    for port in MEASUREMENTS:
        if controller.HasInputPort(port):
            router.connect(estimator, port, controller.GetInputPort(port))
    builder.Connect(reference, controller.GetInputPort("reference"))
    for port in ("q_hat", "qdot_hat", "qddot_hat", "fk_status"):
        router.connect(estimator, port, supervisor.GetInputPort(port))
    builder.Connect(reference, supervisor.GetInputPort("reference"))
    for port in ("force", "saturated"):
        router.connect(controller, port, supervisor.GetInputPort(port))
    router.export(supervisor, "force", FORCE_COMMAND)
    router.export(supervisor, "brake", BRAKE_COMMAND)
    router.export(supervisor, "status", SUPERVISOR_STATUS)
    router.build()
    parts = dict(
        command=command, estimator=estimator, controller=controller, supervisor=supervisor
    )
    named = {"applied": (supervisor, "force")}  # what the stack sends
    if command is None:
        named["command"] = (reference_source, reference.get_name())
    log_sources = export_log_sources(builder, parts, named)
    diagram = builder.Build()
    diagram.set_name("controller_stack")
    return ControllerStack(
        scenario,
        diagram,
        command,
        estimator,
        controller,
        supervisor,
        log_sources=log_sources,
    )
