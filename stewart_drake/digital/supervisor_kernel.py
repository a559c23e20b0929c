"""The supervisor's detectors compiled (docs/supervisor.md): one NORMAL sample of every
detector, in place on the supervisor's state, in one call. :class:`.supervisor.Supervisor`
runs it and, on the sample a fault trips, its own Python stop. The fault codes and the
layouts of the supervisor's state, parameters and outputs are named here."""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from stewart_drake.framework.compiled import njit
from stewart_drake.framework.layouts import Layout
from stewart_drake.mechanism.kinematics_kernel import ik_residual_jacobian
from stewart_drake.mechanism.linear_algebra_kernel import max_abs, solve6
from stewart_drake.mechanism.nominal_model_kernel import plate_terms

#: Fault codes (1-based; 0: none), in the order the detectors run.
FAULTS = (
    "encoder_not_finite",
    "encoder_out_of_stroke",
    "encoder_jump",
    "encoder_frozen",
    "lengths_inconsistent",
    "fk_failures",
    "estimator_coasting",
    "tracking_envelope",
    "force_saturated",
    "cylinder_not_following",
)
#: Encoder faults: the leg concerned is treated as a bad encoder during the stop.
ENCODER_FAULTS = FAULTS[:4]
_CODE = namedtuple("FaultCode", FAULTS)(*range(1, len(FAULTS) + 1))
#: Samples by which the fit's prior (the last good pose) precedes the detection: the
#: encoder detectors' latency bound (30 ms), before which q_hat is not yet corrupted.
PRIOR_DELAY = 10
#: The supervisor's state: its mode, fault code, blamed leg (-1: none or not one leg),
#: fault time, sample count, time the mode began, consecutive FK failures and coasting
#: samples; per leg the last two readings, the run of finite ones, the counters of the
#: detectors, the averaged force residual, the last force sent, the stop's bad encoders,
#: dead cylinders, hold lengths, fitted and prior poses and last measurement; the
#: estimate's history, newest first.
SUPERVISOR_STATE = Layout(
    ("mode", 1),
    ("code", 1),
    ("leg", 1),
    ("fault_time", 1),
    ("k", 1),
    ("mode_time", 1),
    ("fk_failures", 1),
    ("coasting", 1),
    ("z1", 6),
    ("z2", 6),
    ("finite_run", 6),
    ("invalid", 6),
    ("frozen", 6),
    ("saturated", 6),
    ("residual", 6),
    ("follow", 6),
    ("f_prev", 6),
    ("bad", 6),
    ("dead", 6),
    ("l_hold", 6),
    ("q_est", 6),
    ("q_prior", 6),
    ("m_prev", 6),
    ("q_hist", (PRIOR_DELAY, 6)),
)
#: The detectors' constant parameters (:func:`.supervisor.supervisor_limits` and the
#: configuration): scalars, per-leg thresholds, and the nominal model of the force residual
#: (the legs' task-space inertia and weight at home, the plate's inertia, the points).
SUPERVISOR_PARAMETERS = Layout(
    ("max_invalid_samples", 1),
    ("stroke_low", 1),
    ("stroke_high", 1),
    ("jump_limit", 1),
    ("frozen_samples", 1),
    ("closure_residual", 1),
    ("max_fk_failures", 1),
    ("coast_samples", 1),
    ("saturation_samples", 1),
    ("residual_gain", 1),
    ("follow_samples", 1),
    ("sign_velocity", 1),
    ("plate_mass", 1),
    ("static_force", 6),
    ("frozen_force", 6),
    ("follow_force", 6),
    ("tracking_envelope", 6),
    ("coulomb", 6),
    ("viscous", 6),
    ("legs_inertia", (6, 6)),
    ("legs_gravity", 6),
    ("plate_inertia", (3, 3)),
    ("a", (6, 3)),
    ("b", (6, 3)),
)
#: The outputs: the force sent (N), ``status`` = [state, fault code, leg, fault time], the
#: averaged force residual (N) and the command of the cylinders' holding brakes (1: engaged,
#: while no force is sent).
SUPERVISOR_OUTPUTS = Layout(("force", 6), ("status", 4), ("force_residual", 6), ("brake", 1))
_S = SUPERVISOR_STATE.start
_P, _PE = SUPERVISOR_PARAMETERS.start, SUPERVISOR_PARAMETERS.stop
_Y = SUPERVISOR_OUTPUTS.start
_N_Y = SUPERVISOR_OUTPUTS.size
_HIST_SIZE = SUPERVISOR_STATE.blocks["q_hist"].size


