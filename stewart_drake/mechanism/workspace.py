"""Where the platform can go and what it can carry there: the reachable workspace, its
singularities and the force capability (docs/workspace.md), vectorised over poses.

A pose ``q`` (docs/paper.md, "Conventions") is **reachable** when every constraint of
:class:`WorkspaceLimits` holds:

- **stroke**: every leg length within ``[l_min, l_max]`` (paper Table 1);
- **joint angles**: the angle between each leg and its direction at home (the joint's
  neutral axis, as the model mounts its joints: ``hardware/model.py``) at most the
  universal joint's limit at the base and the spherical joint's on the plate, measured in
  the plate's frame U;
- **leg-leg clearance**: each leg is two capsules, the housing (``2 housing_radius`` thick,
  ``housing_length`` up from the base joint) and the rod (``2 rod_radius`` thick,
  ``rod_length`` down from the plate joint); the least distance between the capsules of two
  legs must be at least ``min_clearance``;
- **no singularity**: ``cond(J)`` at most ``max_condition``, J the Jacobian of
  docs/paper.md ("Kinematics") from the plate's velocity and angular velocity (without the
  Euler-angle rates' E(eta), which is the same where the plate is level), in m and rad.

The cylinders' forces ``f`` act on the plate as the wrench ``w = A f`` (force in L, moment
about U's origin in L), ``A = [n_i ; (R b_i) x n_i]`` column by column: the Cartesian form of
``J^T`` (``J^T = blkdiag(I, E^T) A``). Within ``|f_i| <= f_max`` the largest wrench along a
unit direction ``d`` is ``f_max / max_i |(A^-1 d)_i|``; the largest force in every direction
(with no moment) is ``f_max / max_i ||(A^-1)_{i, 0:3}||``, and the payload the plate holds
level, its centre of mass at U's origin, is the vertical capability over ``g`` minus the
plate's mass (the legs' own weight left out, as the paper's model leaves it out).

Along a command, :class:`CommandMargins` keeps the least margins (stroke, joint angles,
clearance, force headroom) and the largest ``cond(J)``, one chunk of samples at a time.
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np

from stewart_drake.framework.errors import array_argument, require
from stewart_drake.mechanism.geometry import AXES, MAX_HOME_CONDITION, PlatformGeometry
from stewart_drake.mechanism.kinematics import jacobian, leg_vectors
from stewart_drake.mechanism.nominal_model_kernel import GRAVITY
from stewart_drake.mechanism.rotations import euler_rate_matrix, rotation_matrix

#: The constraints of a reachable pose (the columns of :attr:`PoseEvaluation.violations`).
CONSTRAINTS = ("stroke", "universal joint", "spherical joint", "leg clearance", "singular")
#: Leg pairs (i < j) and segment pairs (0: housing, 1: rod) of the clearance check.
#: :attr:`PoseEvaluation.limited_by` of a pose that violates more than one constraint.
SEVERAL = len(CONSTRAINTS)
_PAIRS = np.array([(i, j) for i in range(6) for j in range(i + 1, 6)])
_SEGMENTS = np.array([(a, b) for a in range(2) for b in range(2)])
_LEG_I = np.repeat(_PAIRS[:, 0], 4)
_LEG_J = np.repeat(_PAIRS[:, 1], 4)
_SEG_I = np.tile(_SEGMENTS[:, 0], len(_PAIRS))
_SEG_J = np.tile(_SEGMENTS[:, 1], len(_PAIRS))


@dataclass(frozen=True)
class WorkspaceLimits:
    """The constraints of a reachable pose (SI: m, rad, N). :meth:`of` reads them from a
    geometry; ``math.inf`` (or ``-math.inf`` for ``min_clearance``) switches one off."""

    stroke: tuple[float, float]
    universal_joint_limit: float
    spherical_joint_limit: float
    housing_radius: float
    housing_length: float
    rod_radius: float
    rod_length: float
    force_limit: float
    min_clearance: float = 0.0
    max_condition: float = MAX_HOME_CONDITION

    @classmethod
    def of(cls, geometry: PlatformGeometry, **changes) -> "WorkspaceLimits":
        """The limits of ``geometry`` (its stroke, its cylinders' joints, capsules and force
        limit), with ``changes`` applied (field names of this class)."""
        c = geometry.cylinder
        limits = cls(
            stroke=(geometry.stroke_min, geometry.stroke_max),
            universal_joint_limit=math.radians(c.universal_joint_limit_deg),
            spherical_joint_limit=math.radians(c.spherical_joint_limit_deg),
            housing_radius=c.housing_radius,
            housing_length=c.housing_length,
            rod_radius=c.rod_radius,
            rod_length=c.rod_length,
            force_limit=c.effort_limit,
        )
        return replace(limits, **changes)

    @classmethod
    def stroke_only(cls, geometry: PlatformGeometry) -> "WorkspaceLimits":
        """Only the stroke: the joints, the clearance and the singularity switched off."""
        return cls.of(
            geometry,
            universal_joint_limit=math.inf,
            spherical_joint_limit=math.inf,
            min_clearance=-math.inf,
            max_condition=math.inf,
        )

    def describe(self) -> dict:
        """The limits in the units of the reports (mm, deg, N), for a JSON summary."""

        def deg(value):
            return math.degrees(value) if math.isfinite(value) else None

        return {
            "stroke_mm": [1e3 * v for v in self.stroke],
            "universal_joint_limit_deg": deg(self.universal_joint_limit),
            "spherical_joint_limit_deg": deg(self.spherical_joint_limit),
            "housing_capsule_mm": {
                "diameter": 2e3 * self.housing_radius,
                "length": 1e3 * self.housing_length,
            },
            "rod_capsule_mm": {"diameter": 2e3 * self.rod_radius, "length": 1e3 * self.rod_length},
            "min_clearance_mm": 1e3 * self.min_clearance
            if math.isfinite(self.min_clearance)
            else None,
            "max_condition": self.max_condition if math.isfinite(self.max_condition) else None,
            "force_limit_n": self.force_limit,
        }


@dataclass(frozen=True)
class PoseEvaluation:
    """Every constraint at N poses: leg ``lengths`` (N, 6, m), ``stroke_margin`` (N, 6, m,
    negative outside the stroke), the joint angles ``universal_angle`` and
    ``spherical_angle`` (N, 6, rad), the least leg-leg ``clearance`` (N, m) and
    ``condition`` (N,), cond(J)."""

    limits: WorkspaceLimits
    lengths: np.ndarray
    stroke_margin: np.ndarray
    universal_angle: np.ndarray
    spherical_angle: np.ndarray
    clearance: np.ndarray
    condition: np.ndarray

    @property
    def joint_margin(self) -> np.ndarray:
        """The least of ``limit - angle`` over the 12 joints (N, rad)."""
        return np.minimum(
            (self.limits.universal_joint_limit - self.universal_angle).min(axis=-1),
            (self.limits.spherical_joint_limit - self.spherical_angle).min(axis=-1),
        )

    @property
    def violations(self) -> np.ndarray:
        """(N, 5) bool, one column per constraint of :data:`CONSTRAINTS`."""
        lim = self.limits
        return np.stack(
            [
                (self.stroke_margin < 0).any(axis=-1),
                (self.universal_angle > lim.universal_joint_limit).any(axis=-1),
                (self.spherical_angle > lim.spherical_joint_limit).any(axis=-1),
                self.clearance < lim.min_clearance,
                ~(self.condition <= lim.max_condition),
            ],
            axis=-1,
        )

    @property
    def reachable(self) -> np.ndarray:
        """(N,) bool: every constraint holds."""
        return ~self.violations.any(axis=-1)

    @property
    def singular(self) -> np.ndarray:
        """(N,) bool: cond(J) above the limit (or J rank-deficient)."""
        return self.violations[..., 4]

    @property
    def limited_by(self) -> np.ndarray:
        """(N,) what makes each pose unreachable: the index into :data:`CONSTRAINTS` of the
        one constraint it violates, :data:`SEVERAL` when it violates more than one, -1 when
        it is reachable."""
        v = self.violations
        count = v.sum(axis=-1)
        return np.where(count == 0, -1, np.where(count == 1, np.argmax(v, axis=-1), SEVERAL))

    def violated(self, k: int) -> str:
        """The constraints pose ``k`` violates, joined by " + " ("" when reachable)."""
        return " + ".join(name for name, bad in zip(CONSTRAINTS, self.violations[k]) if bad)


def home_directions(geometry: PlatformGeometry) -> np.ndarray:
    """The legs' unit vectors at home (6, 3): the joints' neutral axes, in L at the base
    and in U on the plate (the plate is level at home, so both are the same vectors)."""
    d = leg_vectors(geometry, geometry.home_pose)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _angle_between(u, v) -> np.ndarray:
    """The angle between unit vectors along the last axis (atan2: exact near 0)."""
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), (u * v).sum(axis=-1))


def _components(u, axis: int):
    return (u[0], u[1], u[2]) if axis == 0 else (u[..., 0], u[..., 1], u[..., 2])


def segment_distances(p1, d1, p2, d2, axis: int = -1) -> np.ndarray:
    """The least distance between the segments ``p1 + s d1`` and ``p2 + t d2``, s, t in
    [0, 1], their 3 coordinates along ``axis`` (-1, or 0 for arrays laid out coordinate
    first) (Ericson, *Real-Time Collision Detection*, 2005, Sec. 5.1.9); the segments have
    non-zero length."""
    p1, d1, p2, d2 = (_components(v, axis) for v in (p1, d1, p2, d2))
    r = [x - y for x, y in zip(p1, p2)]

    def dot(u, v):  # three products: faster than a reduction over so short an axis
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    a, e, b = dot(d1, d1), dot(d2, d2), dot(d1, d2)
    c, f = dot(d1, r), dot(d2, r)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12 * a * e, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = (b * s + f) / e
        s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = np.clip(t, 0.0, 1.0)
    gap = [rk + s * uk - t * vk for rk, uk, vk in zip(r, d1, d2)]
    return np.sqrt(dot(gap, gap))


def leg_capsules(geometry: PlatformGeometry, q, limits: WorkspaceLimits):
    """Each leg's two capsules at the poses ``q`` (N, 6): ``(start, axis)`` (N, 6, 2, 3)
    of the housing (index 0, from the base joint) and the rod (index 1, ending at the plate
    joint), and their radii (2,)."""
    q = np.atleast_2d(array_argument(q, "q", 6))
    d = leg_vectors(geometry, q)
    u = d / np.linalg.norm(d, axis=-1, keepdims=True)
    base = np.broadcast_to(geometry.base_points, d.shape)
    tip = base + d
    start = np.stack([base, tip - limits.rod_length * u], axis=-2)
    axis = np.stack([limits.housing_length * u, limits.rod_length * u], axis=-2)
    return start, axis, np.array([limits.housing_radius, limits.rod_radius])


def leg_clearance(geometry: PlatformGeometry, q, limits: WorkspaceLimits) -> np.ndarray:
    """The least distance between the capsules of two different legs (N,), m."""
    start, axis, radius = leg_capsules(geometry, q, limits)
    n = start.shape[0]
    # coordinate first, the 12 capsules flat: (3, N, 12), then the 60 pairs (3, N, 60)
    start = np.ascontiguousarray(np.moveaxis(start.reshape(n, 12, 3), -1, 0))
    axis = np.ascontiguousarray(np.moveaxis(axis.reshape(n, 12, 3), -1, 0))
    first, second = 2 * _LEG_I + _SEG_I, 2 * _LEG_J + _SEG_J
    gaps = segment_distances(
        np.take(start, first, axis=2),
        np.take(axis, first, axis=2),
        np.take(start, second, axis=2),
        np.take(axis, second, axis=2),
        axis=0,
    )
    return (gaps - (radius[_SEG_I] + radius[_SEG_J])).min(axis=-1)


def condition_numbers(geometry: PlatformGeometry, q, length_scale: float | None = None):
    """cond(J) at the poses ``q`` (N,), J the map from the plate's twist ``[pdot;
    omega_L]`` to the leg rates: rows ``[n_i^T, ((R b_i) x n_i)^T]``, docs/paper.md's J
    without the Euler-angle matrix E(eta) (``J_paper = J blkdiag(I, E)``; the same where
    the plate is level, E being then a rotation), so that it describes the pose and not
    its Euler angles. In m and rad, or, with a ``length_scale`` (m), with the rotation
    columns divided by it (angles as arc lengths, e.g. ``length_scale = top_radius``)."""
    J = np.swapaxes(wrench_matrix(geometry, q), -1, -2)
    if length_scale is not None:
        J = J.copy()
        J[..., 3:6] /= length_scale
    # sqrt of the eigenvalues' ratio of J J^T (3x faster than an SVD, exact to ~ cond^2
    # eps); an SVD where that is too coarse (cond > 1e5)
    e = np.linalg.eigvalsh(J @ np.swapaxes(J, -1, -2))
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(e[..., 0] > 0, np.sqrt(e[..., -1] / e[..., 0]), np.inf)
    coarse = ~(cond < 1e5)
    if coarse.any():
        sv = np.linalg.svd(J[coarse], compute_uv=False)
        with np.errstate(divide="ignore"):
            cond[coarse] = np.where(sv[..., -1] > 0, sv[..., 0] / sv[..., -1], np.inf)
    return cond


def evaluate_poses(geometry: PlatformGeometry, q, limits: WorkspaceLimits) -> PoseEvaluation:
    """Every constraint of ``limits`` at the poses ``q`` (N, 6)."""
    q = np.atleast_2d(array_argument(q, "q", 6))
    d = leg_vectors(geometry, q)
    lengths = np.linalg.norm(d, axis=-1)
    u = d / lengths[..., None]
    u0 = home_directions(geometry)
    R = rotation_matrix(q[:, 3:6])
    u_plate = np.einsum("nji,nlj->nli", R, u)  # R^T u, the leg in U
    lo, hi = limits.stroke
    return PoseEvaluation(
        limits=limits,
        lengths=lengths,
        stroke_margin=np.minimum(lengths - lo, hi - lengths),
        universal_angle=_angle_between(u, u0),
        spherical_angle=_angle_between(u_plate, u0),
        clearance=leg_clearance(geometry, q, limits),
        condition=condition_numbers(geometry, q),
    )


def wrench_matrix(geometry: PlatformGeometry, q) -> np.ndarray:
    """``A`` (N, 6, 6): the wrench ``[force; moment about U's origin]`` (in L) that the
    cylinder forces ``f`` (N, positive extending) apply to the plate is ``A f``."""
    q = np.atleast_2d(array_argument(q, "q", 6))
    Rb = geometry.top_points @ np.swapaxes(rotation_matrix(q[:, 3:6]), -1, -2)
    d = q[:, None, 0:3] + Rb - geometry.base_points
    n = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.swapaxes(np.concatenate([n, np.cross(Rb, n)], axis=-1), -1, -2)


def _inverse(A: np.ndarray) -> np.ndarray:
    """``A^-1`` per pose; NaN where A is singular (to rounding)."""
    try:
        out = np.linalg.inv(A)
        if np.all(np.isfinite(out)):
            return out
    except np.linalg.LinAlgError:
        pass
    out = np.full(A.shape, np.nan)  # some are singular: invert the others only
    s = np.linalg.svd(A, compute_uv=False)
    ok = s[..., -1] > 1e-12 * s[..., 0]
    if ok.any():
        out[ok] = np.linalg.inv(A[ok])
    return out


@dataclass(frozen=True)
class ForceCapability:
    """Within ``|f_i| <= force_limit`` at N poses: ``per_axis`` (N, 6), the largest force
    (N) along x, y, z and moment (N m) about x, y, z alone; ``force`` (N,), the largest force
    available in every direction; ``moment`` (N,), likewise for the moment; ``payload``
    (N,), kg held level at U's origin (the vertical capability / g - the plate's mass)."""

    per_axis: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    payload: np.ndarray


def force_capability(geometry: PlatformGeometry, q, force_limit: float) -> ForceCapability:
    """The plate's :class:`ForceCapability` at the poses ``q`` (N, 6); 0 where singular."""
    Ainv = _inverse(wrench_matrix(geometry, q))  # f = A^-1 w
    with np.errstate(invalid="ignore", divide="ignore"):
        per_axis = force_limit / np.abs(Ainv).max(axis=-2)
        force = force_limit / np.linalg.norm(Ainv[..., :, 0:3], axis=-1).max(axis=-1)
        moment = force_limit / np.linalg.norm(Ainv[..., :, 3:6], axis=-1).max(axis=-1)
    per_axis, force, moment = (np.nan_to_num(v, nan=0.0) for v in (per_axis, force, moment))
    # Holding a weight up: the vertical force alone, upwards (the capability is symmetric).
    payload = per_axis[..., 2] / GRAVITY - geometry.plate_mass
    return ForceCapability(per_axis, force, moment, payload)


