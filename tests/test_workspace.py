"""The workspace, singularity and force capability (stewart_drake/mechanism/workspace.py)
against quantities computed here independently: the pure-heave range in closed form, a
singular pose by the rank of Plücker lines built here, the 3-fold and mirror symmetry of the
paper's layout, force capabilities by linear programming (scipy), the Jacobian by finite
differences, segment distances by brute force and the wrench by the nominal model's Eq. 1."""

import math

import numpy as np
import pytest
from scipy.optimize import linprog, minimize
from scipy.spatial.transform import Rotation

from stewart_drake.mechanism.geometry import AXES, PlatformGeometry
from stewart_drake.mechanism.nominal_model import NominalPlateModel
from stewart_drake.mechanism.workspace import (
    CONSTRAINTS,
    CommandMargins,
    WorkspaceLimits,
    axis_ranges,
    condition_numbers,
    evaluate_poses,
    force_capability,
    leg_clearance,
    required_forces,
    segment_distances,
    slice_map,
)

G = PlatformGeometry()
LIMITS = WorkspaceLimits.of(G)
RNG = np.random.default_rng(5)
G_ACC = 9.81


# -- independent kinematics, written here ----------------------------------------------------
def rotation(eta) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (docs/paper.md), by scipy's extrinsic x-y-z."""
    return Rotation.from_euler("xyz", eta).as_matrix()


def legs(q) -> np.ndarray:
    """Leg vectors (6, 3) in L: p + R b_i - a_i."""
    return q[:3] + G.top_points @ rotation(q[3:]).T - G.base_points


def lengths(q) -> np.ndarray:
    return np.linalg.norm(legs(q), axis=1)


def plucker(q) -> np.ndarray:
    """The legs' normalised Plücker lines (6, 6): direction and moment about U's origin."""
    d = legs(q)
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    return np.hstack([n, np.cross(G.top_points @ rotation(q[3:]).T, n)])


def numeric_jacobian(q, h=1e-7) -> np.ndarray:
    return np.column_stack(
        [(lengths(q + h * e) - lengths(q - h * e)) / (2 * h) for e in np.eye(6)]
    )


def random_poses(n, scale=(0.04, 0.04, 0.03, 0.1, 0.1, 0.2)):
    return G.home_pose + RNG.uniform(-1, 1, (n, 6)) * np.array(scale)


# -- the pure-heave range ------------------------------------------------------------------------
def test_pure_heave_range_from_the_stroke_matches_the_closed_form():
    """Level plate, x = y = 0: each leg's length is sqrt(r_i^2 + z^2), r_i its horizontal
    offset, so z runs from max_i sqrt(l_min^2 - r_i^2) to min_i sqrt(l_max^2 - r_i^2)."""
    r = np.hypot(*(G.top_points[:, :2] - G.base_points[:, :2]).T)
    z_low = np.max(np.sqrt(G.stroke[0] ** 2 - r**2))
    z_high = np.min(np.sqrt(G.stroke[1] ** 2 - r**2))
    minus, plus, why_minus, why_plus = axis_ranges(G, WorkspaceLimits.stroke_only(G))["z"]
    assert abs(G.home_pose[2] + minus - z_low) < 1e-4  # 0.1 mm
    assert abs(G.home_pose[2] + plus - z_high) < 1e-4
    assert abs(G.home_pose[2] + plus - z_high) < 1e-8  # the bisection's own tolerance
    assert why_minus == why_plus == "stroke"
    # The heave range is the stroke's: the joints, the clearance and cond(J) do not end it.
    assert axis_ranges(G, LIMITS)["z"][:2] == pytest.approx((minus, plus), abs=1e-9)


def test_a_shorter_stroke_moves_the_heave_range_as_the_closed_form_says():
    short = PlatformGeometry(stroke=[0.40, 0.47])
    r = np.hypot(*(short.top_points[0, :2] - short.base_points[0, :2]))
    minus, plus, *_ = axis_ranges(short, WorkspaceLimits.stroke_only(short))["z"]
    assert short.home_pose[2] + minus == pytest.approx(math.sqrt(0.40**2 - r**2), abs=1e-8)
    assert short.home_pose[2] + plus == pytest.approx(math.sqrt(0.47**2 - r**2), abs=1e-8)


