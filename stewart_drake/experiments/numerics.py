"""How a run is integrated and watched (docs/integration.md).

* :func:`plan_loop`: the integration plan of :mod:`stewart_drake.hardware.integration` for
  a built and initialized closed loop, before the run starts: the step chosen from the
  plant's modes when the scenario left ``simulator:`` at its default, a step it sets
  checked (refused with one line when unstable), every periodic event of the run on the
  step's grid.
* :class:`NonFiniteMonitor`: a ``Simulator.set_monitor`` callback that stops the run at
  the integrator step where the plant's state stops being finite, and says which
  subsystem it started in (the plant's integration, its force element, or a non-finite
  force from the controller stack). One float read per step (a finite sum of the plant's
  state view), so it costs next to nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import EventStatus

from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.integration import IntegrationPlan, plan_integration, same_config
from stewart_drake.hardware.plant import default_simulator_config

#: How many non-finite state names a report lists.
NAMES_SHOWN = 4


def plan_loop(loop, root_context) -> IntegrationPlan:
    """The plan for ``loop`` (initialized in ``root_context``): automatic when the
    scenario's integrator is the plant's default one, else a check of the scenario's."""
    scenario = loop.scenario
    automatic = same_config(scenario.simulator, default_simulator_config(scenario.plant))
    return plan_integration(
        loop.platform,
        root_context,
        scenario.simulator,
        automatic=automatic,
        event_periods=(SAMPLE_PERIOD, scenario.logging.period),
    )


def _non_finite_names(values, names) -> list[str]:
    bad = [names[i] if i < len(names) else f"[{i}]" for i in np.flatnonzero(~np.isfinite(values))]
    more = f" and {len(bad) - NAMES_SHOWN} more" if len(bad) > NAMES_SHOWN else ""
    return [", ".join(bad[:NAMES_SHOWN]) + more] if bad else []


@dataclass
class NonFiniteMonitor:
    """Stops the simulator at the first step whose plant state is not finite (see the
    module docstring); :attr:`report` then holds what was found, :attr:`message` one line.
    ``tripped``: a list the message is appended to (the runner's divergence reasons)."""

    loop: object
    tripped: list = field(default_factory=list)
    report: dict | None = None

    def __post_init__(self):
        platform = self.loop.platform
        self._plant = platform.plant
        self._names = list(self._plant.GetStateNames(False))
        self._discrete = platform.config.closure != "bushing"
        self._view = None
        self._did_nothing = EventStatus.DidNothing()

    def attach(self, simulator) -> None:
        context = self._plant.GetMyContextFromRoot(simulator.get_context())
        if self._discrete:
            self._view = context.get_discrete_state(0).get_value()
        else:
            self._view = context.get_continuous_state_vector().get_value()
        self._integrator = simulator.get_integrator()
        simulator.set_monitor(self)

    def __call__(self, root_context):
        if math.isfinite(self._view.sum()):
            return self._did_nothing
        self.report = self.diagnose(root_context)
        self.tripped.append(self.report["message"])
        return EventStatus.Failed(self._plant, self.report["message"])

    def diagnose(self, root_context) -> dict:
        """Which states are not finite, and where it started: the force the plant was
        given (the controller stack's command), its force element (friction, end stops),
        or the plant's own integration."""
        loop, platform = self.loop, self.loop.platform
        plant_context = self._plant.GetMyContextFromRoot(root_context)
        t = root_context.get_time()
        steps = self._integrator.get_num_steps_taken()
        states = _non_finite_names(np.asarray(self._view), self._names)
        force = platform.force_input.Eval(plant_context)
        element = platform.cylinder_forces
        element_context = element.GetMyContextFromRoot(root_context)
        element_states = element_context.get_continuous_state_vector().CopyToVector()
        stages = {
            name: stage
            for name, stage in (
                ("estimator", loop.estimator),
                ("controller", loop.controller),
                ("supervisor", loop.supervisor),
            )
            if stage is not None and hasattr(stage, "get_state")
        }
        bad_stages = [
            name
            for name, stage in stages.items()
            if not np.isfinite(stage.get_state(stage.GetMyContextFromRoot(root_context))).all()
        ]
        if not np.isfinite(force).all():
            source = "rig: the force the plant was given (from the controller stack)"
        elif not np.isfinite(element_states).all():
            source = "rig: the cylinders' force element (friction and end stops) states"
        else:
            source = "rig: the plant's integration (its forces were finite)"
        where = f" ({'; '.join(states)})" if states else ""
        stages_note = f"; non-finite stage states: {', '.join(bad_stages)}" if bad_stages else ""
        message = (
            f"the plant state became non-finite at t = {t:.6g} s, integrator step {steps}"
            f"{where}; it started in {source}{stages_note}"
        )
        return {
            "time_s": float(t),
            "integrator_step": int(steps),
            "source": source,
            "non_finite_states": states,
            "non_finite_stage_states": bad_stages,
            "message": message,
        }
