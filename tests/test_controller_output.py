"""The supervisor's detectors of the controller's own output (docs/supervisor.md): a
controller whose force becomes NaN, one whose output goes stale (its law gives nothing, the
base holds the last force), and a saturation that comes and goes (the frictionless plant
under the joint-space PID, docs/hold_oscillation.md), in the closed loop."""

import numpy as np
import pytest

from stewart_drake.digital.controllers import ForceController, LawOutput, solve_transposed
from stewart_drake.digital.supervisor import fault_code
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.mechanism.nominal_model import NominalPlateModel

T = 3e-3
#: The sample from which the controllers below fail.
FAIL_AT = 0.6
KP = np.array([3e4, 3e4, 2.5e5, 2e3, 3.5e3, 1.4e3])
KV = np.array([1.4e3, 2.7e3, 1.2e4, 200.0, 200.0, 27.0])


class TaskSpacePD(ForceController):
    """``f = J^-T [G0 - Kp q~ - Kv q~dot]`` (docs/examples/custom_controller.py's law)."""

    def __init__(self, geometry):
        super().__init__(geometry, inputs=("q_hat", "qdot_hat"))
        self._model = NominalPlateModel(geometry)

    def failed(self, context) -> bool:
        return context.get_time() >= FAIL_AT - 1e-9

    def compute_law(self, context, reference, state) -> LawOutput:
        q, qdot = self.measurement(context, "q_hat"), self.measurement(context, "qdot_hat")
        tau = self._model.gravity(q) - KP * (q - reference[:6]) - KV * (qdot - reference[6:12])
        return LawOutput(force=solve_transposed(self.jacobian(q), tau))


class NaNOutput(TaskSpacePD):
    """From FAIL_AT on its force output is NaN (a system that does not guard it)."""

    def step(self, context, x):
        x_next, y = super().step(context, x)
        if self.failed(context):
            y = y.copy()
            y[:6] = np.nan
        return x_next, y


class SilentLaw(TaskSpacePD):
    """From FAIL_AT on its law gives no force: the base holds the last one (stale)."""

    def compute_law(self, context, reference, state) -> LawOutput:
        return (
            LawOutput(force=None)
            if self.failed(context)
            else super().compute_law(context, reference, state)
        )


def run_with(controller_type, duration=1.0):
    scenario = load_paper_scenario(
        "four_axis", overrides=[f"duration={duration}", "logging.metrics_start=0.5"]
    )
    return run_scenario(scenario, controller=controller_type(scenario.geometry))


@pytest.mark.parametrize(
    "controller_type, within",
    [(NaNOutput, 0), (SilentLaw, 1)],
    ids=["non-finite", "stale"],
)
def test_a_failed_controller_is_stopped_within_two_samples(controller_type, within):
    """Detected as controller_output_invalid at FAIL_AT (NaN: the same sample; stale: the
    second identical sample), then the controlled stop holds the plate (before: the last
    force held, the plate open loop until the tracking envelope, 177 ms and 10 mm later)."""
    result = run_with(controller_type)
    first = result.summary["supervisor"]["first_fault"]
    assert first["fault"] == "controller_output_invalid", result.message
    assert FAIL_AT - 1e-9 <= first["time_s"] <= FAIL_AT + within * T + 1e-9
    assert result.status == "faulted" and first["reaction_state"] == "hold"
    status = result.logs["supervisor_status"]
    assert np.all(np.isfinite(result.logs["applied_force"]))
    after = result.logs["time"] > FAIL_AT + 0.2
    pose_error = np.abs(result.logs["pose"][after] - result.logs["pose"][status[:, 0] > 0][0])
    assert pose_error[:, :3].max() < 2e-3  # held, not drifting open loop
    assert fault_code("controller_output_invalid") == status[-1, 1]


@pytest.mark.slow
def test_chattering_saturation_of_the_frictionless_pid_is_a_fault():
    """PID on the plant without friction saturates on and off (a limit cycle: kd T / m = 1.7
    on the light leg modes with nothing to damp them, docs/hold_oscillation.md), never
    0.1 s in a row: the cycle grows from about 1.3 s on, and force_chattering trips once
    its saturated fraction, averaged over 0.5 s, passes a quarter (about 0.3 s later)."""
    scenario = load_paper_scenario(
        "four_axis",
        overrides=[
            "controller.kind=PID",
            "plant.friction.enabled=false",
            "duration=2.0",
            "logging.metrics_start=0.5",
        ],
    )
    result = run_scenario(scenario)
    first = result.summary["supervisor"]["first_fault"]
    assert first["fault"] == "force_chattering", result.message
    saturated = result.logs["saturated"][result.logs["time"] < first["time_s"]]
    assert saturated.mean() > 0.05  # it did saturate, intermittently
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, saturated[:, first["leg"]], 0])))[::2]
    assert runs.max() * T < 0.1  # force_saturated (0.1 s uninterrupted) never saw it
