"""The desired task-space trajectory ``q_d(t)`` and its 3 ms sampled source (docs/paper.md,
"Controllers", "Experiments"; docs/trajectories.md).

A command is the home pose plus an offset made of sinusoids, a pose table (CSV) and the
terms of :mod:`.trajectories` (steps, ramps, waypoints, chirps, multisines, an offset),
optionally faded in by a C2 envelope so that it starts at rest::

    q_d(t) = q_home + e(t) o(t),     o(t) = sum_k A_k sin(2 pi f_k t + phi_k) u_k
                                             + (q_csv(t) - q_home) + sum_j term_j(t)

``qdot_d`` and ``qddot_d`` are analytic (product rule through ``e``; the spline's and the
terms' own derivatives). Units: the config uses the paper's (mm, deg, Hz); ``Trajectory`` and
the ``reference`` port are SI (m, rad, s), like every other module (docs/paper.md,
"Conventions"). A pose table is in m and rad unless ``csv_units: mm/deg`` says otherwise.
"""

import csv
import math
import numbers
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from stewart_drake.digital.commands_kernel import sinusoid_reference
from stewart_drake.digital.trajectories import SI_PER_UNIT, TERM_TYPES, Offset
from stewart_drake.framework.errors import ConfigurationError, SelfChecking, require
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.mechanism.geometry import AXES, PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics
from stewart_drake.mechanism.workspace import CommandMargins, WorkspaceLimits

#: Task coordinates in order (docs/paper.md, "Conventions"): surge, sway, heave, roll, pitch, yaw.
#: Header of a pose table: time (s), then absolute poses (m, rad).
CSV_HEADER = ("t",) + AXES
#: A sinusoid must be resolved by the 3 ms loop.
NYQUIST_FREQUENCY = 0.5 / SAMPLE_PERIOD
#: Step of the workspace check (s).
WORKSPACE_CHECK_STEP = 1e-3
#: Samples per chunk when a command is checked: the memory of the check is this many poses,
#: whatever the duration.
CHUNK_SAMPLES = 4096
#: The margins along a command are sampled at the 3 ms of the command's source, but at most
#: this many times (a longer command is sampled more coarsely: the step is reported).
MARGIN_SAMPLES = 100_000
#: Samples per chunk of the margins (each pose holds 60 capsule pairs: about 4 kB a pose).
MARGIN_CHUNK = 1024
#: The units a pose table may be written in (positions, angles); the first is the default.
CSV_UNITS = ("m/rad", "mm/deg")


