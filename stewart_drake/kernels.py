"""Compiled kernels of the 3 ms stages: one call per stage and sample.

The estimator (trackers + Newton-Raphson FK, paper Sec. 4), the task-space and joint-space
laws (Eq. 13, 15; SPEC section 6), the plate's nominal model (Eq. 1) and the plant truth
are written here once more as loops over plain float64 arrays and compiled by numba
(``cache=True``: compiled once per machine, then loaded from ``__pycache__``). The modules
that own each concept (:mod:`.kinematics`, :mod:`.nominal_model`, :mod:`.tracker`,
:mod:`.controllers`) keep their numpy reference implementations; the tests hold every
kernel to them and to the closed forms. Without numba the same functions run as plain
Python (correct, slower).
"""

from __future__ import annotations

import math

import numpy as np

try:  # pragma: no cover - exercised by whichever environment runs the suite
    from numba import njit as _njit

    def njit(function):
        return _njit(cache=True, nogil=True)(function)

    COMPILED = True
except ImportError:  # pragma: no cover
    def njit(function):
        return function

    COMPILED = False

#: FK status codes (kinematics.FKStatus).
CONVERGED, MAX_ITERATIONS, SINGULAR, MIRROR, INVALID_INPUT = 0, 1, 2, 3, 4
#: kinematics.SINGULAR_CONDITION and LARGE_STEP.
SINGULAR_CONDITION = 1e8
LARGE_STEP = 0.05
GRAVITY = 9.81


# -- linear algebra -----------------------------------------------------------------------
@njit
def solve6(A, b, x):
    """x = A^-1 b by Gaussian elimination with partial pivoting (6x6; A, b untouched).
    Returns 0, or 1 when A is singular or not finite."""
    n = 6
    M = A.copy()
    y = b.copy()
    for k in range(n):
        p = k
        big = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > big:
                big = abs(M[i, k])
                p = i
        if not big > 0.0:  # zero pivot or NaN
            return 1
        if p != k:
            for j in range(n):
                t = M[k, j]
                M[k, j] = M[p, j]
                M[p, j] = t
            t = y[k]
            y[k] = y[p]
            y[p] = t
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            for j in range(k, n):
                M[i, j] -= f * M[k, j]
            y[i] -= f * y[k]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for j in range(i + 1, n):
            s -= M[i, j] * x[j]
        x[i] = s / M[i, i]
    for i in range(n):
        if not math.isfinite(x[i]):
            return 1
    return 0


# -- kinematics (kinematics.FastKinematics, SPEC section 1) ---------------------------------
@njit
def ik_residual_jacobian(q, lengths, a, b, r, J, want_jacobian):
    """r = IK(q) - lengths and, if ``want_jacobian``, J = dl/dq (rows [n_i, (R b_i x n_i) E])."""
    x, y, z = q[0], q[1], q[2]
    ca, sa = math.cos(q[3]), math.sin(q[3])
    cb, sb = math.cos(q[4]), math.sin(q[4])
    cg, sg = math.cos(q[5]), math.sin(q[5])
    r00, r01, r02 = cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa
    r10, r11, r12 = sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa
    r20, r21, r22 = -sb, cb * sa, cb * ca
    e0, e1 = cb * cg, cb * sg
    for i in range(6):
        bx, by, bz = b[i, 0], b[i, 1], b[i, 2]
        px = r00 * bx + r01 * by + r02 * bz
        py = r10 * bx + r11 * by + r12 * bz
        pz = r20 * bx + r21 * by + r22 * bz
        dx, dy, dz = px + x - a[i, 0], py + y - a[i, 1], pz + z - a[i, 2]
        ell = math.sqrt(dx * dx + dy * dy + dz * dz)
        r[i] = ell - lengths[i]
        if want_jacobian:
            inv = 1.0 / ell
            nx, ny, nz = dx * inv, dy * inv, dz * inv
            m0, m1, m2 = py * nz - pz * ny, pz * nx - px * nz, px * ny - py * nx
            J[i, 0] = nx
            J[i, 1] = ny
            J[i, 2] = nz
            J[i, 3] = e0 * m0 + e1 * m1 - sb * m2
            J[i, 4] = cg * m1 - sg * m0
            J[i, 5] = m2


