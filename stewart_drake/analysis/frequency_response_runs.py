"""The closed loop's frequency responses measured by simulation (docs/frequency_response.md).

Per task axis and controller, two runs of the whole closed loop
(:func:`stewart_drake.experiments.closed_loop.build_closed_loop`: the rig and the
controller stack, every stage at its 3 ms), each a periodic multisine of stated small
amplitude around an operating point, the other axes held there:

- ``reference``: the multisine on the axis's reference ``q_d`` (the command,
  :func:`stewart_drake.digital.commands.excitation_command`). It gives the **complementary
  sensitivity** ``q / q_d`` (reference -> true pose) and the **estimator's response**
  ``q_hat / q`` (true -> estimated pose, through the reference:
  :func:`.frequency_response.estimate_through_reference`);
- ``wrench``: the reference held, the multisine as an external force (x, y, z, N) or
  torque (roll, pitch, yaw, N m) on the plate (the rig's ``plate_wrench`` input, world
  frame, at the plate's origin), held over each 3 ms sample. It gives the **compliance**
  ``q / w`` (m/N, rad/(N m)).

Each run starts at rest at the operating point; the multisine fades in over ``taper``,
``settle_periods`` whole periods let the loop reach its periodic steady state, and the
next ``periods`` periods are analysed (:mod:`.frequency_response`). Each run is one task on
the Dask runner (:mod:`stewart_drake.experiments.batch`), or run in this process.

The estimate is the loop's best linear approximation at the amplitude used: friction,
saturation and the robust term are not linear, and another amplitude may give another
response. The amplitude, the operating point, the band and the coherence threshold are
part of every result.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
import uuid
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from stewart_drake.analysis.frequency_response import (
    COHERENCE_THRESHOLD,
    FrequencyResponse,
    estimate_response,
    estimate_through_reference,
    period_samples,
)
from stewart_drake.digital.commands import CommandConfig, excitation_command, trajectory
from stewart_drake.digital.gains import PAPER_CONTROLLERS
from stewart_drake.digital.trajectories import SI_PER_UNIT, Multisine, Offset, TermSignal
from stewart_drake.experiments.batch import StopRequest, dask_client, run_tasks
from stewart_drake.experiments.closed_loop import build_closed_loop
from stewart_drake.experiments.controller_registry import with_controller
from stewart_drake.experiments.numerics import NonFiniteMonitor
from stewart_drake.experiments.rig import PLATE_WRENCH
from stewart_drake.experiments.runner import PROGRESS_INTERVAL, supervisor_tripped
from stewart_drake.experiments.scenarios import Scenario, dump_scenario, load_scenario
from stewart_drake.framework.errors import require
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.plate_wrench import WRENCH_COMPONENTS
from stewart_drake.mechanism.geometry import AXES

#: The runs: the input each excites.
INPUT_KINDS = ("reference", "wrench")
#: SI units of the task axes (the pose) and of the wrench component that drives each.
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
WRENCH_UNITS = tuple(unit for _, unit in WRENCH_COMPONENTS)
#: The report's units of the pose and of each axis's amplitudes (mm, deg; N, N m).
REPORT_UNITS = ("mm", "mm", "mm", "deg", "deg", "deg")


@dataclass(frozen=True)
class Transfer:
    """One measured response: its name, the run that excites it, what goes in and out."""

    name: str
    kind: str
    label: str
    has_bandwidth: bool  # its unity is 0 dB: the -3 dB bandwidth means something

    def units(self, axis: int) -> tuple[str, str]:
        """(input unit, output unit) on task axis ``axis`` (SI)."""
        pose = POSE_UNITS[axis]
        return (WRENCH_UNITS[axis], pose) if self.kind == "wrench" else (pose, pose)


TRANSFERS = (
    Transfer("complementary_sensitivity", "reference", "reference q_d -> true pose q", True),
    Transfer("compliance", "wrench", "plate wrench -> true pose q", False),
    Transfer("estimator", "reference", "true pose q -> estimated pose q_hat", True),
)
TRANSFER_BY_NAME = {t.name: t for t in TRANSFERS}


#: The largest peaks a plan accepts, (translation mm, rotation deg) on the reference and
#: (force N, torque N m) on the plate: a frequency response is a small-signal measurement
#: around the operating point (a 20 mm, 5 deg peak is a tenth of the four-axis scenario's
#: travel; 1000 N is well under the cylinders' 2670 N).
MAX_AMPLITUDE = (20.0, 5.0)
MAX_WRENCH_AMPLITUDE = (1000.0, 100.0)


def _small_pair(value, name: str, units: tuple[str, str], highest) -> tuple[float, float]:
    ok = (
        isinstance(value, (tuple, list))
        and len(value) == 2
        and all(
            isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= top
            for v, top in zip(value, highest)
        )
    )
    allowed = ", ".join(f"(0, {top:g}] {unit}" for top, unit in zip(highest, units))
    require(ok, name, list(value) if isinstance(value, tuple) else value, f"two peaks: {allowed}")
    return float(value[0]), float(value[1])


@dataclass(frozen=True)
class ExcitationPlan:
    """How every run is excited and analysed (the stated assumptions of a result).

    ``band`` (Hz): ``lines`` log-spaced lines inside it, each rounded to a whole multiple
    of ``1 / period`` (fewer when they crowd at the low end), plus ``phase_frequency``
    when it is such a multiple inside the band; ``period`` (s) is a whole number of 3 ms
    samples. A run holds ``realizations`` multisines on these lines one after the other,
    each with its own random phases (``seed``): each fades in over ``taper`` s (the one
    before fading out meanwhile: the two quintic windows add up to one), then ``settle`` s
    let the loop reach its periodic steady state, then ``periods`` whole periods are
    analysed. The spectra pool the analysed periods of every realization, so that the
    loop's nonlinear distortion (friction, saturation), which a single periodic multisine
    would repeat exactly each period, varies between realizations and lowers the coherence
    where it matters; the H1 estimate is then the best linear approximation (Pintelon and
    Schoukens 2012).

    ``amplitude``: the largest peak of the realizations on the reference (mm for x, y, z;
    deg for roll, pitch, yaw), ``wrench_amplitude`` as a force (N) or a torque (N m). The
    lines have one amplitude up to ``corner_frequency`` (Hz) and fall as its ratio to the
    line's frequency above (a constant velocity: the inertial forces of the highest lines
    stay well below the cylinders' 2670 N, the lowest lines large enough to move the
    rods through their friction); every realization has the same amplitudes.
    """

    band: tuple[float, float] = (0.3, 150.0)
    lines: int = 30
    corner_frequency: float = 5.0
    period: float = 3.0
    periods: int = 1
    realizations: int = 4
    settle: float = 0.5
    taper: float = 0.5
    amplitude: tuple[float, float] = (5.0, 1.5)
    wrench_amplitude: tuple[float, float] = (100.0, 10.0)
    coherence_threshold: float = COHERENCE_THRESHOLD
    phase_frequency: float = 1.0
    seed: int = 0

    def validate(self) -> None:
        period_samples(self.period, SAMPLE_PERIOD)
        band_ok = isinstance(self.band, (tuple, list)) and len(self.band) == 2
        require(band_ok, "band", self.band, "two frequencies LOW < HIGH, Hz")
        low, high = (float(v) for v in self.band)
        nyquist = 0.5 / SAMPLE_PERIOD
        require(
            1.0 / self.period <= high and 0 < low < high < nyquist,
            "band",
            list(self.band),
            f"0 < low < high < {nyquist:.1f} Hz (the 3 ms loop's Nyquist frequency), holding a "
            f"whole multiple of 1 / period = {1.0 / self.period:.4g} Hz",
        )
        for name, lowest, highest in (
            ("lines", 1, 200),
            ("periods", 1, 100),
            ("realizations", 1, 100),
        ):
            value = getattr(self, name)
            require(
                isinstance(value, int) and lowest <= value <= highest,
                name,
                value,
                f"an integer in [{lowest}, {highest}]",
            )
        require(
            self.periods * self.realizations >= 2,
            "periods x realizations",
            self.periods * self.realizations,
            ">= 2 (the coherence needs two analysed periods at least)",
        )
        require(
            math.isfinite(self.taper) and 0 < self.taper <= self.period,
            "taper",
            self.taper,
            f"(0, period = {self.period:g}] s",
        )
        require(math.isfinite(self.settle) and self.settle >= 0, "settle", self.settle, ">= 0 s")
        require(
            math.isfinite(self.corner_frequency) and self.corner_frequency > 0,
            "corner frequency",
            self.corner_frequency,
            "> 0 Hz",
        )
        _small_pair(self.amplitude, "amplitude", ("mm", "deg"), MAX_AMPLITUDE)
        _small_pair(self.wrench_amplitude, "wrench amplitude", ("N", "N m"), MAX_WRENCH_AMPLITUDE)
        require(
            0 < self.coherence_threshold < 1,
            "coherence threshold",
            self.coherence_threshold,
            "(0, 1)",
        )

    @property
    def block(self) -> float:
        """One realization's time: its fade-in, the settling and the analysed periods (s)."""
        return self.taper + self.settle + self.periods * self.period

    @property
    def duration(self) -> float:
        """The run's length (s)."""
        return self.realizations * self.block

    def analysis_windows(self) -> list[tuple[float, float]]:
        """The analysed stretch of each realization, ``(start, end)`` in s."""
        lead = self.taper + self.settle
        return [
            (m * self.block + lead, m * self.block + lead + self.periods * self.period)
            for m in range(self.realizations)
        ]

    def frequencies(self) -> np.ndarray:
        """The excited lines (Hz)."""
        lines = Multisine.over_band(
            "x", 1.0, tuple(self.band), count=self.lines, period=self.period
        ).frequencies
        k = self.phase_frequency * self.period
        if self.band[0] <= self.phase_frequency <= self.band[1] and abs(k - round(k)) < 1e-9:
            lines = sorted(set(lines) | {round(k) / self.period})
        return np.asarray(lines, dtype=float)

    def weights(self) -> np.ndarray:
        """Each line's amplitude relative to the lowest line's: 1 up to the corner
        frequency, ``corner / f`` above."""
        return np.minimum(1.0, self.corner_frequency / self.frequencies())

    def phases(self, realization: int) -> list[float]:
        """The random phases (deg, uniform) of one realization."""
        rng = np.random.default_rng([self.seed, realization])
        return [float(p) for p in rng.uniform(0.0, 360.0, self.frequencies().size)]

    def multisines(self, axis: str, peak: float) -> list[Multisine]:
        """The realizations on ``axis``, one after the other, each line's amplitude such
        that the largest peak is ``peak`` (in the amplitude's unit); the last one fades out
        after the run's end."""
        f = [float(v) for v in self.frequencies()]
        weights = [float(w) for w in self.weights()]

        def realization(m: int, amplitude: float) -> Multisine:
            return Multisine(
                axis,
                amplitude,
                f,
                phases=self.phases(m),
                start=m * self.block,
                duration=self.block + self.taper,
                taper=self.taper,
                weights=weights,
            )

        crest = max(realization(m, 1.0).peak() for m in range(self.realizations))
        return [realization(m, peak / crest) for m in range(self.realizations)]

    def peak(self, axis: int, kind: str) -> float:
        """The multisines' peak on ``axis`` for a run of ``kind`` (mm, deg, N or N m)."""
        pair = self.wrench_amplitude if kind == "wrench" else self.amplitude
        return pair[0] if axis < 3 else pair[1]

    def describe(self) -> dict:
        """The plan as JSON-ready assumptions."""
        return {
            "band_hz": list(self.band),
            "excited_lines_hz": self.frequencies().tolist(),
            "line_spacing_hz": 1.0 / self.period,
            "amplitude_spectrum": f"flat up to {self.corner_frequency:g} Hz, falling as "
            "1 / f above (a constant velocity)",
            "line_weights": self.weights().tolist(),
            "period_s": self.period,
            "realizations": self.realizations,
            "analysed_periods_per_realization": self.periods,
            "settle_s": self.settle,
            "taper_s": self.taper,
            "run_duration_s": self.duration,
            "reference_peak": {
                "translation_mm": self.amplitude[0],
                "rotation_deg": self.amplitude[1],
            },
            "wrench_peak": {
                "force_n": self.wrench_amplitude[0],
                "torque_nm": self.wrench_amplitude[1],
            },
            "phases": f"uniform random per realization, seed {self.seed}",
            "coherence_threshold": self.coherence_threshold,
            "phase_frequency_hz": self.phase_frequency,
            "sample_period_s": SAMPLE_PERIOD,
        }