def _finite(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


@dataclass
class Sinusoid(SelfChecking):
    """One term ``amplitude sin(2 pi frequency t + phase)`` on one task coordinate.

    ``axis``: one of x, y, z, roll, pitch, yaw. ``amplitude``: in **mm** for x, y, z and in
    **deg** for roll, pitch, yaw (the units of the paper's commands, Sec. 5). ``frequency``
    in Hz, ``phase`` in deg. The defaults (a zero term) exist only so that YAML can load it.
    """

    axis: str = "roll"
    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0

    def validate(self, name: str = "sinusoid") -> None:
        require(self.axis in AXES, f"{name}.axis", self.axis, f"one of {', '.join(AXES)}")
        require(
            _finite(self.amplitude) and self.amplitude >= 0,
            f"{name}.amplitude",
            self.amplitude,
            ">= 0 (mm for x, y, z; deg for roll, pitch, yaw)",
        )
        require(
            _finite(self.frequency) and 0 <= self.frequency < NYQUIST_FREQUENCY,
            f"{name}.frequency",
            self.frequency,
            f"[0, {NYQUIST_FREQUENCY:.1f}) Hz (below the 3 ms loop's Nyquist frequency)",
        )
        require(_finite(self.phase), f"{name}.phase", self.phase, "a finite angle in deg")

    @property
    def axis_index(self) -> int:
        return AXES.index(self.axis)

    @property
    def amplitude_si(self) -> float:
        """Amplitude in m (x, y, z) or rad (roll, pitch, yaw)."""
        scale = 1e-3 if self.axis_index < 3 else math.pi / 180.0
        return self.amplitude * scale


@dataclass
class CommandConfig(SelfChecking):
    """A command around the home pose: sinusoids, an optional pose table and terms.

    ``csv_file``: a CSV with header ``t,x,y,z,roll,pitch,yaw`` holding **absolute** poses,
    in s and the ``csv_units`` (``m/rad``, the default that older tables were written in,
    or ``mm/deg``), at least 3 rows with strictly increasing t; it is interpolated by a C2
    cubic spline (not-a-knot ends) and held at its first/last pose outside its time range
    (so end it at rest). Sinusoids, if any, are added to it. ``terms``: steps, ramps,
    waypoints, chirps, multisines and offsets (:mod:`.trajectories`, each named by its YAML
    tag, ``!Step`` ...), added too. ``fade_in`` (s): length of the quintic envelope
    ``e = 10 s^3 - 15 s^4 + 6 s^5``, ``s = t / fade_in``, applied to the offset from home; 0
    disables it. The default holds the home pose.
    """

    sinusoids: list[Sinusoid] = field(default_factory=list)
    csv_file: str = ""
    csv_units: str = CSV_UNITS[0]
    fade_in: float = 0.0
    terms: list[typing.Union[TERM_TYPES]] = field(default_factory=list)

    def validate(self) -> None:
        for i, sinusoid in enumerate(self.sinusoids):
            require(
                isinstance(sinusoid, Sinusoid), f"command.sinusoids[{i}]", sinusoid, "a Sinusoid"
            )
            sinusoid.validate(f"command.sinusoids[{i}]")
        require(
            isinstance(self.csv_file, str),
            "command.csv_file",
            self.csv_file,
            "a path string ('' for none)",
        )
        require(
            self.csv_units in CSV_UNITS,
            "command.csv_units",
            self.csv_units,
            f"{' or '.join(CSV_UNITS)} (the pose table's positions and angles)",
        )
        require(
            _finite(self.fade_in) and self.fade_in >= 0, "command.fade_in", self.fade_in, ">= 0 s"
        )
        names = ", ".join(f"!{t.__name__}" for t in TERM_TYPES)
        for i, term in enumerate(self.terms):
            require(isinstance(term, TERM_TYPES), f"command.terms[{i}]", term, f"one of {names}")
            term.validate(f"command.terms[{i}]")


# -- the paper's experiments (docs/paper.md, "Experiments")
# ------------------------------------------
def four_axis_command(fade_in: float = 0.0) -> CommandConfig:
    """Figs. 5, 11-13: roll 2 deg/1 Hz, pitch 5 deg/0.5 Hz, yaw 2.5 deg/1 Hz, heave 5 mm/0.5 Hz."""
    return CommandConfig(
        sinusoids=[
            Sinusoid("roll", 2.0, 1.0),
            Sinusoid("pitch", 5.0, 0.5),
            Sinusoid("yaw", 2.5, 1.0),
            Sinusoid("z", 5.0, 0.5),
        ],
        fade_in=fade_in,
    )


def roll_command(fade_in: float = 0.0) -> CommandConfig:
    """Figs. 6-10: roll 5 deg/0.5 Hz."""
    return CommandConfig(sinusoids=[Sinusoid("roll", 5.0, 0.5)], fade_in=fade_in)


def excitation_command(excitation, operating_point=None) -> CommandConfig:
    """A command for a frequency response: ``excitation`` (a :class:`.trajectories.Chirp`
    or :class:`.trajectories.Multisine` on one axis, of stated amplitude) around the
    ``operating_point`` (6 offsets from home, mm and deg; default home), the other axes
    held there. No fade-in: the run starts at rest at the operating point, e.g.::

        excitation_command(Multisine.over_band("roll", 0.2, (0.5, 20.0)), [0, 0, 5, 0, 0, 0])
    """
    terms = [] if operating_point is None else [Offset(list(map(float, operating_point)))]
    return CommandConfig(terms=[*terms, excitation])


# -- pose table -------------------------------------------------------------------------
def load_pose_table(path: str, units: str = CSV_UNITS[0]) -> tuple[np.ndarray, np.ndarray]:
    """Read a ``t,x,y,z,roll,pitch,yaw`` CSV: times (N,) and absolute poses (N, 6) in m and
    rad (the table in ``units``: ``m/rad`` or ``mm/deg``).

    Blank lines are skipped. Any problem raises ConfigurationError naming file and line.
    """
    require(units in CSV_UNITS, "command.csv_units", units, " or ".join(CSV_UNITS))
    file = Path(path)
    require(file.is_file(), "command.csv_file", path, "an existing CSV file")
    times, poses = [], []
    with file.open(newline="") as stream:
        reader = csv.reader(stream)
        header = next(reader, None)
        names = tuple(cell.strip() for cell in header) if header else None
        require(names == CSV_HEADER, f"{path}:1 header", header, ",".join(CSV_HEADER))
        for row in reader:
            if not any(cell.strip() for cell in row):
                continue
            where = f"{path}:{reader.line_num}"
            require(
                len(row) == len(CSV_HEADER),
                f"{where} row",
                row,
                f"{len(CSV_HEADER)} comma-separated numbers",
            )
            try:
                values = [float(cell) for cell in row]
            except ValueError:
                raise ConfigurationError(
                    f"{where} row = {row!r} is invalid: allowed numbers only"
                ) from None
            require(all(math.isfinite(v) for v in values), f"{where} row", row, "finite numbers")
            require(
                not times or values[0] > times[-1],
                f"{where} t",
                values[0],
                f"> the previous time {times[-1] if times else 0.0!r} (strictly increasing)",
            )
            times.append(values[0])
            poses.append(values[1:])
    require(len(times) >= 3, f"{path} rows", len(times), ">= 3 poses (cubic spline)")
    poses = np.array(poses)
    return np.array(times), poses if units == "m/rad" else poses * SI_PER_UNIT


def _envelope(t: np.ndarray, duration: float):
    """Quintic smoothstep e(t) over [0, duration] and its first two derivatives (C2)."""
    if duration <= 0.0:
        one = np.ones_like(t)
        return one, np.zeros_like(t), np.zeros_like(t)
    s = np.clip(t / duration, 0.0, 1.0)
    e = s**3 * (10.0 + s * (-15.0 + 6.0 * s))
    de = 30.0 * s**2 * (1.0 - s) ** 2 / duration
    dde = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / duration**2
    return e, de, dde


class Trajectory:
    """``q_d(t)``, ``qdot_d(t)``, ``qddot_d(t)`` of a command (see the module docstring)."""

    def __init__(
        self,
        home,
        sinusoids=(),
        pose_spline: PiecewisePolynomial | None = None,
        fade_in: float = 0.0,
        terms=(),
    ):
        self.home = np.array(home, dtype=float)
        # The terms' signals (.trajectories.TermSignal), SI.
        self._terms = tuple(terms)
        self.fade_in = float(fade_in)
        # Sum of sinusoids as sin(omega t + phi) @ B, B[k] = amplitude_k * unit(axis_k).
        self._omega = np.array([2.0 * math.pi * s.frequency for s in sinusoids])
        self._phase = np.radians([s.phase for s in sinusoids])
        self._B = np.zeros((len(sinusoids), 6))
        for k, s in enumerate(sinusoids):
            self._B[k, s.axis_index] = s.amplitude_si
        self._kernel_args = (
            np.array([s.axis_index for s in sinusoids], dtype=np.int64),
            np.array([s.amplitude_si for s in sinusoids], dtype=float),
            self._omega.astype(float),
            self._phase.astype(float),
            self.fade_in,
            self.home,
        )
        self._spline = pose_spline
        if pose_spline is not None:
            self._spline_rates = (pose_spline.derivative(1), pose_spline.derivative(2))

    def evaluate(self, t):
        """``(q_d, qdot_d, qddot_d)``: each (6,) for a scalar t (the compiled sample of the
        3 ms command), (N, 6) for t of shape (N,) (numpy, vectorised)."""
        if self._compiled and isinstance(t, (float, int)):
            out = self.reference_vector(float(t))
            return out[0:6], out[6:12], out[12:18]
        t = np.asarray(t, dtype=float)
        tt = t.reshape(-1)
        o, do, ddo = self._offset(tt)
        e, de, dde = (v[:, None] for v in _envelope(tt, self.fade_in))
        q = self.home + e * o
        qd = de * o + e * do
        qdd = dde * o + 2.0 * de * do + e * ddo
        if t.ndim == 0:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def reference_vector(self, t: float) -> np.ndarray:
        """``[q_d, qdot_d, qddot_d](t)`` (18,) for one time."""
        out = np.empty(18)
        self.reference_into(t, out)
        return out

    def reference_into(self, t: float, out: np.ndarray) -> None:
        """:meth:`reference_vector` written into ``out`` (18,): the command source's call
        (one compiled call without a pose table, :func:`.commands_kernel.sinusoid_reference`)."""
        if self._compiled:
            sinusoid_reference(float(t), *self._kernel_args, out)
        else:
            out[:] = np.concatenate(self.evaluate(float(t)))

    @property
    def _compiled(self) -> bool:
        """Whether one sample is one compiled call (sinusoids only)."""
        return self._spline is None and not self._terms

    def _offset(self, t: np.ndarray):
        phase = np.multiply.outer(t, self._omega) + self._phase
        sin, cos = np.sin(phase), np.cos(phase)
        o = sin @ self._B
        do = (cos * self._omega) @ self._B
        ddo = -(sin * self._omega**2) @ self._B
        if self._spline is not None:
            t0, t1 = self._spline.start_time(), self._spline.end_time()
            tc = np.clip(t, t0, t1)
            inside = ((t >= t0) & (t <= t1))[:, None]
            d1, d2 = self._spline_rates
            o += self._spline.vector_values(tc).T - self.home
            do += inside * d1.vector_values(tc).T
            ddo += inside * d2.vector_values(tc).T
        for term in self._terms:
            for total, part in zip((o, do, ddo), term.evaluate(t)):
                total += part
        return o, do, ddo


def trajectory(config: CommandConfig, geometry: PlatformGeometry) -> Trajectory:
    """The Trajectory of ``config`` around ``geometry.home_pose`` (validates ``config``)."""
    config.validate()  # again: a YAML loader sets fields after __post_init__
    spline = None
    if config.csv_file:
        times, poses = load_pose_table(config.csv_file, config.csv_units)
        spline = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, poses.T, False)
    terms = [term.build() for term in config.terms]
    return Trajectory(geometry.home_pose, config.sinusoids, spline, config.fade_in, terms)