@njit
def _max_abs(r):
    m = 0.0
    for i in range(r.size):
        if not math.isfinite(r[i]):
            return math.inf
        m = max(m, abs(r[i]))
    return m


@njit
def forward_kinematics(a, b, home, lengths, guess, tol, max_iterations, q_out):
    """kinematics.forward_kinematics, compiled: Newton-Raphson with backtracking. Writes
    the pose into ``q_out``; returns (status, iterations, residual)."""
    ok = True
    lmin = math.inf
    for i in range(6):
        if not math.isfinite(lengths[i]):
            ok = False
        elif lengths[i] < lmin:
            lmin = lengths[i]
    finite_guess = True
    for i in range(6):
        if not math.isfinite(guess[i]):
            finite_guess = False
    for i in range(6):
        q_out[i] = guess[i] if finite_guess else home[i]
    if not ok or lmin <= 0.0:
        return INVALID_INPUT, 0, math.inf
    r = np.empty(6)
    J = np.empty((6, 6))
    step = np.empty(6)
    q_new = np.empty(6)
    r_new = np.empty(6)
    ik_residual_jacobian(q_out, lengths, a, b, r, J, True)
    have_jacobian = True
    err = _max_abs(r)
    iteration = 0
    while err > tol:
        if iteration == max_iterations:
            return MAX_ITERATIONS, iteration, err
        if not have_jacobian:
            ik_residual_jacobian(q_out, lengths, a, b, r_new, J, True)
        info = solve6(J, r, step)
        if info != 0:
            return SINGULAR, iteration, err
        if _max_abs(step) > LARGE_STEP and np.linalg.cond(J) > SINGULAR_CONDITION:
            return SINGULAR, iteration, err
        iteration += 1
        scale = 1.0
        accepted = False
        err_new = err
        for _ in range(8):
            for i in range(6):
                q_new[i] = q_out[i] - scale * step[i]
            ik_residual_jacobian(q_new, lengths, a, b, r_new, J, False)
            err_new = _max_abs(r_new)
            if err_new < err:
                accepted = True
                break
            scale *= 0.5
        if not accepted:
            return MAX_ITERATIONS, iteration, err
        if q_new[2] <= 0.0:
            return MIRROR, iteration, err
        for i in range(6):
            q_out[i] = q_new[i]
            r[i] = r_new[i]
        have_jacobian = False
        err = err_new
    return CONVERGED, iteration, err


# -- the estimator (estimator.PoseEstimator._step; tracker.AlphaBetaGammaTracker) -----------
@njit
def _predict(F, s, out):
    """out (3, 6) = F (3x3) @ s (3, 6)."""
    for i in range(3):
        for j in range(6):
            out[i, j] = F[i, 0] * s[0, j] + F[i, 1] * s[1, j] + F[i, 2] * s[2, j]


