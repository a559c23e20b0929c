"""The supervisor's compiled detectors (supervisor_kernel.supervisor_detect and its
one-call NORMAL sample) against the numpy oracle (tests/oracles/supervisor.py): the same
state, outputs, fault code and blamed leg at every sample, over crafted inputs that trip
each detector of FAULTS and over random ones, and in a closed-loop run."""

import math

import numpy as np
import pytest
from oracles import supervisor as oracle

import stewart_drake.digital.supervisor as supervisor_module
import stewart_drake.experiments.controller_stack as controller_stack_module
from stewart_drake.digital.supervisor import FAULTS, Supervisor, SupervisorConfig
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.framework.compiled import COMPILED
from stewart_drake.framework.sampled import SampledSystem
from tests.sampled_steps import Stepper
from tests.test_supervisor import (  # noqa: F401
    GEOMETRY,
    HOME,
    L_HOME,
    legs_limits,
    nominal,
    rest_force,
)

pytestmark = pytest.mark.skipif(not COMPILED, reason="numba not installed")


class OracleSupervisor(Supervisor):
    """The supervisor with the oracle's numpy detectors, every sample by its Python step."""

    def _detect(self, x, *inputs):
        return oracle.detect(self, x, *inputs)

    def write_step(self, context, x, out):
        SampledSystem.write_step(self, context, x, out)


def pair(**fields):
    """Two supervisors of one config: the compiled one and the oracle."""
    config = SupervisorConfig(**fields)
    return [
        Stepper(cls(GEOMETRY, config, limits=legs_limits(config)))
        for cls in (Supervisor, OracleSupervisor)
    ]


def run_both(steppers, inputs) -> list:
    """Step both with the same inputs; assert the same outputs and committed state at every
    sample; return the fault codes seen."""
    codes = []
    fast, ref = steppers
    for k, sample in enumerate(inputs):
        a, b = fast.step(**sample), ref.step(**sample)
        np.testing.assert_array_equal(a["status"], b["status"], err_msg=f"sample {k}")
        for name in ("force", "force_residual"):
            np.testing.assert_allclose(
                a[name], b[name], rtol=1e-12, atol=1e-9, err_msg=f"{name}, sample {k}"
            )
        xa, xb = fast.system.get_state(fast.context), ref.system.get_state(ref.context)
        np.testing.assert_allclose(xa, xb, rtol=1e-12, atol=1e-9, err_msg=f"state, {k}")
        codes.append(int(a["status"][1]))
    return codes


def crafted(rest):
    """(config fields, inputs of sample k) that trip each detector (tests/test_supervisor)."""
    nan0 = np.where(np.arange(6) == 0, math.nan, L_HOME)
    push = rest + np.array([0.0, 0.0, 400.0, 0.0, 0.0, 0.0])
    off = HOME.copy()
    off[5] += 0.06
    flags = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    return {
        "encoder_not_finite": ({}, lambda k: dict(measured_lengths=nan0)),
        "encoder_out_of_stroke": (
            {},
            lambda k: dict(measured_lengths=L_HOME + np.where(np.arange(6) == 2, 0.5, 0.0)),
        ),
        "encoder_jump": (
            {},
            lambda k: dict(
                measured_lengths=L_HOME + np.where(np.arange(6) == 4, 6e-3 * (k == 12), 0.0)
            ),
        ),
        "encoder_frozen": ({}, lambda k: dict(measured_lengths=L_HOME, force=push)),
        "lengths_inconsistent": ({}, lambda k: dict(fk_status=[0.0, 20.0, 5e-3])),
        "fk_failures": ({}, lambda k: dict(fk_status=[0.0, 20.0, 1e-6])),
        "estimator_coasting": (
            dict(max_invalid_samples=10),
            lambda k: dict(measured_lengths=nan0, fk_status=[0.0, 0.0, math.inf]),
        ),
        "tracking_envelope": ({}, lambda k: dict(q_hat=off)),
        "force_saturated": (dict(max_saturation_time=0.03), lambda k: dict(saturated=flags)),
        "cylinder_not_following": (
            {},
            lambda k: dict(force=rest + np.array([0.0, 0.0, 0.0, 150.0, 0.0, 0.0]) + 1e-6 * k),
        ),
        "controller_output_invalid": (
            {},
            lambda k: dict(force=np.where(np.arange(6) == 1, math.nan, rest)),
        ),
        "force_chattering": (
            dict(saturation_window=0.03),
            lambda k: dict(saturated=flags * (k % 2)),
        ),
    }


@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("reaction", ["controlled_stop", "forces_off"])
def test_kernel_equals_the_reference_on_each_fault(fault, reaction, rest_force):  # noqa: F811
    fields, change = crafted(rest_force)[fault]
    steppers = pair(reaction=reaction, actuator_reaction=reaction, **fields)
    inputs = [nominal(k, rest_force, **(change(k) if k >= 10 else {})) for k in range(80)]
    codes = run_both(steppers, inputs)
    assert FAULTS.index(fault) + 1 in codes  # it tripped, and the stop ran after it