def test_each_axis_range_ends_where_its_constraint_is_reached():
    ranges = axis_ranges(G, LIMITS)
    for k, axis in enumerate(AXES):
        for extent, why in (
            (ranges[axis][0], ranges[axis][2]),
            (ranges[axis][1], ranges[axis][3]),
        ):
            q = G.home_pose + extent * np.eye(6)[k]
            l = lengths(q)
            d = legs(q) / l[:, None]
            u0 = legs(G.home_pose) / lengths(G.home_pose)[:, None]
            top = np.degrees(np.arccos(np.clip(np.sum((d @ rotation(q[3:])) * u0, 1), -1, 1)))
            # Independently: on the boundary the binding constraint is at its limit.
            if why == "stroke":
                assert min(l.min() - G.stroke[0], G.stroke[1] - l.max()) == pytest.approx(
                    0, abs=1e-7
                )
            else:
                assert why == "spherical joint"
                assert top.max() == pytest.approx(G.cylinder.spherical_joint_limit_deg, abs=1e-5)
            assert np.all(l >= G.stroke[0] - 1e-7) and np.all(l <= G.stroke[1] + 1e-7)


def test_a_wider_spherical_joint_gives_the_stroke_range_back():
    wide = WorkspaceLimits.of(G, spherical_joint_limit=math.radians(60))
    stroke = axis_ranges(G, WorkspaceLimits.stroke_only(G))
    assert axis_ranges(G, wide)["roll"][:2] == pytest.approx(stroke["roll"][:2], abs=1e-8)
    assert axis_ranges(G, LIMITS)["roll"][1] < stroke["roll"][1] - math.radians(5)


# -- singularity ------------------------------------------------------------------------------
@pytest.mark.parametrize("height", [0.33, 0.406, 0.48])
@pytest.mark.parametrize("yaw_deg", [90.0, -90.0])
def test_the_plate_turned_a_quarter_turn_is_singular_and_flagged(height, yaw_deg):
    """Fichter's singularity of a 6-6 platform with this symmetry: centred, level, turned
    by +/-90 deg about z, the six leg lines belong to one linear complex (rank 5)."""
    q = np.array([0, 0, height, 0, 0, math.radians(yaw_deg)])
    lines = plucker(q)
    s = np.linalg.svd(lines, compute_uv=False)
    assert s[-1] < 1e-12 * s[0] and s[-2] > 1e-3 * s[0]  # rank 5, here computed
    ev = evaluate_poses(G, q, LIMITS)
    assert ev.singular[0] and condition_numbers(G, q)[0] > 1e12
    assert "singular" in ev.violated(0)
    # 5 deg away it is not singular (cond(J) ~ 200; the flag is about J, not the stroke).
    near = q + np.radians([0, 0, 0, 0, 0, 5.0])
    assert not evaluate_poses(G, near, LIMITS).singular[0]
    # No force is left for a payload: it cannot even hold the plate.
    assert force_capability(G, q, LIMITS.force_limit).payload[0] == pytest.approx(-G.plate_mass)


def test_condition_number_is_that_of_the_jacobian_by_finite_differences():
    """Level plates (E(eta) is a rotation there): docs/paper.md's J by finite differences;
    any pose: the Plücker lines built here."""
    level = random_poses(20) * np.array([1, 1, 1, 0, 0, 1])
    expected = [np.linalg.cond(numeric_jacobian(p)) for p in level]
    np.testing.assert_allclose(condition_numbers(G, level), expected, rtol=1e-5)
    tilted = random_poses(20)
    expected = [np.linalg.cond(plucker(p)) for p in tilted]
    np.testing.assert_allclose(condition_numbers(G, tilted), expected, rtol=1e-9)
    assert condition_numbers(G, G.home_pose)[0] == pytest.approx(16.45, abs=0.01)  # docs
    scaled = plucker(G.home_pose) / np.array([1, 1, 1, G.top_radius, G.top_radius, G.top_radius])
    assert condition_numbers(G, G.home_pose, G.top_radius)[0] == pytest.approx(
        np.linalg.cond(scaled), rel=1e-9
    )