def sample_times(duration: float, step: float) -> tuple[int, float | None]:
    """The sampling of ``[0, duration]`` by a check, ``(n, last)``: ``t_i = i step`` for
    ``i < n``, then ``last = duration`` if that grid stops short of it (else None)."""
    n = max(1, math.ceil(duration / step - 1e-12))
    return n, (duration if (n - 1) * step < duration else None)


def command_chunks(trajectory: Trajectory, duration: float, step: float, chunk=CHUNK_SAMPLES):
    """``(t, q_d, qdot_d, qddot_d)`` over ``[0, duration]`` every ``step`` s (and at
    ``duration``), ``chunk`` samples at a time: a check of a long command holds one chunk,
    not the whole command."""
    n, last = sample_times(duration, step)
    for first in range(0, n, chunk):
        t = np.arange(first, min(n, first + chunk), dtype=float) * step
        if last is not None and first + chunk >= n:
            t = np.append(t, last)
        yield (t, *trajectory.evaluate(t))


def check_command_in_workspace(
    geometry: PlatformGeometry, trajectory: Trajectory, duration: float, margin: float = 0.002
):
    """Refuse a command whose legs leave ``[stroke_min + margin, stroke_max - margin]``.

    Samples ``trajectory`` every 1 ms over ``[0, duration]`` and runs the inverse kinematics,
    a chunk of :data:`CHUNK_SAMPLES` samples at a time (its memory does not grow with the
    duration); raises ConfigurationError naming the first leg (1..6) to leave, the time and
    the length. Returns the smallest and largest length of each leg, (6,) each (m).
    """
    require(_finite(duration) and duration > 0, "duration", duration, "> 0 s")
    half_stroke = 0.5 * (geometry.stroke_max - geometry.stroke_min)
    require(
        _finite(margin) and 0 <= margin < half_stroke,
        "margin",
        margin,
        f"[0, {half_stroke:.4f}) m",
    )
    lo, hi = geometry.stroke_min + margin, geometry.stroke_max - margin
    shortest, longest = np.full(6, np.inf), np.full(6, -np.inf)
    for t, q, qd, qdd in command_chunks(trajectory, duration, WORKSPACE_CHECK_STEP):
        for name, values in (("q_d", q), ("qdot_d", qd), ("qddot_d", qdd)):
            bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
            if bad.size:
                require(
                    False,
                    f"command {name} at t = {t[bad[0]]:.3f} s",
                    values[bad[0]],
                    "finite values",
                )
        lengths = inverse_kinematics(geometry, q)
        outside = (lengths < lo) | (lengths > hi)
        if outside.any():
            k, leg = np.argwhere(outside)[0]
            require(
                False,
                f"command: leg {leg + 1} length at t = {t[k]:.3f} s",
                round(float(lengths[k, leg]), 5),
                f"[{lo:.4f}, {hi:.4f}] m (stroke minus a {margin * 1e3:g} mm margin)",
            )
        np.minimum(shortest, lengths.min(axis=0), out=shortest)
        np.maximum(longest, lengths.max(axis=0), out=longest)
    return shortest, longest


