"""A study file: a base scenario, overrides (the ``uncertainty:`` section among them), the
controllers and the number of samples.

.. code-block:: yaml

    study:
      name: robustness
      base: four_axis                 # a scenario name (see scenarios.py) or a file path
      controllers: [RNTC, NCFFC, PIDFFC, PID]
      samples: 200
      seed: 2026                      # sample k draws its plant from (seed, k)
    scenario:                         # what differs from the base, as in a scenario file
      duration: 3.0
      uncertainty:
        parameters:
          - {key: plant.payload_mass, kind: uniform, low: 0.0, high: 12.0}
    calibration: {poses: 30}          # optional: run each sample before and after a
                                      # kinematic calibration (docs/calibration.md)

Loading checks everything (keys, types, ranges, each distribution's support) and names the
key of the first problem, before any run.
"""

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from stewart_drake.experiments.calibration import CalibrationSettings
from stewart_drake.experiments.controller_registry import controller_names
from stewart_drake.experiments.scenarios import (
    Scenario,
    load_paper_scenario,
    load_scenario,
    paper_scenarios,
)
from stewart_drake.experiments.validation import explain_refusal
from stewart_drake.framework.errors import ConfigurationError, require

MAX_SAMPLES = 1_000_000


@dataclass
class StudyConfig:
    """The ``study:`` mapping of a study file."""

    name: str = "study"
    base: str = "four_axis"
    controllers: list[str] = field(default_factory=lambda: ["RNTC", "NCFFC", "PIDFFC"])
    samples: int = 20
    seed: int = 0

    def validate(self, prefix: str = "study") -> None:
        require(
            bool(self.name) and "/" not in self.name,
            f"{prefix}.name",
            self.name,
            "a non-empty name without '/'",
        )
        names = controller_names()
        require(
            len(self.controllers) > 0 and len(set(self.controllers)) == len(self.controllers),
            f"{prefix}.controllers",
            self.controllers,
            f"a non-empty list of distinct controllers from {names}",
        )
        for i, kind in enumerate(self.controllers):
            require(kind in names, f"{prefix}.controllers[{i}]", kind, f"one of {names}")
        require(
            isinstance(self.samples, int) and 1 <= self.samples <= MAX_SAMPLES,
            f"{prefix}.samples",
            self.samples,
            f"an integer in [1, {MAX_SAMPLES}]",
        )
        require(
            isinstance(self.seed, int) and self.seed >= 0,
            f"{prefix}.seed",
            self.seed,
            "an integer >= 0",
        )


@dataclass
class Study:
    """A loaded study: its settings and the base scenario with the overrides applied
    (its ``uncertainty`` says how each sample differs from it)."""

    config: StudyConfig
    scenario: Scenario
    source: str = ""  # the study file, or "" when built in code
    # How each sample is calibrated before it runs again (docs/calibration.md); None: a
    # study without calibration.
    calibration: CalibrationSettings | None = None
    # "" for the study's own runs; "calibrated" for the runs after calibration (their store
    # is another: its fingerprint includes the calibration's settings).
    variant: str = ""

    @property
    def fingerprint(self) -> str:
        """Identifies what the runs depend on (not the number of samples, so a study can
        be extended): the resolved scenario, the controllers and the seed (and, for the
        runs after calibration, how the samples are calibrated)."""
        text = yaml_dump_typed(self.scenario) + repr((self.config.controllers, self.config.seed))
        if self.variant:
            text += repr((self.variant, yaml_dump_typed(self.calibration)))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def resolve_base(name: str, relative_to: Path | None = None) -> Scenario:
    """The base scenario: a file path (relative to the study file first) or a name known
    to the scenario library (:func:`.scenarios.paper_scenarios`)."""
    for path in ([relative_to / name] if relative_to is not None else []) + [Path(name)]:
        if path.suffix in (".yaml", ".yml") and path.is_file():
            return load_scenario(path)
    known = paper_scenarios()
    if name in known:
        return load_paper_scenario(name)
    raise ConfigurationError(
        f"study.base = {name!r} is invalid: allowed a scenario file or "
        f"one of the scenario library's names ({', '.join(known)})"
    )