def required_forces(
    geometry: PlatformGeometry, q, qdot, qddot, coulomb=None, viscous=None
) -> np.ndarray:
    """The cylinder forces (N, 6) that move the plate alone (Table 1's mass and inertia,
    the centre of mass at U's origin) along ``q, qdot, qddot`` (Euler-angle rates), plus
    the nominal friction ``coulomb sign(ldot) + viscous ldot`` (N, N s/m per cylinder) if
    given (NaN where the pose is singular): Newton-Euler,
    ``A f = [m (pddot + g z_L); I_L omega_dot + omega x I_L omega]``
    with ``omega = E eta_dot`` (the same dynamics as the nominal model's Eq. 1,
    ``J^T f = M0 qddot + C0 qdot + G0``)."""
    q = np.atleast_2d(array_argument(q, "q", 6))
    qdot = np.atleast_2d(array_argument(qdot, "qdot", 6))
    qddot = np.atleast_2d(array_argument(qddot, "qddot", 6))
    eta, eta_dot, eta_ddot = q[:, 3:6], qdot[:, 3:6], qddot[:, 3:6]
    R = rotation_matrix(eta)
    E = euler_rate_matrix(eta)
    omega = np.einsum("nij,nj->ni", E, eta_dot)
    b, c = eta[:, 1], eta[:, 2]
    bd, cd = eta_dot[:, 1], eta_dot[:, 2]
    cb, sb, cg, sg = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Edot_eta_dot = np.stack(  # dE/dt eta_dot (rotations.euler_rate_matrix_dot, batched)
        [
            (-sb * cg * bd - cb * sg * cd) * eta_dot[:, 0] - cg * cd * eta_dot[:, 1],
            (-sb * sg * bd + cb * cg * cd) * eta_dot[:, 0] - sg * cd * eta_dot[:, 1],
            -cb * bd * eta_dot[:, 0],
        ],
        axis=-1,
    )
    omega_dot = np.einsum("nij,nj->ni", E, eta_ddot) + Edot_eta_dot
    I_L = R @ geometry.plate_inertia @ np.swapaxes(R, -1, -2)
    Iw = np.einsum("nij,nj->ni", I_L, omega)
    force = geometry.plate_mass * (qddot[:, 0:3] + np.array([0.0, 0.0, GRAVITY]))
    moment = np.einsum("nij,nj->ni", I_L, omega_dot) + np.cross(omega, Iw)
    wrench = np.concatenate([force, moment], axis=-1)
    f = np.einsum("nij,nj->ni", _inverse(wrench_matrix(geometry, q)), wrench)  # NaN: singular
    if coulomb is not None or viscous is not None:
        ldot = np.einsum("nij,nj->ni", jacobian(geometry, q), qdot)
        if coulomb is not None:
            f = f + np.asarray(coulomb) * np.sign(ldot)
        if viscous is not None:
            f = f + np.asarray(viscous) * ldot
    return f


