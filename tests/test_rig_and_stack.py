"""The rig and the controller stack, each built alone with its named ports, and the closed
loop as nothing but their composition (stewart_drake/experiments/rig.py,
controller_stack.py, closed_loop.py)."""

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Multiplexer

from stewart_drake.digital.commands import trajectory
from stewart_drake.experiments.closed_loop import (
    build_closed_loop,
    controller_site_for,
    supervisor_limits_for,
)
from stewart_drake.experiments.controller_stack import build_controller_stack
from stewart_drake.experiments.rig import build_rig
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.experiments.wiring import log_ports
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.faults import FaultConfig
from stewart_drake.mechanism.kinematics import inverse_kinematics

GRAVITY = 9.81  # m/s^2, the plant's (Drake's default gravity field)


def four_axis(duration=0.3, **changes):
    scenario = load_paper_scenario("four_axis")
    scenario.duration, scenario.logging.metrics_start = duration, 0.0
    for name, value in changes.items():
        setattr(scenario, name, value)
    return scenario


def home_scenario(duration=0.3):
    """The default platform holding its home pose: a command of no motion."""
    scenario = four_axis(duration)
    for sinusoid in scenario.command.sinusoids:
        sinusoid.amplitude = 0.0
    return scenario


def ports(system, kind):
    count = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return {get(i).get_name(): get(i).size() for i in range(count)}


