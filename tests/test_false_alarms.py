"""The supervisor never cries wolf (stewart_drake/analysis/false_alarms.py,
docs/supervisor.md). The whole matrix (every scenario of the library under the four
controllers, on plants with the friction as identified, off in the plant and the
feed-forward, off in the plant only, or 25 % above or below it, with no payload or an
unknown 12 kg one) runs from ``stewart-drake false-alarms`` on the Dask runner, and
docs/supervisor.md gives its counts. Here: cells that share a run run identically, the
matrix covers every cell, one cell of each kind raises no fault, and the README's third
example runs to its end under each controller."""

import numpy as np
import pytest

from stewart_drake.analysis.false_alarms import (
    DURATION,
    FRICTION_CASES,
    PAYLOADS,
    behaviour_key,
    cell_scenario,
    matrix_cells,
    run_cell,
)
from stewart_drake.digital.gains import PAPER_CONTROLLERS
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import (
    dump_scenario,
    load_paper_scenario,
    paper_scenarios,
)


@pytest.mark.slow
def test_cells_that_share_a_run_run_identically():
    """The matrix runs one scenario per group of cells: two library scenarios that differ
    by name only (the estimator check is the four-axis experiment) give the same logs,
    and PID ignores the task-space model of the legs-model experiment."""
    pairs = [
        (("four_axis", "RNTC"), ("estimator_check", "RNTC")),
        (("four_axis", "PID"), ("four_axis_legs_model", "PID")),
    ]
    for a, b in pairs:
        sa, sb = (cell_scenario(n, c, "off in the plant only", 0.0, 0.3) for n, c in (a, b))
        assert behaviour_key(sa) == behaviour_key(sb)
        la, lb = run_scenario(sa).logs, run_scenario(sb).logs
        for name in ("pose", "force", "supervisor_status", "force_residual"):
            np.testing.assert_array_equal(la[name], lb[name])
    # and cells that differ do not share one
    ra = cell_scenario("four_axis", "RNTC", "+25 %", 0.0, 0.3)
    rb = cell_scenario("four_axis", "NCFFC", "+25 %", 0.0, 0.3)
    assert behaviour_key(ra) != behaviour_key(rb)


@pytest.mark.slow
def test_the_matrix_covers_every_cell():
    """Every cell of three scenarios (the whole library's 360 take a minute to key): the
    estimator check shares the four-axis runs, the legs-model experiment its PID ones."""
    names = ["four_axis", "estimator_check", "four_axis_legs_model"]
    assert set(names) <= set(paper_scenarios())
    groups = matrix_cells(scenarios=names)
    cells = [c for group in groups.values() for c in group]
    per_scenario = len(PAPER_CONTROLLERS) * len(FRICTION_CASES) * len(PAYLOADS)
    assert len(cells) == len(names) * per_scenario
    assert {(c.scenario_name, c.controller, c.friction, c.payload) for c in cells} == {
        (n, k, f, p)
        for n in names
        for k in PAPER_CONTROLLERS
        for f in FRICTION_CASES
        for p in PAYLOADS
    }
    # four_axis' cells, the estimator check's again, the legs-model's RNTC/NCFFC ones
    assert len(groups) == per_scenario + per_scenario // 2


#: One cell per kind of the library's checks, 2 s each (the whole matrix, 360 cells, runs
#: from ``stewart-drake false-alarms``; docs/supervisor.md gives its counts): each command
#: (four-axis, single-axis roll), the unknown payload, the friction off, and +-25 %.
SUBSET = [
    ("four_axis", "NCFFC", "off in plant and feed-forward", 0.0),
    ("single_axis_roll", "RNTC", "-25 %", 12.0),
    ("four_axis_payload", "PIDFFC", "+25 %", 12.0),
    ("pid_vs_pidffc", "PID", "as identified", 0.0),
]

#: README's third example: a frictionless plant under the default feed-forward (which still
#: compensates the identified friction), the robust term's r0 at 5.
README_EXAMPLE = ["plant.friction.enabled=false", "controller.robust.r0=5"]


@pytest.mark.slow
@pytest.mark.parametrize("controller", PAPER_CONTROLLERS)
def test_the_readme_example_runs_to_its_end_under_each_controller(controller):
    """Before, the supervisor took the missing friction for a cylinder not following (leg
    4 at 0.96 s), cut the forces, and the state became NaN at 1.83 s. Now the task-space
    controllers complete without a fault; the joint-space PID's limit cycle on a
    frictionless plate (docs/hold_oscillation.md) saturates the drives on and off, which
    the supervisor stops as force_chattering, the same run without it leaving its bounds;
    either way the run ends finite, the plate at rest."""
    joint_space = controller in ("PIDFFC", "PID")
    # the task-space runs past the former trip and NaN; the joint-space ones the README's
    # whole 5 s, for the controlled stop to end
    duration = 5.0 if joint_space else 2.5
    overrides = [*README_EXAMPLE, f"controller.kind={controller}", f"duration={duration}"]
    scenario = load_paper_scenario("four_axis", overrides=overrides)
    result = run_scenario(scenario)
    assert all(np.isfinite(v).all() for v in result.logs.values())
    first = result.summary.get("supervisor", {}).get("first_fault")
    if not joint_space:
        assert result.status == "completed" and first is None, result.message
        assert result.ok
        return
    assert result.status == "faulted" and first["fault"] == "force_chattering", first
    assert result.summary["supervisor"]["final_state"] == "stopped"
    assert result.summary["final"]["at_rest"]
    if controller == "PID":
        scenario.supervisor.enabled = False
        reference = run_scenario(scenario)
        assert reference.status == "completed" and not reference.ok  # out of its bounds
        assert "saturated_fraction" in reference.message


@pytest.mark.slow
@pytest.mark.parametrize("name, controller, friction, payload", SUBSET)
def test_no_false_alarm_in_a_cell_of_each_kind(name, controller, friction, payload):
    scenario = cell_scenario(name, controller, friction, payload, DURATION)
    row = run_cell(dump_scenario(scenario))
    assert row["status"] == "completed" and not row["nan_logs"], row
    assert row["fault"] is None, row
