"""Command terms beyond the paper's sinusoids: steps, ramps, waypoints, chirps, multisines
and a constant offset (docs/trajectories.md; the paper's commands are sinusoids, Sec. 4).

Each term is a dataclass a scenario names by its YAML tag inside ``command.terms`` (Drake's
typed-union idiom, as ``controller:`` names its variant)::

    command:
      terms:
        - !Step {axis: z, amplitude: 5.0, start: 0.5, max_velocity: 20.0,
                 max_acceleration: 200.0, max_jerk: 5000.0}
        - !Multisine {axis: roll, amplitude: 0.2, frequencies: [0.5, 1.5, 3.5], start: 1.0,
                      duration: 8.0}

Units are those of the paper's commands (``command.sinusoids``): **mm** for x, y, z and
**deg** for roll, pitch, yaw, with their rates per s, s^2, s^3; times in s, frequencies in
Hz. Every term is an offset from the home pose, and the terms add up (with the sinusoids and
the pose table of :mod:`.commands`).

Every term is twice continuously differentiable, so that ``qddot_d``, which the task-space
laws use (Eq. 13), has no jump: steps, ramps and the ``trapezoidal`` waypoint profile move
with a piecewise-constant jerk (the jerk-limited "double S" of Biagiotti and Melchiorri,
*Trajectory Planning for Automatic Machines and Robots*, Springer 2008, Sec. 3.4: velocity,
acceleration and jerk each within its limit, a trapezoidal velocity whose corners are
rounded); ``min_jerk`` waypoints follow the quintic ``10 s^3 - 15 s^4 + 6 s^5`` between
rests (Flash and Hogan 1985); chirps and multisines are faded in and out by the same quintic
over ``taper`` seconds. :meth:`Term.build` turns a term into a :class:`TermSignal` in SI
units, whose ``evaluate(t)`` gives the offset and its two derivatives, (N, 6) each.
"""

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from stewart_drake.framework.errors import require
from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.mechanism.geometry import AXES

#: Frequencies must be resolved by the 3 ms loop (Hz).
NYQUIST_FREQUENCY = 0.5 / SAMPLE_PERIOD
#: The waypoint profiles.
PROFILES = ("min_jerk", "trapezoidal")
#: The chirp's frequency laws.
SWEEPS = ("linear", "logarithmic")
#: Report units (mm, deg) per SI unit (m, rad), per task axis.
SI_PER_UNIT = np.array([1e-3, 1e-3, 1e-3, math.pi / 180, math.pi / 180, math.pi / 180])


