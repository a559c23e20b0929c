"""Kinematic calibration in the twin (docs/calibration.md): ``stewart-drake calibrate``.

:func:`calibrate` chooses the poses (D-optimal among workspace candidates,
:mod:`stewart_drake.mechanism.calibration_design`), drives the simulated platform through
them under the scenario's own closed loop (:func:`calibration_scenario`: a move-and-hold
command, :class:`~stewart_drake.digital.commands.Waypoints`; run by
:func:`~stewart_drake.experiments.runner.run_scenario`), lets it settle at each, "measures"
each pose with the instrument model (the plate's true pose averaged over the end of the
hold, plus one draw of the instrument's noise), averages the encoder readings the
estimator sees over the same samples, identifies the joint centres and the encoder offsets
(:func:`stewart_drake.mechanism.calibration.identify`) and returns the calibrated scenario
(:func:`calibrated_scenario`): what the controllers and the estimator know replaced by the
identified values, the plant's truth unchanged.

Because the twin knows the truth, the outcome also says how far the identified values are
from it and what pose error the estimate carries at rest before and after, over test poses
drawn in the same workspace (:func:`static_pose_errors`).
"""

import copy
import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from stewart_drake.digital.commands import CommandConfig
from stewart_drake.digital.estimator import EncoderCalibration
from stewart_drake.digital.trajectories import Waypoints
from stewart_drake.experiments.calibration_report import OUTPUT_FILES, RUN_FOLDER, write_report
from stewart_drake.experiments.results import (
    folder_lock,
    foreign_entries,
    publish,
    staging_folder,
)
from stewart_drake.experiments.scenarios import Scenario
from stewart_drake.experiments.uncertainty import UncertaintyConfig
from stewart_drake.framework.errors import ConfigurationError, require
from stewart_drake.mechanism import calibration as cal
from stewart_drake.mechanism import calibration_design as pose_design

KIND = "stewart_drake calibration"


@dataclass
class CalibrationSettings:
    """How a calibration is done (SI unless named otherwise; docs/calibration.md).

    ``poses``: how many are measured; ``design``: ``d-optimal`` or ``random`` among
    ``candidates`` poses drawn in the box ``home +/- translation_range`` (m, each axis) and
    ``+/- rotation_range_deg`` (each angle), every leg ``workspace_margin`` (m) inside its
    stroke; each pose reached by a move of ``move_time`` (s) and held ``hold_time`` (s), of
    which the last ``measure_time`` (s) is averaged; the instrument's noise per axis,
    ``position_std`` (m) and ``orientation_std_arcsec``; ``scale_errors``: identify the
    encoders' scale errors too; ``seed``: the candidates, the random design and the test
    poses; ``instrument_seed``: the instrument's noise; ``test_poses``: how many poses the
    pose error before and after is judged at."""

    poses: int = 30
    design: str = "d-optimal"
    candidates: int = 2000
    translation_range: float = 0.05
    rotation_range_deg: float = 12.0
    workspace_margin: float = 0.005
    move_time: float = 0.8
    hold_time: float = 0.8
    measure_time: float = 0.4
    position_std: float = 10e-6
    orientation_std_arcsec: float = 2.0
    scale_errors: bool = False
    seed: int = 0
    instrument_seed: int = 0
    test_poses: int = 200

    def validate(self) -> None:
        require(
            isinstance(self.poses, int) and 1 <= self.poses <= 1000,
            "--poses",
            self.poses,
            "an integer in [1, 1000]",
        )
        require(
            self.design in pose_design.DESIGNS,
            "--design",
            self.design,
            f"one of {list(pose_design.DESIGNS)}",
        )
        require(
            isinstance(self.candidates, int) and self.poses <= self.candidates <= 100_000,
            "calibration candidates",
            self.candidates,
            f"an integer in [poses = {self.poses}, 100000]",
        )
        require(
            0 < self.measure_time <= self.hold_time,
            "calibration measure_time",
            self.measure_time,
            f"(0, hold_time = {self.hold_time}] s",
        )
        require(
            math.isfinite(self.orientation_std_arcsec) and self.orientation_std_arcsec >= 0,
            "calibration orientation_std_arcsec",
            self.orientation_std_arcsec,
            ">= 0",
        )
        require(
            isinstance(self.seed, int) and self.seed >= 0, "--seed", self.seed, "an integer >= 0"
        )
        require(
            isinstance(self.test_poses, int) and self.test_poses >= 1,
            "calibration test_poses",
            self.test_poses,
            "an integer >= 1",
        )
        self.box, self.instrument  # building them checks their ranges

    @property
    def box(self) -> pose_design.CandidateBox:
        return pose_design.CandidateBox(
            self.translation_range, math.radians(self.rotation_range_deg), self.workspace_margin
        )

    @property
    def instrument(self) -> cal.InstrumentNoise:
        return cal.InstrumentNoise(self.position_std, self.orientation_std_arcsec * cal.ARCSECOND)

    @property
    def free(self) -> tuple:
        return cal.DEFAULT_FREE + (("scale_errors",) if self.scale_errors else ())

    def measured_samples(self, period: float) -> int:
        """The samples averaged per pose (the encoders' sample period ``period``)."""
        return max(1, int(round(self.measure_time / period)))


