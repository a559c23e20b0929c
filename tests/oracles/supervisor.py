"""The supervisor's detectors in numpy (docs/supervisor.md): the oracle of
:func:`stewart_drake.digital.supervisor_kernel.supervisor_detect`. The thresholds are
derived here again from the supervisor's configuration and limits."""

import math

import numpy as np

from stewart_drake.digital.supervisor import ENCODER_FAULTS, fault_code
from stewart_drake.digital.supervisor_kernel import SUPERVISOR_STATE
from stewart_drake.mechanism.kinematics import jacobian

S = {b.name: SUPERVISOR_STATE.slice(b.name) for b in SUPERVISOR_STATE}
FKFAIL = SUPERVISOR_STATE.start.fk_failures
COAST = SUPERVISOR_STATE.start.coasting
INVALID = SUPERVISOR_STATE.start.invalid_output
STALE = SUPERVISOR_STATE.start.stale_output


class Thresholds:
    """What the detectors compare against, from ``supervisor.config`` and ``.limits``."""

    def __init__(self, supervisor):
        cfg, lim, T = supervisor.config, supervisor.limits, supervisor.period
        low, high = cfg.friction_range
        self.lo = lim.stroke[0] - lim.stroke_margin
        self.hi = lim.stroke[1] + lim.stroke_margin
        self.frozen_force = high * lim.breakaway + lim.payload_half_width + cfg.frozen_force_margin
        self.follow_force = lim.payload_half_width + cfg.follow_force_margin
        self.residual_gain = 1.0 - math.exp(-T / cfg.follow_time)
        self.follow_samples = max(1, int(round(0.5 * cfg.follow_time / T)))
        self.sat_samples = max(1, int(round(cfg.max_saturation_time / T)))
        self.coast_samples = max(1, int(round(cfg.max_coast_time / T)))
        self.envelope = np.asarray(cfg.tracking_envelope, dtype=float)
        self.centre, self.half_width, self.high = 0.5 * (low + high), 0.5 * (high - low), high
        self.saturation_gain = 1.0 - math.exp(-T / cfg.saturation_window)


def leg_speeds(supervisor, q, qdot) -> np.ndarray:
    return jacobian(supervisor.geometry, q) @ qdot


def force_residual(supervisor, f, q, qdot, qddot) -> np.ndarray:
    """``f + f_fric0(J qdot) - J^-T [(M0 + M_legs) qddot + C0 qdot + G0 + G_legs]``."""
    lim = supervisor.limits
    J = jacobian(supervisor.geometry, q)
    M0, C0, G0 = supervisor._plate.terms(q, qdot)
    tau = (M0 + lim.leg_inertia) @ qddot + C0 @ qdot + G0 + lim.leg_gravity
    v = J @ qdot
    friction = -(lim.coulomb * np.tanh(v / lim.sign_velocity) + lim.viscous * v)
    return f + friction - np.linalg.solve(J.T, tau)


def residual_band(supervisor, v):
    """(shift, band): the residual moved to the middle of the allowed plant, and the
    friction's half-width there, at leg speeds ``v``."""
    th, lim = Thresholds(supervisor), supervisor.limits
    t = np.tanh(v / lim.sign_velocity)
    friction = -(lim.coulomb * t + lim.viscous * v)
    shift = (th.centre - 1.0) * friction - lim.payload_centre
    band = th.high * lim.breakaway * (1.0 - np.abs(t)) + th.half_width * (
        lim.coulomb * np.abs(t) + lim.viscous * np.abs(v)
    )
    return shift, band


def detect(supervisor, x, z, command, q_hat, qdot_hat, qddot_hat, fk, reference, saturated):
    """The history of the estimate, then every detector in order, in place on ``x``:
    ``(code, blamed)`` (code 0: none)."""
    th = Thresholds(supervisor)
    with np.errstate(invalid="ignore"):
        changed = bool(np.any(z != x[S["z1"]]) or np.any(reference[:6] != x[S["reference_prev"]]))
    x[S["reference_prev"]] = reference[:6]
    if np.isfinite(q_hat).all():
        hist = S["q_hist"]
        x[hist] = np.concatenate((q_hat, x[hist][:-6]))
    finite = np.isfinite(z)
    code, blamed = _encoder_trips(supervisor, th, x, z, finite)
    if not code:
        code, blamed = _estimate_trips(supervisor, th, x, finite, q_hat, fk, reference)
    if not code:
        sat = np.where(saturated > 0.5, x[S["saturated"]] + 1.0, 0.0)
        x[S["saturated"]] = sat
        if np.any(sat > th.sat_samples):
            code, blamed = fault_code("force_saturated"), sat > th.sat_samples
    if not code:
        code, blamed = _follow_trips(supervisor, th, x, q_hat, qdot_hat, qddot_hat)
    if not code:
        code, blamed = _output_trips(supervisor, x, command, changed, saturated)
    if not code:
        flags = (saturated > 0.5).astype(float)
        x[S["saturated_fraction"]] += th.saturation_gain * (flags - x[S["saturated_fraction"]])
        over = x[S["saturated_fraction"]] > supervisor.config.max_saturated_fraction
        if over.any():
            code, blamed = fault_code("force_chattering"), over
    return code, blamed


