"""Rotations of the top plate: Euler angles, their rates, quaternions (docs/paper.md,
"Conventions").

The plate's orientation is ``R_LU = Rz(yaw) Ry(pitch) Rx(roll)`` of ``eta = [roll, pitch,
yaw]`` (Drake's ``RollPitchYaw``, the SDFormat pose convention). The task model's
generalized velocity holds the Euler-angle rates ``eta_dot``; the angular velocity is
``omega_L = E(eta) eta_dot`` in the base frame L and ``omega_U = R^T omega_L = W(eta)
eta_dot`` in the plate frame U (what a rate gyro on the plate reads). Drake's floating body
and MuJoCo keep the orientation as a unit quaternion ``(w, x, y, z)``.

Functions taking ``eta`` accept one vector (3,) or a batch (N, 3) unless they say otherwise.
"""

from __future__ import annotations

import math

import numpy as np

from stewart_drake.framework.errors import array_argument


def rotation_matrix(eta) -> np.ndarray:
    """``R_LU = Rz(gamma) Ry(beta) Rx(alpha)`` for ``eta = [alpha, beta, gamma]``; batched."""
    eta = array_argument(eta, "eta", 3)
    ca, cb, cg = np.cos(eta[..., 0]), np.cos(eta[..., 1]), np.cos(eta[..., 2])
    sa, sb, sg = np.sin(eta[..., 0]), np.sin(eta[..., 1]), np.sin(eta[..., 2])
    R = np.empty(eta.shape[:-1] + (3, 3))
    R[..., 0, 0] = cg * cb
    R[..., 0, 1] = cg * sb * sa - sg * ca
    R[..., 0, 2] = cg * sb * ca + sg * sa
    R[..., 1, 0] = sg * cb
    R[..., 1, 1] = sg * sb * sa + cg * ca
    R[..., 1, 2] = sg * sb * ca - cg * sa
    R[..., 2, 0] = -sb
    R[..., 2, 1] = cb * sa
    R[..., 2, 2] = cb * ca
    return R


def euler_rate_matrix(eta) -> np.ndarray:
    """``E(eta)`` with ``omega_L = E eta_dot``; batched."""
    eta = array_argument(eta, "eta", 3)
    cb, cg = np.cos(eta[..., 1]), np.cos(eta[..., 2])
    sb, sg = np.sin(eta[..., 1]), np.sin(eta[..., 2])
    E = np.zeros(eta.shape[:-1] + (3, 3))
    E[..., 0, 0] = cb * cg
    E[..., 0, 1] = -sg
    E[..., 1, 0] = cb * sg
    E[..., 1, 1] = cg
    E[..., 2, 0] = -sb
    E[..., 2, 2] = 1.0
    return E


def euler_rate_matrix_dot(eta, eta_dot) -> np.ndarray:
    """``dE/dt`` (3x3) of :func:`euler_rate_matrix` for one pose (it depends on beta and
    gamma only)."""
    _, b, c = eta
    _, bd, cd = eta_dot
    cb, sb, cg, sg = math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array(
        [
            [-sb * cg * bd - cb * sg * cd, -cg * cd, 0.0],
            [-sb * sg * bd + cb * cg * cd, -sg * cd, 0.0],
            [-cb * bd, 0.0, 0.0],
        ]
    )


def body_rate_matrix(eta) -> np.ndarray:
    """``W(eta) = R^T E(eta)`` (3x3, one pose) so that ``omega_U = W eta_dot``:
    ``[[1, 0, -sb], [0, ca, sa cb], [0, -sa, ca cb]]`` (no yaw dependence)."""
    ca, sa = math.cos(eta[0]), math.sin(eta[0])
    cb, sb = math.cos(eta[1]), math.sin(eta[1])
    return np.array([[1.0, 0.0, -sb], [0.0, ca, sa * cb], [0.0, -sa, ca * cb]])


def body_angular_velocity(eta, eta_dot) -> np.ndarray:
    """``omega_U = R_LU^T E(eta) eta_dot``, what a rate gyro on the plate reads; batched
    over leading dimensions."""
    eta = array_argument(eta, "eta", 3)
    eta_dot = array_argument(eta_dot, "eta_dot", 3)
    return np.einsum(
        "...ji,...jk,...k->...i", rotation_matrix(eta), euler_rate_matrix(eta), eta_dot
    )


def euler_rates_from_angular_velocity(eta, omega_L) -> np.ndarray:
    """``eta_dot = E(eta)^-1 omega_L`` in closed form, for one pose; singular only at
    pitch = +/-90 deg."""
    eta = array_argument(eta, "eta", 3, single=True)
    omega_L = array_argument(omega_L, "omega_L", 3, single=True)
    cb, sb = math.cos(eta[1]), math.sin(eta[1])
    cg, sg = math.cos(eta[2]), math.sin(eta[2])
    roll_rate = (cg * omega_L[0] + sg * omega_L[1]) / cb
    return np.array([roll_rate, cg * omega_L[1] - sg * omega_L[0], omega_L[2] + sb * roll_rate])


def rpy_from_rotation(R) -> np.ndarray:
    """``[roll, pitch, yaw]`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``, pitch in [-90, 90]
    deg."""
    return np.array(
        [
            math.atan2(R[2, 1], R[2, 2]),
            math.asin(max(-1.0, min(1.0, -R[2, 0]))),
            math.atan2(R[1, 0], R[0, 0]),
        ]
    )


def quaternion_to_rotation(w, x, y, z) -> np.ndarray:
    """The rotation matrix of the quaternion ``(w, x, y, z)``, normalised first."""
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w * n, x * n, y * n, z * n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quaternion(R) -> np.ndarray:
    """The unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix."""
    R = np.asarray(R, dtype=float)
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = math.copysign(
        math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2]
    )
    y = math.copysign(
        math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0]
    )
    z = math.copysign(
        math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1]
    )
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def skew(v) -> np.ndarray:
    """``[v]x`` (3x3) with ``[v]x w = v x w``; batched over leading axes."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _exp_coefficients(theta: float) -> tuple[float, float, float]:
    """``sin t / t``, ``(1 - cos t) / t^2``, ``(t - sin t) / t^3`` (series near 0)."""
    if theta < 1e-4:
        t2 = theta * theta
        return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    s, c = math.sin(theta), math.cos(theta)
    return s / theta, (1.0 - c) / theta**2, (theta - s) / theta**3


def rotation_from_vector(r) -> np.ndarray:
    """``exp([r]x)`` (3x3, Rodrigues): the rotation by ``|r|`` rad about ``r``."""
    r = np.asarray(r, dtype=float)
    a, b, _ = _exp_coefficients(float(np.linalg.norm(r)))
    K = skew(r)
    return np.eye(3) + a * K + b * (K @ K)


def rotation_vector_jacobian(r) -> np.ndarray:
    """The left Jacobian ``J(r)`` of :func:`rotation_from_vector`: a change ``dr`` of the
    rotation vector rotates ``R = exp([r]x)`` by ``J(r) dr`` in the fixed frame,
    ``dR R^T = [J(r) dr]x``; in the moving frame ``R^T dR = [J(r)^T dr]x``."""
    r = np.asarray(r, dtype=float)
    _, b, c = _exp_coefficients(float(np.linalg.norm(r)))
    K = skew(r)
    return np.eye(3) + b * K + c * (K @ K)