# -- what is known and what is true ----------------------------------------------------------
def known_parameters(scenario: Scenario) -> cal.KinematicParameters:
    """What the controllers and the estimator know: the geometry's joint centres (its known
    corrections included) and the estimator's encoder calibration."""
    known = scenario.estimator.encoder_calibration
    return cal.KinematicParameters.of_geometry(
        scenario.geometry, known.zero_offsets, known.scale_errors
    )


def true_parameters(scenario: Scenario) -> cal.KinematicParameters:
    """The plant's truth: its joint centres and its encoders (zero offset and bias
    together), homed to the geometry's home length as the length sensor is."""
    sensor = scenario.length_sensor
    return cal.KinematicParameters.of_geometry(
        scenario.plant_geometry,
        np.add(sensor.zero_offsets, sensor.biases),
        sensor.scale_errors,
    )


def reading_std(scenario: Scenario, samples: int) -> float:
    """The standard deviation (m) of one encoder's average over ``samples`` samples: its
    noise and its quantisation (a uniform error of one count, dithered by the noise)."""
    sensor = scenario.length_sensor
    return math.sqrt(sensor.noise_std**2 + sensor.resolution**2 / 12.0) / math.sqrt(samples)


# -- the scenarios ----------------------------------------------------------------------------
#: SI -> the command terms' units: mm for the translations, deg for the rotations.
_TO_TERM_UNITS = np.array([1e3, 1e3, 1e3, 180 / math.pi, 180 / math.pi, 180 / math.pi])


def move_and_hold(geometry, poses, move_time: float, hold_time: float) -> Waypoints:
    """A :class:`~stewart_drake.digital.trajectories.Waypoints` term from home to each of
    ``poses`` (N, 6, absolute, m and rad) in turn: a minimum-jerk move of ``move_time`` (C2),
    then ``hold_time`` at rest. Pose k is reached at ``k (move_time + hold_time) +
    move_time``; the term ends when the last hold does."""
    offsets = (np.asarray(poses, dtype=float) - geometry.home_pose) * _TO_TERM_UNITS
    times, points = [0.0], [[0.0] * 6]
    for offset in offsets:
        times += [times[-1] + move_time, times[-1] + move_time + hold_time]
        points += [offset.tolist(), offset.tolist()]
    if hold_time <= 0:  # no rest: each pose once
        times, points = times[::2], points[::2]
    return Waypoints(times=times, poses=points, profile="min_jerk")