# -- symmetry of the maps ----------------------------------------------------------------------
def _rotated(q, angle):
    """The pose turned by ``angle`` about z_L: position and orientation."""
    Rz = Rotation.from_euler("z", angle)
    out = q.copy()
    out[..., :3] = Rz.apply(q[..., :3])
    out[..., 3:] = (Rz * Rotation.from_euler("xyz", q[..., 3:]) * Rz.inv()).as_euler("xyz")
    return out


def _mirrored(q):
    """The pose mirrored in the x-z plane: y, roll and yaw change sign."""
    return q * np.array([1, -1, 1, -1, 1, -1])


def _invariants(q):
    ev = evaluate_poses(G, q, LIMITS)
    cap = force_capability(G, q, LIMITS.force_limit)
    return [ev.condition, ev.clearance, ev.reachable, cap.payload, cap.force, cap.moment]


@pytest.mark.parametrize("transform", ["120 deg", "240 deg", "mirror"])
def test_the_layouts_symmetry_leaves_every_quantity_unchanged(transform):
    q = random_poses(200, scale=(0.12, 0.12, 0.06, 0.2, 0.2, 0.4))
    other = (
        _mirrored(q)
        if transform == "mirror"
        else _rotated(q, math.radians(float(transform.split()[0])))
    )
    for a, b in zip(_invariants(q), _invariants(other)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    # A plausible bug breaks it: turning by 60 deg is no symmetry of this layout.
    assert not np.allclose(_invariants(q)[0], _invariants(_rotated(q, math.radians(60)))[0])


def test_an_xy_map_turned_by_120_deg_and_mirrored_equals_itself():
    s = slice_map(G, LIMITS, G.home_pose + [0, 0, 0.01, 0, 0, 0], (0, 1), (0.16, 0.16), 41)
    cond, payload = s.grid(s.evaluation.condition), s.grid(s.capability.payload)
    reach = s.grid(s.evaluation.reachable)
    assert 0.2 < reach.mean() < 0.9  # the map has an edge to compare
    np.testing.assert_allclose(cond, cond[::-1, :], rtol=1e-9)  # y -> -y
    np.testing.assert_array_equal(reach, reach[::-1, :])
    np.testing.assert_allclose(payload, payload[::-1, :], rtol=1e-9)
    turned = _rotated(s.poses.reshape(-1, 6), 2 * math.pi / 3)
    ev = evaluate_poses(G, turned, LIMITS)
    np.testing.assert_allclose(s.evaluation.condition, ev.condition, rtol=1e-9)
    np.testing.assert_array_equal(s.evaluation.reachable, ev.reachable)
    np.testing.assert_allclose(
        s.capability.payload, force_capability(G, turned, LIMITS.force_limit).payload, rtol=1e-9
    )


def test_roll_pitch_maps_are_mirror_images_across_yaw():
    """Mirroring in the x-z plane takes (roll, pitch, yaw) to (-roll, pitch, -yaw)."""
    yaw = math.radians(12)
    plus = slice_map(G, LIMITS, G.home_pose + [0, 0, 0, 0, 0, yaw], (3, 4), (0.4, 0.4), 31)
    minus = slice_map(G, LIMITS, G.home_pose - [0, 0, 0, 0, 0, yaw], (3, 4), (0.4, 0.4), 31)
    at_zero = slice_map(G, LIMITS, G.home_pose, (3, 4), (0.4, 0.4), 31)
    flip = lambda s, v: s.grid(v)[:, ::-1]  # noqa: E731 - roll -> -roll
    np.testing.assert_allclose(
        plus.grid(plus.evaluation.condition), flip(minus, minus.evaluation.condition), rtol=1e-9
    )
    np.testing.assert_array_equal(
        plus.grid(plus.evaluation.reachable), flip(minus, minus.evaluation.reachable)
    )
    np.testing.assert_array_equal(
        at_zero.grid(at_zero.evaluation.reachable), flip(at_zero, at_zero.evaluation.reachable)
    )
    assert not np.array_equal(
        plus.grid(plus.evaluation.reachable), at_zero.grid(at_zero.evaluation.reachable)
    )


# -- the reachable map against constraints computed here -------------------------------------
def test_reachable_map_agrees_with_the_constraints_computed_here():
    s = slice_map(G, LIMITS, G.home_pose, (0, 1), (0.16, 0.16), 25)
    u0 = legs(G.home_pose) / lengths(G.home_pose)[:, None]
    for q, reachable, code in zip(
        s.poses.reshape(-1, 6), s.evaluation.reachable, s.evaluation.limited_by
    ):
        d = legs(q)
        l = np.linalg.norm(d, axis=1)
        u = d / l[:, None]
        base = np.degrees(np.arccos(np.clip(np.sum(u * u0, 1), -1, 1)))
        top = np.degrees(np.arccos(np.clip(np.sum((u @ rotation(q[3:])) * u0, 1), -1, 1)))
        in_stroke = np.all((l >= G.stroke[0]) & (l <= G.stroke[1]))
        joints = (
            base.max() <= G.cylinder.universal_joint_limit_deg
            and top.max() <= G.cylinder.spherical_joint_limit_deg
        )
        assert reachable == (in_stroke and joints)  # no collision, no singularity here
        if not in_stroke and joints:
            assert CONSTRAINTS[code] == "stroke"


# -- leg clearance -----------------------------------------------------------------------------
def brute_force_distance(p1, d1, p2, d2) -> float:
    best = minimize(
        lambda st: np.linalg.norm(p1 + st[0] * d1 - p2 - st[1] * d2),
        x0=[0.5, 0.5],
        bounds=[(0, 1), (0, 1)],
        method="L-BFGS-B",
    ).fun
    grid = np.linspace(0, 1, 201)
    pts1 = p1 + grid[:, None] * d1
    pts2 = p2 + grid[:, None] * d2
    dense = np.min(np.linalg.norm(pts1[:, None] - pts2[None], axis=-1))
    return min(best, dense)


def test_segment_distance_matches_brute_force_including_parallel_and_touching():
    cases = [RNG.normal(size=(4, 3)) for _ in range(30)]
    cases.append(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0.0]]))  # parallel
    cases.append(np.array([[0, 0, 0], [1, 0, 0], [0.5, -1, 0], [0, 2, 0.0]]))  # crossing
    cases.append(np.array([[0, 0, 0], [1, 0, 0], [3, 0, 0], [1, 0, 0.0]]))  # collinear, apart
    for p1, d1, p2, d2 in cases:
        assert segment_distances(p1, d1, p2, d2) == pytest.approx(
            brute_force_distance(p1, d1, p2, d2), abs=2e-4
        )
    assert segment_distances(*cases[-3]) == pytest.approx(1.0, abs=1e-12)
    assert segment_distances(*cases[-2]) == pytest.approx(0.0, abs=1e-12)
    assert segment_distances(*cases[-1]) == pytest.approx(2.0, abs=1e-12)


