"""Shared fixtures of the platform tests: the paper's geometry, random workspace poses and a
platform driven by the 3 ms leg-length PD (stewart_drake.leg_pd.SampledLegPD)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from stewart_drake.commands import four_axis_command, trajectory
from stewart_drake.geometry import PlatformGeometry
from stewart_drake.kinematics import inverse_kinematics
from stewart_drake.leg_pd import SampledLegPD
from stewart_drake.plant import PlantConfig, add_stewart_platform, default_simulator_config

#: Half-widths of the random-pose box around home (m, m, m, rad, rad, rad).
POSE_BOX = np.array([0.03, 0.03, 0.03, np.radians(6.0), np.radians(6.0), np.radians(8.0)])


@pytest.fixture(scope="session")
def geometry() -> PlatformGeometry:
    return PlatformGeometry()


def random_workspace_poses(geometry: PlatformGeometry, count: int, seed: int = 0,
                           margin: float = 0.002) -> np.ndarray:
    """``count`` poses drawn uniformly in POSE_BOX around home whose legs stay at least
    ``margin`` inside the stroke (rejection sampling)."""
    rng = np.random.default_rng(seed)
    lo, hi = geometry.stroke
    poses = []
    while len(poses) < count:
        q = geometry.home_pose + rng.uniform(-1.0, 1.0, (2 * count, 6)) * POSE_BOX
        ell = inverse_kinematics(geometry, q)
        inside = np.all((ell > lo + margin) & (ell < hi - margin), axis=1)
        poses.extend(q[inside])
    return np.array(poses[:count])


@dataclass
class LegPDRun:
    """Logs of one run (rows = 1 ms samples): time, task_pose, leg_lengths, closure_gap,
    plus the simulator (for statistics) and the platform."""

    time: np.ndarray
    pose: np.ndarray
    leg_lengths: np.ndarray
    closure_gap: np.ndarray
    simulator: object
    platform: object
    advance_wall_s: float = 0.0  # wall time of Simulator.AdvanceTo alone (benchmark)


def four_axis_reference(geometry: PlatformGeometry, fade_in: float = 0.5):
    """The paper's four-axis command (SPEC 7) faded in from rest, as SampledLegPD wants it:
    ``t -> (q_d, qdot_d)``."""
    traj = trajectory(four_axis_command(fade_in=fade_in), geometry)

    def reference(t):
        q, qd, _ = traj.evaluate(t)
        return q, qd

    return reference


def run_leg_pd(geometry: PlatformGeometry, config: PlantConfig, reference, duration: float,
               simulator_config=None, feedforward=None, log_period: float = 1e-3,
               balance: bool = True, kp: float = 2.0e5, kd: float = 4.0e3) -> LegPDRun:
    """The platform under SampledLegPD tracking ``reference`` for ``duration`` seconds,
    starting at rest at ``reference(0)``. With ``balance`` (bushing plants only) the start is
    the static balance there and the PD's feed-forward is its force, unless ``feedforward``
    is given. ``kd`` = 4000 N s/m (SampledLegPD's default) needs the cylinders' viscous
    friction: without it the 3 ms PD destabilises the rod's axial mode against the bushing
    (measured: stable at 2000, 0.26 mm gap at 3000, mm-size chatter at 4000 N s/m)."""
    builder = DiagramBuilder()
    platform = add_stewart_platform(builder, geometry, config)
    q0 = np.asarray(reference(0.0)[0], dtype=float)
    if feedforward is None:
        feedforward = static_balance_forces(geometry, q0)
    pd = builder.AddNamedSystem("leg_pd", SampledLegPD(geometry, reference, kp=kp, kd=kd,
                                                       feedforward=feedforward))
    truth = platform.truth
    builder.Connect(truth.GetOutputPort("leg_lengths"), pd.GetInputPort("leg_lengths"))
    builder.Connect(truth.GetOutputPort("leg_velocities"), pd.GetInputPort("leg_velocities"))
    builder.Connect(pd.GetOutputPort("force"), platform.force_input)
    logs = {name: LogVectorOutput(truth.GetOutputPort(name), builder, log_period)
            for name in ("task_pose", "leg_lengths", "closure_gap")}
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(simulator_config or default_simulator_config(config), simulator)
    context = simulator.get_mutable_context()
    plant_context = platform.plant.GetMyMutableContextFromRoot(context)
    if balance and config.closure == "bushing":
        platform.static_balance(plant_context, q0)
    else:
        platform.set_task_state(plant_context, q0)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    data = {name: log.FindLog(context) for name, log in logs.items()}
    return LegPDRun(data["task_pose"].sample_times().copy(),
                    data["task_pose"].data().T.copy(), data["leg_lengths"].data().T.copy(),
                    data["closure_gap"].data().T.copy(), simulator, platform, wall)


_BALANCE_CACHE: dict = {}


def static_balance_forces(geometry: PlatformGeometry, q) -> np.ndarray:
    """Static-balance cylinder forces of the default bushing plant at ``q`` (cached)."""
    key = (id(geometry), tuple(np.round(q, 12)))
    if key not in _BALANCE_CACHE:
        builder = DiagramBuilder()
        platform = add_stewart_platform(builder, geometry, PlantConfig())
        context = platform.plant.CreateDefaultContext()
        _BALANCE_CACHE[key] = platform.static_balance(context, np.asarray(q, float))
    return _BALANCE_CACHE[key].copy()