def _finite(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _check_axis(axis, name: str) -> None:
    require(axis in AXES, f"{name}.axis", axis, f"one of {', '.join(AXES)}")


def _check_positive(value, name: str, unit: str) -> None:
    require(_finite(value) and value > 0, name, value, f"> 0 {unit}")


def _check_time(value, name: str) -> None:
    require(_finite(value) and value >= 0, name, value, ">= 0 s")


def _unit(axis: str) -> str:
    return "mm" if AXES.index(axis) < 3 else "deg"


def smoothstep(s):
    """The quintic ``e(s) = 10 s^3 - 15 s^4 + 6 s^5`` on [0, 1] (clipped outside) and its
    first two derivatives with respect to s: zero rate and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    e = s**3 * (10.0 + s * (-15.0 + 6.0 * s))
    de = 30.0 * s**2 * (1.0 - s) ** 2
    dde = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return e, de, dde


# ------------------------------------------------------------------------------------------
# Profiles in SI units
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JerkProfile:
    """A rest-to-rest motion of one coordinate with a piecewise-constant jerk.

    ``breaks`` (K+1,) are the times at which the jerk changes; ``jerk`` (K,) holds it on each
    piece; ``position``, ``velocity``, ``acceleration`` (K+1,) are the state at each break
    (integrated exactly). Before the first break the coordinate rests at ``position[0]``,
    after the last at ``position[-1]``.
    """

    breaks: np.ndarray
    jerk: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    @classmethod
    def from_jerks(cls, start: float, durations, jerks, position: float = 0.0) -> "JerkProfile":
        """Integrate pieces of constant jerk from rest at ``position`` at ``start``."""
        durations = np.asarray(durations, dtype=float)
        jerks = np.asarray(jerks, dtype=float)
        keep = durations > 0.0
        durations, jerks = durations[keep], jerks[keep]
        breaks = start + np.concatenate([[0.0], np.cumsum(durations)])
        q, v, a = [float(position)], [0.0], [0.0]
        for T, j in zip(durations, jerks):
            q.append(q[-1] + v[-1] * T + a[-1] * T**2 / 2 + j * T**3 / 6)
            v.append(v[-1] + a[-1] * T + j * T**2 / 2)
            a.append(a[-1] + j * T)
        return cls(breaks, jerks, np.array(q), np.array(v), np.array(a))

    @property
    def duration(self) -> float:
        return float(self.breaks[-1] - self.breaks[0])

    def evaluate(self, t: np.ndarray):
        """Position, velocity and acceleration at the times ``t`` (N,)."""
        if self.jerk.size == 0:
            return np.full(t.shape, self.position[0]), np.zeros(t.shape), np.zeros(t.shape)
        k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, self.jerk.size - 1)
        dt = np.clip(t - self.breaks[k], 0.0, None)
        j, a0, v0, q0 = self.jerk[k], self.acceleration[k], self.velocity[k], self.position[k]
        q = q0 + v0 * dt + a0 * dt**2 / 2 + j * dt**3 / 6
        v = v0 + a0 * dt + j * dt**2 / 2
        a = a0 + j * dt
        after = t >= self.breaks[-1]  # at rest at the end (before the start: dt = 0)
        return (
            np.where(after, self.position[-1], q),
            np.where(after, 0.0, v),
            np.where(after, 0.0, a),
        )


def double_s(distance: float, v_max: float, a_max: float, j_max: float, start: float = 0.0):
    """The time-optimal rest-to-rest :class:`JerkProfile` over ``distance`` (signed) within
    ``|v| <= v_max``, ``|a| <= a_max``, ``|jerk| <= j_max`` (Biagiotti and Melchiorri 2008,
    Sec. 3.4, with zero boundary velocities): seven pieces of jerk ``+j, 0, -j, 0, -j, 0, +j``
    lasting ``Tj, Ta - 2 Tj, Tj, Tv, Tj, Ta - 2 Tj, Tj``."""
    h = abs(float(distance))
    sign = 1.0 if distance >= 0 else -1.0
    if h == 0.0:
        return JerkProfile.from_jerks(start, [], [])
    if v_max * j_max >= a_max**2:  # the acceleration limit is reached on the way to v_max
        Tj, Ta = a_max / j_max, a_max / j_max + v_max / a_max
    else:
        Tj = math.sqrt(v_max / j_max)
        Ta = 2.0 * Tj
    Tv = h / v_max - Ta
    if Tv < 0.0:  # v_max is not reached
        Tv = 0.0
        if h >= 2.0 * a_max**3 / j_max**2:
            Tj = a_max / j_max
            Ta = Tj / 2.0 + math.sqrt((Tj / 2.0) ** 2 + h / a_max)
        else:
            Tj = (h / (2.0 * j_max)) ** (1.0 / 3.0)
            Ta = 2.0 * Tj
    j = sign * j_max
    profile = JerkProfile.from_jerks(
        start,
        [Tj, Ta - 2 * Tj, Tj, Tv, Tj, Ta - 2 * Tj, Tj],
        [j, 0.0, -j, 0.0, -j, 0.0, j],
    )
    return _scaled_to(profile, float(distance))


def _scaled_to(profile: JerkProfile, distance: float) -> JerkProfile:
    """The profile scaled (by a factor 1 + O(1e-15)) to end exactly at ``distance``."""
    reached = profile.position[-1] - profile.position[0]
    k = distance / reached if reached != 0 else 1.0
    return JerkProfile(
        profile.breaks,
        profile.jerk * k,
        profile.position[0] + (profile.position - profile.position[0]) * k,
        profile.velocity * k,
        profile.acceleration * k,
    )


def stretched(profile: JerkProfile, duration: float) -> JerkProfile:
    """The same path run in ``duration`` (>= its own) from the same start: time scaled by
    ``s = duration / profile.duration``, so velocity / s, acceleration / s^2, jerk / s^3."""
    if profile.jerk.size == 0 or profile.duration == 0:
        return profile
    s = duration / profile.duration
    t0 = profile.breaks[0]
    return JerkProfile(
        t0 + (profile.breaks - t0) * s,
        profile.jerk / s**3,
        profile.position,
        profile.velocity / s,
        profile.acceleration / s**2,
    )


def concatenated(pieces: list[JerkProfile], position: float = 0.0) -> JerkProfile:
    """Rest-to-rest profiles one after the other (each starting at or after the previous
    one's end, from where it ended) as one profile; the gaps are rests."""
    breaks, jerks = [], []
    for piece in pieces:
        if piece.jerk.size == 0:
            continue
        if breaks and piece.breaks[0] > breaks[-1]:
            jerks.append(0.0)  # a rest between two moves
        elif breaks:
            breaks.pop()
        breaks += list(piece.breaks)
        jerks += list(piece.jerk)
    if not jerks:
        return JerkProfile.from_jerks(0.0, [], [], position)
    return JerkProfile.from_jerks(breaks[0], np.diff(breaks), jerks, position)


class TermSignal:
    """One term in SI units: ``evaluate(t)`` -> offset, its rate and acceleration, (N, 6)."""

    def evaluate(self, t: np.ndarray):  # pragma: no cover - the interface
        raise NotImplementedError


class AxisProfiles(TermSignal):
    """One :class:`JerkProfile` per task axis (None: that axis stays at zero)."""

    def __init__(self, profiles: dict[int, JerkProfile]):
        self.profiles = profiles

    def evaluate(self, t):
        out = [np.zeros((t.size, 6)) for _ in range(3)]
        for axis, profile in self.profiles.items():
            for column, values in zip(out, profile.evaluate(t)):
                column[:, axis] = values
        return tuple(out)


class MinimumJerkPath(TermSignal):
    """Rests at ``poses[i]`` (K, 6) at ``times[i]``, joined by quintic moves."""

    def __init__(self, times: np.ndarray, poses: np.ndarray):
        self.times, self.poses = times, poses

    def evaluate(self, t):
        times, poses = self.times, self.poses
        if times.size == 1:
            q = np.broadcast_to(poses[0], (t.size, 6)).copy()
            return q, np.zeros_like(q), np.zeros_like(q)
        k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
        T = (times[k + 1] - times[k])[:, None]
        e, de, dde = smoothstep((t - times[k])[:, None] / T)
        delta = poses[k + 1] - poses[k]
        return poses[k] + e * delta, de * delta / T, dde * delta / T**2


class WindowedSignal(TermSignal):
    """``A w(tau) y(tau)`` on one axis, ``tau = t - start``, with ``y`` and its two
    derivatives from ``shape(tau)`` and the window ``w`` rising and falling over ``taper``
    (quintic, zero outside ``[0, duration]``)."""

    def __init__(self, axis: int, amplitude: float, start, duration, taper, shape):
        self.axis, self.amplitude = axis, amplitude
        self.start, self.duration, self.taper, self.shape = start, duration, taper, shape

    def window(self, tau):
        rise, drise, ddrise = smoothstep(tau / self.taper)
        fall, dfall, ddfall = smoothstep((self.duration - tau) / self.taper)
        w = rise * fall
        dw = (drise * fall - rise * dfall) / self.taper
        ddw = (ddrise * fall - 2.0 * drise * dfall + rise * ddfall) / self.taper**2
        return w, dw, ddw

    def evaluate(self, t):
        out = [np.zeros((t.size, 6)) for _ in range(3)]
        tau = t - self.start
        inside = (tau > 0.0) & (tau < self.duration)
        if inside.any():
            tau = tau[inside]
            w, dw, ddw = self.window(tau)
            y, dy, ddy = self.shape(tau)
            a = self.amplitude
            out[0][inside, self.axis] = a * w * y
            out[1][inside, self.axis] = a * (dw * y + w * dy)
            out[2][inside, self.axis] = a * (ddw * y + 2.0 * dw * dy + w * ddy)
        return tuple(out)


class ConstantOffset(TermSignal):
    def __init__(self, offset: np.ndarray):
        self.offset = offset

    def evaluate(self, t):
        q = np.broadcast_to(self.offset, (t.size, 6)).copy()
        return q, np.zeros_like(q), np.zeros_like(q)


# ------------------------------------------------------------------------------------------
# The scenario's terms (mm, deg)
# ------------------------------------------------------------------------------------------
class Term:
    """What every command term offers: ``validate(name)`` and ``build()`` (its SI signal).

    A term is checked when the command is (``CommandConfig.validate``), not when it is
    made: Drake's YAML loader builds each one from its defaults before it sets the fields,
    and a step's limits have no default that could stand for the user's.
    """

    def validate(self, name: str = "term") -> None:  # pragma: no cover - the interface
        raise NotImplementedError

    def build(self) -> TermSignal:  # pragma: no cover - the interface
        raise NotImplementedError


def _check_limits(term, name: str, names: tuple[str, ...]) -> None:
    unit = _unit(term.axis)
    for limit, power in zip(names, ("/s", "/s^2", "/s^3")):
        _check_positive(getattr(term, limit), f"{name}.{limit}", unit + power)


@dataclass
class Step(Term):
    """A move by ``amplitude`` (mm or deg, signed) on ``axis``, starting at rest at
    ``start`` (s) and ending at rest, as fast as ``max_velocity``, ``max_acceleration`` and
    ``max_jerk`` allow (per s, s^2, s^3 of the axis's unit). The zero defaults exist only so
    that YAML can load it: the limits must be set."""

    axis: str = "z"
    amplitude: float = 0.0
    start: float = 0.0
    max_velocity: float = 0.0
    max_acceleration: float = 0.0
    max_jerk: float = 0.0

    def validate(self, name: str = "step") -> None:
        _check_axis(self.axis, name)
        require(_finite(self.amplitude), f"{name}.amplitude", self.amplitude, "a finite number")
        _check_time(self.start, f"{name}.start")
        _check_limits(self, name, ("max_velocity", "max_acceleration", "max_jerk"))

    def build(self) -> TermSignal:
        i = AXES.index(self.axis)
        scale = SI_PER_UNIT[i]
        profile = double_s(
            self.amplitude * scale,
            self.max_velocity * scale,
            self.max_acceleration * scale,
            self.max_jerk * scale,
            start=self.start,
        )
        return AxisProfiles({i: profile})


@dataclass
class Ramp(Term):
    """A move at the constant ``rate`` (mm/s or deg/s, signed) on ``axis`` for ``duration``
    (s, between the middles of the speed-up and the slow-down, so it ends
    ``rate * duration`` away), starting at rest at ``start``; the speed changes within
    ``max_acceleration`` and ``max_jerk``."""

    axis: str = "z"
    rate: float = 0.0
    start: float = 0.0
    duration: float = 0.0
    max_acceleration: float = 0.0
    max_jerk: float = 0.0

    def validate(self, name: str = "ramp") -> None:
        _check_axis(self.axis, name)
        require(
            _finite(self.rate) and self.rate != 0,
            f"{name}.rate",
            self.rate,
            f"a finite non-zero rate ({_unit(self.axis)}/s, signed)",
        )
        _check_time(self.start, f"{name}.start")
        _check_positive(self.duration, f"{name}.duration", "s")
        _check_limits(self, name, ("max_acceleration", "max_jerk"))
        speed_up = self._speed_up_time()
        require(
            self.duration >= speed_up,
            f"{name}.duration",
            self.duration,
            f">= {speed_up:.4g} s, the time max_acceleration and max_jerk need to reach "
            f"the rate {self.rate:g} {_unit(self.axis)}/s",
        )

    def _speed_up_time(self) -> float:
        v, a, j = abs(self.rate), self.max_acceleration, self.max_jerk
        return a / j + v / a if v * j >= a * a else 2.0 * math.sqrt(v / j)

    def build(self) -> TermSignal:
        i = AXES.index(self.axis)
        scale = SI_PER_UNIT[i]
        profile = double_s(
            self.rate * self.duration * scale,
            abs(self.rate) * scale,
            self.max_acceleration * scale,
            self.max_jerk * scale,
            start=self.start,
        )
        return AxisProfiles({i: profile})


@dataclass
class Waypoints(Term):
    """Poses to pass through at rest: ``poses[i]`` (6 offsets from home: x, y, z in mm,
    roll, pitch, yaw in deg) is left at ``times[i]`` (s, increasing) and ``poses[i+1]``
    reached by ``times[i+1]``. Before ``times[0]`` the command rests at ``poses[0]``, after
    the last time at the last pose.

    ``profile``: ``min_jerk`` moves on the quintic in exactly ``times[i+1] - times[i]``;
    ``trapezoidal`` moves each axis by the jerk-limited trapezoid of :class:`Step` within
    ``max_velocity``, ``max_acceleration``, ``max_jerk`` (6 values each, per axis, mm or deg
    per s, s^2, s^3), every axis slowed to the slowest one's time, then rests until
    ``times[i+1]`` (refused if the limits need longer)."""

    times: list[float] = field(default_factory=list)
    poses: list[list[float]] = field(default_factory=list)
    profile: str = "min_jerk"
    max_velocity: list[float] = field(default_factory=list)
    max_acceleration: list[float] = field(default_factory=list)
    max_jerk: list[float] = field(default_factory=list)

    _LIMITS = ("max_velocity", "max_acceleration", "max_jerk")

    def validate(self, name: str = "waypoints") -> None:
        times = self.times
        require(
            len(times) >= 1 and all(_finite(t) and t >= 0 for t in times),
            f"{name}.times",
            times,
            "at least one time >= 0 s",
        )
        for i in range(1, len(times)):
            require(
                times[i] > times[i - 1],
                f"{name}.times[{i}]",
                times[i],
                f"> times[{i - 1}] = {times[i - 1]} s (strictly increasing)",
            )
        require(
            len(self.poses) == len(times),
            f"{name}.poses",
            f"{len(self.poses)} poses",
            f"one pose per time ({len(times)})",
        )
        for i, pose in enumerate(self.poses):
            require(
                len(pose) == 6 and all(_finite(v) for v in pose),
                f"{name}.poses[{i}]",
                pose,
                "6 finite offsets from home [x, y, z (mm), roll, pitch, yaw (deg)]",
            )
        require(self.profile in PROFILES, f"{name}.profile", self.profile, " or ".join(PROFILES))
        if self.profile == "trapezoidal":
            for limit in self._LIMITS:
                values = getattr(self, limit)
                require(
                    len(values) == 6 and all(_finite(v) and v > 0 for v in values),
                    f"{name}.{limit}",
                    values,
                    "6 values > 0, one per axis (mm or deg per s, s^2, s^3), for the "
                    "trapezoidal profile",
                )
            self._trapezoids(name)

    def _trapezoids(self, name: str) -> list[list[JerkProfile]]:
        """Per segment, per axis, the jerk-limited move stretched to the slowest axis."""
        poses = np.asarray(self.poses, dtype=float) * SI_PER_UNIT
        limits = [np.asarray(getattr(self, k)) * SI_PER_UNIT for k in self._LIMITS]
        segments = []
        for i in range(len(self.times) - 1):
            moves = [
                double_s(poses[i + 1, k] - poses[i, k], *(lim[k] for lim in limits))
                for k in range(6)
            ]
            needed = max(move.duration for move in moves)
            gap = self.times[i + 1] - self.times[i]
            require(
                needed <= gap * (1 + 1e-12),
                f"{name}.times[{i + 1}]",
                self.times[i + 1],
                f">= {self.times[i] + needed:.6g} s: the move from poses[{i}] needs "
                f"{needed:.4g} s at the trapezoidal limits",
            )
            segments.append([_shifted(stretched(m, needed), self.times[i]) for m in moves])
        return segments

    def build(self) -> TermSignal:
        times = np.asarray(self.times, dtype=float)
        poses = np.asarray(self.poses, dtype=float) * SI_PER_UNIT
        if self.profile == "min_jerk":
            return MinimumJerkPath(times, poses)
        segments = self._trapezoids("waypoints")
        profiles = {
            k: concatenated([segment[k] for segment in segments], position=poses[0, k])
            for k in range(6)
        }
        return AxisProfiles(profiles)


def _shifted(profile: JerkProfile, start: float) -> JerkProfile:
    return JerkProfile(
        profile.breaks - (profile.breaks[0] if profile.breaks.size else 0.0) + start,
        profile.jerk,
        profile.position,
        profile.velocity,
        profile.acceleration,
    )


def _check_window(term, name: str) -> None:
    _check_axis(term.axis, name)
    require(
        _finite(term.amplitude) and term.amplitude >= 0,
        f"{name}.amplitude",
        term.amplitude,
        f">= 0 {_unit(term.axis)}",
    )
    _check_time(term.start, f"{name}.start")
    _check_positive(term.duration, f"{name}.duration", "s")
    _check_positive(term.taper, f"{name}.taper", "s (the fade in and out that keeps it C2)")
    require(
        2.0 * term.taper <= term.duration,
        f"{name}.taper",
        term.taper,
        f"<= duration / 2 = {term.duration / 2:g} s",
    )


def _check_frequency(value, name: str, lowest: float = 0.0) -> None:
    require(
        _finite(value) and lowest < value < NYQUIST_FREQUENCY,
        name,
        value,
        f"({lowest:g}, {NYQUIST_FREQUENCY:.1f}) Hz (below the 3 ms loop's Nyquist frequency)",
    )


@dataclass
class Chirp(Term):
    """``amplitude sin(phi(tau))`` on ``axis`` (mm or deg), its frequency swept from
    ``start_frequency`` to ``end_frequency`` (Hz) over ``duration`` (s) from ``start``,
    ``linear`` or ``logarithmic`` in time; faded in and out over ``taper`` (s)."""

    axis: str = "z"
    amplitude: float = 0.0
    start_frequency: float = 0.1
    end_frequency: float = 10.0
    start: float = 0.0
    duration: float = 10.0
    sweep: str = "logarithmic"
    taper: float = 0.5

    def validate(self, name: str = "chirp") -> None:
        _check_window(self, name)
        _check_frequency(self.start_frequency, f"{name}.start_frequency")
        _check_frequency(self.end_frequency, f"{name}.end_frequency")
        require(self.sweep in SWEEPS, f"{name}.sweep", self.sweep, " or ".join(SWEEPS))

    def frequency(self, tau):
        """The instantaneous frequency (Hz) at ``tau`` s after ``start``."""
        f0, f1, T = self.start_frequency, self.end_frequency, self.duration
        if self.sweep == "linear":
            return f0 + (f1 - f0) * tau / T
        return f0 * (f1 / f0) ** (tau / T)

    def _shape(self, tau):
        f0, f1, T = self.start_frequency, self.end_frequency, self.duration
        f = self.frequency(tau)
        if self.sweep == "linear":
            phase = 2 * math.pi * (f0 * tau + (f1 - f0) * tau**2 / (2 * T))
            dphase, ddphase = 2 * math.pi * f, 2 * math.pi * (f1 - f0) / T
        elif f1 == f0:
            phase, dphase, ddphase = 2 * math.pi * f0 * tau, 2 * math.pi * f0, 0.0
        else:
            rate = math.log(f1 / f0) / T
            phase = 2 * math.pi * f0 * (np.exp(rate * tau) - 1.0) / rate
            dphase, ddphase = 2 * math.pi * f, 2 * math.pi * f * rate
        s, c = np.sin(phase), np.cos(phase)
        return s, dphase * c, ddphase * c - dphase**2 * s

    def build(self) -> TermSignal:
        i = AXES.index(self.axis)
        return WindowedSignal(
            i, self.amplitude * SI_PER_UNIT[i], self.start, self.duration, self.taper, self._shape
        )


@dataclass
class Multisine(Term):
    """A sum of sines on ``axis``, ``amplitude`` (mm or deg) each, at ``frequencies`` (Hz)
    with ``phases`` (deg; empty: Schroeder's ``-180 k (k - 1) / K``, which keeps the peak of
    the sum low), from ``start`` for ``duration`` (s), faded in and out over ``taper`` (s).
    Frequencies that are whole multiples of ``1 / period`` make it periodic in ``period``
    (no leakage in a spectrum over whole periods): see :meth:`over_band`."""

    axis: str = "z"
    amplitude: float = 0.0
    frequencies: list[float] = field(default_factory=list)
    phases: list[float] = field(default_factory=list)
    start: float = 0.0
    duration: float = 10.0
    taper: float = 0.5

    @classmethod
    def over_band(
        cls,
        axis: str,
        amplitude: float,
        band: tuple[float, float],
        *,
        count: int = 20,
        period: float = 10.0,
        start: float = 0.0,
        periods: int = 3,
        taper: float | None = None,
    ) -> "Multisine":
        """``count`` log-spaced frequencies over ``band`` (Hz), each rounded to a distinct
        whole multiple of ``1 / period`` inside the band (so fewer when it is narrow), held for
        ``periods`` whole periods plus a taper of one period at each end (default)."""
        low, high = band
        require(
            0 < low < high < NYQUIST_FREQUENCY,
            "multisine band",
            band,
            f"0 < low < high < {NYQUIST_FREQUENCY:.1f} Hz",
        )
        base = 1.0 / period
        lowest, highest = max(1, math.ceil(low / base - 1e-9)), math.floor(high / base + 1e-9)
        require(
            highest >= lowest,
            "multisine band",
            band,
            f"a band holding a whole multiple of 1 / period = {base:g} Hz",
        )
        multiples = np.unique(
            np.clip(np.round(np.geomspace(low, high, count) / base), lowest, highest).astype(int)
        )
        taper = period if taper is None else taper
        return cls(
            axis=axis,
            amplitude=amplitude,
            frequencies=[float(m * base) for m in multiples],
            start=start,
            duration=periods * period + 2 * taper,
            taper=taper,
        )

    def validate(self, name: str = "multisine") -> None:
        _check_window(self, name)
        require(len(self.frequencies) >= 1, f"{name}.frequencies", self.frequencies, ">= 1 Hz")
        for i, f in enumerate(self.frequencies):
            _check_frequency(f, f"{name}.frequencies[{i}]")
        require(
            len(self.phases) in (0, len(self.frequencies))
            and all(_finite(p) for p in self.phases),
            f"{name}.phases",
            self.phases,
            f"[] (Schroeder phases) or {len(self.frequencies)} finite angles in deg",
        )

    def phase_angles(self) -> np.ndarray:
        """The phases (rad): the given ones, or Schroeder's."""
        if self.phases:
            return np.radians(self.phases)
        k = np.arange(1, len(self.frequencies) + 1)
        return -math.pi * k * (k - 1) / len(self.frequencies)

    def _shape(self, tau):
        omega = 2 * math.pi * np.asarray(self.frequencies)
        phase = np.multiply.outer(tau, omega) + self.phase_angles()
        s, c = np.sin(phase), np.cos(phase)
        return s.sum(axis=1), (c * omega).sum(axis=1), -(s * omega**2).sum(axis=1)

    def peak(self) -> float:
        """The largest ``|sum|`` once faded in (mm or deg), sampled at 1/20 of the highest
        frequency's period over the duration."""
        step = 0.05 / max(self.frequencies)
        tau = np.arange(0.0, self.duration, step)
        return self.amplitude * float(np.max(np.abs(self._shape(tau)[0])))

    def build(self) -> TermSignal:
        i = AXES.index(self.axis)
        return WindowedSignal(
            i, self.amplitude * SI_PER_UNIT[i], self.start, self.duration, self.taper, self._shape
        )


@dataclass
class Offset(Term):
    """A constant offset from home, ``pose`` = [x, y, z (mm), roll, pitch, yaw (deg)]: an
    operating point for the other terms (with ``command.fade_in`` = 0 the run starts there,
    at rest; with a fade-in the command moves there smoothly)."""

    pose: list[float] = field(default_factory=lambda: [0.0] * 6)

    def validate(self, name: str = "offset") -> None:
        require(
            len(self.pose) == 6 and all(_finite(v) for v in self.pose),
            f"{name}.pose",
            self.pose,
            "6 finite offsets from home [x, y, z (mm), roll, pitch, yaw (deg)]",
        )

    def build(self) -> TermSignal:
        return ConstantOffset(np.asarray(self.pose, dtype=float) * SI_PER_UNIT)


#: Every term a command may hold, by its YAML tag (``!Step`` ...); an untagged mapping in
#: ``command.terms`` is a Step (Drake's reading of the first member of a Union).
TERM_TYPES = (Step, Ramp, Waypoints, Chirp, Multisine, Offset)