def command_margins(
    geometry: PlatformGeometry,
    trajectory: Trajectory,
    duration: float,
    *,
    coulomb=None,
    viscous=None,
    limits: WorkspaceLimits | None = None,
) -> dict:
    """The command's margins to the workspace's limits (:class:`.workspace.CommandMargins`:
    least stroke margin per leg, largest cond(J), least force headroom with the cylinders'
    ``coulomb`` and ``viscous`` friction, least joint-angle margin and leg clearance), in
    mm, deg and N, sampled every 3 ms (coarser beyond :data:`MARGIN_SAMPLES` samples: the
    step is reported) one chunk at a time."""
    require(_finite(duration) and duration > 0, "duration", duration, "> 0 s")
    limits = WorkspaceLimits.of(geometry) if limits is None else limits
    step = max(SAMPLE_PERIOD, duration / MARGIN_SAMPLES)
    margins = CommandMargins(geometry, limits, coulomb, viscous)
    for t, q, qd, qdd in command_chunks(trajectory, duration, step, MARGIN_CHUNK):
        margins.add(t, q, qd, qdd)
    return {"step_s": step, **margins.report(), "limits": limits.describe()}


class TaskSpaceCommand(LeafSystem):
    """Sampled reference source: output ``reference`` (18) = ``[q_d, qdot_d, qddot_d](t_k)``.

    A periodic discrete update at ``t_k = offset + k period`` stores ``evaluate(t_k + lead)``
    (``lead``: see closed_loop.sample_offset);
    the output is that state (a zero-order hold, prerequisite: the discrete state only, so
    the SampledSystem stages downstream recompute once per period). Initial state:
    ``evaluate(0)``. Drake handles the publish events of a time before its discrete
    updates, so a logger publishing at ``t_k`` itself still records ``evaluate(t_{k-1})``,
    and a downstream stage committing at ``t_k`` commits what it computed from it.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        period: float = SAMPLE_PERIOD,
        offset: float = 0.0,
        lead: float = 0.0,
    ):
        super().__init__()
        require(_finite(period) and period > 0, "command.period", period, "> 0 s")
        require(_finite(offset) and offset >= 0, "command.offset", offset, ">= 0 s")
        require(_finite(lead) and 0 <= lead < period, "command.lead", lead, f"[0, {period}) s")
        self.trajectory = trajectory
        self.period = float(period)
        self.lead = float(lead)
        self._state = self.DeclareDiscreteState(BasicVector(trajectory.reference_vector(0.0)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, float(offset), self._sample)
        self.DeclareStateOutputPort("reference", self._state)

    def _sample(self, context, discrete_state) -> None:
        # straight into the held state (a view of it)
        self.trajectory.reference_into(
            context.get_time() + self.lead,
            discrete_state.get_mutable_vector(self._state).get_mutable_value(),
        )