@njit
def estimator_step(x, z, F_len, K_len, F_pose, K_pose, a, b, home, tol, max_iterations,
                   x_next, y):
    """One 3 ms step of the paper's estimator: length tracker on ``z``, FK warm-started
    from the pose tracker's prediction then the last converged pose, pose tracker.
    ``x`` (42) -> ``x_next`` (42); ``y`` (33) the outputs of estimator.OUTPUTS."""
    s_len = x[0:18].reshape(3, 6)
    s_pose = x[18:36].reshape(3, 6)
    lengths = np.empty((3, 6))
    pose = np.empty((3, 6))
    _predict(F_len, s_len, lengths)
    _predict(F_pose, s_pose, pose)
    all_finite = True
    for j in range(6):
        rj = z[j] - lengths[0, j]
        if math.isfinite(rj):
            for i in range(3):
                lengths[i, j] += K_len[i] * rj
        else:
            all_finite = False
    last_good = x[36:42].copy()
    converged = False
    iterations = 0
    residual = math.inf
    if all_finite:
        q = np.empty(6)
        status, its, residual = forward_kinematics(a, b, home, lengths[0], pose[0].copy(),
                                                   tol, max_iterations, q)
        iterations += its
        if status != CONVERGED:
            status, its, residual = forward_kinematics(a, b, home, lengths[0], last_good,
                                                       tol, max_iterations, q)
            iterations += its
        converged = status == CONVERGED
        if converged:
            for j in range(6):
                rj = q[j] - pose[0, j]
                for i in range(3):
                    pose[i, j] += K_pose[i] * rj
                last_good[j] = q[j]
    for i in range(3):
        for j in range(6):
            x_next[6 * i + j] = lengths[i, j]
            x_next[18 + 6 * i + j] = pose[i, j]
    for j in range(6):
        x_next[36 + j] = last_good[j]
        y[j] = lengths[0, j]
        y[6 + j] = lengths[1, j]
        y[12 + j] = pose[0, j]
        y[18 + j] = pose[1, j]
        y[24 + j] = pose[2, j]
    y[30] = 1.0 if converged else 0.0
    y[31] = float(iterations)
    y[32] = residual


# -- the plate's nominal model (nominal_model.NominalPlateModel.terms, Eq. 1) ---------------
@njit
def plate_terms(mass, I, q, qdot, M0, C0, G0):
    """M0(q), C0(q, qdot), G0 of the plate (see nominal_model)."""
    ca, sa = math.cos(q[3]), math.sin(q[3])
    cb, sb = math.cos(q[4]), math.sin(q[4])
    ua, ub, ug = qdot[3], qdot[4], qdot[5]
    W = np.array([[1.0, 0.0, -sb], [0.0, ca, sa * cb], [0.0, -sa, ca * cb]])
    IW = I @ W
    w0, w1, w2 = ua - sb * ug, ca * ub + sa * cb * ug, -sa * ub + ca * cb * ug
    Iw0 = IW[0, 0] * ua + IW[0, 1] * ub + IW[0, 2] * ug
    Iw1 = IW[1, 0] * ua + IW[1, 1] * ub + IW[1, 2] * ug
    Iw2 = IW[2, 0] * ua + IW[2, 1] * ub + IW[2, 2] * ug
    X = np.array([
        [0.0, -cb * ug, -cb * ub],
        [-sa * ub + ca * cb * ug, -sa * ua - sa * sb * ug, ca * cb * ua - sa * sb * ub],
        [-ca * ub - sa * cb * ug, -ca * ua - ca * sb * ug, -sa * cb * ua - ca * sb * ub]])
    S_w = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    S_Iw = np.array([[0.0, -Iw2, Iw1], [Iw2, 0.0, -Iw0], [-Iw1, Iw0, 0.0]])
    C = W.T @ (I @ X + S_w @ IW - S_Iw @ W)
    P = W.T @ IW
    for i in range(6):
        G0[i] = 0.0
        for j in range(6):
            M0[i, j] = 0.0
            C0[i, j] = 0.0
    for i in range(3):
        M0[i, i] = mass
        for j in range(3):
            M0[3 + i, 3 + j] = 0.5 * (P[i, j] + P[j, i])
            C0[3 + i, 3 + j] = 0.5 * C[i, j]
    G0[2] = mass * GRAVITY


# -- the laws (controllers.TaskSpaceController, JointSpacePidController) --------------------
@njit
def _friction_feed_forward(ff_on, coulomb, viscous, inv_v, ldot_d, out):
    for i in range(6):
        out[i] = (coulomb[i] * math.tanh(ldot_d[i] * inv_v) + viscous[i] * ldot_d[i]
                  if ff_on else 0.0)


