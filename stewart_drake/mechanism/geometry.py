"""The platform's geometry and mass properties: the one source of truth (paper Table 1).

Everything else (the SDFormat model, the kinematics, the nominal model of the controller and
the tests) reads these values from here; nothing carries a second copy.

Layout (docs/paper.md, "Platform parameters"): base points in pairs at +/- ``base_pair_half_angle``
around 0, 120 and 240 deg; top points in pairs at +/- ``top_pair_half_angle`` around 60, 180 and
300 deg; each base point is joined to the nearest point of the neighbouring top pair. Leg ``i``
joins ``base_points[i]`` (frame L) to ``top_points[i]`` (frame U).

A calibrated machine's joints are not exactly where the layout puts them: the known
corrections ``base_point_corrections`` / ``top_point_corrections`` (6x3, m; zero by default,
identified by kinematic calibration, docs/calibration.md) are added to the layout's points,
so every stage built from the geometry (estimator, controllers, supervisor) uses them. The
home pose stays the layout's: it is a pose in L that the commands are written around, and
knowing the joints better does not move it.
"""

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from stewart_drake.framework.errors import require
from stewart_drake.mechanism.kinematics_kernel import FastKinematics

#: The six task-space coordinates, in the order of every pose vector (m, m, m, rad, rad, rad).
AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: Largest condition number of J at the home pose a geometry may have (this project's layout
#: of the paper's platform: 16).
MAX_HOME_CONDITION = 1e3
#: Largest offset (m, per coordinate) of a joint centre from the layout, known or not: a
#: mis-built platform beyond it, not a calibration.
MAX_JOINT_OFFSET = 0.01


def zero_point_offsets() -> list[list[float]]:
    """6 rows of [0, 0, 0]: no joint offset from the layout."""
    return [[0.0, 0.0, 0.0] for _ in range(6)]


def check_point_offsets(field_name: str, values) -> None:
    """Require 6 rows of [x, y, z] (m), each finite and within ``MAX_JOINT_OFFSET``;
    ConfigurationError names the first element out of range."""
    require(
        len(values) == 6 and all(len(row) == 3 for row in values),
        field_name,
        values,
        "6 rows of [x, y, z] (m)",
    )
    for i, row in enumerate(values):
        for j, value in enumerate(row):
            require(
                math.isfinite(value) and abs(value) <= MAX_JOINT_OFFSET,
                f"{field_name}[{i}][{j}]",
                value,
                f"[-{MAX_JOINT_OFFSET}, {MAX_JOINT_OFFSET}] m",
            )


@dataclass
class CylinderParameters:
    """One electric cylinder (leg): housing on a universal joint, rod on a prismatic joint.

    The paper does not model the legs; these values are the plant's, and deliberately
    unknown to the controller's nominal model (docs/paper.md, "Platform parameters"). The
    ball-screw figures are those of a Parker ETS32-class cylinder with a 10 mm lead: ``gear_ratio``
    = 2 pi / lead (rad/m) and the motor-plus-screw ``rotor_inertia`` (kg m^2) reflect to
    ``rotor_inertia * gear_ratio**2`` (kg) of apparent rod mass.

    The joints' angle limits bound the workspace (:mod:`.workspace`, docs/workspace.md): the
    largest angle between the leg and its direction at home (the joint's neutral axis, as the
    model mounts it), at the universal joint on the base and at the spherical joint on the
    plate. The paper does not give them; the defaults are those of catalogue joints of this
    size (docs/workspace.md, "Limits"). The model's joints themselves have no angle limits.
    """

    housing_mass: float = 2.0  # kg, motor + housing, centre of mass 0.12 m above the U-joint
    housing_com: float = 0.12  # m along the leg from the universal joint
    housing_length: float = 0.30  # m, visual and inertia
    housing_radius: float = 0.035  # m
    rod_mass: float = 0.8  # kg, rod + tip
    rod_length: float = 0.30  # m, the rod's centre of mass is half a length below the tip
    rod_radius: float = 0.012  # m
    rotor_inertia: float = 1.0e-5  # kg m^2, motor rotor + ball screw
    gear_ratio: float = 2.0 * math.pi / 0.010  # rad/m, 10 mm lead
    effort_limit: float = 2670.0  # N: +/-10 V D/A times 267 N/V (Table 1, Sec. 4.2)
    amplifier_gain: float = 267.0  # N/V
    universal_joint_limit_deg: float = 45.0  # deg, base joint (a single Cardan joint)
    spherical_joint_limit_deg: float = 18.0  # deg, plate joint (a ball joint, DIN 71802)

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        for name in (
            "housing_mass",
            "housing_length",
            "housing_radius",
            "rod_mass",
            "rod_length",
            "rod_radius",
            "gear_ratio",
            "effort_limit",
            "amplifier_gain",
        ):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, f"cylinder.{name}", value, "> 0")
        require(
            math.isfinite(self.rotor_inertia) and self.rotor_inertia >= 0,
            "cylinder.rotor_inertia",
            self.rotor_inertia,
            ">= 0",
        )
        for name in ("universal_joint_limit_deg", "spherical_joint_limit_deg"):
            value = getattr(self, name)
            require(
                math.isfinite(value) and 0 < value <= 90, f"cylinder.{name}", value, "(0, 90] deg"
            )
        require(
            0 <= self.housing_com <= self.housing_length,
            "cylinder.housing_com",
            self.housing_com,
            f"[0, housing_length = {self.housing_length}]",
        )

    @property
    def reflected_mass(self) -> float:
        """Apparent axial mass of the rotor, ``rotor_inertia * gear_ratio**2`` (kg)."""
        return self.rotor_inertia * self.gear_ratio**2


