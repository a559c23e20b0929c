"""What the real platform has that the controllers' model does not: the plant-only "truth
deviations" of a scenario.

``scenario.geometry`` stays the one source of truth for everything the controllers, the
estimator and the feed-forward know. The plant is built from :func:`plant_geometry`, a
perturbed copy of it:

* :class:`CalibrationErrors` (``plant.calibration``): where the twelve joints really are,
  each base point ``a_i`` and top point ``b_i`` (6x3 each, m) offset from what the
  controllers know (the layout plus the geometry's known corrections, if any);
* :class:`ModelErrors` (``plant.model_errors``): the plate's mass and inertia off by an
  amount, and the legs' masses and the rotor inertia replaced by the plant's own values.

The payload's mass, height, centre-of-mass offset and inertia are ``plant.payload_*``.
All zeros / unset (the defaults) give the nominal geometry itself.
"""

import copy
import math
import typing
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from stewart_drake.framework.errors import SelfChecking, require, require_vector
from stewart_drake.mechanism.geometry import (
    PlatformGeometry,
    check_point_offsets,
    zero_point_offsets,
)


@dataclass
class CalibrationErrors(SelfChecking):
    """Offsets (m) of the plant's joint centres from the known geometry (the layout plus
    ``geometry.base_point_corrections`` / ``top_point_corrections``): base points in frame
    L, top points in frame U, row i for leg i."""

    base_point_errors: list[list[float]] = field(default_factory=zero_point_offsets)
    top_point_errors: list[list[float]] = field(default_factory=zero_point_offsets)

    def validate(self, prefix: str = "plant.calibration") -> None:
        check_point_offsets(f"{prefix}.base_point_errors", self.base_point_errors)
        check_point_offsets(f"{prefix}.top_point_errors", self.top_point_errors)

    @property
    def is_zero(self) -> bool:
        return not (np.any(self.base_point_errors) or np.any(self.top_point_errors))


@dataclass
class ModelErrors(SelfChecking):
    """The plant's mass properties where they differ from the nominal geometry's.
    ``plate_mass_error`` (kg) and ``plate_inertia_error`` ([dIxx, dIyy, dIzz], kg m^2) are
    added to the plate's; ``housing_mass``, ``rod_mass`` (kg) and ``rotor_inertia``
    (kg m^2) replace the cylinders' values when set."""

    plate_mass_error: float = 0.0
    plate_inertia_error: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    housing_mass: typing.Optional[float] = None
    rod_mass: typing.Optional[float] = None
    rotor_inertia: typing.Optional[float] = None

    def validate(self, prefix: str = "plant.model_errors") -> None:
        require(
            math.isfinite(self.plate_mass_error) and abs(self.plate_mass_error) <= 20.0,
            f"{prefix}.plate_mass_error",
            self.plate_mass_error,
            "[-20, 20] kg",
        )
        require_vector(
            self.plate_inertia_error,
            f"{prefix}.plate_inertia_error",
            ("dIxx", "dIyy", "dIzz"),
            0.3,
            "kg m^2",
        )
        for name, upper in (("housing_mass", 20.0), ("rod_mass", 20.0), ("rotor_inertia", 1e-3)):
            value = getattr(self, name)
            if value is not None:
                low = 0.0 if name == "rotor_inertia" else 0.01
                require(
                    math.isfinite(value) and low <= value <= upper,
                    f"{prefix}.{name}",
                    value,
                    f"[{low:g}, {upper:g}] or unset (the nominal value)",
                )

    @property
    def is_zero(self) -> bool:
        return (
            self.plate_mass_error == 0.0
            and not np.any(self.plate_inertia_error)
            and self.housing_mass is None
            and self.rod_mass is None
            and self.rotor_inertia is None
        )


@dataclass
class CalibratedGeometry(PlatformGeometry):
    """A :class:`PlatformGeometry` whose attachment points (the layout's plus the known
    corrections) are offset by calibration errors (6x3 arrays, m): the real platform's
    geometry, for the plant only. Its home pose is the layout's, as every geometry's."""

    base_point_errors: list = field(default_factory=zero_point_offsets)
    top_point_errors: list = field(default_factory=zero_point_offsets)

    @cached_property
    def base_points(self) -> np.ndarray:
        points = PlatformGeometry.base_points.func(self) + np.asarray(self.base_point_errors)
        points.setflags(write=False)
        return points

    @cached_property
    def top_points(self) -> np.ndarray:
        points = PlatformGeometry.top_points.func(self) + np.asarray(self.top_point_errors)
        points.setflags(write=False)
        return points


def plant_geometry(
    nominal: PlatformGeometry, calibration: CalibrationErrors, model_errors: ModelErrors
) -> PlatformGeometry:
    """The geometry the plant is built from: ``nominal`` itself when nothing deviates,
    otherwise a perturbed copy (the nominal object is never changed)."""
    if calibration.is_zero and model_errors.is_zero:
        return nominal
    fields = {
        name: copy.deepcopy(getattr(nominal, name))
        for name in PlatformGeometry.__dataclass_fields__
    }
    m = model_errors
    fields["plate_mass"] = nominal.plate_mass + m.plate_mass_error
    fields["plate_inertia_diagonal"] = [
        float(v + e) for v, e in zip(nominal.plate_inertia_diagonal, m.plate_inertia_error)
    ]
    cylinder = fields["cylinder"]
    for name in ("housing_mass", "rod_mass", "rotor_inertia"):
        if getattr(m, name) is not None:
            setattr(cylinder, name, float(getattr(m, name)))
    cylinder.validate()
    if calibration.is_zero:
        geometry = PlatformGeometry(**fields)
    else:
        geometry = CalibratedGeometry(
            **fields,
            base_point_errors=np.asarray(calibration.base_point_errors, float),
            top_point_errors=np.asarray(calibration.top_point_errors, float),
        )
    geometry.validate()
    return geometry
