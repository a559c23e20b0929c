"""The cylinders' holding brakes (stewart_drake/hardware/brakes.py): the law's limits in
closed form, and the platform held by them (friction off, no force) against its static
deflection, or falling without them."""

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from stewart_drake.experiments.scenarios import load_scenario
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.hardware.brakes import BrakeConfig, HoldingBrakeLaw
from stewart_drake.hardware.plant import (
    PlantConfig,
    add_stewart_platform,
    default_simulator_config,
)
from stewart_drake.mechanism.force_laws import NUMPY
from stewart_drake.mechanism.friction import FrictionConfig


def law(engaged: float) -> HoldingBrakeLaw:
    brake = HoldingBrakeLaw(BrakeConfig())
    brake.bind_inputs([engaged])
    return brake


def test_engaged_it_yields_at_the_holding_force_and_holds_as_a_damped_spring():
    brake, c = law(1.0), BrakeConfig()
    for v in (0.05, -0.2):  # sliding steadily: z at its steady deflection, no rate
        z = np.sign(v) * c.holding_force / c.stiffness
        assert brake.rates(0, [z], 0.4, v, NUMPY)[0] == pytest.approx(0.0, abs=1e-12)
        assert brake.force(0, [z], 0.4, v, NUMPY) == pytest.approx(-np.sign(v) * c.holding_force)
    # at rest (v -> 0) it is the spring sigma z, and for slow motion dz/dt -> v
    z, v = 2e-5, 1e-7
    assert brake.force(0, [z], 0.4, 0.0, NUMPY) == pytest.approx(-c.stiffness * z)
    assert brake.rates(0, [0.0], 0.4, v, NUMPY)[0] == pytest.approx(v, rel=1e-6)


def test_released_it_pushes_nothing_and_forgets_its_deflection():
    brake, c = law(0.0), BrakeConfig()
    assert brake.force(0, [3e-5], 0.4, 0.1, NUMPY) == 0.0
    assert brake.rates(0, [3e-5], 0.4, 0.1, NUMPY)[0] == pytest.approx(-c.release_rate * 3e-5)
    h = 1e-3  # the discrete plant's update: exact decay
    assert brake.next_states(0, [3e-5], 0.4, 0.0, NUMPY, h)[0] == pytest.approx(
        3e-5 * np.exp(-c.release_rate * h)
    )


def test_bad_brake_settings_are_refused_naming_the_field():
    with pytest.raises(ConfigurationError, match="plant.brakes.holding_force = -1.0"):
        load_scenario(text="plant: {brakes: {holding_force: -1.0}}")
    with pytest.raises(ConfigurationError, match="brakes.stiffness"):
        BrakeConfig(stiffness=float("nan"))


def unpowered(geometry, engaged: float, duration: float = 0.3):
    """The frictionless platform from its static balance at home with every cylinder's
    force zero and the brakes' command ``engaged``: (time, leg lengths, the balance's
    forces)."""
    config = PlantConfig(friction=FrictionConfig(enabled=False))
    builder = DiagramBuilder()
    platform = add_stewart_platform(builder, geometry, config, brake_input=True)
    log = LogVectorOutput(platform.truth.GetOutputPort("leg_lengths"), builder, 3e-3)
    builder.ExportInput(platform.force_input, "forces")
    builder.ExportInput(platform.brake_input, "brakes")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(default_simulator_config(config), simulator)
    context = simulator.get_mutable_context()
    plant_context = platform.plant.GetMyMutableContextFromRoot(context)
    balance = platform.static_balance(plant_context, geometry.home_pose)
    diagram.GetInputPort("forces").FixValue(context, np.zeros(6))
    diagram.GetInputPort("brakes").FixValue(context, [engaged])
    simulator.AdvanceTo(duration)
    data = log.FindLog(context)
    return data.sample_times(), data.data().T, balance


def test_the_brakes_hold_the_unpowered_frictionless_platform(geometry):
    """Forces zero, no friction: engaged, each leg sinks by its share of the weight over
    the brake's stiffness (micrometres) and stops;
    released, the platform falls."""
    t, held, balance = unpowered(geometry, 1.0)
    sink = held[0] - held[-1]
    expected = balance / BrakeConfig().stiffness  # m, each leg's share / stiffness
    np.testing.assert_allclose(sink, expected, rtol=0.05, atol=2e-7)
    assert np.abs(held[-1] - held[-10]).max() < 1e-8  # at rest
    _, falling, _ = unpowered(geometry, 0.0)
    assert (falling[0] - falling[-1]).max() > 5e-3
