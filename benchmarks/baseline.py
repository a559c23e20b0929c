"""The baseline loop of the speed benchmarks: the closed loop before its speed-up, rebuilt.

- plant: bushings of 1e7 N/m along the leg and 3e6 N/m across, 500 N s/m on every axis;
- integrator: fixed-step semi-explicit Euler at 0.5 ms;
- stages: numpy steps (the estimator, the controllers and the truth of tests/oracles/,
  the numpy gyro), as the loop ran before the compiled kernels, in the SampledSystem
  mechanism of that time (a cache entry holding a new ``(x_next, y)`` tuple per sample,
  read by ``CacheEntry.Eval``).

The diagram's composition is today's in both loops: the supervisor with its compiled NORMAL
step, and no identity stages (the fault stages and the ideal actuators are left out of a
scenario without faults or drive errors). What the baseline rebuilds is what the speed-up
changed: the closure, the integrator, the stages, their outputs connected port to port (no
``stage_outputs`` Selector, every signal logged from its own port), and the cylinder force
element with its scattering ``MatrixGain`` after the law (here after today's element, which
costs the same: one more system and port evaluation per derivative). docs/performance.md
gives the history.

``with baseline_stages(): run(baseline_scenario(scenario))`` runs it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, ValueProducer
from pydrake.systems.primitives import MatrixGain

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the oracles

from oracles import controllers as controller_oracle  # noqa: E402
from oracles import truth as truth_oracle  # noqa: E402
from oracles.estimator import estimator_step  # noqa: E402

import stewart_drake.experiments.wiring as wiring_module  # noqa: E402
import stewart_drake.hardware.plant as plant_module  # noqa: E402
from stewart_drake.digital.controllers import (  # noqa: E402
    JointSpacePidController,
    TaskSpaceController,
)
from stewart_drake.digital.estimator import PoseEstimator  # noqa: E402
from stewart_drake.framework.sampled import SampledSystem  # noqa: E402
from stewart_drake.hardware.force_elements import LAW_INPUTS  # noqa: E402
from stewart_drake.hardware.sensors import RateGyro  # noqa: E402
from stewart_drake.hardware.truth import PlatformTruth  # noqa: E402
from stewart_drake.mechanism.rotations import body_angular_velocity  # noqa: E402

BASELINE_CLOSURE = dict(
    bushing_stiffness=1e7,
    bushing_lateral_stiffness=3e6,
    bushing_damping=500.0,
    bushing_lateral_damping=500.0,
)
BASELINE_STEP = 0.0005


def baseline_plant(plant_config):
    """``plant_config`` with the baseline loop's closure."""
    return dataclasses.replace(plant_config, **BASELINE_CLOSURE)


def baseline_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(
        integration_scheme="semi_explicit_euler",
        max_step_size=BASELINE_STEP,
        use_error_control=False,
        target_realtime_rate=0.0,
        publish_every_time_step=False,
    )


def baseline_scenario(scenario):
    """``scenario`` with the baseline loop's closure and integrator."""
    return dataclasses.replace(
        scenario, plant=baseline_plant(scenario.plant), simulator=baseline_simulator_config()
    )


def _estimator_step(self, context, x):
    return estimator_step(self, x, self.GetInputPort("measured_lengths").Eval(context))


def _task_space_step(self, context, x):
    return controller_oracle.task_space_step(self, context, x, legs=self.legs)


def _joint_pid_step(self, context, x):
    return controller_oracle.joint_pid_step(self, context, x)


def _truth_calc_all(self, context, output):
    output.SetFromVector(truth_oracle.evaluate(self, self.get_input_port(0).Eval(context)))


def _gyro_true_value(self, context):
    eta = self.get_input_port(0).Eval(context)[3:6]
    eta_dot = self.get_input_port(1).Eval(context)[3:6]
    return body_angular_velocity(eta, eta_dot)


# The SampledSystem mechanism of the baseline loop (bound when a stage is declared, so a stage
# built inside baseline_stages keeps it).
def _allocate_tuple(self):
    return AbstractValue.Make(object())


def _calc_tuple(self, context, abstract_value):
    x = context.get_discrete_state(self._state_index).get_value()
    x_next, y = self.evaluate_step(context, x)
    abstract_value.set_value((np.asarray(x_next, dtype=float), np.asarray(y, dtype=float)))


def _commit_tuple(self, context, discrete_state):
    discrete_state.get_mutable_vector(self._state_index).SetFromVector(
        self._step_cache.Eval(context)[0]
    )


def _declare_tuple_output(self, name, size):
    start = self._output_size
    self._output_size += size
    stop = self._output_size

    def calc(context, output):
        output.SetFromVector(self._step_cache.Eval(context)[1][start:stop])

    return self.DeclareVectorOutputPort(
        name, size, calc, prerequisites_of_calc={self._step_cache.ticket()}
    )


def _declare_tuple_outputs(self, outputs):
    """The step cache of that time, then one port per output (no sampled.BLOCK: the logger
    reads each)."""
    from stewart_drake.framework.layouts import Layout

    self.outputs = outputs if isinstance(outputs, Layout) else Layout(*outputs)
    self._step_cache = self.DeclareCacheEntry(
        description="sampled step",
        value_producer=ValueProducer(
            allocate=_allocate_tuple.__get__(self), calc=_calc_tuple.__get__(self)
        ),
        prerequisites_of_calc={self.xd_ticket(), self.all_input_ports_ticket()},
    )
    for block in self.outputs:
        _declare_tuple_output(self, block.name, block.size)


_force_element = plant_module.build_leg_force_element


def _force_element_with_scatter(name, *args, **kwargs):
    """Today's force element followed by a MatrixGain over the generalized forces."""
    builder = DiagramBuilder()
    element = builder.AddSystem(_force_element(f"{name}_law", *args, **kwargs))
    size = element.get_output_port(0).size()
    scatter = builder.AddNamedSystem("scatter_forces", MatrixGain(np.eye(size)))
    builder.Connect(element.get_output_port(0), scatter.get_input_port())
    builder.ExportInput(element.get_input_port(0), "plant_state")
    if element.HasInputPort(LAW_INPUTS):  # the holding brakes' command (released: zero)
        builder.ExportInput(element.GetInputPort(LAW_INPUTS), LAW_INPUTS)
    builder.ExportOutput(scatter.get_output_port(), "generalized_force")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


_ABSENT = object()


@contextlib.contextmanager
def baseline_stages():
    """Inside: every stage built or run uses its numpy step (the oracles) in the
    mechanism of that time."""
    patches = [
        (PoseEstimator, "step", _estimator_step),
        (PoseEstimator, "write_step", SampledSystem.write_step),
        (TaskSpaceController, "step", _task_space_step),
        (TaskSpaceController, "write_step", SampledSystem.write_step),
        (JointSpacePidController, "step", _joint_pid_step),
        (JointSpacePidController, "write_step", SampledSystem.write_step),
        (SampledSystem, "_commit", _commit_tuple),
        (SampledSystem, "declare_sampled_outputs", _declare_tuple_outputs),
        (PlatformTruth, "_calc_all", _truth_calc_all),
        (RateGyro, "_true_value", _gyro_true_value),
        (wiring_module, "has_block", lambda system: False),
        (plant_module, "build_leg_force_element", _force_element_with_scatter),
    ]
    saved = [(cls, name, cls.__dict__.get(name, _ABSENT)) for cls, name, _ in patches]
    try:
        for cls, name, function in patches:
            setattr(cls, name, function)
        yield
    finally:
        for cls, name, function in saved:
            if function is _ABSENT:
                delattr(cls, name)
            else:
                setattr(cls, name, function)