def test_clearance_at_home_is_the_base_pairs_gap_minus_the_housings():
    """At home the housings of a base pair diverge from their joints, 2 R_L sin(10 deg)
    apart: that gap minus two housing radii is the least clearance."""
    gap = 2 * G.base_radius * math.sin(math.radians(G.base_pair_half_angle_deg))
    expected = gap - 2 * G.cylinder.housing_radius
    assert leg_clearance(G, G.home_pose, LIMITS)[0] == pytest.approx(expected, abs=1e-12)
    fat = WorkspaceLimits.of(G, housing_radius=0.045)  # housings that touch at home
    ev = evaluate_poses(G, G.home_pose, fat)
    assert not ev.reachable[0] and ev.violated(0) == "leg clearance"


# -- force capability --------------------------------------------------------------------------
def linprog_capability(q, direction) -> float:
    """max alpha s.t. A f = alpha d, |f_i| <= f_max, A built here from the Plücker lines."""
    A = plucker(q).T
    c = np.zeros(7)
    c[6] = -1.0
    res = linprog(
        c,
        A_eq=np.hstack([A, -np.asarray(direction, float)[:, None]]),
        b_eq=np.zeros(6),
        bounds=[(-LIMITS.force_limit, LIMITS.force_limit)] * 6 + [(0, None)],
        method="highs",
    )
    assert res.status == 0
    return res.x[6]