def signal_values(signals, t) -> np.ndarray:
    """The sum of ``signals`` (:class:`~stewart_drake.digital.trajectories.TermSignal`,
    the first of their three outputs) at the times ``t``: (N, 6)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    return sum((s.evaluate(t)[0] for s in signals), np.zeros((t.size, 6)))


class SampledExcitation(LeafSystem):
    """A source of the sum of ``signals`` (:func:`signal_values`), sampled every
    ``period`` at ``offset + k period`` (the value at ``t_k + lead``) and held: output
    ``value`` (6). Its output changes only at the samples, so what it drives is
    recomputed once per sample."""

    def __init__(self, signals, period: float = SAMPLE_PERIOD, offset=0.0, lead=0.0):
        super().__init__()
        self._signals, self._lead = tuple(signals), float(lead)
        state = self.DeclareDiscreteState(BasicVector(signal_values(self._signals, 0.0)[0]))
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), float(offset), self._sample)
        self.DeclareStateOutputPort("value", state)

    def _sample(self, context, discrete_state) -> None:
        values = signal_values(self._signals, context.get_time() + self._lead)[0]
        discrete_state.get_mutable_vector(0).SetFromVector(values)


@dataclass
class ResponseTask:
    """One run: ``kind`` (``reference`` or ``wrench``) on ``axis`` under ``controller``;
    ``scenario_yaml``, the scenario as run (its command the excitation or the hold);
    ``wrench``, the multisines on the plate, in N or N m (``wrench`` runs)."""

    axis: str
    controller: str
    kind: str
    scenario_yaml: str
    plan: ExcitationPlan
    wrench: list[Multisine] = field(default_factory=list)

    def wrench_signals(self) -> list[TermSignal]:
        """The wrench's multisines as signals in N and N m (none for a reference run)."""
        return [m.signal(m.amplitude) for m in self.wrench]

    @property
    def key(self) -> str:
        return f"{self.axis}-{self.controller}-{self.kind}"