@njit
def _saturate_and_pack(force, ok, x, extra_next, sliding, w2_norm, v2, limit, x_next, y,
                       saturated):
    """The ForceController step's tail: hold the last force if the law failed, clip at
    +/- limit, pack the outputs (force, saturated, sliding, w2_norm, v2)."""
    n_extra = x.size - 6
    for i in range(6):
        f = force[i] if ok else x[i]
        c = min(max(f, -limit), limit)
        saturated[i] = 1.0 if c != f else 0.0
        y[i] = c
        y[6 + i] = saturated[i]
        y[12 + i] = sliding[i] if ok else 0.0
        y[19 + i] = v2[i] if ok else 0.0
        x_next[i] = c
    y[18] = w2_norm if ok else 0.0
    for i in range(n_extra):
        x_next[6 + i] = extra_next[i] if ok else x[6 + i]


@njit
def task_space_step(x, q, qdot, reference, Kp, Kv, S, Ki, integrates, r0, r1, v2_scale,
                    eps2, mass, inertia, ff_on, coulomb, viscous, inv_v, a, b, limit,
                    period, x_next, y):
    """RNTC / NCFFC (Eq. 13 + 15), saturation and the integral's anti-windup: one sample.
    ``x`` = [last force (6), integral (6 if ``integrates``)]; ``y`` (25) = OUTPUTS."""
    q_err = np.empty(6)
    qdot_err = np.empty(6)
    s = np.empty(6)
    for i in range(6):
        q_err[i] = q[i] - reference[i]
        qdot_err[i] = qdot[i] - reference[6 + i]
        s[i] = qdot_err[i] + S[i] * q_err[i]
    M0 = np.empty((6, 6))
    C0 = np.empty((6, 6))
    G0 = np.empty(6)
    plate_terms(mass, inertia, q, qdot, M0, C0, G0)
    v2 = np.zeros(6)
    w2_norm = 0.0
    if r0 > 0.0 or r1 > 0.0:
        rho3 = r0
        if r1 > 0.0:
            acc = 0.0
            for i in range(6):
                acc += q_err[i] * q_err[i] + qdot_err[i] * qdot_err[i]
            rho3 += r1 * math.sqrt(acc)
        acc = 0.0
        for i in range(6):
            acc += (rho3 * s[i]) ** 2
        w2_norm = math.sqrt(acc)
        scale = -rho3 * v2_scale / max(w2_norm, eps2)
        for i in range(6):
            v2[i] = scale * (rho3 * s[i])
    tau = np.empty(6)
    for i in range(6):
        t = G0[i]
        for j in range(6):
            t += (M0[i, j] * (reference[12 + j] - S[j] * qdot_err[j])
                  + C0[i, j] * (reference[6 + j] - S[j] * q_err[j])
                  - Kp[i, j] * q_err[j] - Kv[i, j] * qdot_err[j])
        tau[i] = t + v2[i]
        if integrates:
            tau[i] -= Ki[i] * x[6 + i]
    r = np.empty(6)
    J = np.empty((6, 6))
    ik_residual_jacobian(q, np.zeros(6), a, b, r, J, True)
    force = np.empty(6)
    ok = True
    for i in range(6):
        if not math.isfinite(tau[i]):
            ok = False
        for j in range(6):
            if not math.isfinite(J[i, j]):
                ok = False
    if ok:
        ok = solve6(J.T.copy(), tau, force) == 0
    if ok and ff_on:
        J_d = np.empty((6, 6))
        ik_residual_jacobian(reference[0:6], np.zeros(6), a, b, r, J_d, True)
        ldot_d = J_d @ reference[6:12]
        ff = np.empty(6)
        _friction_feed_forward(ff_on, coulomb, viscous, inv_v, ldot_d, ff)
        for i in range(6):
            force[i] += ff[i]
    for i in range(6):
        if not math.isfinite(force[i]):
            ok = False
    saturated = np.empty(6)
    extra_next = x[6:].copy()
    _saturate_and_pack(force, ok, x, extra_next, s, w2_norm, v2, limit, x_next, y,
                       saturated)
    if ok and integrates:
        any_saturated = False
        for i in range(6):
            if saturated[i] > 0.0:
                any_saturated = True
        if not any_saturated:
            for i in range(6):
                x_next[6 + i] = x[6 + i] + period * q_err[i]


