"""The ``uncertainty:`` section of a scenario: distributions over the plant-side fields,
and the sampling that turns a scenario into one plain draw of it
(docs/robustness/README.md).

Each entry of ``uncertainty.parameters`` names a numeric field of the scenario by its dotted
key, e.g. ``plant.payload_mass``, ``plant.friction.coulomb`` (a list: each element drawn on
its own, or one draw for all with ``shared: true``) or ``plant.calibration.
base_point_errors[2][0]`` (one element), and a distribution in SI units::

    kind: fixed    value                 # always ``value``
    kind: uniform  low, high             # U(low, high)
    kind: normal   mean, std             # N(mean, std^2), redrawn beyond mean +/- 3 std

``apply`` says what the draw does to the scenario's value: ``set`` (default) replaces it,
``add`` adds to it, ``scale`` multiplies it (so a per-cylinder friction keeps its own
identified value times a common-law error). Integer fields (latencies) take the rounded
draw. Only the plant's side may be uncertain (``plant.``, ``length_sensor.``,
``rate_gyro.``, ``actuators.``): the geometry, the estimator, the controllers and their
feed-forward are what the controllers know, and stay nominal.

:func:`sample_scenario` draws one sample; the result has no uncertainty left and is a
complete scenario that ``stewart-drake simulate`` runs on its own.
"""

import copy
import math
import re
from dataclasses import dataclass, field

import numpy as np

from stewart_drake.framework.errors import ConfigurationError, require

KINDS = ("fixed", "uniform", "normal")
APPLY = ("set", "add", "scale")
#: The parts of a scenario that are the real system's (the rest is what the controllers know).
PLANT_SIDE = ("plant.", "length_sensor.", "rate_gyro.", "actuators.")
TRUNCATION = 3.0  # normal draws beyond mean +/- TRUNCATION std are drawn again
_INDEX = re.compile(r"\[(\d+)\]")


@dataclass
class UncertainParameter:
    """One uncertain field (see the module docstring)."""

    key: str = ""
    kind: str = "fixed"
    value: float = 0.0  # fixed
    low: float = 0.0  # uniform
    high: float = 0.0
    mean: float = 0.0  # normal
    std: float = 0.0
    apply: str = "set"  # set | add | scale
    shared: bool = False  # a list field: one draw for every element

    def validate(self, prefix: str) -> None:
        require(self.kind in KINDS, f"{prefix}.kind", self.kind, f"one of {KINDS}")
        require(self.apply in APPLY, f"{prefix}.apply", self.apply, f"one of {APPLY}")
        for name in ("value", "low", "high", "mean", "std"):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float)) and math.isfinite(value),
                f"{prefix}.{name}",
                value,
                "a finite number",
            )
        if self.kind == "uniform":
            require(self.low <= self.high, f"{prefix}.low", self.low, f"<= high = {self.high}")
        if self.kind == "normal":
            require(self.std >= 0, f"{prefix}.std", self.std, ">= 0")

    @property
    def support(self) -> tuple[float, float]:
        """The smallest and largest possible draw."""
        if self.kind == "fixed":
            return self.value, self.value
        if self.kind == "uniform":
            return self.low, self.high
        return self.mean - TRUNCATION * self.std, self.mean + TRUNCATION * self.std

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "fixed":
            return float(self.value)
        if self.kind == "uniform":
            return float(rng.uniform(self.low, self.high))
        while True:
            z = rng.standard_normal()
            if abs(z) <= TRUNCATION:
                return float(self.mean + self.std * z)


@dataclass
class UncertaintyConfig:
    """Distributions over plant-side fields; empty (the default): a nominal scenario."""

    parameters: list[UncertainParameter] = field(default_factory=list)
    # Draw new noise seeds for the length sensor and the rate gyro in every sample.
    resample_noise_seeds: bool = False

    @property
    def is_empty(self) -> bool:
        return not self.parameters and not self.resample_noise_seeds

    def validate(self, scenario=None, prefix: str = "uncertainty") -> None:
        """Check each distribution and, given the scenario, each key and the ends of each
        support (every other field nominal): ConfigurationError names the entry's key."""
        for i, p in enumerate(self.parameters):
            where = f"{prefix}.parameters[{i}]"
            p.validate(where)
            if scenario is None:
                continue
            require(
                p.key.startswith(PLANT_SIDE),
                f"{where}.key",
                p.key,
                f"a field under {', '.join(PLANT_SIDE)} (the controllers' model, the "
                "geometry and the feed-forward stay nominal)",
            )
            elements(scenario, p.key, where)  # the key exists and holds numbers
            _check_payload_bound(scenario, p, where)
            base = _without_uncertainty(scenario)
            for end in sorted(set(p.support)):
                trial = copy.deepcopy(base)
                for path in elements(trial, p.key, where):
                    _apply(trial, path, p, end)
                try:
                    trial.validate()
                except ConfigurationError as error:
                    raise ConfigurationError(
                        f"uncertainty key {p.key!r} ({where}): a draw of {end:g} makes the "
                        f"scenario invalid: {error}"
                    ) from None


