"""Speed of kinematic calibration (docs/calibration.md): the identification alone for N = 30,
60 and 120 poses, the D-optimal design, and a whole ``calibrate`` run in the twin.

    python benchmarks/calibration_benchmark.py --json [--repeats 5] [--no-run]

Identification: synthetic measurements of a plant drawn from the robustness study's ranges
(joints 0.2 mm, zeros 50 um) at random workspace poses, with the laser tracker's noise;
``identify`` (two weight passes of Levenberg-Marquardt, the covariance and the SVD at the
start and at the solution) timed ``--repeats`` times, the median kept (and the least-squares
evaluations). Design: ``select_poses`` of 30 among 2000 candidates (greedy and exchanges).
The whole run: ``calibrate`` of the four-axis scenario on such a plant with 30 poses
(0.8 s moves, 0.8 s holds: 48 s simulated), one call after a first that compiled the
kernels, its wall time split into the closed-loop run and the rest. The machine is shared:
each figure is a median or a single run, as stated, not a best case. The identification's
small matrix products and SVDs lose much to OpenBLAS's threads on a loaded machine; run with
``OPENBLAS_NUM_THREADS=1`` to see the single-threaded time (``blas_threads`` says which).
"""

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stewart_drake.mechanism import calibration as cal  # noqa: E402
from stewart_drake.mechanism import calibration_design as pose_design  # noqa: E402
from stewart_drake.mechanism.geometry import PlatformGeometry  # noqa: E402

READING_STD = 0.2e-6  # m: a hold's average of the encoders (2 um noise, 2.5 um counts)


def identification_times(counts, repeats: int) -> dict:
    geometry = PlatformGeometry()
    rng = np.random.default_rng(1)
    known = cal.KinematicParameters.of_geometry(geometry)
    truth = cal.KinematicParameters(
        geometry.base_points + rng.normal(0, 2e-4, (6, 3)),
        geometry.top_points + rng.normal(0, 2e-4, (6, 3)),
        known.reference_lengths,
        rng.normal(0, 5e-5, 6),
    )
    candidates = pose_design.candidate_poses(geometry, 2000, rng)
    out = {}
    for n in counts:
        q = candidates[:n]
        exact = cal.predicted_readings(truth, q)
        seconds, evaluations = [], []
        for _ in range(repeats):
            data = cal.Measurements(cal.InstrumentNoise().draw(q, rng), exact, READING_STD)
            start = time.perf_counter()
            result = cal.identify(data, known)
            seconds.append(time.perf_counter() - start)
            evaluations.append(result.evaluations)
        out[str(n)] = {
            "median_s": statistics.median(seconds),
            "min_s": min(seconds),
            "evaluations": int(statistics.median(evaluations)),
            "parameters": len(known.vector()),
        }
    start = time.perf_counter()
    pose_design.select_poses(known, candidates, 30, reading_std=READING_STD)
    out["design_30_of_2000_s"] = time.perf_counter() - start
    return out


def calibrate_time() -> dict:
    from stewart_drake.experiments.calibration import CalibrationSettings, calibrate
    from stewart_drake.experiments.scenarios import load_paper_scenario

    rng = np.random.default_rng(2)
    scenario = load_paper_scenario("four_axis")
    scenario.plant.calibration.base_point_errors = rng.normal(0, 2e-4, (6, 3)).tolist()
    scenario.plant.calibration.top_point_errors = rng.normal(0, 2e-4, (6, 3)).tolist()
    scenario.length_sensor.zero_offsets = rng.normal(0, 5e-5, 6).tolist()
    calibrate(
        scenario, CalibrationSettings(poses=8, move_time=0.3, hold_time=0.3, measure_time=0.1)
    )
    start = time.perf_counter()
    outcome = calibrate(scenario, CalibrationSettings(poses=30))
    wall = time.perf_counter() - start
    run = outcome.report["run"]
    return {
        "poses": 30,
        "simulated_s": run["simulated_time_s"],
        "wall_s": wall,
        "closed_loop_run_s": run["wall_time_s"],
        "design_identification_and_report_s": wall - run["wall_time_s"],
        "realtime_factor": run["simulated_time_s"] / run["wall_time_s"],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-run", action="store_true", help="skip the whole calibrate run")
    args = parser.parse_args(argv)
    result = {
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
        "identification": identification_times((30, 60, 120), args.repeats),
    }
    if not args.no_run:
        result["calibrate"] = calibrate_time()
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