@njit
def joint_pid_step(x, lengths, rates, reference, kp, ki, kd, zero_slope, ff_on, coulomb,
                   viscous, inv_v, a, b, limit, period, x_next, y):
    """PIDFFC / PID per cylinder, saturation and clamping anti-windup: one sample.
    ``x`` = [last force (6), integral of e (6)]; ``y`` (25) = OUTPUTS."""
    l_d = np.empty(6)
    J_d = np.empty((6, 6))
    ik_residual_jacobian(reference[0:6], np.zeros(6), a, b, l_d, J_d, True)
    ldot_d = J_d @ reference[6:12]
    ff = np.empty(6)
    _friction_feed_forward(ff_on, coulomb, viscous, inv_v, ldot_d, ff)
    e = np.empty(6)
    force = np.empty(6)
    sliding = np.empty(6)
    ok = True
    for i in range(6):
        e[i] = l_d[i] - lengths[i]
        edot = ldot_d[i] - rates[i]
        force[i] = kp * e[i] + ki * x[6 + i] + kd * edot + ff[i]
        sliding[i] = -(edot + zero_slope * e[i])
        if not math.isfinite(force[i]):
            ok = False
    saturated = np.empty(6)
    extra_next = x[6:].copy()
    _saturate_and_pack(force, ok, x, extra_next, sliding, 0.0, np.zeros(6), limit, x_next,
                       y, saturated)
    if ok:
        for i in range(6):
            winding_up = saturated[i] > 0.0 and e[i] * force[i] > 0.0
            x_next[6 + i] = x[6 + i] if winding_up else x[6 + i] + period * e[i]


# -- the plant truth (plant.PlatformTruth.evaluate) -----------------------------------------
@njit
def truth(x, iq_plate, iv_plate, iq_leg, iv_leg, iq_u, R0, a, b, home_length, out):
    """[task_pose, task_velocity (Euler rates), leg_lengths, leg_velocities, closure_gap]
    (30) of a plant state ``x``."""
    i, j = iq_plate, iv_plate
    w, qx, qy, qz = x[i], x[i + 1], x[i + 2], x[i + 3]
    n = 1.0 / math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
    w, qx, qy, qz = w * n, qx * n, qy * n, qz * n
    R = np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)],
        [2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)],
        [2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)]])
    roll = math.atan2(R[2, 1], R[2, 2])
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    yaw = math.atan2(R[1, 0], R[0, 0])
    for k in range(3):
        out[k] = x[i + 4 + k]
        out[6 + k] = x[j + 3 + k]
    out[3], out[4], out[5] = roll, pitch, yaw
    # Euler rates from the world-frame angular velocity (kinematics, SPEC section 1).
    om0, om1, om2 = x[j], x[j + 1], x[j + 2]
    cb, sb = math.cos(pitch), math.sin(pitch)
    cg, sg = math.cos(yaw), math.sin(yaw)
    roll_rate = (cg * om0 + sg * om1) / cb
    out[9] = roll_rate
    out[10] = cg * om1 - sg * om0
    out[11] = om2 + sb * roll_rate
    for k in range(6):
        ell = x[iq_leg[k]] + home_length
        out[12 + k] = ell
        out[18 + k] = x[iv_leg[k]]
        t0, t1 = x[iq_u[k]], x[iq_u[k] + 1]
        c1 = math.cos(t1)
        u0, u1, u2 = math.sin(t1), -math.sin(t0) * c1, math.cos(t0) * c1
        gap = 0.0
        for m in range(3):
            tip = a[k, m] + ell * (R0[k, m, 0] * u0 + R0[k, m, 1] * u1 + R0[k, m, 2] * u2)
            anchor = x[i + 4 + m] + R[m, 0] * b[k, 0] + R[m, 1] * b[k, 1] + R[m, 2] * b[k, 2]
            gap += (tip - anchor) ** 2
        out[24 + k] = math.sqrt(gap)