def _check_payload_bound(scenario, p: UncertainParameter, where: str) -> None:
    """A payload the study may put on the plate must be within what the supervisor is
    told the plate may carry unmodelled (docs/supervisor.md), or the heavier samples'
    weight would be taken for a drive fault."""
    if p.key != "plant.payload_mass" or not scenario.supervisor.enabled:
        return
    base = scenario.plant.payload_mass
    high = max({"set": v, "add": base + v, "scale": base * v}[p.apply] for v in p.support)
    bound = scenario.supervisor.unknown_payload_mass
    require(
        high <= bound + 1e-9,
        f"{where} (plant.payload_mass up to {high:g} kg)",
        p.key,
        f"payloads within supervisor.unknown_payload_mass = {bound:g} kg (raise it to "
        f"{high:g}: the supervisor allows for an unknown payload only up to that mass)",
    )


def _without_uncertainty(scenario):
    out = copy.copy(scenario)
    out.uncertainty = UncertaintyConfig()
    return copy.deepcopy(out)


# -- dotted keys ------------------------------------------------------------------------
def _split(key: str):
    """'plant.calibration.base_point_errors[2][0]' -> ['plant', 'calibration',
    'base_point_errors', 2, 0]."""
    parts = []
    for token in key.split("."):
        name = _INDEX.split(token)[0]
        if name:
            parts.append(name)
        parts += [int(i) for i in _INDEX.findall(token)]
    return parts


def _get(obj, parts):
    for part in parts:
        obj = obj[part] if isinstance(part, int) else getattr(obj, part)
    return obj


def elements(scenario, key: str, where: str = "uncertainty") -> list[list]:
    """Paths (lists of attribute names and indices) of every number ``key`` stands for:
    one for a scalar field, one per element for a list (or a list of lists)."""
    parts = _split(key)
    try:
        value = _get(scenario, parts)
    except (AttributeError, IndexError, TypeError):
        raise ConfigurationError(
            f"{where}.key = {key!r} is invalid: allowed the dotted key of a numeric field "
            "of the scenario (e.g. plant.payload_mass, plant.friction.coulomb[2])"
        ) from None
    out = []

    def walk(v, path):
        if isinstance(v, (list, tuple, np.ndarray)):
            for i, sub in enumerate(v):
                walk(sub, path + [i])
        elif isinstance(v, (int, float)) and not isinstance(v, bool) or v is None:
            out.append(path)
        else:
            raise ConfigurationError(
                f"{where}.key = {key!r} is invalid: allowed a numeric field, not "
                f"{type(v).__name__}"
            )

    walk(value, parts)
    return out


def column_name(path) -> str:
    """['plant', 'friction', 'coulomb', 2] -> 'plant.friction.coulomb[2]'."""
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else part)
    return text


def _apply(scenario, path, parameter: UncertainParameter, draw: float) -> float:
    """Set the number at ``path`` from ``draw``; returns the value set. The attribute
    holding it is assigned anew (so dataclasses that cache derived values see it)."""
    (*head,) = path
    # the first non-index attribute from the end: the field to assign
    split = max(i for i, part in enumerate(head) if not isinstance(part, int))
    owner = _get(scenario, head[:split])
    name, indices = head[split], head[split + 1 :]
    current = getattr(owner, name)
    nominal = _get(current, indices) if indices else current
    nominal = 0.0 if nominal is None else nominal
    if parameter.apply == "add":
        value = nominal + draw
    elif parameter.apply == "scale":
        value = nominal * draw
    else:
        value = draw
    if (
        isinstance(nominal, int)
        and not isinstance(nominal, bool)
        and not isinstance(current, float)
        and _is_int_field(owner, name)
    ):
        value = int(round(value))
    else:
        value = float(value)
    if indices:
        container = copy.deepcopy(current)
        target = container
        for i in indices[:-1]:
            target = target[i]
        target[indices[-1]] = value
        setattr(owner, name, container)
    else:
        setattr(owner, name, value)
    return value


def _is_int_field(owner, name: str) -> bool:
    hints = getattr(type(owner), "__annotations__", {})
    return hints.get(name) in (int, "int")


def sample_scenario(scenario, rng: np.random.Generator):
    """One draw: ``(scenario, parameters)``, a deep copy of ``scenario`` with every
    uncertain field set and no uncertainty left, and ``{column name: value}`` of every
    number drawn (in the order of the entries)."""
    config = scenario.uncertainty
    out = _without_uncertainty(scenario)
    drawn = {}
    for i, p in enumerate(config.parameters):
        paths = elements(out, p.key, f"uncertainty.parameters[{i}]")
        common = p.draw(rng) if p.shared else None
        for path in paths:
            value = _apply(out, path, p, common if p.shared else p.draw(rng))
            drawn[column_name(path)] = value
    if config.resample_noise_seeds:
        for name in ("length_sensor", "rate_gyro"):
            seed = int(rng.integers(0, 2**31 - 1))
            getattr(out, name).seed = seed
            drawn[f"{name}.seed"] = seed
    return out, drawn
