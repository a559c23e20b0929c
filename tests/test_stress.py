"""The stress matrix (docs/integration.md, docs/supervisor.md): every friction mode the
schema allows (the identified LuGre friction, none, viscous only) under each of the four
controllers, the forces cut by the supervisor mid-motion (``reaction: forces_off`` on a lost
encoder) so that the plate falls onto its end stops. No run may end in NaN, every run's
status must say what its logs show (faulted exactly when the supervisor left ``normal``,
never ``diverged``), and the plate must end at rest, inside the stroke, held by its brakes
(hardware/brakes.py) or its friction, with the final pose and speed in the summary."""

import numpy as np
import pytest

from stewart_drake.digital.gains import PAPER_CONTROLLERS
from stewart_drake.digital.supervisor import fault_code
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.hardware.faults import FaultConfig

#: The dropout's first sample is the one at START; encoder_not_finite needs
#: max_invalid_samples (3) of them.
START, DURATION = 0.5, 1.2
FRICTION_MODES = ("identified", "none", "viscous only")


def stress_scenario(friction: str, controller: str):
    scenario = load_paper_scenario("four_axis")
    scenario.duration = DURATION
    scenario.logging.metrics_start = 0.25
    scenario.controller.kind = controller
    plant = scenario.plant.friction
    if friction == "none":
        plant.enabled = False
    elif friction == "viscous only":
        plant.coulomb = [0.0] * 6
    scenario.supervisor.reaction = "forces_off"
    scenario.faults = [FaultConfig(kind="dropout", start=START, legs=[2])]
    scenario.validate()
    return scenario


@pytest.mark.slow
@pytest.mark.parametrize("controller", PAPER_CONTROLLERS)
@pytest.mark.parametrize("friction", FRICTION_MODES)
def test_forces_off_ends_at_rest_with_a_true_status(friction, controller):
    result = run_scenario(stress_scenario(friction, controller))
    logs, summary = result.logs, result.summary
    # nothing but the injected dropout and the estimator's report on it is non-finite
    non_finite = {k for k, v in logs.items() if not np.isfinite(v).all()}
    assert non_finite <= {"encoder_readings", "fk_status"}, non_finite
    assert "encoder_readings" in non_finite
    status = logs["supervisor_status"]
    tripped = np.flatnonzero(status[:, 0] != 0)
    assert result.status == "faulted" and len(tripped)  # the status says what happened
    first = status[tripped[0]]
    assert first[1] == fault_code("encoder_not_finite") and first[2] == 2
    k0 = int(np.searchsorted(logs["time"], START - 1e-9))
    assert not np.any(status[:k0, 0])  # no fault before the injected one (no false alarm)
    assert START < first[3] <= START + 3 * 3e-3 + 1e-9  # within three samples
    assert np.all(status[tripped[0] :, 0] == 5)  # off from then on
    assert np.all(logs["applied_force"][tripped[0] + 1 :] == 0.0)
    # at rest, from the logged truth: the pose moves less than 2 mm/s and 0.2 deg/s would
    # over the last 0.1 s; and the summary's final state says so
    last = logs["pose"][logs["time"] >= logs["time"][-1] - 0.1]
    drift = np.abs(last[-1] - last[0])
    assert np.all(drift[:3] < 2e-3 * 0.1) and np.all(np.degrees(drift[3:]) < 0.2 * 0.1), drift
    assert summary["final"]["finite"] and summary["final"]["at_rest"], summary["final"]
    g = result.scenario.geometry
    lengths = logs["leg_lengths"][-1]
    assert np.all(lengths >= g.stroke_min - 1e-3) and np.all(lengths <= g.stroke_max + 1e-3)
    # held or fallen, never risen: it ends no higher than where the forces went off
    assert logs["pose"][-1, 2] <= logs["pose"][tripped[0], 2] + 1e-3