@dataclass
class TaskResult:
    """What a run gives back (picklable): its status, its responses by transfer name, and
    what says whether the excitation stayed small (the largest cylinder force, the share
    of samples with a saturated cylinder)."""

    axis: str
    controller: str
    kind: str
    status: str
    message: str = ""
    responses: dict[str, FrequencyResponse] = field(default_factory=dict)
    wall_time_s: float = 0.0
    simulated_time_s: float = 0.0
    max_force_n: float | None = None
    saturated_share: float | None = None

    @property
    def key(self) -> str:
        return f"{self.axis}-{self.controller}-{self.kind}"


def operating_point_of(scenario: Scenario) -> list[float]:
    """The pose of ``scenario``'s command at t = 0 as an offset from home (mm, deg)."""
    q0 = trajectory(scenario.command, scenario.geometry).evaluate(0.0)[0]
    return [float(v) for v in (q0 - scenario.geometry.home_pose) / SI_PER_UNIT]


def plan_tasks(
    scenario: Scenario,
    plan: ExcitationPlan,
    axes=AXES,
    controllers=PAPER_CONTROLLERS,
    operating_point=None,
) -> list[ResponseTask]:
    """The runs of a measurement, each scenario validated (a command that would leave the
    workspace is refused here, before any run). ``operating_point``: 6 offsets from home
    (mm, deg), default the command's pose at t = 0."""
    plan.validate()
    for axis in axes:
        require(axis in AXES, "axes", axis, f"a task axis: {', '.join(AXES)}")
    for name in controllers:
        require(
            name in PAPER_CONTROLLERS,
            "controllers",
            name,
            f"one of the paper's {', '.join(PAPER_CONTROLLERS)}",
        )
    point = operating_point_of(scenario) if operating_point is None else list(operating_point)
    require(
        len(point) == 6 and all(math.isfinite(v) for v in point),
        "operating point",
        point,
        "6 offsets from home: x, y, z (mm), roll, pitch, yaw (deg)",
    )
    excitations = {
        (axis, kind): plan.multisines(axis, plan.peak(AXES.index(axis), kind))
        for axis in axes
        for kind in INPUT_KINDS
    }
    tasks = []
    for name in controllers:
        base = with_controller(scenario, name, "controllers")
        base.duration = plan.duration + 2 * base.logging.period  # the last row is dropped
        base.logging.metrics_start = plan.analysis_windows()[0][0]
        for axis in axes:
            for kind in INPUT_KINDS:
                run = copy.deepcopy(base)
                multisines = excitations[(axis, kind)]
                if kind == "reference":
                    run.command = excitation_command(multisines[0], point)
                    run.command.terms += copy.deepcopy(multisines[1:])
                else:
                    run.command = CommandConfig(terms=[Offset(list(point))])
                run.name = f"{scenario.name}_freqresp_{axis}_{name}_{kind}"
                run.validate()
                wrench = multisines if kind == "wrench" else []
                tasks.append(ResponseTask(axis, name, kind, dump_scenario(run), plan, wrench))
    return tasks