# ------------------------------------------------------------------------------------------
# Ranges, slices
# ------------------------------------------------------------------------------------------
#: How far a ray from home is searched (m for x, y, z; rad for roll, pitch, yaw).
SEARCH_EXTENT = np.array([0.3, 0.3, 0.3, math.pi / 2, math.pi / 2, math.pi / 2])


@dataclass(frozen=True)
class RayExtent:
    """How far the ray ``origin + s direction`` stays reachable: ``extent`` (s at the
    boundary, in the units of ``direction``) and the constraint violated just beyond it
    (``limited_by``: names of :data:`CONSTRAINTS` joined by " + ", or ``"search extent"``)."""

    extent: np.ndarray
    limited_by: list[str]


def ray_extents(
    geometry: PlatformGeometry,
    limits: WorkspaceLimits,
    origin,
    directions,
    max_extent,
    *,
    samples: int = 400,
    tolerance: float = 1e-9,
) -> RayExtent:
    """The first boundary along each ray ``origin + s directions[k]``, ``0 <= s <=
    max_extent[k]``: the rays are sampled at ``samples`` points, then the first step into
    an unreachable pose is bisected to ``tolerance`` (relative to ``max_extent``). A ray
    whose origin is unreachable has extent 0. ``limited_by``: the constraints violated just
    beyond the boundary."""
    origin = array_argument(origin, "origin", 6, single=True)
    directions = np.atleast_2d(array_argument(directions, "directions", 6))
    max_extent = np.broadcast_to(np.asarray(max_extent, dtype=float), directions.shape[:1])
    s = np.linspace(0.0, 1.0, samples + 1)
    poses = origin + (s[None, :, None] * max_extent[:, None, None]) * directions[:, None, :]
    ok = evaluate_poses(geometry, poses.reshape(-1, 6), limits).reachable.reshape(poses.shape[:2])
    first_bad = np.where(ok.all(axis=1), samples + 1, np.argmin(ok, axis=1))
    lo = np.where(first_bad > 0, (first_bad - 1) / samples, 0.0)
    hi = np.minimum(first_bad / samples, 1.0)
    inside = ok[:, 0] & (first_bad <= samples)
    for _ in range(int(math.ceil(math.log2(1.0 / (samples * tolerance))))):
        mid = 0.5 * (lo + hi)
        pose = origin + (mid * max_extent)[:, None] * directions
        good = evaluate_poses(geometry, pose, limits).reachable
        lo, hi = np.where(good | ~inside, mid, lo), np.where(good | ~inside, hi, mid)
    beyond = evaluate_poses(geometry, origin + (hi * max_extent)[:, None] * directions, limits)
    names = [
        "search extent" if first_bad[k] > samples else beyond.violated(k) or "unreachable origin"
        for k in range(directions.shape[0])
    ]
    extent = np.where(first_bad > samples, max_extent, np.where(ok[:, 0], lo * max_extent, 0.0))
    return RayExtent(extent, names)