def random_inputs(seed: int, rest, samples: int = 100) -> list:
    """A moving platform (random pose, rates, accelerations, forces) and, from a random
    sample on, random faults of one kind per seed: NaN or implausible readings, jumps,
    repeated readings under a push, FK failures, saturation flags, a missing force."""
    rng = np.random.default_rng(seed)
    kind, start, bad = seed % 6, int(rng.integers(5, 60)), int(rng.integers(6))
    inputs, z = [], L_HOME.copy()
    for k in range(samples):
        q = HOME + rng.normal(0.0, [2e-3, 2e-3, 2e-3, 5e-3, 5e-3, 5e-3])
        z = z + rng.normal(0.0, 2e-6, 6)
        sample = dict(
            measured_lengths=z.copy(),
            q_hat=q,
            qdot_hat=rng.normal(0.0, 0.05, 6),
            qddot_hat=rng.normal(0.0, 1.0, 6),
            fk_status=[1.0, 2.0, 1e-9],
            force=rest + rng.normal(0.0, 20.0, 6),
            saturated=np.zeros(6),
        )
        # persistent faults on one leg (0, 2, 4, 5), random ones on any (1, 3)
        leg, now = int(rng.integers(6)), k >= start and rng.random() < 0.5
        if kind == 0 and k >= start:
            sample["measured_lengths"][bad] = math.nan
        elif kind == 1 and now:
            sample["measured_lengths"][leg] += rng.choice([5e-3, 0.3])
        elif kind == 2 and k >= start:
            sample["measured_lengths"] = inputs[-1]["measured_lengths"]
            sample["force"] = rest + 300.0
        elif kind == 3 and now:
            sample["fk_status"] = [0.0, 20.0, rng.choice([1e-6, 5e-3, math.inf])]
        elif kind == 4 and k >= start:
            sample["saturated"][bad] = 1.0
        elif kind == 5 and k >= start:
            sample["force"][bad] += 300.0
        inputs.append(nominal(k, rest, **sample))
    return inputs


@pytest.mark.parametrize("seed", range(12))
def test_kernel_equals_the_reference_on_random_inputs(seed, rest_force):  # noqa: F811
    fields = dict(
        max_invalid_samples=2,
        max_fk_failures=2,
        frozen_samples=2,
        max_saturation_time=0.006,
        reaction=("controlled_stop", "forces_off")[seed // 6],
    )
    codes = run_both(pair(**fields), random_inputs(seed, rest_force))
    assert max(codes) > 0, codes  # something tripped


def test_the_running_loop_uses_the_kernel_and_matches_the_reference(monkeypatch):
    """Four-axis run: the logged supervisor outputs of the kernel's run equal the
    reference's (the residual to 1e-9 N)."""

    def scenario():
        s = load_paper_scenario("four_axis")
        s.duration, s.logging.metrics_start = 0.15, 0.0
        return s

    fast = run_scenario(scenario())
    monkeypatch.setattr(controller_stack_module, "Supervisor", OracleSupervisor)
    ref = run_scenario(scenario())
    assert type(ref.loop.supervisor) is OracleSupervisor
    for name in ("supervisor_status", "force", "applied_force"):
        np.testing.assert_array_equal(fast.logs[name], ref.logs[name])
    residual = ref.logs["force_residual"]
    assert np.abs(residual).max() > 1.0
    np.testing.assert_allclose(fast.logs["force_residual"], residual, rtol=0, atol=1e-9)


def test_normal_samples_take_the_one_call_path(monkeypatch):
    """While nothing trips, every sample of the running loop is one compiled call
    (supervisor_kernel.supervisor_normal_step) and the Python step never runs; the first
    fault hands the sample to the Python step, which starts the stop."""
    calls = {"kernel": 0, "python": 0}
    kernel, python_step = supervisor_module.supervisor_normal_step, Supervisor.step

    def counted_kernel(*args):
        calls["kernel"] += 1
        return kernel(*args)

    def counted_python(self, context, x):
        calls["python"] += 1
        return python_step(self, context, x)

    monkeypatch.setattr(supervisor_module, "supervisor_normal_step", counted_kernel)
    monkeypatch.setattr(Supervisor, "step", counted_python)
    scenario = load_paper_scenario("four_axis")
    scenario.duration, scenario.logging.metrics_start = 0.15, 0.0
    result = run_scenario(scenario)
    assert result.ok, result.message
    assert calls["python"] == 0
    assert calls["kernel"] >= 50  # one per sample of the 0.15 s run
    stepper = pair()[0]
    stepper.step(**nominal(0, np.zeros(6)))
    calls.update(kernel=0, python=0)
    out_of_stroke = L_HOME + np.where(np.arange(6) == 2, 0.5, 0.0)
    tripped = stepper.step(**nominal(1, np.zeros(6), measured_lengths=out_of_stroke))
    assert tripped["status"][1] > 0
    assert calls == {"kernel": 1, "python": 1}