@njit
def body_rates(eta, eta_dot, out):
    """omega_U = W(eta) eta_dot, W = R^T E = [[1, 0, -sb], [0, ca, sa cb], [0, -sa, ca cb]]."""
    ca, sa = math.cos(eta[0]), math.sin(eta[0])
    cb, sb = math.cos(eta[1]), math.sin(eta[1])
    out[0] = eta_dot[0] - sb * eta_dot[2]
    out[1] = ca * eta_dot[1] + sa * cb * eta_dot[2]
    out[2] = -sa * eta_dot[1] + ca * cb * eta_dot[2]


# -- the command and the sensors' digitisation (commands.Trajectory, sensors) --------------
@njit
def sinusoid_reference(t, axes, amplitudes, omegas, phases, fade_in, home, out):
    """[q_d, qdot_d, qddot_d](t) (18) of home + e(t) sum_k A_k sin(w_k t + phi_k) u_k with
    the quintic fade-in e (commands.Trajectory without a pose table)."""
    o = np.zeros(6)
    do = np.zeros(6)
    ddo = np.zeros(6)
    for k in range(axes.size):
        s, c = math.sin(omegas[k] * t + phases[k]), math.cos(omegas[k] * t + phases[k])
        a, w = amplitudes[k], omegas[k]
        o[axes[k]] += a * s
        do[axes[k]] += a * w * c
        ddo[axes[k]] -= a * w * w * s
    e, de, dde = 1.0, 0.0, 0.0
    if fade_in > 0.0 and t < fade_in:
        x = min(max(t / fade_in, 0.0), 1.0)
        e = x**3 * (10.0 + x * (-15.0 + 6.0 * x))
        de = 30.0 * x**2 * (1.0 - x) ** 2 / fade_in
        dde = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / fade_in**2
    for i in range(6):
        out[i] = home[i] + e * o[i]
        out[6 + i] = de * o[i] + e * do[i]
        out[12 + i] = dde * o[i] + 2.0 * de * do[i] + e * ddo[i]


@njit
def digitise(value, noise, step, lo_code, hi_code, out):
    """``clip(round((value + noise) / step), lo_code, hi_code) * step`` (no-op rounding for
    ``step = 0``): an encoder or A/D reading (sensors.quantise)."""
    for i in range(value.size):
        v = value[i] + noise[i]
        if step > 0.0:
            out[i] = min(max(float(round(v / step)), lo_code), hi_code) * step
        else:
            out[i] = v


# -- the supervisor's detectors (supervisor.Supervisor._detect; speed7a's section) ---------
#: Rows of the supervisor's per-leg thresholds (``legs`` argument), and the scalars
#: (``limits``): supervisor.Supervisor builds both once.
SUP_STATIC, SUP_FROZEN_FORCE, SUP_FOLLOW_FORCE, SUP_ENVELOPE, SUP_COULOMB, SUP_VISCOUS = \
    range(6)
(SUP_MAX_INVALID, SUP_LO, SUP_HI, SUP_JUMP, SUP_FROZEN_SAMPLES, SUP_CLOSURE,
 SUP_MAX_FK, SUP_COAST_SAMPLES, SUP_SAT_SAMPLES, SUP_RESIDUAL_GAIN, SUP_FOLLOW_SAMPLES,
 SUP_SIGN_VELOCITY, SUP_PLATE_MASS) = range(13)
#: The nominal model's terms (``model`` argument): the legs' task-space inertia (6x6) and
#: weight (6) at home, the plate's inertia (3x3), the base and top points (6x3 each).
SUP_MODEL_SIZE = 36 + 6 + 9 + 18 + 18
#: Offsets in the supervisor's state (``layout`` argument, supervisor._SLICES' starts).
(SUPX_Z1, SUPX_Z2, SUPX_RUN, SUPX_INVALID, SUPX_FROZEN, SUPX_SAT, SUPX_RESIDUAL,
 SUPX_FOLLOW, SUPX_F_PREV, SUPX_Q_HIST, SUPX_HIST_SIZE, SUPX_FKFAIL, SUPX_COAST) = range(13)