def simulate_task(scenario: Scenario, wrench=(), progress=None):
    """Run the closed loop of ``scenario`` (with the sum of the signals ``wrench`` on
    the plate, in N and N m, when given) to its end: ``(logs, status, message)``."""
    loop = build_closed_loop(scenario, plate_wrench=bool(wrench))
    diagram = loop.diagram
    if wrench:
        builder = DiagramBuilder()
        builder.AddSystem(loop.diagram)
        offset = scenario.plant.sample_offset
        source = builder.AddNamedSystem(
            "plate_wrench_source",
            SampledExcitation(
                wrench, offset=offset, lead=(SAMPLE_PERIOD - offset) % SAMPLE_PERIOD
            ),
        )
        builder.Connect(source.get_output_port(), loop.diagram.GetInputPort(PLATE_WRENCH))
        diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    loop.initialize(context)
    non_finite = NonFiniteMonitor(loop)  # a non-finite state ends the run at its step
    non_finite.attach(simulator)
    status, message = "completed", ""
    try:
        simulator.Initialize()
        chunks, t = 0, 0.0
        while t < scenario.duration:
            chunks += 1
            t = min(scenario.duration, chunks * PROGRESS_INTERVAL)
            simulator.AdvanceTo(t)
            if progress is not None:
                progress(t, scenario.duration)
    except KeyboardInterrupt:
        raise
    except (Exception, SystemExit) as error:  # noqa: BLE001 - pydrake may raise SystemExit
        status = "failed"
        message = f"{type(error).__name__} at t = {context.get_time():.4g} s: {error}"
    logs = loop.logs(context)
    if non_finite.report is not None:
        status, message = "diverged", non_finite.report["message"]
    elif status == "completed" and supervisor_tripped(
        loop.supervisor.get_state(loop.supervisor.GetMyContextFromRoot(context))
    ):
        status = "faulted"
        message = "the supervisor stopped the platform (docs/supervisor.md)"
    return logs, status, message


