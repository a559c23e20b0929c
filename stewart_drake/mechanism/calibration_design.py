"""Which poses to measure for a kinematic calibration (docs/calibration.md, "Pose
selection"): candidates inside the workspace, and a D-optimal choice among them.

* :func:`candidate_poses`: poses drawn uniformly in a box around home, kept when every leg
  stays inside its stroke by a margin and the platform's Jacobian is well conditioned (the
  workspace test of the commands, :func:`stewart_drake.digital.commands
  .check_command_in_workspace`, applied pose by pose).
* :func:`select_poses`: the D-optimal design: the N candidates that maximise ``log det`` of
  the information matrix ``M = sum_j A_j^T A_j`` of the whitened identification Jacobian
  (``A_j``: pose j's six rows, :func:`.calibration.whitened_jacobian`), chosen greedily
  (each step adds the candidate of largest ``log det(I + A_c M^-1 A_c^T)``) and then
  improved by exchanges (Fedorov: swap a chosen pose for a candidate while ``det M`` grows).
  D-optimality minimises the volume of the parameters' confidence ellipsoid and, unlike
  E- or A-optimality, does not depend on the parameters' units.
* ``select_poses(..., method="random")``: N candidates at random, the design's reference.
* :func:`travel_order`: the order to visit them in (nearest neighbour from home).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stewart_drake.framework.errors import ConfigurationError, require
from stewart_drake.mechanism import calibration as cal
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics, jacobian

#: Largest condition number of the platform's Jacobian at a candidate (home: 16).
MAX_POSE_CONDITION = 100.0
#: Exchange passes at most; a pass stops the search when no swap raises log det by this.
EXCHANGE_PASSES, EXCHANGE_GAIN = 10, 1e-6
#: Metres per radian when the visiting order weighs a rotation against a translation
#: (a rotation moves the top joints by about the top plate's radius).
TRAVEL_RADIUS = 0.16


@dataclass(frozen=True)
class CandidateBox:
    """Where candidates are drawn: ``home +/- [translation_range] * 3 +/- [rotation_range]
    * 3`` (m, rad), kept with every leg at least ``margin`` (m) inside its stroke."""

    translation_range: float = 0.05
    rotation_range: float = math.radians(12.0)
    margin: float = 0.005

    def __post_init__(self):
        for name, upper in (
            ("translation_range", 0.2),
            ("rotation_range", math.radians(45.0)),
            ("margin", 0.05),
        ):
            value = getattr(self, name)
            require(
                math.isfinite(value) and 0 <= value <= upper,
                f"candidates.{name}",
                value,
                f"[0, {upper:g}]",
            )


def in_workspace(geometry: PlatformGeometry, poses, margin: float) -> np.ndarray:
    """(N,) bool: every leg of ``geometry`` at ``poses`` (N, 6) within ``[stroke_min +
    margin, stroke_max - margin]`` and the Jacobian's condition number at most
    :data:`MAX_POSE_CONDITION`."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    lengths = inverse_kinematics(geometry, poses)
    inside = np.all(
        (lengths >= geometry.stroke_min + margin) & (lengths <= geometry.stroke_max - margin),
        axis=1,
    )
    condition = np.full(len(poses), math.inf)
    if inside.any():
        condition[inside] = np.linalg.cond(jacobian(geometry, poses[inside]))
    return inside & (condition <= MAX_POSE_CONDITION)


def candidate_poses(
    geometry: PlatformGeometry,
    count: int,
    rng: np.random.Generator,
    box: CandidateBox = CandidateBox(),
) -> np.ndarray:
    """``count`` poses (count, 6) drawn uniformly in ``box`` around ``geometry``'s home and
    inside its workspace (:func:`in_workspace`)."""
    require(isinstance(count, int) and count >= 1, "candidates", count, "an integer >= 1")
    half = np.array([box.translation_range] * 3 + [box.rotation_range] * 3)
    kept = []
    total = 0
    for _ in range(100):
        trial = geometry.home_pose + rng.uniform(-1.0, 1.0, (2 * count, 6)) * half
        kept.append(trial[in_workspace(geometry, trial, box.margin)])
        total += len(kept[-1])
        if total >= count:
            return np.concatenate(kept)[:count]
    require(False, "candidates", box, "a box with poses inside the workspace")


@dataclass
class Design:
    """Chosen poses: ``indices`` into the candidates, ``poses`` (N, 6), the design's
    ``log_det`` of the information matrix (whitened, parameters in SI units), and the
    ``identifiability`` it gives at the parameters it was designed for."""

    indices: np.ndarray
    poses: np.ndarray
    log_det: float
    identifiability: cal.Identifiability
    method: str

    def summary(self) -> dict:
        a = self.identifiability
        return {
            "method": self.method,
            "poses": int(len(self.indices)),
            "log_det": self.log_det,
            "condition_number": a.condition_number,
            "smallest_singular_value": float(a.singular_values[-1]),
            "singular_values": a.singular_values.tolist(),
        }


