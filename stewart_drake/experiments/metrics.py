"""Figures of merit of a run, in the units of the paper's plots (mm, deg, %).

Tracking errors use the exact command ``q_d(t)`` at the logged times and, like the
estimation errors, saturation and FK failures, are measured from ``logging.metrics_start`` on
(after the command's fade-in); the loop-closure gap is the largest over the whole run.
``saturated_fraction`` counts cylinder-samples (a sample with two saturated cylinders of six
counts 2/6).
"""

import numpy as np

from stewart_drake.mechanism.geometry import AXES
from stewart_drake.mechanism.kinematics import inverse_kinematics
from stewart_drake.mechanism.rotations import body_angular_velocity

#: SI -> report units: mm for the translations, deg for the rotations.
TO_REPORT_UNITS = np.array([1e3, 1e3, 1e3, 180 / np.pi, 180 / np.pi, 180 / np.pi])


def per_dof_errors(error: np.ndarray) -> dict:
    """Max, RMS and mean of each DOF of ``error`` (samples x 6, SI) in mm and deg."""
    scaled = error * TO_REPORT_UNITS
    return {
        name: {
            "max": float(np.max(np.abs(scaled[:, i]))),
            "rms": float(np.sqrt(np.mean(scaled[:, i] ** 2))),
            "mean": float(np.mean(scaled[:, i])),
        }
        for i, name in enumerate(AXES)
    }


def tracking_error(logs: dict, trajectory) -> np.ndarray:
    """``q - q_d`` at every logged time (SI)."""
    return logs["pose"] - trajectory.evaluate(logs["time"])[0]


def summarize(logs: dict, trajectory, geometry, metrics_start: float) -> dict:
    """Max and RMS tracking and estimation errors, Fig. 5 and Fig. 6 checks, closure gap,
    saturation and FK failures, as a JSON-ready dict."""
    window = logs["time"] >= metrics_start
    if not np.any(window):
        return {"samples": 0}
    err = tracking_error(logs, trajectory)[window]
    est = (logs["q_hat"] - logs["pose"])[window]
    tracking = per_dof_errors(err)
    # Fig. 5: inverse kinematics of the estimate against the measured lengths.
    ik_error = (
        inverse_kinematics(geometry, logs["q_hat"][window]) - logs["measured_lengths"][window]
    )
    # Fig. 6: the estimate's body rates against the rate gyro (deg/s).
    omega_hat = body_angular_velocity(logs["q_hat"][window, 3:], logs["qdot_hat"][window, 3:])
    gyro_error = np.degrees(omega_hat - logs["gyro"][window])
    return {
        "samples": int(window.sum()),
        "window_s": [float(metrics_start), float(logs["time"][-1])],
        "max_translation_mm": max(tracking[d]["max"] for d in AXES[:3]),
        "max_rotation_deg": max(tracking[d]["max"] for d in AXES[3:]),
        "tracking": tracking,
        "estimation": per_dof_errors(est),
        "ik_of_estimate_vs_measured": {
            "max_mm": float(np.max(np.abs(ik_error)) * 1e3),
            "max_percent_of_home_length": float(
                np.max(np.abs(ik_error)) / geometry.home_length * 100
            ),
        },
        "angular_rate_vs_gyro_deg_s": {
            axis: {
                "max": float(np.max(np.abs(gyro_error[:, i]))),
                "rms": float(np.sqrt(np.mean(gyro_error[:, i] ** 2))),
            }
            for i, axis in enumerate(("roll", "pitch", "yaw"))
        },
        "max_closure_gap_mm": float(np.max(logs["closure_gap"]) * 1e3),
        "saturated_fraction": float(np.mean(logs["saturated"][window] > 0.5)),
        "max_force_n": float(np.max(np.abs(logs["force"][window]))),
        "fk_failures": int(np.sum(logs["fk_status"][window, 0] < 0.5)),
    }


#: A plate slower than this (m/s, deg/s) at the end of a run is at rest.
AT_REST_SPEED = 2e-3
AT_REST_RATE_DEG = 0.2


def final_state(logs: dict) -> dict:
    """Where the plate ended (the last logged row of the truth): pose (mm, deg), speed
    (mm/s), body rates (deg/s), the legs' lengths (mm), and whether it is at rest (slower
    than :data:`AT_REST_SPEED` and :data:`AT_REST_RATE_DEG`). Non-finite values become
    None (JSON has no NaN)."""
    if not len(logs.get("time", ())):
        return {}
    pose, velocity = logs["pose"][-1], logs["velocity"][-1]
    speed = float(np.linalg.norm(velocity[:3]))
    rate = float(np.degrees(np.max(np.abs(velocity[3:]))))
    finite = bool(np.isfinite(pose).all() and np.isfinite(velocity).all())

    def clean(values):
        return [float(v) if np.isfinite(v) else None for v in values]

    lengths = logs["leg_lengths"][-1] * 1e3
    return {
        "time_s": float(logs["time"][-1]),
        "pose": clean(pose * TO_REPORT_UNITS),
        "speed_mm_s": speed * 1e3 if finite else None,
        "rate_deg_s": rate if finite else None,
        "leg_lengths_mm": clean(lengths),
        "finite": finite,
        "at_rest": finite and speed < AT_REST_SPEED and rate < AT_REST_RATE_DEG,
    }