@njit
def _supervisor_encoder_leg(x, z, i, layout, limits, legs, trips):
    """Leg ``i``'s encoder checks (codes 1-4) into ``trips[:, i]``, counters in ``x``."""
    z1, z2, run = layout[SUPX_Z1], layout[SUPX_Z2], layout[SUPX_RUN]
    inv, frz, fp = layout[SUPX_INVALID], layout[SUPX_FROZEN], layout[SUPX_F_PREV]
    finite = math.isfinite(z[i])
    x[inv + i] = 0.0 if finite else x[inv + i] + 1.0
    trips[0, i] = x[inv + i] >= limits[SUP_MAX_INVALID]
    trips[1, i] = finite and (z[i] < limits[SUP_LO] or z[i] > limits[SUP_HI])
    second = abs(z[i] - 2.0 * x[z1 + i] + x[z2 + i])
    trips[2, i] = finite and x[run + i] >= 2.0 and second > limits[SUP_JUMP]
    pushing = abs(x[fp + i] - legs[SUP_STATIC, i]) > legs[SUP_FROZEN_FORCE, i]
    same = finite and x[run + i] >= 1.0 and z[i] == x[z1 + i]
    x[frz + i] = x[frz + i] + 1.0 if (same and pushing) else 0.0
    trips[3, i] = x[frz + i] >= limits[SUP_FROZEN_SAMPLES]


@njit
def _supervisor_encoders(x, z, layout, limits, legs, trips):
    """The encoder detectors (codes 1-4): counters updated in ``x``, each one's legs in
    ``trips`` (4 x 6); then the readings' history. Returns the first code that trips."""
    for i in range(6):
        _supervisor_encoder_leg(x, z, i, layout, limits, legs, trips)
    for code in range(4):
        for i in range(6):
            if trips[code, i]:
                return code + 1
    z1, z2, run = layout[SUPX_Z1], layout[SUPX_Z2], layout[SUPX_RUN]
    for i in range(6):
        if math.isfinite(z[i]):
            x[z2 + i] = x[z1 + i]
            x[z1 + i] = z[i]
            x[run + i] = min(x[run + i] + 1.0, 2.0)
        else:
            x[run + i] = 0.0
    return 0


@njit
def _supervisor_estimate(x, z, q_hat, fk, reference, layout, limits, legs, blamed):
    """FK, coasting and the tracking envelope (codes 5-8); ``blamed`` set when one trips."""
    all_finite = True
    for i in range(6):
        all_finite = all_finite and math.isfinite(z[i])
        blamed[i] = True
    converged = fk[0] > 0.5
    fkfail, coast = layout[SUPX_FKFAIL], layout[SUPX_COAST]
    x[fkfail] = 0.0 if (converged or not all_finite) else x[fkfail] + 1.0
    x[coast] = 0.0 if converged else x[coast] + 1.0
    if (not converged and all_finite and math.isfinite(fk[2])
            and fk[2] > limits[SUP_CLOSURE]):
        return 5
    if x[fkfail] >= limits[SUP_MAX_FK]:
        return 6
    if x[coast] > limits[SUP_COAST_SAMPLES]:
        for i in range(6):
            blamed[i] = all_finite or not math.isfinite(z[i])
        return 7
    return _supervisor_envelope(q_hat, reference, legs)


@njit
def _supervisor_envelope(q_hat, reference, legs):
    """Code 8 when ``|q_hat - q_d|`` leaves the tracking envelope on an axis."""
    for i in range(6):
        if abs(q_hat[i] - reference[i]) > legs[SUP_ENVELOPE, i]:
            return 8
    return 0