def _encoder_trips(supervisor, th, x, z, finite):
    cfg, lim = supervisor.config, supervisor.limits
    z1, z2 = x[S["z1"]], x[S["z2"]]
    run = x[S["finite_run"]]
    trips = []
    invalid = np.where(finite, 0.0, x[S["invalid"]] + 1.0)
    x[S["invalid"]] = invalid
    trips.append(invalid >= cfg.max_invalid_samples)
    with np.errstate(invalid="ignore"):
        trips.append(finite & ((z < th.lo) | (z > th.hi)))
        second = np.abs(z - 2.0 * z1 + z2)
        trips.append(finite & (run >= 2) & (second > lim.jump_limit))
        pushing = np.abs(x[S["f_prev"]] - lim.resting_load) > th.frozen_force
        same = finite & (run >= 1) & (z == z1)
    frozen = np.where(same & pushing, x[S["frozen"]] + 1.0, 0.0)
    x[S["frozen"]] = frozen
    trips.append(frozen >= cfg.frozen_samples)
    for i, name in enumerate(ENCODER_FAULTS):
        if trips[i].any():
            return fault_code(name), trips[i]
    x[S["z2"]] = np.where(finite, z1, z2)
    x[S["z1"]] = np.where(finite, z, z1)
    x[S["finite_run"]] = np.where(finite, np.minimum(run + 1.0, 2.0), 0.0)
    return 0, None


def _estimate_trips(supervisor, th, x, finite, q_hat, fk, reference):
    cfg = supervisor.config
    all_legs = np.ones(6, dtype=bool)
    converged = fk[0] > 0.5
    x[FKFAIL] = 0.0 if converged or not finite.all() else x[FKFAIL] + 1.0
    x[COAST] = 0.0 if converged else x[COAST] + 1.0
    if not converged and finite.all() and math.isfinite(fk[2]) and fk[2] > cfg.closure_residual:
        return fault_code("lengths_inconsistent"), all_legs
    if x[FKFAIL] >= cfg.max_fk_failures:
        return fault_code("fk_failures"), all_legs
    if x[COAST] > th.coast_samples:
        return fault_code("estimator_coasting"), ~finite if not finite.all() else all_legs
    if np.any(np.abs(q_hat - reference[0:6]) > th.envelope):
        return fault_code("tracking_envelope"), all_legs
    return 0, None


def _follow_trips(supervisor, th, x, q_hat, qdot_hat, qddot_hat):
    raw = force_residual(supervisor, x[S["f_prev"]], q_hat, qdot_hat, qddot_hat)
    if np.isfinite(raw).all():
        shift, band = residual_band(supervisor, leg_speeds(supervisor, q_hat, qdot_hat))
        for name, value in (("residual", raw), ("residual_shift", shift), ("residual_band", band)):
            x[S[name]] += th.residual_gain * (value - x[S[name]])
    moved = np.abs(x[S["residual"]] + x[S["residual_shift"]])
    beyond = moved > x[S["residual_band"]] + th.follow_force
    follow = np.where(beyond, x[S["follow"]] + 1.0, 0.0)
    x[S["follow"]] = follow
    stuck = follow >= th.follow_samples
    if stuck.any():
        return fault_code("cylinder_not_following"), stuck
    return 0, None


def _output_trips(supervisor, x, command, changed, saturated):
    cfg = supervisor.config
    finite = np.isfinite(command)
    x[INVALID] = 0.0 if finite.all() else x[INVALID] + 1.0
    if x[INVALID] >= cfg.max_invalid_outputs:
        return fault_code("controller_output_invalid"), ~finite
    free = saturated <= 0.5
    same = bool(np.all(command[free] == x[S["command_prev"]][free]))
    x[S["command_prev"]] = command
    stale = finite.all() and changed and free.any() and same
    x[STALE] = x[STALE] + 1.0 if stale else 0.0
    if x[STALE] >= cfg.stale_output_samples:
        return fault_code("controller_output_invalid"), np.ones(6, dtype=bool)
    return 0, None