def calibration_scenario(scenario: Scenario, poses, settings: CalibrationSettings) -> Scenario:
    """``scenario`` with a command that visits ``poses`` (N, 6) and holds each (validated:
    the command must stay inside the workspace of the known and of the plant's geometry).
    Faults, uncertainty and the run's bounds are left out; the supervisor stays on."""
    out = copy.deepcopy(scenario)
    waypoints = move_and_hold(scenario.geometry, poses, settings.move_time, settings.hold_time)
    out.name = f"{scenario.name}_calibration"[:100]
    out.description = (
        f"Kinematic calibration of {scenario.name!r}: {len(poses)} poses, moved to and held"
    )
    out.command = CommandConfig(terms=[waypoints])
    out.duration = waypoints.times[-1]
    out.logging.metrics_start = 0.0
    out.logging.save_html_replay = False
    out.faults = []
    out.bounds.enabled = False
    out.uncertainty = UncertaintyConfig()
    try:
        out.validate()
    except ConfigurationError as error:
        raise ConfigurationError(f"calibration poses: {error}") from None
    return out


def calibrated_scenario(scenario: Scenario, identified: cal.KinematicParameters) -> Scenario:
    """``scenario`` with the identified joint centres as the geometry's known corrections
    and the identified encoder calibration as the estimator's; ``plant.calibration`` is
    re-expressed against the new known geometry so that the plant's true joints stay where
    they were (``layout + corrections + errors`` unchanged)."""
    out = copy.deepcopy(scenario)
    g, errors = out.geometry, out.plant.calibration
    for points, corrections, plant_errors, layout in (
        (
            identified.base_points,
            "base_point_corrections",
            "base_point_errors",
            g.layout_base_points,
        ),
        (identified.top_points, "top_point_corrections", "top_point_errors", g.layout_top_points),
    ):
        total = np.asarray(getattr(g, corrections)) + np.asarray(getattr(errors, plant_errors))
        new = points - layout
        setattr(g, corrections, new.tolist())
        setattr(errors, plant_errors, (total - new).tolist())
    out.estimator.encoder_calibration = EncoderCalibration(
        zero_offsets=identified.zero_offsets.tolist(),
        scale_errors=identified.scale_errors.tolist(),
    )
    out.description = (scenario.description + " (kinematically calibrated)").strip()
    out.validate()
    return out


# -- measuring --------------------------------------------------------------------------------
@dataclass
class PoseMeasurements:
    """What the calibration run gives per pose: the true pose and the readings averaged
    over the measuring window, the instrument's measurement, and how still the plate was
    (peak-to-peak over the window: translation m, rotation rad)."""

    true_poses: np.ndarray
    readings: np.ndarray
    measured_poses: np.ndarray
    samples: int
    motion_translation: np.ndarray
    motion_rotation: np.ndarray


def measure(logs: dict, count: int, settings: CalibrationSettings, rng) -> PoseMeasurements:
    """Average each pose's window (the last ``measure_time`` of its hold) of the logged
    true pose and encoder readings; the instrument measures the average pose."""
    period = settings.move_time + settings.hold_time
    t = logs["time"]
    true, readings, motion_t, motion_r, samples = [], [], [], [], []
    for k in range(count):
        end = (k + 1) * period
        window = (t >= end - settings.measure_time - 1e-9) & (t < end - 1e-9)
        require(
            int(window.sum()) > 0,
            "calibration run",
            f"no logged sample in the window of pose {k + 1}",
            "a complete run",
        )
        pose = logs["pose"][window]
        true.append(pose.mean(axis=0))
        readings.append(logs["encoder_readings"][window].mean(axis=0))
        spread = np.ptp(pose, axis=0)
        motion_t.append(float(np.linalg.norm(spread[:3])))
        motion_r.append(float(np.linalg.norm(spread[3:])))
        samples.append(int(window.sum()))
    true = np.array(true)
    return PoseMeasurements(
        true,
        np.array(readings),
        settings.instrument.draw(true, rng),
        int(min(samples)),
        np.array(motion_t),
        np.array(motion_r),
    )


