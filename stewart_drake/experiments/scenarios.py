"""Scenario files: everything one run needs, as dataclasses loaded with Drake's
``yaml_load_typed`` (unknown keys and wrong types are refused, naming the key).

A scenario file only lists what differs from the defaults (the paper's platform, sensors,
estimator and RNTC gains). The paper's experiments are the named children of one scenario
library, ``diagrams/scenarios.yaml`` (:func:`load_paper_scenario`, loaded with
``yaml_load_typed(..., child_name=...)`` as Drake's ``hardware_sim`` does); ``--set
KEY=VALUE`` overrides (:mod:`.overrides`) apply before the validation.
"""

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from stewart_drake.digital.commands import CommandConfig, check_command_in_workspace, trajectory
from stewart_drake.digital.estimator import EstimatorConfig
from stewart_drake.digital.gains import ControllerConfig
from stewart_drake.digital.supervisor import SupervisorConfig
from stewart_drake.experiments.bounds import RunBounds
from stewart_drake.experiments.hil_config import HilConfig
from stewart_drake.experiments.overrides import apply as apply_overrides
from stewart_drake.experiments.teleop_config import TeleopConfig
from stewart_drake.experiments.uncertainty import UncertaintyConfig
from stewart_drake.experiments.validation import (
    check_document,
    check_name,
    check_simulator,
    explain_refusal,
    field_types,
    plain_yaml,
    resolve_csv_file,
)
from stewart_drake.framework.errors import ConfigurationError, require
from stewart_drake.framework.resources import data_dir
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.actuators import ActuatorConfig
from stewart_drake.hardware.faults import FaultConfig, validate_faults
from stewart_drake.hardware.plant import PlantConfig, default_simulator_config
from stewart_drake.hardware.plant_errors import plant_geometry
from stewart_drake.hardware.sensors import LengthSensorConfig, RateGyroConfig
from stewart_drake.mechanism.geometry import PlatformGeometry

#: Where the paper's experiments live: the repository's diagrams/ folder, or the copy a
#: wheel installs (stewart_drake/framework/resources.py).
SCENARIO_DIR = data_dir("diagrams")
#: The scenario library: one named child per paper experiment.
SCENARIO_LIBRARY = SCENARIO_DIR / "scenarios.yaml"


@dataclass
class LoggingConfig:
    """What a run records (s)."""

    period: float = SAMPLE_PERIOD  # s, the loggers' publish period: 3 ms / an integer
    metrics_start: float = 1.0  # s, errors are measured from here on (after the fade-in)
    save_html_replay: bool = False  # a self-contained Meshcat animation (replay.html)

    def validate(self, prefix: str = "logging") -> None:
        ratio = SAMPLE_PERIOD / self.period if self.period > 0 else math.inf
        require(
            math.isfinite(self.period)
            and self.period >= 1e-4
            and abs(ratio - round(ratio)) < 1e-9,
            f"{prefix}.period",
            self.period,
            f"{SAMPLE_PERIOD * 1e3:g} ms divided by an integer, >= 0.1 ms (so each "
            "logged row lines up with the held samples)",
        )
        require(
            math.isfinite(self.metrics_start) and self.metrics_start >= 0,
            f"{prefix}.metrics_start",
            self.metrics_start,
            ">= 0 s",
        )


@dataclass
class Scenario:
    """One simulation: platform, sensing, estimation, control, command and integrator."""

    name: str = "default"
    description: str = ""
    duration: float = 5.0  # s
    geometry: PlatformGeometry = field(default_factory=PlatformGeometry)
    plant: PlantConfig = field(default_factory=PlantConfig)
    length_sensor: LengthSensorConfig = field(default_factory=LengthSensorConfig)
    rate_gyro: RateGyroConfig = field(default_factory=RateGyroConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    command: CommandConfig = field(default_factory=CommandConfig)
    simulator: SimulatorConfig = field(default_factory=default_simulator_config)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    # injected faults, the safety supervisor, the run's verdict bounds (docs/supervisor.md)
    faults: list[FaultConfig] = field(default_factory=list)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    bounds: RunBounds = field(default_factory=RunBounds)
    # The drives between the force command and the plant (identity by default).
    actuators: ActuatorConfig = field(default_factory=ActuatorConfig)
    # Distributions over the plant-side fields, for studies (stewart_drake.studies); a run
    # of this scenario alone uses the values as written and ignores it.
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)
    # The rig and the controller stack as two processes over LCM (stewart-drake rig /
    # control; docs/hardware_in_the_loop.md); a run in one diagram ignores it.
    hil: HilConfig = field(default_factory=HilConfig)
    # Moving the platform by hand in Meshcat (stewart-drake teleop; docs/teleoperation.md).
    teleop: TeleopConfig = field(default_factory=TeleopConfig)

    @property
    def plant_geometry(self) -> PlatformGeometry:
        """The geometry the plant is built from: ``geometry`` with the plant's calibration
        and model errors (:func:`.plant_errors.plant_geometry`); the controllers, the
        estimator and the feed-forward keep ``geometry``."""
        return plant_geometry(self.geometry, self.plant.calibration, self.plant.model_errors)

    def validate(self) -> None:
        """Check every part, the command against the workspace included, before any
        simulation starts (ConfigurationError names the field)."""
        check_name(self.name)
        require(
            isinstance(self.duration, (int, float))
            and math.isfinite(self.duration)
            and 0 < self.duration <= 3600,
            "duration",
            self.duration,
            "(0, 3600] s",
        )
        self.geometry.validate()
        self.plant.validate()
        self.length_sensor.validate("length_sensor")
        self.rate_gyro.validate("rate_gyro")
        self.estimator.validate()
        for name, period in (
            ("length_sensor.period", self.length_sensor.period),
            ("rate_gyro.period", self.rate_gyro.period),
            ("estimator.period", self.estimator.period),
        ):
            require(
                abs(period - SAMPLE_PERIOD) < 1e-12,
                name,
                period,
                f"{SAMPLE_PERIOD} s, the controller's and the command's sample period",
            )
        if hasattr(self.controller, "validate"):
            self.controller.validate()
        self.command.validate()
        self.logging.validate()
        validate_faults(self.faults)
        for i, fault in enumerate(self.faults):
            require(
                fault.start < self.duration,
                f"faults[{i}].start",
                fault.start,
                f"< duration = {self.duration} s (a fault inside the run)",
            )
        self.supervisor.validate()
        self.bounds.validate()
        require(
            self.logging.metrics_start < self.duration,
            "logging.metrics_start",
            self.logging.metrics_start,
            f"< duration = {self.duration} s",
        )
        check_simulator(self.simulator)
        check_command_in_workspace(
            self.geometry, trajectory(self.command, self.geometry), self.duration
        )
        self.actuators.validate("actuators")
        real = self.plant_geometry
        if real is not self.geometry:  # the plant's own legs must reach the command too
            try:
                check_command_in_workspace(
                    real, trajectory(self.command, self.geometry), self.duration
                )
            except ConfigurationError as error:
                raise ConfigurationError(
                    f"plant.calibration / plant.model_errors: {error}"
                ) from None
        self.uncertainty.validate(self)
        self.hil.validate()
        self.teleop.validate()