def axis_ranges(geometry: PlatformGeometry, limits: WorkspaceLimits, origin=None) -> dict:
    """The reachable range along each task axis alone from ``origin`` (default home):
    ``{axis: (minus, plus, limited_by_minus, limited_by_plus)}``, SI (m, rad)."""
    origin = geometry.home_pose if origin is None else origin
    directions = np.vstack([np.eye(6), -np.eye(6)])
    found = ray_extents(geometry, limits, origin, directions, np.tile(SEARCH_EXTENT, 2))
    return {
        axis: (-found.extent[6 + k], found.extent[k], found.limited_by[6 + k], found.limited_by[k])
        for k, axis in enumerate(AXES)
    }


@dataclass(frozen=True)
class Slice:
    """A grid over two task axes around a pose: ``axes`` (i, j), the grid coordinates
    ``u`` (nu,) and ``v`` (nv,) of axis i and j (offsets from ``center``, SI), the poses
    (nv, nu, 6), their :class:`PoseEvaluation` (flat, nv * nu) and
    :class:`ForceCapability`."""

    axes: tuple[int, int]
    center: np.ndarray
    u: np.ndarray
    v: np.ndarray
    poses: np.ndarray
    evaluation: PoseEvaluation
    capability: ForceCapability = field(repr=False)

    def grid(self, values) -> np.ndarray:
        """Flat per-pose ``values`` as the (nv, nu) grid."""
        return np.asarray(values).reshape(self.v.size, self.u.size)