_DERIVED = (
    "layout_base_points",
    "layout_top_points",
    "base_points",
    "top_points",
    "home_height",
    "fast_kinematics",
)


@dataclass
class PlatformGeometry:
    """Paper Table 1 plus the symmetric 6-6 layout (docs/paper.md, "Legs and the 6-6
    layout"). SI units throughout.

    ``PlatformGeometry()`` is the paper's platform. Derived arrays (``base_points``,
    ``top_points``, ``home_pose``) are computed once and read-only; setting a field
    recomputes them (call :meth:`validate` after changing fields by hand; assign a whole
    list, e.g. ``base_point_corrections``, rather than one of its elements).
    ``base_point_corrections`` / ``top_point_corrections``: what is known of the joints'
    offsets from the layout (calibration, docs/calibration.md), in L and U.
    """

    base_radius: float = 0.24  # R_L, m
    top_radius: float = 0.16  # R_U, m
    base_pair_half_angle_deg: float = 10.0
    top_pair_half_angle_deg: float = 10.0
    stroke: list[float] = field(default_factory=lambda: [0.365, 0.51])  # l_min, l_max, m
    home_length: float = 0.435  # nominal leg length, m
    plate_mass: float = 24.0  # kg
    plate_inertia_diagonal: list[float] = field(
        default_factory=lambda: [0.4315, 0.4316, 0.6111]
    )  # Ixx, Iyy, Izz, kg m^2
    plate_radius: float = 0.20  # m, visual only
    plate_thickness: float = 0.02  # m, visual only
    cylinder: CylinderParameters = field(default_factory=CylinderParameters)
    base_point_corrections: list[list[float]] = field(default_factory=zero_point_offsets)
    top_point_corrections: list[list[float]] = field(default_factory=zero_point_offsets)

    def __setattr__(self, name, value):
        super().__setattr__(name, value)
        for derived in _DERIVED:
            self.__dict__.pop(derived, None)

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Check every field; ConfigurationError names the first one out of range."""
        self.cylinder.validate()
        check_point_offsets("geometry.base_point_corrections", self.base_point_corrections)
        check_point_offsets("geometry.top_point_corrections", self.top_point_corrections)
        for name in (
            "base_radius",
            "top_radius",
            "plate_mass",
            "home_length",
            "plate_radius",
            "plate_thickness",
        ):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, f"geometry.{name}", value, "> 0")
        for name in ("base_pair_half_angle_deg", "top_pair_half_angle_deg"):
            value = getattr(self, name)
            require(0 < value < 60, f"geometry.{name}", value, "(0, 60) deg")
        require(
            len(self.stroke) == 2
            and all(math.isfinite(v) for v in self.stroke)
            and 0 < self.stroke[0] < self.stroke[1],
            "geometry.stroke",
            self.stroke,
            "[l_min, l_max] with 0 < l_min < l_max, finite",
        )
        lo, hi = self.stroke
        require(
            lo < self.home_length < hi,
            "geometry.home_length",
            self.home_length,
            f"inside the stroke ({lo}, {hi})",
        )
        require(
            len(self.plate_inertia_diagonal) == 3,
            "geometry.plate_inertia_diagonal",
            self.plate_inertia_diagonal,
            "3 values [Ixx, Iyy, Izz]",
        )
        ixx, iyy, izz = self.plate_inertia_diagonal
        require(
            min(ixx, iyy, izz) > 0 and ixx + iyy >= izz and iyy + izz >= ixx and izz + ixx >= iyy,
            "geometry.plate_inertia_diagonal",
            self.plate_inertia_diagonal,
            "positive and satisfying the triangle inequality",
        )
        # The home pose must exist: the leg must reach over the horizontal offset.
        offset = float(np.max(np.linalg.norm(self._horizontal_offsets(), axis=1)))
        require(
            offset < self.home_length,
            "geometry.home_length",
            self.home_length,
            f"> the horizontal leg offset {offset:.4f} m of this layout",
        )
        self._check_home_pose()

    def _check_home_pose(self) -> None:
        """The home pose must be well-conditioned (before any model is built): legs not
        vertical, and the Jacobian at home far from singular (Sec. 2)."""
        layout = (
            "geometry (base_radius, top_radius, base_pair_half_angle_deg, top_pair_half_angle_deg)"
        )
        values = [
            self.base_radius,
            self.top_radius,
            self.base_pair_half_angle_deg,
            self.top_pair_half_angle_deg,
        ]
        offset = float(np.min(np.linalg.norm(self._horizontal_offsets(), axis=1)))
        require(
            offset > 1e-3 * self.home_length,
            layout,
            values,
            "a layout whose legs lean at home (here a leg is vertical: the plate could "
            "not be held sideways)",
        )
        condition = float(np.linalg.cond(self.fast_kinematics.jacobian(self.home_pose)))
        require(
            condition <= MAX_HOME_CONDITION,
            layout,
            values,
            f"a layout whose Jacobian at home is well-conditioned (condition number "
            f"{condition:.3g} > {MAX_HOME_CONDITION:g}: singular at home)",
        )

    # -- attachment points ------------------------------------------------------------
    def _angles(self) -> tuple[np.ndarray, np.ndarray]:
        db = math.radians(self.base_pair_half_angle_deg)
        dt = math.radians(self.top_pair_half_angle_deg)
        c = np.radians([0.0, 0.0, 120.0, 120.0, 240.0, 240.0])
        base = c + db * np.array([-1, 1, -1, 1, -1, 1])
        # Base point at c - db joins the top pair centred at c - 60 deg (its + side);
        # base point at c + db joins the pair at c + 60 deg (its - side).
        top = c + np.array([-1, 1, -1, 1, -1, 1]) * (math.radians(60.0) - dt)
        return base, top

    def _horizontal_offsets(self) -> np.ndarray:
        return self.top_points[:, :2] - self.base_points[:, :2]

    @cached_property
    def layout_base_points(self) -> np.ndarray:
        """The layout's a_i in frame L (6x3, m), in the base plane z = 0, no correction."""
        base, _ = self._angles()
        return _read_only(
            np.column_stack(
                [self.base_radius * np.cos(base), self.base_radius * np.sin(base), np.zeros(6)]
            )
        )

    @cached_property
    def layout_top_points(self) -> np.ndarray:
        """The layout's b_i in frame U (6x3, m), in the plate plane z = 0, no correction."""
        _, top = self._angles()
        return _read_only(
            np.column_stack(
                [self.top_radius * np.cos(top), self.top_radius * np.sin(top), np.zeros(6)]
            )
        )

    @cached_property
    def base_points(self) -> np.ndarray:
        """a_i in frame L (6x3, m): the layout's plus ``base_point_corrections``."""
        return _read_only(
            self.layout_base_points + np.asarray(self.base_point_corrections, dtype=float)
        )

    @cached_property
    def top_points(self) -> np.ndarray:
        """b_i in frame U (6x3, m): the layout's plus ``top_point_corrections``."""
        return _read_only(
            self.layout_top_points + np.asarray(self.top_point_corrections, dtype=float)
        )

    # -- derived quantities -----------------------------------------------------------
    @cached_property
    def home_height(self) -> float:
        """Height of U above L with the plate level and every leg of the layout (no
        correction) at ``home_length``."""
        offset = np.linalg.norm(
            self.layout_top_points[:, :2] - self.layout_base_points[:, :2], axis=1
        )
        return float(math.sqrt(self.home_length**2 - offset[0] ** 2))

    @property
    def home_pose(self) -> np.ndarray:
        """q at home: [x, y, z, roll, pitch, yaw] = [0, 0, home_height, 0, 0, 0]."""
        return np.array([0.0, 0.0, self.home_height, 0.0, 0.0, 0.0])

    @cached_property
    def fast_kinematics(self) -> FastKinematics:
        """The compiled single-pose kinematics of this geometry's attachment points."""
        return FastKinematics(self.base_points, self.top_points)

    @property
    def plate_inertia(self) -> np.ndarray:
        """Rotational inertia of the plate about its centre of mass (U's origin), in U."""
        return np.diag(self.plate_inertia_diagonal)

    @property
    def stroke_min(self) -> float:
        return self.stroke[0]

    @property
    def stroke_max(self) -> float:
        return self.stroke[1]


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array
