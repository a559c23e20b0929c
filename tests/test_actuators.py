"""The actuators stage (issue 8): gain error, latency in whole samples and the exact force
lag, each against a closed form, alone and in the closed loop; identity by default."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from scipy.integrate import quad

from stewart_drake.actuators import ActuatorConfig, Actuators, ForceLag
from stewart_drake.errors import ConfigurationError
from stewart_drake.runner import run_scenario
from stewart_drake.sampled import SAMPLE_PERIOD
from stewart_drake.scenarios import load_paper_scenario

T = SAMPLE_PERIOD


def command(k: int) -> np.ndarray:
    """The held command of sample k (distinct per sample and per cylinder)."""
    return 100.0 * (k + 1) + np.arange(6.0)


class HeldCommand(LeafSystem):
    """Outputs command(k) on [t_k, t_{k+1}), updated at t_k like a controller."""

    def __init__(self):
        super().__init__()
        self._k = self.DeclareDiscreteState(BasicVector(np.concatenate([[0.0], command(0)])))
        self.DeclarePeriodicDiscreteUpdateEvent(T, 0.0, self._update)
        self.DeclareVectorOutputPort("u", 6, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._k).get_value()[1:]))

    def _update(self, context, state):
        t = context.get_time()
        k = int(round(t / T))
        state.get_mutable_vector(self._k).SetFromVector(np.concatenate([[k], command(k)]))


def rig(config: ActuatorConfig, step: float = 0.0):
    builder = DiagramBuilder()
    source = builder.AddSystem(HeldCommand())
    actuators = builder.AddSystem(Actuators(config, step))
    builder.Connect(source.get_output_port(0), actuators.GetInputPort("commanded_force"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    actuators.set_initial_force(actuators.GetMyMutableContextFromRoot(context),
                                (1.0 + np.asarray(config.gain_errors)) * command(0))
    simulator.Initialize()

    def applied(t):
        simulator.AdvanceTo(t)
        return actuators.GetOutputPort("applied_force").Eval(
            actuators.GetMyContextFromRoot(context)).copy()

    return applied


def test_default_is_the_identity():
    assert ActuatorConfig().is_identity
    applied = rig(ActuatorConfig())
    for k in range(1, 5):
        np.testing.assert_array_equal(applied((k + 0.5) * T), command(k))


@pytest.mark.parametrize("latency", [1, 2, 3])
def test_latency_delays_the_command_by_whole_samples(latency):
    applied = rig(ActuatorConfig(latency_samples=latency))
    for k in range(latency, latency + 5):
        np.testing.assert_array_equal(applied((k + 0.5) * T), command(k - latency))


def test_gain_error_scales_each_cylinder():
    errors = [0.05, -0.05, 0.1, 0.0, -0.2, 0.3]
    applied = rig(ActuatorConfig(gain_errors=errors))
    for k in range(1, 4):
        np.testing.assert_allclose(applied((k + 0.5) * T), (1 + np.array(errors)) * command(k),
                                   rtol=1e-15)


@pytest.mark.parametrize("tau", [1e-4, 1e-3])
def test_force_lag_is_the_exact_first_order_response(tau):
    """Between samples, y(t) = u_k + (y(t_k) - u_k) exp(-(t - t_k)/tau), with y(t_k)
    from the closed form of the previous samples (computed here independently)."""
    applied = rig(ActuatorConfig(time_constant=tau))
    y = command(0).copy()  # steady at t = 0
    checks = []
    for k in range(0, 4):
        u = command(k)
        for fraction in (0.2, 0.7):
            checks.append(((k + fraction) * T, u + (y - u) * math.exp(-fraction * T / tau)))
        y = u + (y - u) * math.exp(-T / tau)
    for t, expected in checks:
        np.testing.assert_allclose(applied(t), expected, rtol=1e-12)


def test_force_lag_output_is_its_mean_over_the_integrator_step():
    """With a fixed integrator step h, the output at t is (1/h) * integral of y over
    [t, t + h], so the fixed-step plant receives the lag's exact impulse."""
    tau, h = 2e-4, 5e-4
    lag = ForceLag(tau, step=h)
    context = lag.CreateDefaultContext()
    lag.set_initial_output(context, np.zeros(6))
    lag.get_input_port(0).FixValue(context, np.ones(6))
    context.SetTime(1e-4)
    y = lag.get_output_port(0).Eval(context)
    mean = quad(lambda s: 1 - math.exp(-s / tau), 1e-4, 1e-4 + h)[0] / h
    np.testing.assert_allclose(y, mean, rtol=1e-12)


@pytest.mark.parametrize("field, value", [("gain_errors", [0.0] * 5),
                                          ("gain_errors", [0.0] * 5 + [-1.5]),
                                          ("time_constant", -1e-3),
                                          ("latency_samples", -1), ("latency_samples", 1.5)])
def test_bad_actuator_config_names_the_field(field, value):
    with pytest.raises(ConfigurationError, match=f"actuators.{field}"):
        ActuatorConfig(**{field: value})


def _four_axis(duration=0.3):
    scenario = load_paper_scenario("four_axis")
    scenario.duration, scenario.logging.metrics_start = duration, 0.0
    return scenario


def test_in_the_loop_gain_scales_the_applied_force_not_the_logged_command():
    errors = np.array([0.05, -0.03, 0.02, 0.0, -0.05, 0.04])
    scenario = _four_axis()
    scenario.actuators.gain_errors = errors.tolist()
    logs = run_scenario(scenario).logs
    np.testing.assert_allclose(logs["applied_force"][1:], (1 + errors) * logs["force"][1:],
                               rtol=1e-12, atol=1e-9)
    assert np.max(np.abs(logs["applied_force"] - logs["force"])) > 1.0


def test_in_the_loop_one_sample_of_latency_delays_the_applied_force_by_3_ms():
    scenario = _four_axis(0.15)
    scenario.actuators.latency_samples = 1
    logs = run_scenario(scenario).logs
    assert scenario.logging.period == pytest.approx(T)
    np.testing.assert_array_equal(logs["applied_force"][1:], logs["force"][:-1])
    assert np.max(np.abs(logs["applied_force"][1:] - logs["force"][1:])) > 1.0


def test_in_the_loop_the_default_applies_the_command():
    logs = run_scenario(_four_axis(0.1)).logs
    np.testing.assert_array_equal(logs["applied_force"][1:], logs["force"][1:])