def static_pose_errors(
    truth: cal.KinematicParameters, knowledge: cal.KinematicParameters, poses
) -> np.ndarray:
    """(N, 2): at each pose, what an estimator knowing ``knowledge`` makes of the plant's
    exact readings: translation (m) and rotation (rad, of the Euler angles) error norms."""
    readings = cal.predicted_readings(truth, poses)
    error = cal.estimated_poses(knowledge, readings, poses) - poses
    return np.column_stack(
        [np.linalg.norm(error[:, :3], axis=1), np.linalg.norm(error[:, 3:], axis=1)]
    )


def pose_error_stats(errors: np.ndarray) -> dict:
    """``{translation_mm: {rms, max}, rotation_deg: {rms, max}}`` of (N, 2) error norms."""
    out = {}
    for column, (name, scale) in enumerate(
        (("translation_mm", 1e3), ("rotation_deg", 180 / math.pi))
    ):
        values = errors[:, column] * scale
        out[name] = {"rms": float(np.sqrt(np.mean(values**2))), "max": float(np.max(values))}
    return out


def predicted_pose_std(identified: cal.KinematicParameters, covariance, poses, free) -> dict:
    """The pose error the parameters' covariance predicts at ``poses``: per pose the
    square root of the trace of its translation (mm) and rotation (deg) blocks; RMS and max."""
    cov = cal.pose_error_covariance(identified, covariance, poses, free)
    values = np.column_stack(
        [
            np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2)),
            np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2)),
        ]
    )
    return pose_error_stats(values)


# -- the whole procedure ---------------------------------------------------------------------
@dataclass
class CalibrationOutcome:
    """What :func:`calibrate` did: the calibrated scenario, the identification, the designs
    (chosen and its random reference) and the report's numbers (``report``)."""

    scenario: Scenario
    calibrated: Scenario
    result: cal.IdentificationResult
    design: pose_design.Design
    random_design: pose_design.Design
    measurements: PoseMeasurements
    report: dict = field(default_factory=dict)
    out_dir: Path | None = None


class CalibrationRunError(RuntimeError):
    """The calibration run did not complete: its ``status`` and ``message``."""

    def __init__(self, status: str, message: str):
        super().__init__(f"the calibration run {status}: {message}")
        self.status, self.message = status, message


def choose_poses(scenario: Scenario, settings: CalibrationSettings, rng, poses=None):
    """``(design, random design, test poses)``: the poses to measure (``poses`` given: those,
    each checked to lie in the workspace), the random reference of the same number and the
    test poses, all drawn among workspace candidates of the known geometry."""
    known = known_parameters(scenario)
    std = reading_std(scenario, settings.measured_samples(scenario.length_sensor.period))
    candidates = pose_design.candidate_poses(
        scenario.geometry, settings.candidates, rng, settings.box
    )
    tests = pose_design.candidate_poses(scenario.geometry, settings.test_poses, rng, settings.box)
    reference = pose_design.select_poses(
        known,
        candidates,
        settings.poses,
        reading_std=std,
        instrument=settings.instrument,
        free=settings.free,
        method="random",
        rng=rng,
    )
    if poses is not None:
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        require(poses.shape[1:] == (6,), "calibration poses", poses.shape, "(N, 6) poses")
        inside = pose_design.in_workspace(scenario.geometry, poses, settings.workspace_margin)
        if not inside.all():
            k = int(np.flatnonzero(~inside)[0])
            require(
                False,
                f"calibration pose {k + 1}",
                np.round(poses[k], 6).tolist(),
                f"a pose with every leg at least {settings.workspace_margin * 1e3:g} mm inside "
                "the stroke, the platform's Jacobian well conditioned",
            )
        chosen = pose_design.design_of(
            known, poses, reading_std=std, instrument=settings.instrument, free=settings.free
        )
    elif settings.design == "random":
        chosen = reference
    else:
        chosen = pose_design.select_poses(
            known,
            candidates,
            settings.poses,
            reading_std=std,
            instrument=settings.instrument,
            free=settings.free,
        )
    return chosen, reference, tests


