"""Scenario files: everything one run needs, as dataclasses loaded with Drake's
``yaml_load_typed`` (unknown keys and wrong types are refused, naming the key).

A scenario file only lists what differs from the defaults (the paper's platform, sensors,
estimator and RNTC gains); ``diagrams/*.yaml`` holds one per paper experiment.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from .commands import CommandConfig, check_command_in_workspace, trajectory
from .errors import ConfigurationError, require
from .estimator import EstimatorConfig
from .gains import ControllerConfig
from .geometry import PlatformGeometry
from .plant import PlantConfig, default_simulator_config
from .sensors import LengthSensorConfig, RateGyroConfig

#: Where the paper's experiments live (the repository's diagrams/ folder).
SCENARIO_DIR = Path(__file__).resolve().parents[1] / "diagrams"


@dataclass
class LoggingConfig:
    """What a run records (s)."""

    period: float = 0.003  # s, the loggers' publish period
    metrics_start: float = 1.0  # s, errors are measured from here on (after the fade-in)
    save_html_replay: bool = False  # a self-contained Meshcat animation (replay.html)

    def validate(self, prefix: str = "logging") -> None:
        require(math.isfinite(self.period) and 1e-4 <= self.period <= 1.0,
                f"{prefix}.period", self.period, "[1e-4, 1] s")
        require(math.isfinite(self.metrics_start) and self.metrics_start >= 0,
                f"{prefix}.metrics_start", self.metrics_start, ">= 0 s")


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

    def validate(self) -> None:
        """Check every part, the command against the workspace included, before any
        simulation starts (ConfigurationError names the field)."""
        require(isinstance(self.duration, (int, float)) and math.isfinite(self.duration)
                and 0 < self.duration <= 3600, "duration", self.duration, "(0, 3600] s")
        self.geometry.validate()
        self.plant.validate()
        self.length_sensor.validate("length_sensor")
        self.rate_gyro.validate("rate_gyro")
        self.estimator.__post_init__()
        self.controller.validate()
        self.command.validate()
        self.logging.validate()
        require(self.logging.metrics_start < self.duration, "logging.metrics_start",
                self.logging.metrics_start, f"< duration = {self.duration} s")
        require(self.simulator.integration_scheme in _integration_schemes(),
                "simulator.integration_scheme", self.simulator.integration_scheme,
                f"one of {_integration_schemes()}")
        require(math.isfinite(self.simulator.accuracy) and 0 < self.simulator.accuracy < 1,
                "simulator.accuracy", self.simulator.accuracy, "(0, 1)")
        require(math.isfinite(self.simulator.max_step_size)
                and 0 < self.simulator.max_step_size <= 0.1, "simulator.max_step_size",
                self.simulator.max_step_size, "(0, 0.1] s")
        check_command_in_workspace(self.geometry, trajectory(self.command, self.geometry),
                                   self.duration)


def _integration_schemes():
    from pydrake.systems.analysis import GetIntegrationSchemes
    return GetIntegrationSchemes()


def load_scenario(path=None, text: str | None = None) -> Scenario:
    """Load and validate a scenario file (or YAML ``text``); missing keys keep defaults.

    A missing file, an unknown key, a wrong type or a value out of range raises
    :class:`ConfigurationError` with one line that names it.
    """
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigurationError(f"scenario file {str(path)!r} is invalid: no such file")
        text = path.read_text()
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text or "{}", defaults=Scenario())
    except ConfigurationError:
        raise
    except (RuntimeError, ValueError, TypeError, AssertionError) as error:
        where = f"scenario file {str(path)!r}" if path is not None else "scenario"
        message = " ".join(str(error).split())
        raise ConfigurationError(f"{where} is invalid: {message}") from None
    scenario.validate()
    return scenario


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML (every field), e.g. to store beside a run's results."""
    return yaml_dump_typed(scenario)


def paper_scenarios() -> dict[str, Path]:
    """The scenario files of the paper's experiments, by name."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.yaml"))}