def load_study(
    path=None, text: str | None = None, samples: int | None = None, calibrate: int | None = None
) -> Study:
    """Load and check a study file (or YAML ``text``); ``samples`` overrides its count;
    ``calibrate`` (poses) makes it a calibration study, with the file's ``calibration:``
    settings if it has them. Raises ConfigurationError (one line naming the key) on any
    problem."""
    where, folder = "study file", None
    if path is not None:
        path = Path(path)
        where, folder = f"study file {str(path)!r}", path.resolve().parent
        if not path.is_file():
            raise ConfigurationError(f"{where} is invalid: no such file")
        text = path.read_text()
    try:
        data = yaml.safe_load(text or "") or {}
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigurationError(f"{where} is invalid: YAML syntax error{at}") from None
    if not isinstance(data, dict):
        raise ConfigurationError(
            f"{where} is invalid: the top level must be a mapping with "
            "the keys 'study' and 'scenario'"
        )
    unknown = set(data) - {"study", "scenario", "calibration"}
    if unknown:
        raise ConfigurationError(
            f"{where} is invalid: key {sorted(unknown)[0]!r}: unknown "
            "key (known here: study, scenario, calibration)"
        )
    config = _load_config(data.get("study") or {}, where)
    if samples is not None:
        config.samples = samples
    config.validate()
    base = resolve_base(config.base, folder)
    overrides = data.get("scenario") or {}
    if not isinstance(overrides, dict):
        raise ConfigurationError(
            f"{where} is invalid: key 'scenario': expected a mapping of "
            f"scenario keys, got {type(overrides).__name__}"
        )
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(overrides), defaults=base)
    except Exception as error:  # noqa: BLE001 - Drake's refusal, explained with the key
        explained = explain_refusal(yaml.safe_dump(overrides), error, Scenario).replace(
            "key '", "key 'scenario."
        )
        raise ConfigurationError(f"{where} is invalid: {explained}") from None
    scenario.validate()
    calibration = _load_calibration(data, where, calibrate)
    return Study(config, scenario, str(path) if path is not None else "", calibration)


def _load_calibration(data: dict, where: str, poses: int | None) -> CalibrationSettings | None:
    """The ``calibration:`` section (None when absent and ``poses`` is not given)."""
    if "calibration" not in data and poses is None:
        return None
    section = data.get("calibration") or {}
    if not isinstance(section, dict):
        raise ConfigurationError(f"{where} is invalid: key 'calibration': expected a mapping")
    try:
        settings = yaml_load_typed(schema=CalibrationSettings, data=yaml.safe_dump(section))
    except Exception as error:  # noqa: BLE001 - Drake's refusal, explained with the key
        explained = explain_refusal(yaml.safe_dump(section), error, CalibrationSettings)
        explained = explained.replace("key '", "key 'calibration.")
        raise ConfigurationError(f"{where} is invalid: {explained}") from None
    if poses is not None:
        settings.poses = poses
    settings.validate()
    return settings


def _load_config(data, where: str) -> StudyConfig:
    if not isinstance(data, dict):
        raise ConfigurationError(f"{where} is invalid: key 'study': expected a mapping")
    known = StudyConfig.__dataclass_fields__
    for key, value in data.items():
        if key not in known:
            raise ConfigurationError(
                f"{where} is invalid: key 'study.{key}': unknown key "
                f"(known here: {', '.join(known)})"
            )
    try:
        return yaml_load_typed(schema=StudyConfig, data=yaml.safe_dump(data))
    except Exception as error:  # noqa: BLE001
        for key, value in data.items():
            try:
                yaml_load_typed(schema=StudyConfig, data=yaml.safe_dump({key: value}))
            except Exception as inner:  # noqa: BLE001
                message = " ".join(str(inner).split())
                raise ConfigurationError(
                    f"{where} is invalid: key 'study.{key}': {message}"
                ) from None
        raise ConfigurationError(f"{where} is invalid: {error}") from None