def set_controller_types(types: tuple) -> None:
    """The config types ``Scenario.controller`` may hold, ``ControllerConfig`` first
    (:func:`.controller_registry.register_controller` calls it): their ``Union``, so that
    Drake's ``yaml_load_typed`` reads a mapping tagged ``!TypeName`` into that type and an
    untagged one into a ``ControllerConfig``, and ``yaml_dump_typed`` writes the tag."""
    schema = types[0] if len(types) == 1 else typing.Union[types]
    Scenario.__dataclass_fields__["controller"].type = schema
    Scenario.__annotations__["controller"] = schema


def load_scenario(
    path=None, text: str | None = None, child_name: str | None = None, overrides=()
) -> Scenario:
    """Load and validate a scenario file (or YAML ``text``); missing keys keep defaults.
    ``child_name``: the scenario of that name in a scenario library (a file of named
    scenarios); ``overrides``: ``KEY=VALUE`` strings (:mod:`.overrides`), applied before
    the validation.

    A missing or empty file (write ``{}`` for the defaults), a YAML syntax error, a key
    given twice, an unknown key, a wrong type (a quoted number included) or a value out of
    range raises :class:`ConfigurationError` with one line that names it (the dotted key,
    e.g. ``controller.robust.r0``, for unknown keys and wrong types). A relative
    ``command.csv_file`` resolves against the scenario file's folder.
    """
    where = "scenario"
    if path is not None:
        path = Path(path)
        where = f"scenario file {str(path)!r}"
        if not path.is_file():
            raise ConfigurationError(f"{where} is invalid: no such file")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as error:
            raise ConfigurationError(f"{where} is invalid: cannot be read ({error})") from None
    text = "{}" if text is None else text
    check_document(
        text, where, Scenario if child_name is None else _library_schema(text), field_types
    )  # empty, duplicate keys, "5"
    try:
        scenario = _load_typed(text, child_name)
    except ConfigurationError:
        raise
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ConfigurationError(f"{where} is invalid: YAML syntax error{at}: {problem}") from None
    except (RuntimeError, ValueError, TypeError, AssertionError, AttributeError) as error:
        raise ConfigurationError(
            f"{where} is invalid: {explain_refusal(text, error, Scenario, child_name)}"
        ) from None
    resolve_csv_file(scenario.command, path)  # relative to the scenario file's folder
    if overrides:
        scenario = apply_overrides(scenario, overrides)
    scenario.validate()
    return scenario


def load_paper_scenario(name: str, overrides=()) -> Scenario:
    """The paper's experiment ``name`` (a child of ``diagrams/scenarios.yaml``), with
    ``overrides`` applied, validated."""
    known = paper_scenarios()
    if name not in known:
        raise ConfigurationError(
            f"scenario {name!r} is invalid: no such paper scenario "
            f"(paper scenarios: {', '.join(known)})"
        )
    return load_scenario(known[name], child_name=name, overrides=overrides)


def _load_typed(text: str, child_name: str | None = None) -> Scenario:
    if child_name is not None:
        names = library_names(text)
        if child_name not in names:
            raise ConfigurationError(
                f"scenario {child_name!r} is invalid: not in this "
                f"library (its scenarios: {', '.join(names)})"
            )
    return yaml_load_typed(schema=Scenario, data=text, child_name=child_name, defaults=Scenario())


def _library_schema(text: str):
    """A dataclass with one Scenario field per child of a library (for check_document)."""
    try:
        names = [n for n in library_names(text) if str(n).isidentifier()]
    except yaml.YAMLError:
        names = []
    return dataclasses.make_dataclass("ScenarioLibrary", [(n, Scenario) for n in names])


def library_names(text: str) -> list[str]:
    """The names of the scenarios of a library's YAML ``text``."""
    data = plain_yaml(text)
    return [k for k, v in data.items() if isinstance(v, dict)] if isinstance(data, dict) else []


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML (every field), e.g. to store beside a run's results."""
    return yaml_dump_typed(scenario)


def paper_scenarios() -> dict[str, Path]:
    """The paper's experiments by name -> the library file that holds each (load one with
    :func:`load_paper_scenario`, or ``load_scenario(path, child_name=name)``)."""
    return {name: SCENARIO_LIBRARY for name in library_names(SCENARIO_LIBRARY.read_text())}