@njit
def _supervisor_encoder_leg(x, z, i, p, trips):
    """Leg ``i``'s encoder checks (the codes of :data:`ENCODER_FAULTS`) into
    ``trips[:, i]``, counters in ``x``."""
    z1, z2, run = _S.z1, _S.z2, _S.finite_run
    inv, frz, fp = _S.invalid, _S.frozen, _S.f_prev
    finite = math.isfinite(z[i])
    x[inv + i] = 0.0 if finite else x[inv + i] + 1.0
    trips[0, i] = x[inv + i] >= p[_P.max_invalid_samples]
    trips[1, i] = finite and (z[i] < p[_P.stroke_low] or z[i] > p[_P.stroke_high])
    second = abs(z[i] - 2.0 * x[z1 + i] + x[z2 + i])
    trips[2, i] = finite and x[run + i] >= 2.0 and second > p[_P.jump_limit]
    pushing = abs(x[fp + i] - p[_P.static_force + i]) > p[_P.frozen_force + i]
    same = finite and x[run + i] >= 1.0 and z[i] == x[z1 + i]
    x[frz + i] = x[frz + i] + 1.0 if (same and pushing) else 0.0
    trips[3, i] = x[frz + i] >= p[_P.frozen_samples]


@njit
def _supervisor_encoders(x, z, p, trips):
    """The encoder detectors (codes 1-4): counters updated in ``x``, each one's legs in
    ``trips`` (4 x 6); then the readings' history. Returns the first code that trips."""
    for i in range(6):
        _supervisor_encoder_leg(x, z, i, p, trips)
    for code in range(4):  # the encoder faults' codes are 1-4, in this order
        for i in range(6):
            if trips[code, i]:
                return code + 1
    z1, z2, run = _S.z1, _S.z2, _S.finite_run
    for i in range(6):
        if math.isfinite(z[i]):
            x[z2 + i] = x[z1 + i]
            x[z1 + i] = z[i]
            x[run + i] = min(x[run + i] + 1.0, 2.0)
        else:
            x[run + i] = 0.0
    return 0


@njit
def _supervisor_estimate(x, z, q_hat, fk, reference, p, blamed):
    """FK, coasting and the tracking envelope (codes 5-8); ``blamed`` set when one trips."""
    all_finite = True
    for i in range(6):
        all_finite = all_finite and math.isfinite(z[i])
        blamed[i] = True
    converged = fk[0] > 0.5
    fkfail, coast = _S.fk_failures, _S.coasting
    x[fkfail] = 0.0 if (converged or not all_finite) else x[fkfail] + 1.0
    x[coast] = 0.0 if converged else x[coast] + 1.0
    if not converged and all_finite and math.isfinite(fk[2]) and fk[2] > p[_P.closure_residual]:
        return _CODE.lengths_inconsistent
    if x[fkfail] >= p[_P.max_fk_failures]:
        return _CODE.fk_failures
    if x[coast] > p[_P.coast_samples]:
        for i in range(6):
            blamed[i] = all_finite or not math.isfinite(z[i])
        return _CODE.estimator_coasting
    return _supervisor_envelope(q_hat, reference, p)


@njit
def _supervisor_envelope(q_hat, reference, p):
    """Code 8 when ``|q_hat - q_d|`` leaves the tracking envelope on an axis."""
    for i in range(6):
        if abs(q_hat[i] - reference[i]) > p[_P.tracking_envelope + i]:
            return _CODE.tracking_envelope
    return 0


@njit
def supervisor_force_residual(f, q, qdot, qddot, p, out):
    """The leg forces sent minus those the plate's motion shows (N, into ``out``)::

        r = f + f_fric0(J qdot) - J^-T [(M0 + M_legs) qddot + C0 qdot + G0 + G_legs]

    (Eq. 1 with the nominal friction ``f_fric0 = -(Fc tanh(v / v_s) + b v)``, the
    estimator's ``q, qdot, qddot``): about zero while every cylinder delivers its force, the
    missing force of a cylinder that does not. Returns 1 when not finite (a singular or
    NaN Jacobian), 0 otherwise."""
    leg_inertia = p[_P.legs_inertia : _PE.legs_inertia].reshape((6, 6))
    leg_gravity = p[_P.legs_gravity : _PE.legs_gravity]
    inertia = p[_P.plate_inertia : _PE.plate_inertia].reshape((3, 3))
    a, b = p[_P.a : _PE.a].reshape((6, 3)), p[_P.b : _PE.b].reshape((6, 3))
    r, J = np.empty(6), np.empty((6, 6))
    ik_residual_jacobian(q, np.zeros(6), a, b, r, J, True)
    M0, C0, G0 = np.empty((6, 6)), np.empty((6, 6)), np.empty(6)
    plate_terms(p[_P.plate_mass], inertia, q, qdot, M0, C0, G0)
    tau = np.empty(6)
    for i in range(6):
        s = G0[i] + leg_gravity[i]
        for j in range(6):
            s += (M0[i, j] + leg_inertia[i, j]) * qddot[j] + C0[i, j] * qdot[j]
        tau[i] = s
    legs_force = np.empty(6)
    if solve6(J.T.copy(), tau, legs_force):
        return 1
    inv_v = 1.0 / p[_P.sign_velocity]
    for i in range(6):
        v = 0.0
        for j in range(6):
            v += J[i, j] * qdot[j]
        friction = -(p[_P.coulomb + i] * math.tanh(v * inv_v) + p[_P.viscous + i] * v)
        out[i] = f[i] + friction - legs_force[i]
        if not math.isfinite(out[i]):
            return 1
    return 0