def whitened_rows(
    parameters: cal.KinematicParameters,
    poses,
    reading_std: float,
    instrument: cal.InstrumentNoise,
    free=cal.DEFAULT_FREE,
) -> np.ndarray:
    """(N, 6, p): each pose's whitened rows of the identification Jacobian."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    terms = cal.model_terms(parameters, poses, free)
    std = np.broadcast_to(np.asarray(reading_std, dtype=float), poses.shape)
    return cal.residual_whiteners(terms, instrument, std) @ terms.jacobian(free)


def _log_det(M: np.ndarray) -> float:
    sign, value = np.linalg.slogdet(M)
    return float(value) if sign > 0 else -math.inf


def _gains(A: np.ndarray, M_inv: np.ndarray) -> np.ndarray:
    """log det(I + A_c M^-1 A_c^T) for every candidate's rows A_c (K, 6, p)."""
    S = (A @ M_inv) @ np.swapaxes(A, 1, 2) + np.eye(cal.LEGS)
    sign, value = np.linalg.slogdet(S)
    return np.where(sign > 0, value, -np.inf)


def d_optimal(A: np.ndarray, count: int) -> np.ndarray:
    """Indices of ``count`` rows-blocks of ``A`` (K, 6, p) maximising ``log det sum A^T A``:
    greedy from a small ridge, then exchanges (see the module docstring)."""
    K, _, p = A.shape
    scale = np.sqrt(np.einsum("kip,kip->p", A, A) / K)  # columns to unit size: numerics only
    A = A / np.where(scale > 0, scale, 1.0)
    M = 1e-9 * np.eye(p)
    chosen = []
    available = np.ones(K, dtype=bool)
    for _ in range(count):
        gains = np.where(available, _gains(A, np.linalg.inv(M)), -np.inf)
        best = int(np.argmax(gains))
        chosen.append(best)
        available[best] = False
        M = M + A[best].T @ A[best]
    M = M - 1e-9 * np.eye(p)
    for _ in range(EXCHANGE_PASSES):
        improved = False
        for position in range(count):
            out = chosen[position]
            reduced = M - A[out].T @ A[out]
            if _log_det(reduced) == -math.inf:
                continue
            gains = np.where(available, _gains(A, np.linalg.inv(reduced)), -np.inf)
            best = int(np.argmax(gains))
            current = _log_det(M) - _log_det(reduced)
            if gains[best] > current + EXCHANGE_GAIN:
                chosen[position] = best
                available[best], available[out] = False, True
                M = reduced + A[best].T @ A[best]
                improved = True
        if not improved:
            break
    return np.array(chosen)


def select_poses(
    parameters: cal.KinematicParameters,
    candidates,
    count: int,
    *,
    reading_std: float,
    instrument: cal.InstrumentNoise = cal.InstrumentNoise(),
    free=cal.DEFAULT_FREE,
    method: str = "d-optimal",
    rng: np.random.Generator | None = None,
) -> Design:
    """``count`` of ``candidates`` (K, 6) by ``method``: ``d-optimal``
    (:func:`d_optimal`) or ``random`` (needs ``rng``). Refused (ConfigurationError): too
    few poses for the parameters, more than the candidates, or a design that leaves a
    direction unidentifiable (named)."""
    require(method in DESIGNS, "calibration design", method, f"one of {list(DESIGNS)}")
    candidates = np.atleast_2d(np.asarray(candidates, dtype=float))
    free = cal.check_blocks(free)
    cal.check_pose_count(count, free)
    require(
        count <= len(candidates),
        "calibration poses",
        count,
        f"<= the {len(candidates)} candidates",
    )
    if method == "d-optimal":
        indices = d_optimal(
            whitened_rows(parameters, candidates, reading_std, instrument, free), count
        )
    else:
        require(rng is not None, "calibration design", method, "a random generator for 'random'")
        indices = rng.choice(len(candidates), size=count, replace=False)
    return design_of(
        parameters,
        candidates[indices],
        reading_std=reading_std,
        instrument=instrument,
        free=free,
        method=method,
        indices=indices,
    )


def design_of(
    parameters: cal.KinematicParameters,
    poses,
    *,
    reading_std: float,
    instrument: cal.InstrumentNoise = cal.InstrumentNoise(),
    free=cal.DEFAULT_FREE,
    method: str = "given",
    indices=None,
) -> Design:
    """The :class:`Design` of measuring ``poses`` (N, 6); refused (ConfigurationError) when
    they are too few or leave a direction unidentifiable (named)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    free = cal.check_blocks(free)
    cal.check_pose_count(len(poses), free)
    rows = whitened_rows(parameters, poses, reading_std, instrument, free).reshape(
        -1, cal.layout(free).size
    )
    analysis = cal.analyse_jacobian(rows, parameters, poses, free)
    if not analysis.identifiable:
        raise ConfigurationError(analysis.refusal())
    indices = np.arange(len(poses)) if indices is None else np.asarray(indices)
    return Design(indices, poses, _log_det(rows.T @ rows), analysis, method)


#: The designs :func:`select_poses` knows.
DESIGNS = ("d-optimal", "random")


def travel_order(poses, start) -> np.ndarray:
    """A visiting order of ``poses`` (N, 6) from ``start``: always the nearest pose next
    (distance: translation plus rotation times :data:`TRAVEL_RADIUS`)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    weight = np.array([1.0] * 3 + [TRAVEL_RADIUS] * 3)
    left = list(range(len(poses)))
    order, here = [], np.asarray(start, dtype=float)
    while left:
        distance = [np.linalg.norm((poses[k] - here) * weight) for k in left]
        nearest = left.pop(int(np.argmin(distance)))
        order.append(nearest)
        here = poses[nearest]
    return np.array(order, dtype=int)
