"""Frequency responses estimated from sampled records of an input and an output, and the
numbers a control engineer reads off them (docs/frequency_response.md).

The input is a periodic multisine (:class:`~stewart_drake.digital.trajectories.Multisine`,
its lines whole multiples of ``1 / period``), recorded over whole periods in periodic
steady state. The spectra are Welch's (``scipy.signal.welch`` and ``scipy.signal.csd``)
with one period per segment, a rectangular window and no overlap: every excited line then
falls on a bin, with no leakage, and the average runs over the periods. At each excited
line ``f_k``:

- the **H1 estimate** ``H(f_k) = S_uy(f_k) / S_uu(f_k)`` (``S_uy = E[conj(U) Y]``), which
  output noise does not bias;
- the **coherence** ``gamma^2 = |S_uy|^2 / (S_uu S_yy)``: the share of the output's power
  at that line that is the periodic response to the input (1: none of it is noise or
  transient);
- the **normalised random error** of ``|H|`` (and the standard deviation of its phase, in
  rad), ``sqrt(1 - gamma^2) / (|gamma| sqrt(2 n))`` over ``n`` periods (Bendat and Piersol,
  *Random Data*, 4th ed., Wiley 2010, Ch. 9).

In a closed loop the loop's own noise reaches an internal signal ``u`` and the output
``y`` alike, and H1 from ``u`` to ``y`` is biased; :func:`estimate_through_reference`
uses the loop's exogenous reference ``r`` as an instrument, ``H = S_ry / S_ru`` (the
indirect method of measurements in feedback; Pintelon and Schoukens, *System
Identification: A Frequency Domain Approach*, 2nd ed., Wiley 2012).

A response is returned as a :class:`FrequencyResponse`; :func:`response_metrics` gives the
-3 dB bandwidth, the resonance peak and its frequency and the phase at a frequency, from
the lines whose coherence passes the threshold only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal

from stewart_drake.framework.errors import require

#: Lines below this coherence are drawn and stored, but left out of the metrics. The
#: estimator is held to 1 dB and 5 deg where the coherence exceeds it (its validation on
#: systems of known response, tests/test_frequency_response.py).
COHERENCE_THRESHOLD = 0.99
#: The bandwidth's level: where the magnitude first falls this far below 0 dB.
BANDWIDTH_LEVEL_DB = -3.0


@dataclass
class FrequencyResponse:
    """A frequency response at the excited lines: ``frequency`` (Hz, increasing),
    ``response`` (complex, output unit per input unit), ``coherence`` (0-1) and
    ``segments`` (the periods averaged)."""

    frequency: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    segments: int
    input_unit: str = ""
    output_unit: str = ""

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.response)

    @property
    def magnitude_db(self) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(self.magnitude)

    @property
    def phase_deg(self) -> np.ndarray:
        """The phase in deg, unwrapped from the lowest line (which is in (-180, 180])."""
        return np.degrees(np.unwrap(np.angle(self.response)))

    @property
    def random_error(self) -> np.ndarray:
        """The normalised random error of ``|H|`` at each line (also the phase's standard
        deviation in rad), from the coherence and the number of periods."""
        g2 = np.clip(self.coherence, 1e-12, 1.0)
        return np.sqrt(1.0 - g2) / (np.sqrt(g2) * math.sqrt(2.0 * self.segments))

    def reliable(self, threshold: float = COHERENCE_THRESHOLD) -> np.ndarray:
        """The lines whose coherence exceeds ``threshold`` (a boolean mask)."""
        return np.isfinite(self.response) & (self.coherence > threshold)

    def at(self, z: np.ndarray) -> FrequencyResponse:
        """The same lines with another ``response`` (e.g. a ratio of two estimates)."""
        return FrequencyResponse(
            self.frequency, z, self.coherence, self.segments, self.input_unit, self.output_unit
        )

    def to_dict(self) -> dict:
        """The lines as JSON-ready lists (magnitude, dB, unwrapped phase, coherence)."""
        return {
            "frequency_hz": self.frequency.tolist(),
            "magnitude": self.magnitude.tolist(),
            "magnitude_db": self.magnitude_db.tolist(),
            "phase_deg": self.phase_deg.tolist(),
            "coherence": self.coherence.tolist(),
            "random_error": self.random_error.tolist(),
            "periods": self.segments,
            "unit": f"{self.output_unit}/{self.input_unit}"
            if self.input_unit != self.output_unit
            else "1",
        }


def period_samples(period: float, sample_time: float) -> int:
    """The samples in one period; refused unless the period is a whole number of them."""
    n = period / sample_time
    require(
        sample_time > 0 and n >= 4 and abs(n - round(n)) < 1e-6,
        "excitation period",
        period,
        f"a whole number (>= 4) of samples of {sample_time:g} s",
    )
    return int(round(n))


def excited_bins(frequencies, period: float) -> np.ndarray:
    """The bin of each excited line in a spectrum over one period (``f period``); refused
    unless every line is a whole multiple of ``1 / period``."""
    f = np.asarray(frequencies, dtype=float)
    k = f * period
    require(
        f.size > 0 and np.all(np.abs(k - np.round(k)) < 1e-6) and np.all(np.round(k) >= 1),
        "excited frequencies",
        f.tolist(),
        f"whole multiples of 1 / period = {1.0 / period:g} Hz",
    )
    return np.round(k).astype(int)


def line_spectra(u, y, sample_time: float, period: float):
    """Welch's auto and cross spectra of ``u`` and ``y`` (1-D, the same length, whole
    periods) over one-period rectangular segments without overlap, each segment's mean
    removed: ``(frequency, S_uu, S_yy, S_uy, segments)``, ``S_uy = E[conj(U) Y]``."""
    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    n = period_samples(period, sample_time)
    require(
        u.shape == y.shape and u.ndim == 1,
        "records",
        f"{u.shape} and {y.shape}",
        "two 1-D records of the same length",
    )
    require(
        u.size >= n and u.size % n == 0,
        "record length",
        u.size,
        f"a whole number of periods of {n} samples",
    )
    fs = 1.0 / sample_time
    options = dict(fs=fs, window="boxcar", nperseg=n, noverlap=0, detrend="constant")
    f, s_uu = scipy.signal.welch(u, **options)
    _, s_yy = scipy.signal.welch(y, **options)
    _, s_uy = scipy.signal.csd(u, y, **options)
    return f, s_uu, s_yy, s_uy, u.size // n


def estimate_response(
    u, y, sample_time: float, period: float, frequencies, *, input_unit="", output_unit=""
) -> FrequencyResponse:
    """The H1 estimate of the response from ``u`` to ``y`` at the excited ``frequencies``
    (Hz, whole multiples of ``1 / period``), with its coherence (module docstring)."""
    _, s_uu, s_yy, s_uy, segments = line_spectra(u, y, sample_time, period)
    k = excited_bins(frequencies, period)
    require(
        np.all(k < s_uu.size - 1),
        "excited frequencies",
        list(frequencies),
        f"below the Nyquist frequency {0.5 / sample_time:g} Hz",
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        h = s_uy[k] / s_uu[k]
        coherence = np.abs(s_uy[k]) ** 2 / (s_uu[k] * s_yy[k])
    return FrequencyResponse(
        np.asarray(frequencies, dtype=float),
        h,
        np.nan_to_num(coherence.real, nan=0.0),
        segments,
        input_unit,
        output_unit,
    )


def estimate_through_reference(
    r, u, y, sample_time: float, period: float, frequencies, *, input_unit="", output_unit=""
) -> FrequencyResponse:
    """The response from ``u`` to ``y``, both inside a loop driven by the exogenous ``r``:
    ``(S_ry / S_rr) / (S_ru / S_rr)``; its coherence is the lesser of ``r``'s with ``u``
    and with ``y``."""
    to_u = estimate_response(r, u, sample_time, period, frequencies)
    to_y = estimate_response(r, y, sample_time, period, frequencies)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = to_y.response / to_u.response
    return FrequencyResponse(
        to_u.frequency,
        h,
        np.minimum(to_u.coherence, to_y.coherence),
        to_u.segments,
        input_unit,
        output_unit,
    )


# ------------------------------------------------------------------------------------------
# What is read off a response
# ------------------------------------------------------------------------------------------
def _interpolate_log(f, values, at: float) -> float | None:
    """``values`` at ``at`` Hz, linear in log frequency between the lines around it (None
    outside the lines)."""
    if f.size == 0 or at < f[0] or at > f[-1]:
        return None
    return float(np.interp(math.log(at), np.log(f), values))


def bandwidth(
    response: FrequencyResponse,
    threshold: float = COHERENCE_THRESHOLD,
    level_db: float = BANDWIDTH_LEVEL_DB,
) -> dict:
    """The lowest frequency at which ``|H|`` falls below ``level_db`` (re 1, i.e. 0 dB),
    interpolated linearly in dB and log frequency between the two reliable lines around
    the crossing: ``{"hz": value, "bound": "within" | "above" | "below"}``, ``above``
    when it stays over the level up to the last reliable line (the bandwidth is beyond it:
    ``hz`` is that line) and ``below`` when the first reliable line is already under it."""
    keep = response.reliable(threshold)
    f, db = response.frequency[keep], response.magnitude_db[keep]
    if f.size == 0:
        return {"hz": None, "bound": "no reliable line"}
    under = np.flatnonzero(db < level_db)
    if under.size == 0:
        return {"hz": float(f[-1]), "bound": "above"}
    i = int(under[0])
    if i == 0:
        return {"hz": float(f[0]), "bound": "below"}
    x0, x1 = math.log(f[i - 1]), math.log(f[i])
    share = (level_db - db[i - 1]) / (db[i] - db[i - 1])
    return {"hz": float(math.exp(x0 + share * (x1 - x0))), "bound": "within"}


def resonance_peak(response: FrequencyResponse, threshold: float = COHERENCE_THRESHOLD) -> dict:
    """The largest ``|H|`` over the reliable lines and its line: ``{"magnitude",
    "db", "hz"}`` (at the lines' resolution, ``1 / period``)."""
    keep = np.flatnonzero(response.reliable(threshold))
    if keep.size == 0:
        return {"magnitude": None, "db": None, "hz": None}
    i = keep[np.argmax(response.magnitude[keep])]
    return {
        "magnitude": float(response.magnitude[i]),
        "db": float(response.magnitude_db[i]),
        "hz": float(response.frequency[i]),
    }


def phase_at(
    response: FrequencyResponse, frequency: float, threshold: float = COHERENCE_THRESHOLD
) -> float | None:
    """The unwrapped phase (deg) at ``frequency`` Hz: the line's own if it is an excited
    reliable line, else interpolated in log frequency between the reliable lines around it
    (None outside them)."""
    keep = response.reliable(threshold)
    return _interpolate_log(response.frequency[keep], response.phase_deg[keep], frequency)


def response_metrics(
    response: FrequencyResponse,
    *,
    threshold: float = COHERENCE_THRESHOLD,
    phase_frequency: float = 1.0,
    with_bandwidth: bool = True,
) -> dict:
    """The numbers of one response, from its reliable lines: the lowest reliable line's
    magnitude (and in dB), the -3 dB bandwidth (``with_bandwidth``; a response whose unity
    is 0 dB), the resonance peak and its frequency, the phase at ``phase_frequency`` Hz,
    and the count of reliable lines."""
    keep = np.flatnonzero(response.reliable(threshold))
    low = int(keep[0]) if keep.size else None
    return {
        "low_frequency_hz": None if low is None else float(response.frequency[low]),
        "low_frequency_magnitude": None if low is None else float(response.magnitude[low]),
        "low_frequency_db": None if low is None else float(response.magnitude_db[low]),
        "bandwidth": bandwidth(response, threshold) if with_bandwidth else None,
        "peak": resonance_peak(response, threshold),
        "phase_frequency_hz": phase_frequency,
        "phase_deg": phase_at(response, phase_frequency, threshold),
        "reliable_lines": int(keep.size),
        "lines": int(response.frequency.size),
    }