@njit
def supervisor_force_residual(f, q, qdot, qddot, limits, legs, model, out):
    """supervisor.Supervisor.force_residual into ``out``; returns 1 when not finite (a
    singular or NaN Jacobian), 0 otherwise."""
    leg_inertia, leg_gravity = model[0:36].reshape((6, 6)), model[36:42]
    inertia = model[42:51].reshape((3, 3))
    a, b = model[51:69].reshape((6, 3)), model[69:87].reshape((6, 3))
    r, J = np.empty(6), np.empty((6, 6))
    ik_residual_jacobian(q, np.zeros(6), a, b, r, J, True)
    M0, C0, G0 = np.empty((6, 6)), np.empty((6, 6)), np.empty(6)
    plate_terms(limits[SUP_PLATE_MASS], inertia, q, qdot, M0, C0, G0)
    tau = np.empty(6)
    for i in range(6):
        s = G0[i] + leg_gravity[i]
        for j in range(6):
            s += (M0[i, j] + leg_inertia[i, j]) * qddot[j] + C0[i, j] * qdot[j]
        tau[i] = s
    legs_force = np.empty(6)
    if solve6(J.T.copy(), tau, legs_force):
        return 1
    inv_v = 1.0 / limits[SUP_SIGN_VELOCITY]
    for i in range(6):
        v = 0.0
        for j in range(6):
            v += J[i, j] * qdot[j]
        friction = -(legs[SUP_COULOMB, i] * math.tanh(v * inv_v) + legs[SUP_VISCOUS, i] * v)
        out[i] = f[i] + friction - legs_force[i]
        if not math.isfinite(out[i]):
            return 1
    return 0


@njit
def _supervisor_follow(x, q_hat, qdot_hat, qddot_hat, layout, limits, legs, model, blamed):
    """The averaged force residual and the cylinder-not-following detector (code 10)."""
    res, fol, fp = layout[SUPX_RESIDUAL], layout[SUPX_FOLLOW], layout[SUPX_F_PREV]
    raw = np.empty(6)
    if supervisor_force_residual(x[fp:fp + 6], q_hat, qdot_hat, qddot_hat, limits, legs,
                                 model, raw) == 0:
        gain = limits[SUP_RESIDUAL_GAIN]
        for i in range(6):
            x[res + i] += gain * (raw[i] - x[res + i])
    code = 0
    for i in range(6):
        x[fol + i] = x[fol + i] + 1.0 if abs(x[res + i]) > legs[SUP_FOLLOW_FORCE, i] else 0.0
        blamed[i] = x[fol + i] >= limits[SUP_FOLLOW_SAMPLES]
        if blamed[i]:
            code = 10
    return code


@njit
def supervisor_detect(x, z, q_hat, qdot_hat, qddot_hat, fk, reference, saturated, layout,
                      limits, legs, model, blamed):
    """One NORMAL sample of the supervisor's detectors, in place on its state ``x``
    (supervisor.Supervisor._detect, and the last good poses' history before it).
    Returns the first fault code that trips (0: none) and sets ``blamed`` (6 bools)."""
    hist, size = layout[SUPX_Q_HIST], layout[SUPX_HIST_SIZE]
    if _max_abs(q_hat) < math.inf:
        for i in range(size - 1, 5, -1):
            x[hist + i] = x[hist + i - 6]
        for i in range(6):
            x[hist + i] = q_hat[i]
    trips = np.zeros((4, 6), dtype=np.bool_)
    code = _supervisor_encoders(x, z, layout, limits, legs, trips)
    if code:
        for i in range(6):
            blamed[i] = trips[code - 1, i]
        return code
    code = _supervisor_estimate(x, z, q_hat, fk, reference, layout, limits, legs, blamed)
    if code:
        return code
    sat = layout[SUPX_SAT]
    for i in range(6):
        x[sat + i] = x[sat + i] + 1.0 if saturated[i] > 0.5 else 0.0
        blamed[i] = x[sat + i] > limits[SUP_SAT_SAMPLES]
        code = 9 if blamed[i] else code
    if code:
        return code
    return _supervisor_follow(x, q_hat, qdot_hat, qddot_hat, layout, limits, legs, model,
                              blamed)