def calibrate(
    scenario: Scenario,
    settings: CalibrationSettings | None = None,
    out_dir=None,
    *,
    poses=None,
    progress=None,
) -> CalibrationOutcome:
    """Calibrate ``scenario``'s platform in the twin (see the module docstring).

    Everything is checked before the run (ConfigurationError, one line): the settings,
    the poses (too few, outside the workspace, a singular design), the run's scenario and
    ``out_dir`` (new, empty or an earlier calibration's). ``poses`` (N, 6): measure these
    instead of a designed set. ``progress(t, duration)``: the run's progress. With
    ``out_dir``, writes :data:`OUTPUT_FILES` and the run's folder ``run/`` there,
    atomically. A run that does not complete raises :class:`CalibrationRunError`
    (``out_dir`` untouched)."""
    settings = settings or CalibrationSettings()
    settings.validate()
    scenario.validate()
    if out_dir is not None:
        out_dir = check_calibration_folder(out_dir)
    start = time.perf_counter()
    rng = np.random.default_rng(settings.seed)
    chosen, reference, tests = choose_poses(scenario, settings, rng, poses)
    order = pose_design.travel_order(chosen.poses, scenario.geometry.home_pose)
    plan = calibration_scenario(scenario, chosen.poses[order], settings)
    if out_dir is None:
        return _calibrate(
            scenario, settings, chosen, reference, tests, order, plan, None, progress, start
        )
    with folder_lock(out_dir):
        staged = staging_folder(out_dir)
        try:
            outcome = _calibrate(
                scenario, settings, chosen, reference, tests, order, plan, staged, progress, start
            )
            write_report(outcome, staged)
            publish(staged, out_dir)
        finally:
            shutil.rmtree(staged, ignore_errors=True)
    outcome.out_dir = out_dir
    return outcome


def _calibrate(scenario, settings, chosen, reference, tests, order, plan, staged, progress, start):
    from stewart_drake.experiments.runner import run_scenario

    run = run_scenario(plan, None if staged is None else staged / RUN_FOLDER, progress=progress)
    if run.status != "completed":
        raise CalibrationRunError(run.status, run.message)
    rng = np.random.default_rng([settings.instrument_seed, 1])  # the instrument's own draws
    measured = measure(run.logs, len(order), settings, rng)
    data = cal.Measurements(
        measured.measured_poses,
        measured.readings,
        reading_std(scenario, measured.samples),
        settings.instrument,
    )
    known = known_parameters(scenario)
    result = cal.identify(data, known, settings.free)
    calibrated = calibrated_scenario(scenario, result.parameters)
    outcome = CalibrationOutcome(scenario, calibrated, result, chosen, reference, measured)
    outcome.report = summarize(outcome, settings, tests, run, time.perf_counter() - start)
    return outcome


def summarize(outcome: CalibrationOutcome, settings, tests, run, wall: float) -> dict:
    """The report's numbers (JSON-ready; see docs/calibration.md)."""
    scenario, result = outcome.scenario, outcome.result
    truth, known, identified = (
        true_parameters(scenario),
        known_parameters(scenario),
        result.parameters,
    )
    free = settings.free
    error = identified.vector(free) - truth.vector(free)
    labels = result.identifiability.labels
    joints = np.array([label[0] in "ab" for label in labels])
    offsets = np.array([label.startswith("o") for label in labels])
    chosen_std = predicted_pose_std(identified, result.covariance, tests, free)
    designs = {}
    for name, d in (("chosen", outcome.design), ("random", outcome.random_design)):
        a = d.identifiability
        designs[name] = {
            **d.summary(),
            "predicted_std": _block_std(a.std, labels),
            "predicted_pose_std": predicted_pose_std(known, a.covariance, tests, free),
        }
    measured = outcome.measurements
    return {
        "kind": KIND,
        "scenario": scenario.name,
        "settings": asdict(settings),
        "free": list(free),
        "design": designs,
        "run": {
            "status": run.status,
            "simulated_time_s": float(run.simulated_time),
            "wall_time_s": float(run.wall_time),
            "samples_per_pose": measured.samples,
            "max_motion_in_window_um": float(np.max(measured.motion_translation) * 1e6),
            "max_rotation_in_window_arcsec": float(
                np.max(measured.motion_rotation) / cal.ARCSECOND
            ),
        },
        "identification": result.summary(),
        "predicted_std": _block_std(result.std, labels),
        "predicted_pose_std": chosen_std,
        "truth": {
            "joint_error_um": _rms_max(error[joints] * 1e6),
            "offset_error_um": _rms_max(error[offsets] * 1e6),
            "normalised_error": float(error @ np.linalg.solve(result.covariance, error)),
            "parameters": len(error),
            "static_pose_error": {
                "before": pose_error_stats(static_pose_errors(truth, known, tests)),
                "after": pose_error_stats(static_pose_errors(truth, identified, tests)),
            },
            "test_poses": len(tests),
        },
        "wall_time_s": wall,
    }


