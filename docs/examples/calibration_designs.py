"""The D-optimal design against random poses of the same number (docs/calibration.md, "Pose
selection"): the figures of that section, from the model alone (no simulation).

    python docs/examples/calibration_designs.py [--poses 30] [--random 20] [--draws 40]
    python docs/examples/calibration_designs.py --twin 0 1 2 3   # in the twin, random poses

For the paper's platform, the candidates of ``stewart-drake calibrate`` (2000 poses in the
box +/- 50 mm, +/- 12 deg, every leg 5 mm inside its stroke; seed 0), the laser tracker's
noise (10 um, 2 arc-seconds) and an encoder average over 133 samples: the D-optimal design's
and ``--random`` random designs' singular values, condition number and predicted standard
deviations; then, for one plant drawn from the robustness study's ranges (joints 0.2 mm,
zeros 50 um), ``--draws`` identifications from noisy synthetic measurements with each
design and the static pose error they leave over 200 test poses (the median of the draws'
maxima).

``--twin K ...``: samples K of ``diagrams/calibration.yaml`` calibrated in the twin with
random poses instead (the study's calibration of each sample otherwise: its settings and
instrument noise), then run under RNTC: the static pose error left and the max translation
error, to set beside the study's own (D-optimal) calibrations.
"""

import argparse
import math
import statistics

import numpy as np

from stewart_drake.experiments.calibration import CalibrationSettings
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.mechanism import calibration as cal
from stewart_drake.mechanism import calibration_design as pose_design


def static_error(truth, knowledge, poses):
    readings = cal.predicted_readings(truth, poses)
    error = cal.estimated_poses(knowledge, readings, poses) - poses
    return float(np.max(np.linalg.norm(error[:, :3], axis=1))) * 1e3


def random_poses_in_the_twin(samples) -> None:
    from stewart_drake.experiments.calibration import calibrate
    from stewart_drake.experiments.controller_registry import with_controller
    from stewart_drake.experiments.runner import run_scenario
    from stewart_drake.studies import load_study
    from stewart_drake.studies.calibration import sample_settings
    from stewart_drake.studies.sampling import draw_sample

    study = load_study("diagrams/calibration.yaml")
    print(
        "| sample | static error after (mm) | (deg) | condition number "
        "| RNTC max translation (mm) |"
    )
    print("| ---: | ---: | ---: | ---: | ---: |")
    for k in samples:
        settings = sample_settings(study, k)
        settings.design = "random"
        outcome = calibrate(draw_sample(study, k).scenario_for("RNTC"), settings)
        run = run_scenario(with_controller(outcome.calibrated, "RNTC"))
        after = outcome.report["truth"]["static_pose_error"]["after"]
        condition = outcome.report["identification"]["identifiability"]["condition_number"]
        print(
            f"| {k} | {after['translation_mm']['max']:.4f} | {after['rotation_deg']['max']:.5f} "
            f"| {condition:.0f} | {run.summary['max_translation_mm']:.4f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=30)
    parser.add_argument("--random", type=int, default=20)
    parser.add_argument("--draws", type=int, default=40)
    parser.add_argument("--twin", type=int, nargs="+", metavar="K")
    args = parser.parse_args()
    if args.twin:
        random_poses_in_the_twin(args.twin)
        return
    settings = CalibrationSettings(poses=args.poses)
    g = load_paper_scenario("four_axis").geometry
    known = cal.KinematicParameters.of_geometry(g)
    std = math.sqrt(2e-6**2 + 2.5e-6**2 / 12) / math.sqrt(133)
    rng = np.random.default_rng(settings.seed)
    candidates = pose_design.candidate_poses(g, settings.candidates, rng, settings.box)
    tests = pose_design.candidate_poses(g, settings.test_poses, rng, settings.box)
    chosen = pose_design.select_poses(known, candidates, args.poses, reading_std=std)
    randoms = [
        pose_design.select_poses(
            known, candidates, args.poses, reading_std=std, method="random", rng=rng
        )
        for _ in range(args.random)
    ]

    def row(d):
        a = d.identifiability
        cov = cal.pose_error_covariance(known, a.covariance, tests)
        pose_std = np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2)).max() * 1e3
        return (
            a.condition_number,
            a.singular_values[-1],
            math.sqrt(np.mean(a.std[:36] ** 2)) * 1e6,
            math.sqrt(np.mean(a.std[36:] ** 2)) * 1e6,
            pose_std,
        )

    print(
        "| design | condition number | smallest singular value | joint std RMS (um) | "
        "offset std RMS (um) | predicted pose std max (mm) |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    print("| D-optimal | " + " | ".join(f"{v:.3g}" for v in row(chosen)) + " |")
    table = np.array([row(d) for d in randoms])
    print(
        f"| random (median of {args.random}; range) | "
        + " | ".join(f"{np.median(c):.3g} ({c.min():.3g}-{c.max():.3g})" for c in table.T)
        + " |"
    )
    print(
        "\nsingular values, D-optimal:",
        np.array2string(chosen.identifiability.singular_values, precision=3),
    )
    print(
        "singular values, first random:",
        np.array2string(randoms[0].identifiability.singular_values, precision=3),
    )
    truth_rng = np.random.default_rng(2026)
    truth = cal.KinematicParameters(
        g.base_points + truth_rng.normal(0, 2e-4, (6, 3)),
        g.top_points + truth_rng.normal(0, 2e-4, (6, 3)),
        known.reference_lengths,
        truth_rng.normal(0, 5e-5, 6),
    )
    print(f"\nstatic pose error before calibration: {static_error(truth, known, tests):.3g} mm")
    for name, designs in (("D-optimal", [chosen]), ("random", randoms[:5])):
        errors = []
        for d in designs:
            exact = cal.predicted_readings(truth, d.poses)
            for _ in range(args.draws // len(designs)):
                data = cal.Measurements(
                    settings.instrument.draw(d.poses, rng),
                    exact + std * rng.standard_normal(exact.shape),
                    std,
                    settings.instrument,
                )
                errors.append(static_error(truth, cal.identify(data, known).parameters, tests))
        print(
            f"after, {name}: median over {len(errors)} identifications of the max static "
            f"error {statistics.median(errors):.3g} mm "
            f"(90 % below {np.percentile(errors, 90):.3g})"
        )


if __name__ == "__main__":
    main()
