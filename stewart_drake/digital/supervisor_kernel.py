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
    "controller_output_invalid",
    "force_chattering",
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
#: estimate's history, newest first; then the controller's last force and the reference's
#: last pose (a stale output), the runs of non-finite and stale outputs, the averaged
#: saturated fraction per cylinder, and the averaged shift of the force residual to the
#: middle of what the supervisor allows for and the averaged half-width of that band.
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
    ("command_prev", 6),
    ("reference_prev", 6),
    ("invalid_output", 1),
    ("stale_output", 1),
    ("saturated_fraction", 6),
    ("residual_shift", 6),
    ("residual_band", 6),
)
#: The detectors' constant parameters (:func:`.supervisor.supervisor_limits` and the
#: configuration): scalars, per-leg thresholds, and the nominal model of the force residual
#: (the legs' task-space inertia and weight at home, the plate's inertia, the points). The
#: residual's band: the friction's centre, half-width and upper end as multiples of the
#: controller's identified friction (``coulomb``, ``viscous``, ``breakaway``), and the
#: centre of an unknown payload's weight on each leg (``follow_force`` holds its half-width
#: with the margin).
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
    ("max_invalid_outputs", 1),
    ("stale_samples", 1),
    ("saturation_gain", 1),
    ("max_saturated_fraction", 1),
    ("friction_centre", 1),
    ("friction_half_width", 1),
    ("friction_high", 1),
    ("resting_load", 6),
    ("frozen_force", 6),
    ("follow_force", 6),
    ("tracking_envelope", 6),
    ("coulomb", 6),
    ("viscous", 6),
    ("breakaway", 6),
    ("payload_centre", 6),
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
    pushing = abs(x[fp + i] - p[_P.resting_load + i]) > p[_P.frozen_force + i]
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
def _residual(f, q, qdot, qddot, p, out, speeds):
    """:func:`supervisor_force_residual` into ``out``, and the legs' speeds ``J qdot``
    into ``speeds``; 1 when not finite."""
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
        speeds[i] = v
        friction = -(p[_P.coulomb + i] * math.tanh(v * inv_v) + p[_P.viscous + i] * v)
        out[i] = f[i] + friction - legs_force[i]
        if not math.isfinite(out[i]):
            return 1
    return 0


@njit
def supervisor_force_residual(f, q, qdot, qddot, p, out):
    """The leg forces sent minus those the plate's motion shows (N, into ``out``)::

        r = f + f_fric0(J qdot) - J^-T [(M0 + M_legs) qddot + C0 qdot + G0 + G_legs]

    (Eq. 1 with the controller's identified friction ``f_fric0 = -(Fc tanh(v / v_s) + b
    v)``, the estimator's ``q, qdot, qddot``): about zero while every cylinder delivers its
    force, the missing force of a cylinder that does not. Returns 1 when not finite (a
    singular or NaN Jacobian), 0 otherwise."""
    return _residual(f, q, qdot, qddot, p, out, np.empty(6))


@njit
def supervisor_residual_band(speeds, p, shift, band):
    """What the residual of :func:`supervisor_force_residual` leaves out, per leg at the
    legs' ``speeds``: ``shift``, the residual's move to the middle of the plant the
    supervisor allows for (friction ``friction_centre`` times the identified, half the
    unknown payload's weight), and ``band``, the friction's half-width about it: the whole
    static friction range at rest (``friction_high`` times the breakaway), sliding
    ``friction_half_width`` times the Coulomb and viscous friction."""
    inv_v = 1.0 / p[_P.sign_velocity]
    centre, half, high = p[_P.friction_centre], p[_P.friction_half_width], p[_P.friction_high]
    for i in range(6):
        v = speeds[i]
        sign = math.tanh(v * inv_v)
        t = abs(sign)
        nominal = p[_P.coulomb + i] * t + p[_P.viscous + i] * abs(v)
        friction = -(p[_P.coulomb + i] * sign + p[_P.viscous + i] * v)
        shift[i] = (centre - 1.0) * friction - p[_P.payload_centre + i]
        band[i] = high * p[_P.breakaway + i] * (1.0 - t) + half * nominal


