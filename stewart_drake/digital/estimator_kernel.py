"""The estimator's 3 ms sample compiled (paper Sec. 4; docs/paper.md, "The five steps"):
the length tracker, Newton-Raphson FK warm-started from the pose tracker's prediction (then
from the last converged pose), the pose tracker, in one call. :class:`.estimator.PoseEstimator`
runs it; the layouts of its parameters, state and outputs are named here."""

from __future__ import annotations

import math

import numpy as np

from stewart_drake.framework.compiled import njit
from stewart_drake.framework.layouts import Layout
from stewart_drake.mechanism.kinematics_kernel import CONVERGED, forward_kinematics

#: The constant parameters: the trackers' transition matrices F and gains K = [g, h/T,
#: 2k/T^2] (lengths, then pose), the base and top points, the home pose, FK's settings and
#: the encoders' known calibration (a reading z is the length L0 + (z - L0 - offset) *
#: inverse_gain, L0 the reference length the encoders are homed to).
ESTIMATOR_PARAMETERS = Layout(
    ("length_transition", (3, 3)),
    ("length_gain", 3),
    ("pose_transition", (3, 3)),
    ("pose_gain", 3),
    ("a", (6, 3)),
    ("b", (6, 3)),
    ("home", 6),
    ("fk_tolerance", 1),
    ("fk_max_iterations", 1),
    ("encoder_reference", 1),
    ("encoder_offsets", 6),
    ("encoder_inverse_gains", 6),
)
#: The state: each tracker's [x; v; a] (3 x 6, row-major) and the last converged pose.
ESTIMATOR_STATE = Layout(
    ("length_tracker", (3, 6)), ("pose_tracker", (3, 6)), ("last_converged", 6)
)
#: The outputs (ports of the same names): ``fk_status`` = [converged 1/0, Newton
#: iterations, residual max |IK(q) - l| in m].
ESTIMATOR_OUTPUTS = Layout(
    ("lengths_hat", 6),
    ("length_rates_hat", 6),
    ("q_hat", 6),
    ("qdot_hat", 6),
    ("qddot_hat", 6),
    ("fk_status", 3),
)
_P, _Q = ESTIMATOR_PARAMETERS.start, ESTIMATOR_PARAMETERS.stop
_X, _XE = ESTIMATOR_STATE.start, ESTIMATOR_STATE.stop
_Y = ESTIMATOR_OUTPUTS.start
_N_Y = ESTIMATOR_OUTPUTS.size


@njit
def _predict(F, s, out):
    """out (3, 6) = F (3x3) @ s (3, 6)."""
    for i in range(3):
        for j in range(6):
            out[i, j] = F[i, 0] * s[0, j] + F[i, 1] * s[1, j] + F[i, 2] * s[2, j]


@njit(inline=True)
def _track_lengths(K, z, lengths):
    """Correct the length tracker's prediction by ``z`` where it is finite; returns whether
    every length was."""
    all_finite = True
    for j in range(6):
        rj = z[j] - lengths[0, j]
        if math.isfinite(rj):
            for i in range(3):
                lengths[i, j] += K[i] * rj
        else:
            all_finite = False
    return all_finite


@njit(inline=True)
def _pack_estimate(lengths, pose, last_good, converged, iterations, residual, out):
    """``out = [y, x_next]``: y of :data:`ESTIMATOR_OUTPUTS`, x_next of
    :data:`ESTIMATOR_STATE`."""
    n = _N_Y
    for j in range(6):
        out[_Y.lengths_hat + j] = lengths[0, j]
        out[_Y.length_rates_hat + j] = lengths[1, j]
        out[_Y.q_hat + j] = pose[0, j]
        out[_Y.qdot_hat + j] = pose[1, j]
        out[_Y.qddot_hat + j] = pose[2, j]
        out[n + _X.last_converged + j] = last_good[j]
        for i in range(3):
            out[n + _X.length_tracker + 6 * i + j] = lengths[i, j]
            out[n + _X.pose_tracker + 6 * i + j] = pose[i, j]
    out[_Y.fk_status] = 1.0 if converged else 0.0
    out[_Y.fk_status + 1] = float(iterations)
    out[_Y.fk_status + 2] = residual


@njit(inline=True)
def _corrected_readings(z, p):
    """The lengths the readings ``z`` stand for, by the encoders' known calibration (NaN
    stays NaN)."""
    reference = p[_P.encoder_reference]
    out = np.empty(6)
    for j in range(6):
        out[j] = (
            reference
            + (z[j] - reference - p[_P.encoder_offsets + j]) * p[_P.encoder_inverse_gains + j]
        )
    return out


@njit
def estimator_step(x, z, p, out):
    """One 3 ms step of the paper's estimator: the readings ``z`` corrected by the encoders'
    known calibration, length tracker on them, FK warm-started from the pose tracker's
    prediction then the last converged pose, pose tracker.
    ``x`` the state (:data:`ESTIMATOR_STATE`); ``p`` the parameters
    (:data:`ESTIMATOR_PARAMETERS`); ``out`` = [y, x_next] (:func:`_pack_estimate`)."""
    a = p[_P.a : _Q.a].reshape(6, 3)
    b = p[_P.b : _Q.b].reshape(6, 3)
    home = p[_P.home : _Q.home]
    tol, max_iterations = p[_P.fk_tolerance], int(p[_P.fk_max_iterations])
    lengths = np.empty((3, 6))
    pose = np.empty((3, 6))
    _predict(
        p[_P.length_transition : _Q.length_transition].reshape(3, 3),
        x[_X.length_tracker : _XE.length_tracker].reshape(3, 6),
        lengths,
    )
    _predict(
        p[_P.pose_transition : _Q.pose_transition].reshape(3, 3),
        x[_X.pose_tracker : _XE.pose_tracker].reshape(3, 6),
        pose,
    )
    last_good = x[_X.last_converged : _XE.last_converged].copy()
    converged = False
    iterations = 0
    residual = math.inf
    if _track_lengths(p[_P.length_gain : _Q.length_gain], _corrected_readings(z, p), lengths):
        q = np.empty(6)
        status, its, residual = forward_kinematics(
            a, b, home, lengths[0], pose[0].copy(), tol, max_iterations, q
        )
        iterations += its
        if status != CONVERGED:
            status, its, residual = forward_kinematics(
                a, b, home, lengths[0], last_good, tol, max_iterations, q
            )
            iterations += its
        converged = status == CONVERGED
        if converged:
            K = p[_P.pose_gain : _Q.pose_gain]
            for j in range(6):
                rj = q[j] - pose[0, j]
                for i in range(3):
                    pose[i, j] += K[i] * rj
                last_good[j] = q[j]
    _pack_estimate(lengths, pose, last_good, converged, iterations, residual, out)
