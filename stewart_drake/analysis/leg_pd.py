"""A plain 3 ms leg-length PD with a static gravity feed-forward: the plant's test rig.

Not one of the paper's controllers (see :mod:`.controllers`): it reads the TRUE leg
lengths and velocities at each sample ``t_k`` and holds the force until ``t_{k+1}``,
so the plant can be exercised and benchmarked without the sensing chain.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from stewart_drake.digital.commands import four_axis_command, trajectory
from stewart_drake.framework.errors import require
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.integration import plan_integration
from stewart_drake.hardware.plant import add_stewart_platform, default_simulator_config
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import fast_kinematics

_ZEROS6 = np.zeros(6)


class SampledLegPD(LeafSystem):
    """``f_k = f0 + kp (l_d(t_k) - l(t_k)) + kd (ldot_d(t_k) - ldot(t_k))``, held (ZOH).

    Inputs ``leg_lengths`` and ``leg_velocities`` (6 each, the plant truth); output
    ``force`` (6, N). ``pose_reference(t) -> (q_d, qdot_d)`` gives the task-space
    reference, mapped to the legs by inverse kinematics and the Jacobian. The default kd
    keeps the rod's axial mode against the bushing stable at 3 ms even with friction off
    (4000 N s/m is not).
    """

    def __init__(
        self,
        geometry: PlatformGeometry,
        pose_reference,
        kp: float = 2.0e5,
        kd: float = 2.0e3,
        feedforward=None,
        period: float = SAMPLE_PERIOD,
        offset: float = 0.0,
    ):
        super().__init__()
        self._g, self._reference = geometry, pose_reference
        self._kinematics = fast_kinematics(geometry)
        for name, value in (("kp", kp), ("kd", kd)):
            require(math.isfinite(value) and value >= 0, f"leg_pd.{name}", value, ">= 0")
        self._kp, self._kd = kp, kd
        self._f0 = np.zeros(6) if feedforward is None else np.asarray(feedforward, float)
        require(
            self._f0.shape == (6,) and bool(np.all(np.isfinite(self._f0))),
            "leg_pd.feedforward",
            self._f0.tolist(),
            "6 finite forces (N)",
        )
        self._limit = geometry.cylinder.effort_limit
        self._period = float(period)
        self.DeclareVectorInputPort("leg_lengths", 6)
        self.DeclareVectorInputPort("leg_velocities", 6)
        state = self.DeclareDiscreteState(BasicVector(self._f0.copy()))
        # Sampling at ``offset`` (PlantConfig.sample_offset) reads the state of the next
        # grid time t_k, whose reference it uses.
        self._lead = (period - offset) % period
        self.DeclarePeriodicDiscreteUpdateEvent(period, float(offset), self._update)
        self.DeclareStateOutputPort("force", state)

    @property
    def period(self) -> float:
        return self._period

    def force(self, t: float, lengths, velocities) -> np.ndarray:
        """The law at sample time ``t`` for measured ``lengths`` and ``velocities`` (also
        run on the MuJoCo twin, :mod:`.mujoco_model`)."""
        q_d, qdot_d = self._reference(t)
        l_d, J_d = self._kinematics.residual_and_jacobian(q_d, _ZEROS6)
        ldot_d = J_d @ qdot_d
        e = l_d - lengths
        edot = ldot_d - velocities
        return np.clip(self._f0 + self._kp * e + self._kd * edot, -self._limit, self._limit)

    def _update(self, context, discrete_state):
        f = self.force(
            context.get_time() + self._lead,
            self.get_input_port(0).Eval(context),
            self.get_input_port(1).Eval(context),
        )
        discrete_state.get_mutable_vector(0).SetFromVector(f)


def four_axis_reference(geometry: PlatformGeometry, fade_in: float = 0.5):
    """The paper's four-axis command (docs/paper.md, "Experiments") faded in from rest, as
    SampledLegPD wants it: ``t -> (q_d, qdot_d)``."""
    traj = trajectory(four_axis_command(fade_in=fade_in), geometry)

    def reference(t):
        q, qd, _ = traj.evaluate(t)
        return q, qd

    return reference


@dataclass
class LegPDRun:
    """Logs of one :func:`simulate_leg_pd` run (rows = samples): time, task pose, leg
    lengths, closure gap, plus the simulator (for statistics), the platform and the wall
    time of ``Simulator.AdvanceTo`` alone."""

    time: np.ndarray
    pose: np.ndarray
    leg_lengths: np.ndarray
    closure_gap: np.ndarray
    simulator: object
    platform: object
    advance_wall_s: float = 0.0


def simulate_leg_pd(
    geometry: PlatformGeometry,
    config,
    reference,
    duration: float,
    simulator_config=None,
    feedforward=None,
    log_period: float = 1e-3,
    balance: bool = True,
    kp: float = 2.0e5,
    kd: float = 2.0e3,
) -> LegPDRun:
    """The platform (``config``: a plant.PlantConfig) under :class:`SampledLegPD` tracking
    ``reference`` for ``duration`` s, starting at rest at ``reference(0)``. With ``balance``
    the start is the static balance there (bushings stretched by their load; the ball
    constraints' loops are rigid); the PD's feed-forward is the static-balance force unless
    ``feedforward`` is given. Without ``simulator_config`` the step is chosen from the
    plant's modes, on the grid of the PD's samples and the logger
    (:func:`.integration.plan_integration`)."""
    builder = DiagramBuilder()
    platform = add_stewart_platform(builder, geometry, config)
    q0 = np.asarray(reference(0.0)[0], dtype=float)
    if feedforward is None:  # the plant is finalized: its own balance, on a spare context
        feedforward = platform.static_balance(platform.plant.CreateDefaultContext(), q0)
    pd = builder.AddNamedSystem(
        "leg_pd",
        SampledLegPD(
            geometry, reference, kp=kp, kd=kd, feedforward=feedforward, offset=config.sample_offset
        ),
    )
    truth = platform.truth
    builder.Connect(truth.GetOutputPort("leg_lengths"), pd.GetInputPort("leg_lengths"))
    builder.Connect(truth.GetOutputPort("leg_velocities"), pd.GetInputPort("leg_velocities"))
    builder.Connect(pd.GetOutputPort("force"), platform.force_input)
    logs = {
        name: LogVectorOutput(truth.GetOutputPort(name), builder, log_period)
        for name in ("task_pose", "leg_lengths", "closure_gap")
    }
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = platform.plant.GetMyMutableContextFromRoot(context)
    if balance:
        platform.static_balance(plant_context, q0)
    else:
        platform.set_task_state(plant_context, q0)
    if simulator_config is None:
        default = default_simulator_config(config)
        plan = plan_integration(
            platform, context, default, automatic=True, event_periods=(pd.period, log_period)
        )
        simulator_config = plan.simulator_config(default)
    ApplySimulatorConfig(simulator_config, simulator)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    data = {name: log.FindLog(context) for name, log in logs.items()}
    return LegPDRun(
        data["task_pose"].sample_times().copy(),
        data["task_pose"].data().T.copy(),
        data["leg_lengths"].data().T.copy(),
        data["closure_gap"].data().T.copy(),
        simulator,
        platform,
        wall,
    )