@njit
def _supervisor_follow(x, q_hat, qdot_hat, qddot_hat, p, blamed):
    """The averaged force residual and the cylinder-not-following detector (code 10): the
    averaged residual, moved to the middle of the band, beyond the averaged band plus
    ``follow_force`` (the payload's half-width and the margin)."""
    res, fol, fp = _S.residual, _S.follow, _S.f_prev
    shift, band = _S.residual_shift, _S.residual_band
    raw, speeds = np.empty(6), np.empty(6)
    if _residual(x[fp : fp + 6], q_hat, qdot_hat, qddot_hat, p, raw, speeds) == 0:
        gain = p[_P.residual_gain]
        moved, half = np.empty(6), np.empty(6)
        supervisor_residual_band(speeds, p, moved, half)
        for i in range(6):
            x[res + i] += gain * (raw[i] - x[res + i])
            x[shift + i] += gain * (moved[i] - x[shift + i])
            x[band + i] += gain * (half[i] - x[band + i])
    code = 0
    for i in range(6):
        beyond = abs(x[res + i] + x[shift + i]) > x[band + i] + p[_P.follow_force + i]
        x[fol + i] = x[fol + i] + 1.0 if beyond else 0.0
        blamed[i] = x[fol + i] >= p[_P.follow_samples]
        if blamed[i]:
            code = _CODE.cylinder_not_following
    return code


@njit
def _supervisor_output(x, command, changed, saturated, p, blamed):
    """The controller's own output (code 11): not finite for ``max_invalid_outputs``
    samples in a row, or stale, bit-identical on every cylinder it does not saturate while
    the readings or the reference changed, for ``stale_samples`` samples in a row."""
    cp = _S.command_prev
    finite = max_abs(command) < math.inf
    x[_S.invalid_output] = 0.0 if finite else x[_S.invalid_output] + 1.0
    if x[_S.invalid_output] >= p[_P.max_invalid_outputs]:
        for i in range(6):
            blamed[i] = not math.isfinite(command[i])
        return _CODE.controller_output_invalid
    free, same = 0, True
    for i in range(6):
        if saturated[i] <= 0.5:
            free += 1
            same = same and command[i] == x[cp + i]
        x[cp + i] = command[i]
    stale = finite and changed and free > 0 and same
    x[_S.stale_output] = x[_S.stale_output] + 1.0 if stale else 0.0
    if x[_S.stale_output] >= p[_P.stale_samples]:
        for i in range(6):
            blamed[i] = True
        return _CODE.controller_output_invalid
    return 0


@njit
def _supervisor_chattering(x, saturated, p, blamed):
    """Code 12: a cylinder's saturated fraction, averaged over ``saturation_window``,
    above ``max_saturated_fraction`` (a saturation that comes and goes, which the
    uninterrupted ``force_saturated`` never sees)."""
    sf, gain = _S.saturated_fraction, p[_P.saturation_gain]
    code = 0
    for i in range(6):
        flag = 1.0 if saturated[i] > 0.5 else 0.0
        x[sf + i] += gain * (flag - x[sf + i])
        blamed[i] = x[sf + i] > p[_P.max_saturated_fraction]
        if blamed[i]:
            code = _CODE.force_chattering
    return code


@njit
def _inputs_changed(x, z, reference):
    """Whether the controller's inputs (the readings, the reference pose) changed since the
    last sample; keeps the reference pose for the next."""
    changed = False
    rp = _S.reference_prev
    for i in range(6):
        changed = changed or z[i] != x[_S.z1 + i] or reference[i] != x[rp + i]
        x[rp + i] = reference[i]
    return changed


@njit
def _push_history(x, q_hat):
    """A finite estimate onto the last good poses' history, newest first."""
    hist, size = _S.q_hist, _HIST_SIZE
    if max_abs(q_hat) < math.inf:
        for i in range(size - 1, 5, -1):
            x[hist + i] = x[hist + i - 6]
        for i in range(6):
            x[hist + i] = q_hat[i]


@njit
def supervisor_detect(
    x, z, command, q_hat, qdot_hat, qddot_hat, fk, reference, saturated, p, blamed
):
    """One NORMAL sample of the supervisor's detectors, in place on its state ``x``
    (and the last good poses' history before it); ``command``: the controller's force.
    Returns the first fault code that trips (0: none) and sets ``blamed`` (6 bools)."""
    changed = _inputs_changed(x, z, reference)  # before the encoders' history moves on
    _push_history(x, q_hat)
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
    code = _supervisor_follow(x, q_hat, qdot_hat, qddot_hat, p, blamed)
    if code:
        return code
    code = _supervisor_output(x, command, changed, saturated, p, blamed)
    if code:
        return code
    return _supervisor_chattering(x, saturated, p, blamed)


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
        xn, z, command, q_hat, qdot_hat, qddot_hat, fk, reference, saturated, p, blamed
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