def estimate_task(task: ResponseTask, logs: dict, sample_time: float) -> dict:
    """The responses of one run's logs (module docstring), by transfer name."""
    plan = task.plan
    a = AXES.index(task.axis)
    count = plan.periods * period_samples(plan.period, sample_time)
    starts = [int(round(begin / sample_time)) for begin, _ in plan.analysis_windows()]
    require(
        len(logs["time"]) >= starts[-1] + count,
        "run",
        f"{len(logs['time'])} samples",
        f">= {starts[-1] + count} (the analysed periods)",
    )
    rows = np.concatenate([np.arange(i, i + count) for i in starts])
    f = plan.frequencies()
    pose = logs["pose"][rows, a]
    estimate = dict(sample_time=sample_time, period=plan.period, frequencies=f)
    out = {}
    for transfer in TRANSFERS:
        if transfer.kind != task.kind:
            continue
        into, unit = transfer.units(a)
        if transfer.name == "complementary_sensitivity":
            r = logs["reference"][rows, a]
            out[transfer.name] = estimate_response(
                r, pose, **estimate, input_unit=into, output_unit=unit
            )
        elif transfer.name == "estimator":
            r, q_hat = logs["reference"][rows, a], logs["q_hat"][rows, a]
            out[transfer.name] = estimate_through_reference(
                r, pose, q_hat, **estimate, input_unit=into, output_unit=unit
            )
        else:
            w = signal_values(task.wrench_signals(), logs["time"][rows])[:, a]
            out[transfer.name] = estimate_response(
                w, pose, **estimate, input_unit=into, output_unit=unit
            )
    return out