def _rms_max(values) -> dict:
    values = np.asarray(values, dtype=float)
    return {"rms": float(np.sqrt(np.mean(values**2))), "max": float(np.max(np.abs(values)))}


def _block_std(std, labels) -> dict:
    """The predicted standard deviations by kind: joints and offsets (um), scales."""
    std = np.asarray(std)
    kinds = {"joint_um": "ab", "offset_um": "o", "scale": "s"}
    out = {}
    for name, letters in kinds.items():
        keep = np.array([label[0] in letters for label in labels])
        if keep.any():
            scale = 1e6 if name.endswith("_um") else 1.0
            out[name] = _rms_max(std[keep] * scale)
    return out


# -- the output folder -----------------------------------------------------------------------
def check_calibration_folder(out_dir, option: str = "--out") -> Path:
    """Refuse, before the run, an ``out_dir`` that is a file or holds anything but an
    earlier calibration's files (naming them)."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigurationError(f"{option} = {str(out_dir)!r} is invalid: this path is a file")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        try:
            manifest = json.loads((out_dir / "calibration.json").read_text())
        except (OSError, ValueError):
            manifest = {}
        if manifest.get("kind") != KIND:
            raise ConfigurationError(
                f"{option} = {str(out_dir)!r} is invalid: it is not empty and holds no "
                "calibration.json of an earlier calibration (choose a new folder)"
            )
        own = set(manifest.get("files", OUTPUT_FILES)) | {RUN_FOLDER}
        foreign = sorted(
            p.name for p in out_dir.iterdir() if p.name not in own and not p.name.startswith(".")
        )
        foreign += [f"{RUN_FOLDER}/{e}" for e in foreign_entries(out_dir / RUN_FOLDER)]
        if foreign:
            raise ConfigurationError(
                f"{option} = {str(out_dir)!r} is invalid: it holds files that no calibration "
                f"wrote: {', '.join(foreign[:5])}"
            )
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    return out_dir


#: Header of a file of poses to measure (m, rad): the pose table's columns without ``t``.
POSE_FILE_HEADER = ("x", "y", "z", "roll", "pitch", "yaw")


def load_poses(path) -> np.ndarray:
    """The poses (N, 6) of a CSV file with the header ``x,y,z,roll,pitch,yaw`` (absolute
    poses in L, m and rad); any problem raises ConfigurationError naming the file."""
    path = Path(path)
    require(path.is_file(), "--pose-file", str(path), "an existing CSV file")
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    header = tuple(cell.strip() for cell in lines[0].split(",")) if lines else ()
    require(header == POSE_FILE_HEADER, f"{path}:1 header", lines[:1], ",".join(POSE_FILE_HEADER))
    try:
        poses = np.array([[float(v) for v in line.split(",")] for line in lines[1:]], dtype=float)
    except ValueError:
        raise ConfigurationError(
            f"--pose-file {str(path)!r} is invalid: allowed numbers only"
        ) from None
    require(
        poses.ndim == 2 and poses.shape[1:] == (6,) and bool(np.all(np.isfinite(poses))),
        f"--pose-file {str(path)!r}",
        f"{len(poses)} rows",
        "rows of 6 finite numbers",
    )
    return poses