def test_force_capability_matches_linear_programming():
    for q in [G.home_pose, *random_poses(4, scale=(0.1, 0.1, 0.05, 0.2, 0.2, 0.3))]:
        cap = force_capability(G, q, LIMITS.force_limit)
        for k in range(6):
            assert cap.per_axis[0, k] == pytest.approx(
                linprog_capability(q, np.eye(6)[k]), rel=1e-7
            )
        # Payload: the vertical force minus the plate's weight, in kg.
        up = linprog_capability(q, [0, 0, 1, 0, 0, 0])
        assert cap.payload[0] == pytest.approx(up / G_ACC - G.plate_mass, rel=1e-7)
        # The force in every direction: no unit force direction does worse.
        for _ in range(30):
            d = RNG.normal(size=3)
            d /= np.linalg.norm(d)
            assert linprog_capability(q, [*d, 0, 0, 0]) >= cap.force[0] * (1 - 1e-7)
    # ...and one does (the row of A^-1 with the largest norm, done here by LP as well).
    A_inv = np.linalg.inv(plucker(G.home_pose).T)
    row = A_inv[np.argmax(np.linalg.norm(A_inv[:, :3], axis=1)), :3]
    worst = linprog_capability(G.home_pose, [*(row / np.linalg.norm(row)), 0, 0, 0])
    assert worst == pytest.approx(force_capability(G, G.home_pose, 2670.0).force[0], rel=1e-7)


def test_payload_at_home_is_six_legs_vertical_share():
    """At home every leg is inclined by the same angle theta from vertical and the layout is
    symmetric: the vertical force is 6 f_max cos(theta) at most."""
    u = legs(G.home_pose) / lengths(G.home_pose)[:, None]
    vertical = 6 * LIMITS.force_limit * u[0, 2]
    cap = force_capability(G, G.home_pose, LIMITS.force_limit)
    assert cap.per_axis[0, 2] == pytest.approx(vertical, rel=1e-9)
    assert cap.payload[0] == pytest.approx(vertical / G_ACC - G.plate_mass, rel=1e-9)


# -- the forces along a motion -------------------------------------------------------------------
def test_required_forces_solve_the_nominal_models_eq1():
    """J^T f = M0 qddot + C0 qdot + G0 (the Euler-Lagrange model of nominal_model.py)."""
    model = NominalPlateModel(G)
    q = random_poses(10)
    qd = RNG.normal(size=(10, 6)) * 0.3
    qdd = RNG.normal(size=(10, 6)) * 2.0
    f = required_forces(G, q, qd, qdd)
    for k in range(10):
        M0, C0, G0 = model.terms(q[k], qd[k])
        J = numeric_jacobian(q[k])
        np.testing.assert_allclose(J.T @ f[k], M0 @ qdd[k] + C0 @ qd[k] + G0, rtol=1e-6, atol=1e-5)
    coulomb, viscous = np.full(6, 50.0), np.full(6, 600.0)
    with_friction = required_forces(G, q, qd, qdd, coulomb, viscous)
    ldot = np.array([numeric_jacobian(p) @ v for p, v in zip(q, qd)])
    np.testing.assert_allclose(
        with_friction - f, 50.0 * np.sign(ldot) + 600.0 * ldot, rtol=1e-6, atol=1e-6
    )


def test_command_margins_keep_the_least_over_chunks():
    t = np.linspace(0, 2, 401)
    q = G.home_pose + np.outer(np.sin(np.pi * t), [0, 0, 0.03, 0, 0.05, 0])
    qd = np.outer(np.pi * np.cos(np.pi * t), [0, 0, 0.03, 0, 0.05, 0])
    qdd = np.outer(-(np.pi**2) * np.sin(np.pi * t), [0, 0, 0.03, 0, 0.05, 0])
    whole, pieces = CommandMargins(G, LIMITS), CommandMargins(G, LIMITS)
    whole.add(t, q, qd, qdd)
    for part in np.array_split(np.arange(t.size), 7):
        pieces.add(t[part], q[part], qd[part], qdd[part])
    assert pieces.report() == whole.report()
    report = whole.report()
    l = np.array([lengths(p) for p in q])
    margin = np.minimum(l - G.stroke[0], G.stroke[1] - l).min(axis=0)
    np.testing.assert_allclose(report["stroke_margin_mm"]["per_leg"], margin * 1e3, rtol=1e-9)
    f = required_forces(G, q, qd, qdd)
    assert report["force_headroom_n"]["least"] == pytest.approx(2670 - np.abs(f).max())