def test_the_rig_alone_has_its_named_ports_and_holds_the_plate_on_the_balancing_force():
    """A rig fed the plant's own static balance as a constant command (no controller)
    keeps the plate at home: after 0.3 s the pose moves by less than 1 um, and the
    encoders read the home leg lengths to within one count of the encoder."""
    scenario = home_scenario()
    q0 = scenario.geometry.home_pose
    rig = build_rig(scenario, initial_pose=q0)
    assert ports(rig.diagram, "input") == {"force_command": 6, "brake_command": 1}
    outputs = ports(rig.diagram, "output")
    assert outputs["measured_lengths"] == 6 and outputs["angular_velocity"] == 3
    assert "query_object" in outputs
    # nothing of the controller's is in the rig
    names = {s.get_name() for s in rig.diagram.GetSystems()}
    assert not names & {"estimator", "supervisor", "command", "RNTC"}

    balance_context = rig.platform.plant.CreateDefaultContext()
    force = rig.platform.static_balance(balance_context, q0)
    builder = DiagramBuilder()
    builder.AddSystem(rig.diagram)
    source = builder.AddSystem(ConstantVectorSource(force))
    builder.Connect(source.get_output_port(), rig.diagram.GetInputPort("force_command"))
    released = builder.AddSystem(ConstantVectorSource([0.0]))  # the brakes: released
    builder.Connect(released.get_output_port(), rig.diagram.GetInputPort("brake_command"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    rig.set_initial_state(context, q0, np.zeros(6))
    simulator.AdvanceTo(0.3)
    pose = rig.truth.GetOutputPort("task_pose").Eval(rig.truth.GetMyContextFromRoot(context))
    assert np.abs(pose - q0).max() < 1e-6
    measured = rig.diagram.GetOutputPort("measured_lengths").Eval(
        rig.diagram.GetMyContextFromRoot(context)
    )
    expected = inverse_kinematics(scenario.geometry, q0)
    resolution = scenario.length_sensor.resolution
    noise = scenario.length_sensor.noise_std
    assert np.abs(measured - expected).max() <= resolution + 5 * noise


def test_the_stack_alone_commands_the_plates_weight_at_home():
    """The controller stack fed constant encoder readings of the home pose, with no
    plant behind it: no fault, and RNTC's force is the plate's weight shared by the six
    legs, m g / (6 cos(theta)) per leg for the symmetric, level home pose (theta: the
    legs' angle from the vertical; at rest on the reference the error, the sliding
    variable, the robust term and the friction feed-forward are all zero)."""
    scenario = home_scenario()
    q0 = scenario.geometry.home_pose
    stack = build_controller_stack(
        scenario,
        initial_pose=q0,
        trajectory=trajectory(scenario.command, scenario.geometry),
        site=controller_site_for(scenario),
        supervisor_limits=supervisor_limits_for(scenario),
    )
    assert ports(stack.diagram, "input") == {"measured_lengths": 6}
    outputs = ports(stack.diagram, "output")
    assert outputs["force_command"] == 6 and outputs["supervisor_status"] == 4
    assert outputs["brake_command"] == 1
    names = {s.get_name() for s in stack.diagram.GetSystems()}
    assert not names & {"plant", "scene_graph", "truth", "length_sensor"}

    builder = DiagramBuilder()
    builder.AddSystem(stack.diagram)
    lengths = inverse_kinematics(scenario.geometry, q0)
    source = builder.AddSystem(ConstantVectorSource(lengths))
    builder.Connect(source.get_output_port(), stack.diagram.GetInputPort("measured_lengths"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    stack.set_initial_pose(context, q0)
    simulator.AdvanceTo(0.03)
    stack_context = stack.diagram.GetMyContextFromRoot(context)
    force = stack.diagram.GetOutputPort("force_command").Eval(stack_context)
    status = stack.diagram.GetOutputPort("supervisor_status").Eval(stack_context)
    assert status[1] == 0  # no fault
    g = scenario.geometry
    leg = g.top_points[0] + q0[:3] - g.base_points[0]  # the plate is level at home
    cos_theta = leg[2] / np.linalg.norm(leg)
    per_leg = g.plate_mass * GRAVITY / (6 * cos_theta)
    np.testing.assert_allclose(force, per_leg, rtol=1e-9)


def test_an_external_reference_replaces_the_command():
    """Built without a trajectory, the stack takes ``reference`` (18) as an input: the
    scenario's own reference fed in from outside gives the same forces, sample for
    sample, as the stack's internal command over 0.1 s of the four-axis command."""
    scenario = four_axis()
    traj = trajectory(scenario.command, scenario.geometry)
    q0 = traj.evaluate(0.0)[0]
    lengths = inverse_kinematics(scenario.geometry, q0)

    def forces(external: bool):
        stack = build_controller_stack(
            scenario,
            initial_pose=q0,
            trajectory=None if external else traj,
            site=controller_site_for(scenario),
            supervisor_limits=supervisor_limits_for(scenario),
        )
        builder = DiagramBuilder()
        builder.AddSystem(stack.diagram)
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(lengths)).get_output_port(),
            stack.diagram.GetInputPort("measured_lengths"),
        )
        if external:
            assert ports(stack.diagram, "input")["reference"] == 18
            # the internal command is a zero-order hold of the reference at the samples
            from stewart_drake.digital.commands import TaskSpaceCommand

            command = builder.AddSystem(TaskSpaceCommand(traj))
            builder.Connect(
                command.GetOutputPort("reference"), stack.diagram.GetInputPort("reference")
            )
        else:
            assert "reference" not in ports(stack.diagram, "input")
        logger = LogVectorOutput(
            stack.diagram.GetOutputPort("force_command"), builder, SAMPLE_PERIOD
        )
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        stack.set_initial_pose(context, q0)
        simulator.AdvanceTo(0.1)
        return logger.FindLog(context).data()

    internal, external = forces(False), forces(True)
    assert np.abs(internal).max() > 100.0
    np.testing.assert_array_equal(internal, external)


@pytest.mark.parametrize(
    "faults",
    [
        [],
        [
            FaultConfig(kind="bias", start=0.1, legs=[1], magnitude=0.002),
            FaultConfig(kind="force_scale", start=0.15, legs=[3], magnitude=0.5),
        ],
    ],
    ids=["no faults", "encoder and force faults"],
)
def test_the_closed_loop_is_the_rig_and_the_stack_wired_port_to_port(faults):
    """The rig and the stack built alone and wired here, by their port names, log the
    same samples, bit for bit, as the closed loop the runner builds."""
    scenario = four_axis(0.3, faults=faults)
    expected = run_scenario(scenario).logs

    traj = trajectory(scenario.command, scenario.geometry)
    q0 = traj.evaluate(0.0)[0]
    rig = build_rig(scenario, initial_pose=q0)
    stack = build_controller_stack(
        scenario,
        initial_pose=q0,
        trajectory=traj,
        site=controller_site_for(scenario),
        supervisor_limits=supervisor_limits_for(scenario),
    )
    builder = DiagramBuilder()
    builder.AddSystem(rig.diagram)
    builder.AddSystem(stack.diagram)
    for port in ("force_command", "brake_command"):
        builder.Connect(stack.diagram.GetOutputPort(port), rig.diagram.GetInputPort(port))
    builder.Connect(
        rig.diagram.GetOutputPort("measured_lengths"),
        stack.diagram.GetInputPort("measured_lengths"),
    )
    sources, columns = log_ports(
        [(rig.diagram, rig.log_sources), (stack.diagram, stack.log_sources)]
    )
    mux = builder.AddSystem(Multiplexer([p.size() for p in sources]))
    for i, port in enumerate(sources):
        builder.Connect(port, mux.get_input_port(i))
    logger = LogVectorOutput(mux.get_output_port(0), builder, scenario.logging.period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    rig.set_initial_state(context, q0, traj.evaluate(0.0)[1])
    stack.set_initial_pose(context, q0)
    simulator.AdvanceTo(scenario.duration)
    data = logger.FindLog(context).data().T
    # the closed loop's logs hold each sampled signal one row earlier (see ClosedLoop.logs)
    for name in ("pose", "leg_lengths", "closure_gap"):
        start, stop = columns[name]
        np.testing.assert_array_equal(data[: len(expected[name]), start:stop], expected[name])
    for name in ("force", "applied_force", "q_hat", "encoder_readings", "supervisor_status"):
        start, stop = columns[name]
        rows = len(expected[name])
        np.testing.assert_array_equal(data[1 : rows + 1, start:stop], expected[name], name)


def test_the_closed_loop_hands_the_visualizer_the_rigs_scene():
    """With a Meshcat the visualizer reads the rig's exported query object."""
    from stewart_drake.experiments.visualization import start_meshcat

    loop = build_closed_loop(four_axis(0.05), meshcat=start_meshcat(verbose=False))
    assert loop.visualizer is not None
    assert loop.rig.diagram.GetOutputPort("query_object").size() == 0  # an abstract port