def slice_map(
    geometry: PlatformGeometry,
    limits: WorkspaceLimits,
    center,
    axes: tuple[int, int],
    extent: tuple[float, float],
    points: int = 81,
) -> Slice:
    """Evaluate the ``points x points`` grid ``center + u e_i + v e_j`` with ``|u| <=
    extent[0]``, ``|v| <= extent[1]`` (SI)."""
    center = array_argument(center, "center", 6, single=True)
    require(points >= 3, "points", points, ">= 3")
    u = np.linspace(-extent[0], extent[0], points)
    v = np.linspace(-extent[1], extent[1], points)
    poses = np.broadcast_to(center, (points, points, 6)).copy()
    poses[..., axes[0]] += u[None, :]
    poses[..., axes[1]] += v[:, None]
    flat = poses.reshape(-1, 6)
    return Slice(
        axes,
        center,
        u,
        v,
        poses,
        evaluate_poses(geometry, flat, limits),
        force_capability(geometry, flat, limits.force_limit),
    )


# ------------------------------------------------------------------------------------------
# Along a command
# ------------------------------------------------------------------------------------------
class CommandMargins:
    """The least margins of a command, fed one chunk of samples at a time (:meth:`add`):
    per leg the least stroke margin; the largest cond(J); the least force headroom
    ``force_limit - max |f_i|`` of :func:`required_forces` (the plate's nominal dynamics and
    the given nominal friction); the least joint-angle margin and leg clearance. Memory does
    not grow with the number of samples."""

    def __init__(
        self, geometry: PlatformGeometry, limits: WorkspaceLimits, coulomb=None, viscous=None
    ):
        self.geometry, self.limits = geometry, limits
        self.coulomb, self.viscous = coulomb, viscous
        self.samples = 0
        self.stroke = np.full(6, np.inf)
        self.stroke_time = np.zeros(6)
        self.worst = {}  # name -> (value, time, detail)

    def _keep(self, name: str, values: np.ndarray, t: np.ndarray, detail, largest=False):
        k = int(np.argmax(values) if largest else np.argmin(values))
        value = float(values[k])
        old = self.worst.get(name)
        if old is None or (value > old[0] if largest else value < old[0]):
            self.worst[name] = (value, float(t[k]), detail(k))

    def add(self, t, q, qdot, qddot) -> None:
        """Take the samples at times ``t`` (N,) of the command ``q, qdot, qddot`` (N, 6)."""
        g, lim = self.geometry, self.limits
        ev = evaluate_poses(g, q, lim)
        self.samples += t.size
        k = np.argmin(ev.stroke_margin, axis=0)
        better = ev.stroke_margin[k, np.arange(6)] < self.stroke
        self.stroke = np.where(better, ev.stroke_margin[k, np.arange(6)], self.stroke)
        self.stroke_time = np.where(better, t[k], self.stroke_time)
        self._keep("condition", ev.condition, t, lambda k: None, largest=True)
        universal = lim.universal_joint_limit - ev.universal_angle
        spherical = lim.spherical_joint_limit - ev.spherical_angle
        self._keep("universal", universal.min(axis=1), t, lambda k: int(np.argmin(universal[k])))
        self._keep("spherical", spherical.min(axis=1), t, lambda k: int(np.argmin(spherical[k])))
        self._keep("clearance", ev.clearance, t, lambda k: None)
        forces = np.abs(required_forces(g, q, qdot, qddot, self.coulomb, self.viscous))
        forces = np.nan_to_num(forces, nan=np.inf)  # a singular pose: no force suffices
        headroom = lim.force_limit - forces.max(axis=1)
        self._keep("force", headroom, t, lambda k: int(np.argmax(forces[k])))

    def report(self) -> dict:
        """The margins in mm, deg and N, with the time (s) and leg (1..6) of each."""
        w = self.worst

        def joint(key):
            value, t, leg = w[key]
            return {"margin_deg": math.degrees(value), "time_s": t, "leg": leg + 1}

        value, t, leg = w["force"]
        return {
            "samples": self.samples,
            "stroke_margin_mm": {
                "per_leg": [1e3 * v for v in self.stroke],
                "time_s": list(map(float, self.stroke_time)),
                "least": 1e3 * float(self.stroke.min()),
            },
            "max_condition_number": {"value": w["condition"][0], "time_s": w["condition"][1]},
            "force_headroom_n": {"least": value, "time_s": t, "leg": leg + 1},
            "joint_angle_margin": {
                "universal": joint("universal"),
                "spherical": joint("spherical"),
                "least_deg": math.degrees(min(w["universal"][0], w["spherical"][0])),
            },
            "leg_clearance_mm": {"least": 1e3 * w["clearance"][0], "time_s": w["clearance"][1]},
        }


def reach_toward(
    geometry: PlatformGeometry, limits: WorkspaceLimits, start, target, samples: int = 16
) -> np.ndarray:
    """The pose farthest from ``start`` toward ``target`` (both (6,)) such that every pose
    on the straight segment up to it is reachable under ``limits``: ``target`` itself when
    the whole segment is; ``start`` when the first step out of it is not (or ``start`` is
    not reachable). The segment is checked at ``samples`` evenly spaced poses, then the
    first failing interval is bisected to 1/1024 of the segment."""
    start = np.asarray(start, dtype=float)
    step = np.asarray(target, dtype=float) - start
    fractions = np.linspace(0.0, 1.0, samples + 1)
    ok = evaluate_poses(geometry, start + fractions[:, None] * step, limits).reachable
    if ok.all():
        return start + step
    first_bad = int(np.argmin(ok))
    if first_bad == 0:
        return start
    lo, hi = fractions[first_bad - 1], fractions[first_bad]
    while hi - lo > 1.0 / 1024:
        mid = 0.5 * (lo + hi)
        if evaluate_poses(geometry, start + mid * step, limits).reachable[0]:
            lo = mid
        else:
            hi = mid
    return start + lo * step