@njit
def _supervisor_follow(x, q_hat, qdot_hat, qddot_hat, p, blamed):
    """The averaged force residual and the cylinder-not-following detector (code 10)."""
    res, fol, fp = _S.residual, _S.follow, _S.f_prev
    raw = np.empty(6)
    if supervisor_force_residual(x[fp : fp + 6], q_hat, qdot_hat, qddot_hat, p, raw) == 0:
        gain = p[_P.residual_gain]
        for i in range(6):
            x[res + i] += gain * (raw[i] - x[res + i])
    code = 0
    for i in range(6):
        x[fol + i] = x[fol + i] + 1.0 if abs(x[res + i]) > p[_P.follow_force + i] else 0.0
        blamed[i] = x[fol + i] >= p[_P.follow_samples]
        if blamed[i]:
            code = _CODE.cylinder_not_following
    return code


@njit
def supervisor_detect(x, z, q_hat, qdot_hat, qddot_hat, fk, reference, saturated, p, blamed):
    """One NORMAL sample of the supervisor's detectors, in place on its state ``x``
    (and the last good poses' history before it).
    Returns the first fault code that trips (0: none) and sets ``blamed`` (6 bools)."""
    hist, size = _S.q_hist, _HIST_SIZE
    if max_abs(q_hat) < math.inf:
        for i in range(size - 1, 5, -1):
            x[hist + i] = x[hist + i - 6]
        for i in range(6):
            x[hist + i] = q_hat[i]
    trips = np.zeros((4, 6), dtype=np.bool_)
    code = _supervisor_encoders(x, z, p, trips)
    if code:
        for i in range(6):
            blamed[i] = trips[code - 1, i]
        return code
    code = _supervisor_estimate(x, z, q_hat, fk, reference, p, blamed)
    if code:
        return code
    sat = _S.saturated
    for i in range(6):
        x[sat + i] = x[sat + i] + 1.0 if saturated[i] > 0.5 else 0.0
        blamed[i] = x[sat + i] > p[_P.saturation_samples]
        code = _CODE.force_saturated if blamed[i] else code
    if code:
        return code
    return _supervisor_follow(x, q_hat, qdot_hat, qddot_hat, p, blamed)


@njit
def supervisor_normal_step(
    x, z, command, q_hat, qdot_hat, qddot_hat, fk, reference, saturated, p, blamed, out
):
    """One whole NORMAL-mode sample of :class:`.supervisor.Supervisor` (its Python step
    while nothing trips): ``out = [force, status, force residual, x_next]`` from the read-only
    state ``x``, with ``force`` the command (the last force if it is not finite). Returns
    the fault code that tripped (0: none); on a fault ``out`` is not complete and the
    caller runs the Python step, which starts the stop."""
    n_y = _N_Y
    for i in range(x.size):
        out[n_y + i] = x[i]
    xn = out[n_y:]
    xn[_S.k] += 1.0
    code = supervisor_detect(
        xn, z, q_hat, qdot_hat, qddot_hat, fk, reference, saturated, p, blamed
    )
    if code:
        return code
    fp, status, res = _S.f_prev, _S.mode, _S.residual
    finite = max_abs(command) < math.inf
    for i in range(6):
        f = command[i] if finite else xn[fp + i]
        xn[fp + i] = f
        out[_Y.force + i] = f
        out[_Y.force_residual + i] = xn[res + i]
    for i in range(4):
        out[_Y.status + i] = xn[status + i]
    out[_Y.brake] = 0.0
    return 0