def run_task(task: ResponseTask, stop: StopRequest | None = None) -> TaskResult | None:
    """Simulate one run and estimate its responses (in a Dask worker, or here); never
    raises for a run that goes wrong (its status says so). ``stop``: the job's stop
    request (None: asked to stop before it started)."""
    stop = StopRequest(None) if stop is None else stop
    if stop.requested():
        return None
    result = TaskResult(task.axis, task.controller, task.kind, "failed")
    start = time.perf_counter()
    try:
        scenario = load_scenario(text=task.scenario_yaml)
        logs, result.status, result.message = simulate_task(
            scenario, task.wrench_signals(), stop.check
        )
        result.simulated_time_s = float(logs["time"][-1]) if len(logs["time"]) else 0.0
        if len(logs.get("force", ())):
            result.max_force_n = float(np.max(np.abs(logs["force"])))
            result.saturated_share = float(np.mean(np.any(logs["saturated"] > 0.5, axis=1)))
        if result.status == "completed":
            result.responses = estimate_task(task, logs, scenario.logging.period)
    except KeyboardInterrupt:
        result.status, result.message = "interrupted", "the job was asked to stop"
    except Exception as error:  # noqa: BLE001 - the job goes on; the report shows it
        result.status, result.message = "failed", f"{type(error).__name__}: {error}"
    result.wall_time_s = time.perf_counter() - start
    return result


def measure(
    tasks: list[ResponseTask],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    in_process: bool = False,
    on_done=None,
) -> list[TaskResult]:
    """Run ``tasks`` on the Dask runner (a LocalCluster of ``workers`` processes, the
    cluster at ``scheduler``, or a ``distributed.Client`` already open), or one after the
    other in this process (``in_process``); ``on_done(done, total, result)`` after each.
    Returns the results in the order of ``tasks``."""
    results = {}

    def done(args, result):
        if result is None:
            return
        results[result.key] = result
        if on_done is not None:
            on_done(len(results), len(tasks), result)

    def failed(args, error):
        task = args[0]
        text = " ".join(str(error).split())
        done(
            args,
            TaskResult(
                task.axis,
                task.controller,
                task.kind,
                "failed",
                f"its worker failed: {type(error).__name__}: {text}",
            ),
        )

    if in_process:
        for task in tasks:
            done((task,), run_task(task))
        return [results[t.key] for t in tasks if t.key in results]
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(scheduler, workers))
        run_tasks(
            client,
            run_task,
            [(task.key, (task,)) for task in tasks],
            done,
            failed,
            f"freqresp-{uuid.uuid4().hex[:8]}",
        )
    return [results[t.key] for t in tasks if t.key in results]
