"""The estimator's sample in numpy (paper Sec. 4; docs/paper.md, "The five steps"): the
oracle of :func:`stewart_drake.digital.estimator_kernel.estimator_step`."""

import math

import numpy as np

from oracles.kinematics import forward_kinematics


def estimator_step(estimator, x, z):
    """``(x_next, y)`` of one sample of ``estimator`` (a PoseEstimator: its trackers and
    configuration) from the state ``x`` and the readings ``z``."""
    cfg, g = estimator.config, estimator.geometry
    c = cfg.encoder_calibration
    z = g.home_length + (np.asarray(z, dtype=float) - g.home_length - c.zero_offsets) / (
        1.0 + np.asarray(c.scale_errors)
    )
    lengths = estimator.length_tracker.step(x[0:18].reshape(3, 6), z)
    pose = estimator.pose_tracker.predict(x[18:36].reshape(3, 6))
    last_good = x[36:42]
    converged, iterations, residual = False, 0, math.inf
    if np.isfinite(z).all():
        for guess in (pose[0], last_good):  # the prediction first, then the last pose
            result = forward_kinematics(
                g, lengths[0], guess, cfg.fk_tolerance, cfg.fk_max_iterations
            )
            iterations += result.iterations
            if result.converged:
                break
        converged, residual = result.converged, result.residual
    if converged:
        pose = estimator.pose_tracker.correct(pose, result.pose)
        last_good = result.pose
    x_next = np.concatenate([lengths.ravel(), pose.ravel(), last_good])
    y = np.concatenate(
        [
            lengths[0],
            lengths[1],
            pose[0],
            pose[1],
            pose[2],
            [1.0 if converged else 0.0, float(iterations), residual],
        ]
    )
    return x_next, y
