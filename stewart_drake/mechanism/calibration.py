"""Kinematic calibration of the 6-6 platform (docs/calibration.md): where the twelve joint
centres are and what the encoders read, identified from poses that an external instrument
(a laser tracker, a CMM) measures, by weighted nonlinear least squares on the leg-length
residuals (``scipy.optimize.least_squares``).

The model of the reading of encoder i at measured pose j (docs/calibration.md, "Model")::

    z_ij = L0_i + (1 + s_i) (l_ij - L0_i) + o_i,     l_ij = || P_L(b_i; pose_j) - a_i ||
    P_L  = t_B + R_B (p_j + R_j (t_U + R_U b_i))

``a_i`` (in L) and ``b_i`` (in U) are the joint centres, ``o_i`` the zero offset (the
sensor's zero offset and bias together: no measurement tells them apart), ``s_i`` the scale
error, ``L0_i`` the reference length the encoder is homed to, ``(p_j, R_j)`` the pose the
instrument measures (its target P in its own frame T) and ``(t_B, R_B)``, ``(t_U, R_U)`` the
registration of the instrument's frames to L and U (``R = exp([r]x)``, rotation vectors).

Which of these are identified is a choice of parameter blocks (:data:`BLOCKS`);
:data:`DEFAULT_FREE` are the 36 joint coordinates and the six zero offsets. The frames L and
U are the instrument's (registration zero and fixed) and the reference lengths are the
homing length: left free, either makes the problem singular (:func:`identifiability` shows
the null space and names it; :func:`identify` refuses it, naming the directions).

The measurement noise is the instrument's (per-axis position and orientation standard
deviations, :class:`InstrumentNoise`) and the encoders' (``reading_std``). The pose noise
enters every leg's residual of one pose through the leg-length Jacobian, so each pose's six
residuals are whitened with their covariance ``C_j = G_j S G_j^T + diag(reading_std^2)``
(``G_j``: readings by pose error): the least squares is the maximum-likelihood estimate to
first order, and its parameter covariance is ``(J_w^T J_w)^-1`` of the whitened Jacobian.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import svd
from scipy.optimize import least_squares
from scipy.stats import chi2 as chi_square

from stewart_drake.framework.errors import ConfigurationError, require
from stewart_drake.framework.layouts import Layout
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.rotations import (
    euler_rate_matrix,
    rotation_from_vector,
    rotation_matrix,
    rotation_vector_jacobian,
    rpy_from_rotation,
)

LEGS = 6
#: One arc-second (rad).
ARCSECOND = math.pi / (180.0 * 3600.0)
#: The parameter blocks the model knows: name -> (shape, what it is). Joint and per-leg
#: blocks are leg-major (``a1.x, a1.y, a1.z, a2.x, ...``).
BLOCKS = {
    "base_points": ((LEGS, 3), "joint centres a_i in L (m)"),
    "top_points": ((LEGS, 3), "joint centres b_i in U (m)"),
    "zero_offsets": ((LEGS,), "encoder zero offsets o_i (m)"),
    "scale_errors": ((LEGS,), "encoder scale errors s_i"),
    "reference_lengths": ((LEGS,), "encoder reference lengths L0_i (m)"),
    "base_frame": ((6,), "registration of the instrument's frame T in L [t (m), r (rad)]"),
    "top_frame": ((6,), "registration of U in the instrument's target frame P [t, r]"),
}
#: The identified blocks unless told otherwise: the 36 joint coordinates and six offsets.
DEFAULT_FREE = ("base_points", "top_points", "zero_offsets")
#: A singular value below this fraction of the largest (of the column-scaled, whitened
#: Jacobian) spans a direction that the data do not determine.
RANK_TOLERANCE = 1e-9
#: Least-squares tolerances: tight enough that noise-free data give the truth to 1e-9 m.
SOLVER_TOLERANCE = 1e-15
#: Passes of the weights: each pass evaluates the residual covariance at the previous
#: estimate (the second changes the estimate by a small fraction of its std).
WEIGHT_PASSES = 2
_AXES = "xyz"


def parameter_labels(free=DEFAULT_FREE) -> list[str]:
    """A name per parameter of the blocks ``free``, in the vector's order: ``a3.x``,
    ``b1.z``, ``o2`` (zero offset), ``s4`` (scale error), ``L0_5``, ``T.tx`` / ``T.rz``
    (the instrument's base frame), ``P.tx`` (its target frame)."""
    labels = []
    for name in free:
        if name in ("base_points", "top_points"):
            letter = "a" if name == "base_points" else "b"
            labels += [f"{letter}{i + 1}.{_AXES[k]}" for i in range(LEGS) for k in range(3)]
        elif name in ("zero_offsets", "scale_errors", "reference_lengths"):
            prefix = {"zero_offsets": "o", "scale_errors": "s", "reference_lengths": "L0_"}[name]
            labels += [f"{prefix}{i + 1}" for i in range(LEGS)]
        else:
            frame = "T" if name == "base_frame" else "P"
            labels += [f"{frame}.{kind}{_AXES[k]}" for kind in "tr" for k in range(3)]
    return labels


def check_blocks(free) -> tuple:
    """``free`` as a tuple of known, distinct block names (ConfigurationError otherwise)."""
    free = tuple(free)
    require(
        len(free) > 0 and len(set(free)) == len(free) and all(b in BLOCKS for b in free),
        "calibration parameters",
        list(free),
        f"distinct blocks of {list(BLOCKS)}",
    )
    return free


def layout(free=DEFAULT_FREE) -> Layout:
    """The parameter vector of the blocks ``free``, in that order."""
    return _layout(check_blocks(free))


@functools.lru_cache(maxsize=64)
def _layout(free: tuple) -> Layout:
    return Layout(*[(name, BLOCKS[name][0]) for name in free])


@dataclass(frozen=True)
class InstrumentNoise:
    """The pose instrument's noise: standard deviations per axis of the position (m) and
    of the orientation (rad, a small rotation ``R_measured = exp([d]x) R`` in its frame).
    The default is a laser tracker's: 10 um and 2 arc-seconds."""

    position_std: float = 10e-6
    orientation_std: float = 2.0 * ARCSECOND

    def __post_init__(self):
        for name in ("position_std", "orientation_std"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, f"instrument.{name}", value, ">= 0")

    def covariance(self) -> np.ndarray:
        """The 6x6 covariance of ``[d position, d orientation]``."""
        return np.diag([self.position_std**2] * 3 + [self.orientation_std**2] * 3)

    def draw(self, poses, rng: np.random.Generator) -> np.ndarray:
        """``poses`` (N, 6) as the instrument measures them: each perturbed by one draw."""
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        out = poses.copy()
        out[:, :3] += self.position_std * rng.standard_normal((len(poses), 3))
        turns = self.orientation_std * rng.standard_normal((len(poses), 3))
        R = rotation_matrix(poses[:, 3:])
        for j in range(len(poses)):
            out[j, 3:] = rpy_from_rotation(rotation_from_vector(turns[j]) @ R[j])
        return out


@dataclass
class KinematicParameters:
    """Everything the reading model depends on (SI; see the module docstring). Build the
    one a geometry stands for with :meth:`of_geometry`."""

    base_points: np.ndarray
    top_points: np.ndarray
    reference_lengths: np.ndarray
    zero_offsets: np.ndarray = field(default_factory=lambda: np.zeros(LEGS))
    scale_errors: np.ndarray = field(default_factory=lambda: np.zeros(LEGS))
    base_frame: np.ndarray = field(default_factory=lambda: np.zeros(6))
    top_frame: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self):
        for name, (shape, _) in BLOCKS.items():
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ConfigurationError(
                    f"calibration parameters.{name} = {value.tolist()!r} is invalid: "
                    f"allowed finite numbers of shape {shape}"
                )
            object.__setattr__(self, name, value)

    @classmethod
    def of_geometry(
        cls, geometry: PlatformGeometry, zero_offsets=None, scale_errors=None
    ) -> KinematicParameters:
        """The geometry's joint centres (its known corrections included), the encoders'
        known zero offsets and scale errors (default zero), homed to its ``home_length``;
        the instrument's frames are L and U."""
        return cls(
            geometry.base_points,
            geometry.top_points,
            np.full(LEGS, geometry.home_length),
            np.zeros(LEGS) if zero_offsets is None else zero_offsets,
            np.zeros(LEGS) if scale_errors is None else scale_errors,
        )

    def vector(self, free=DEFAULT_FREE) -> np.ndarray:
        """The values of the blocks ``free`` as one vector (:func:`layout`)."""
        return np.concatenate([getattr(self, name).ravel() for name in check_blocks(free)])

    def with_vector(self, x, free=DEFAULT_FREE) -> KinematicParameters:
        """A copy with the blocks ``free`` set from the vector ``x``."""
        shape = layout(free)
        x = np.asarray(x, dtype=float)
        return replace(
            self, **{b.name: x[b.start : b.stop].reshape(b.shape).copy() for b in shape}
        )


# -- the reading model ----------------------------------------------------------------------
@dataclass
class ModelTerms:
    """The readings of a set of measured poses and their derivatives.

    ``readings`` (N, 6); ``lengths`` (N, 6) the joint-centre distances; ``blocks``: name ->
    (N, 6, size) derivative of the readings by that block; ``pose`` (N, 6, 6): by the
    measured pose's error ``[d position, d orientation]`` in the instrument's frame."""

    readings: np.ndarray
    lengths: np.ndarray
    blocks: dict
    pose: np.ndarray

    def jacobian(self, free=DEFAULT_FREE) -> np.ndarray:
        """(N, 6, p): the readings by the parameters of ``free``."""
        return np.concatenate([self.blocks[name] for name in free], axis=2)


def _per_leg(values: np.ndarray) -> np.ndarray:
    """(N, 6, k) per-leg derivatives -> (N, 6, 6 k), block-diagonal in the legs."""
    n, legs, k = values.shape
    out = np.zeros((n, legs, legs, k))
    out[:, np.arange(legs), np.arange(legs), :] = values
    return out.reshape(n, legs, legs * k)


def model_terms(parameters: KinematicParameters, poses, blocks=tuple(BLOCKS)) -> ModelTerms:
    """The readings that ``parameters`` predict at the measured ``poses`` (N, 6: ``[x, y,
    z, roll, pitch, yaw]`` of the target in the instrument's frame) and their derivatives
    by the parameter ``blocks`` asked for (all by default) and by the pose."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    P = parameters
    R_B, R_U = rotation_from_vector(P.base_frame[3:]), rotation_from_vector(P.top_frame[3:])
    R = rotation_matrix(poses[:, 3:])  # (N, 3, 3)
    c = P.top_frame[:3] + P.top_points @ R_U.T  # the top points in P (6, 3)
    w = np.einsum("nij,kj->nki", R, c)  # R_j c_i (N, 6, 3)
    v = poses[:, None, :3] + w  # in T
    d = P.base_frame[:3] + v @ R_B.T - P.base_points  # (N, 6, 3), in L
    lengths = np.linalg.norm(d, axis=2)
    gain = 1.0 + P.scale_errors  # (6,)
    readings = P.reference_lengths + gain * (lengths - P.reference_lengths) + P.zero_offsets
    n = d / lengths[..., None]
    n_T = n @ R_B  # R_B^T n, in T
    g = gain[None, :, None]
    terms = ModelTerms(readings, lengths, {}, g * np.concatenate([n_T, np.cross(w, n_T)], axis=2))
    if not blocks:
        return terms
    RR = np.einsum("ij,njk->nik", R_B, R)  # R_B R_j
    n_U = np.einsum("nji,nkj->nki", RR @ R_U, n)  # (R_B R_j R_U)^T n, in U (N, 6, 3)
    derivatives = {
        "base_points": lambda: _per_leg(-g * n),
        "top_points": lambda: _per_leg(g * n_U),
        "zero_offsets": lambda: _per_leg(np.ones(lengths.shape + (1,))),
        "scale_errors": lambda: _per_leg((lengths - P.reference_lengths)[..., None]),
        "reference_lengths": lambda: _per_leg(
            np.broadcast_to(-P.scale_errors, lengths.shape)[..., None]
        ),
        "base_frame": lambda: (
            g
            * np.concatenate(
                [n, np.cross(v @ R_B.T, n) @ rotation_vector_jacobian(P.base_frame[3:])], axis=2
            )
        ),
        "top_frame": lambda: (
            g
            * np.concatenate(
                [
                    np.einsum("nji,nkj->nki", RR, n),
                    np.cross(P.top_points, n_U) @ rotation_vector_jacobian(P.top_frame[3:]).T,
                ],
                axis=2,
            )
        ),
    }
    terms.blocks.update({name: derivatives[name]() for name in blocks})
    return terms


def predicted_readings(parameters: KinematicParameters, poses) -> np.ndarray:
    """The encoder readings (N, 6) that ``parameters`` predict at ``poses`` (N, 6)."""
    return model_terms(parameters, poses, blocks=()).readings


# -- the measurements and their noise -----------------------------------------------------
@dataclass
class Measurements:
    """N measured poses (N, 6, the instrument's, SI), the encoder readings there (N, 6, m),
    the readings' standard deviation (m: a number, or (N, 6)) and the instrument's noise."""

    poses: np.ndarray
    readings: np.ndarray
    reading_std: object = 1e-6
    instrument: InstrumentNoise = field(default_factory=InstrumentNoise)

    def __post_init__(self):
        poses = np.atleast_2d(np.asarray(self.poses, dtype=float))
        readings = np.atleast_2d(np.asarray(self.readings, dtype=float))
        require(
            poses.ndim == 2 and poses.shape[1] == 6 and poses.shape == readings.shape,
            "calibration measurements",
            f"poses {poses.shape}, readings {readings.shape}",
            "poses and readings of the same shape (N, 6)",
        )
        require(
            bool(np.all(np.isfinite(poses)) and np.all(np.isfinite(readings))),
            "calibration measurements",
            "non-finite values",
            "finite poses and readings",
        )
        std = np.broadcast_to(np.asarray(self.reading_std, dtype=float), poses.shape)
        require(
            bool(np.all(np.isfinite(std)) and np.all(std >= 0)),
            "calibration reading_std",
            self.reading_std,
            ">= 0 m",
        )
        self.poses, self.readings, self.reading_std = poses, readings, std.copy()

    @property
    def count(self) -> int:
        return len(self.poses)


def residual_whiteners(
    terms: ModelTerms, instrument: InstrumentNoise, reading_std: np.ndarray
) -> np.ndarray:
    """(N, 6, 6): per pose, ``W_j`` with ``W_j C_j W_j^T = I`` for the covariance ``C_j =
    G_j S G_j^T + diag(reading_std_j^2)`` of its six residuals (``G_j``: readings by the
    pose error, ``S``: the instrument's covariance); ``W_j = chol(C_j)^-1``."""
    G = terms.pose
    C = G @ instrument.covariance() @ np.swapaxes(G, 1, 2)
    C[:, np.arange(LEGS), np.arange(LEGS)] += reading_std**2
    try:
        L = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        raise ConfigurationError(
            "calibration noise is invalid: allowed an instrument or an encoder noise > 0 "
            "(the residuals' covariance is singular)"
        ) from None
    return np.linalg.inv(L)


# -- identifiability ------------------------------------------------------------------------
@dataclass
class Direction:
    """A direction of the parameter space: its name and its unit vector (the labels of
    ``labels``), and the singular value it goes with (of the column-scaled Jacobian)."""

    name: str
    vector: np.ndarray
    singular_value: float

    def as_dict(self) -> dict:
        return {"name": self.name, "singular_value": self.singular_value}


@dataclass
class Identifiability:
    """What a set of poses determines of the parameters ``free`` (at ``parameters``).

    ``singular_values``: of the whitened Jacobian with each column scaled to unit norm (a
    condition number free of the parameters' units; Hollerbach and Wampler's scaled
    Jacobian); ``condition_number`` their ratio (inf when singular); ``null_directions``:
    the directions the data do not determine, named (:func:`named_null_space`);
    ``weakest``: the three least determined directions; ``covariance`` (p x p) and
    ``std`` of the parameters (``None`` / inf when singular); ``rank`` of the Jacobian."""

    free: tuple
    labels: list
    singular_values: np.ndarray
    condition_number: float
    rank: int
    null_directions: list
    weakest: list
    covariance: np.ndarray | None
    std: np.ndarray

    @property
    def identifiable(self) -> bool:
        return self.rank == len(self.labels)

    def refusal(self) -> str:
        """The one-line reason a singular design is refused."""
        names = "; ".join(d.name for d in self.null_directions[:6])
        more = len(self.null_directions) - 6
        return (
            f"calibration design is invalid: it leaves {len(self.null_directions)} parameter "
            f"direction(s) unidentifiable ({names}{f'; and {more} more' if more > 0 else ''}): "
            "fix those parameters or measure poses that move them"
        )

    def summary(self) -> dict:
        return {
            "parameters": len(self.labels),
            "rank": self.rank,
            "condition_number": self.condition_number,
            "singular_values": self.singular_values.tolist(),
            "null_directions": [d.as_dict() for d in self.null_directions],
            "weakest_directions": [d.as_dict() for d in self.weakest],
        }


def whitened_jacobian(
    parameters: KinematicParameters, measurements: Measurements, free=DEFAULT_FREE
) -> np.ndarray:
    """(6N, p): the readings by the parameters, each pose's rows whitened."""
    terms = model_terms(parameters, measurements.poses, free)
    W = residual_whiteners(terms, measurements.instrument, measurements.reading_std)
    return (W @ terms.jacobian(free)).reshape(-1, layout(free).size)


def identifiability(
    parameters: KinematicParameters, measurements: Measurements, free=DEFAULT_FREE
) -> Identifiability:
    """The identifiability of the blocks ``free`` from ``measurements`` at ``parameters``:
    the SVD of the whitened Jacobian, its null space named, the parameters' covariance."""
    free = check_blocks(free)
    J = whitened_jacobian(parameters, measurements, free)
    return analyse_jacobian(J, parameters, measurements.poses, free)


def analyse_jacobian(J: np.ndarray, parameters, poses, free) -> Identifiability:
    """:func:`identifiability` of a whitened Jacobian ``J`` (6N, p) of the blocks ``free``."""
    labels = parameter_labels(free)
    scale = np.linalg.norm(J, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    _, s, Vt = svd(J / scale, full_matrices=J.shape[0] < J.shape[1])
    s = np.concatenate([s, np.zeros(len(labels) - len(s))])
    rank = int(np.sum(s > RANK_TOLERANCE * s[0]))
    directions = Vt / scale  # rows: in the parameters' own units
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    null = named_null_space(J, scale, directions[rank:], s[rank:], parameters, poses, free)
    weakest = [
        Direction(component_name(directions[k], labels), directions[k], float(s[k]))
        for k in range(rank - 1, max(rank - 4, -1), -1)
    ]
    if rank == len(labels):
        covariance = (Vt.T / s**2) @ Vt / np.outer(scale, scale)
        std = np.sqrt(np.diag(covariance))
        condition = float(s[0] / s[-1])
    else:
        covariance, std, condition = None, np.full(len(labels), math.inf), math.inf
    return Identifiability(free, labels, s, condition, rank, null, weakest, covariance, std)


def component_name(vector: np.ndarray, labels, count: int = 4) -> str:
    """``+0.71 a1.x +0.71 b1.x``: the largest components of a direction, signed."""
    order = np.argsort(-np.abs(vector))
    keep = [k for k in order[:count] if abs(vector[k]) >= 0.1 * abs(vector[order[0]])]
    return " ".join(f"{vector[k]:+.2f} {labels[k]}" for k in keep) + (
        " ..." if np.sum(np.abs(vector) > 0.05) > len(keep) else ""
    )


def gauge_generators(parameters: KinematicParameters, poses, free) -> list[tuple[str, np.ndarray]]:
    """Named parameter changes that may leave every reading unchanged (the null space's
    usual members), each a vector over the blocks ``free``; a generator is listed only
    when every block it moves is free (see :func:`named_null_space`)."""
    shape = layout(free)
    P = parameters
    out = []

    def vector(**moves):
        if not all(name in shape.blocks for name in moves):
            return None
        x = np.zeros(shape.size)
        for name, value in moves.items():
            x[shape.slice(name)] = np.asarray(value, dtype=float).ravel()
        return x

    unit = np.eye(3)
    R_U = rotation_from_vector(P.top_frame[3:])
    base_turn = np.linalg.inv(rotation_vector_jacobian(P.base_frame[3:]))
    top_turn = np.linalg.inv(rotation_vector_jacobian(P.top_frame[3:]).T)
    for k in range(3):
        e, axis = unit[k], _AXES[k]
        out.append(
            (
                f"every base point with the instrument's frame, along {axis}",
                vector(base_points=np.tile(e, (LEGS, 1)), base_frame=np.r_[e, 0, 0, 0]),
            )
        )
        out.append(
            (
                f"every base point with the instrument's frame, about {axis}",
                vector(
                    base_points=np.cross(e, P.base_points),
                    base_frame=np.r_[np.cross(e, P.base_frame[:3]), base_turn @ e],
                ),
            )
        )
        out.append(
            (
                f"every top point with the target's frame, along {axis}",
                vector(top_points=-np.tile(R_U.T @ e, (LEGS, 1)), top_frame=np.r_[e, 0, 0, 0]),
            )
        )
        out.append(
            (
                f"every top point with the target's frame, about {axis}",
                vector(
                    top_points=-np.cross(e, P.top_points), top_frame=np.r_[0, 0, 0, top_turn @ e]
                ),
            )
        )
    # a_i and b_i shifted together: unseen when the plate keeps one orientation
    M0 = (
        rotation_from_vector(P.base_frame[3:]) @ rotation_matrix(np.atleast_2d(poses)[0, 3:]) @ R_U
    )
    for i in range(LEGS):
        for k in range(3):
            a, b = np.zeros((LEGS, 3)), np.zeros((LEGS, 3))
            a[i], b[i] = unit[k], M0.T @ unit[k]
            out.append(
                (
                    f"a{i + 1} and b{i + 1} shifted together along {_AXES[k]}",
                    vector(base_points=a, top_points=b),
                )
            )
        o, L0 = np.zeros(LEGS), np.zeros(LEGS)
        o[i], L0[i] = P.scale_errors[i], 1.0
        out.append(
            (
                f"reference length L0_{i + 1} with zero offset o{i + 1}",
                vector(zero_offsets=o, reference_lengths=L0)
                if "zero_offsets" in shape.blocks
                else vector(reference_lengths=L0),
            )
        )
    return [(name, x) for name, x in out if x is not None and np.any(x)]


def named_null_space(J, scale, basis, values, parameters, poses, free) -> list[Direction]:
    """The null space of ``J`` (spanned by the rows of ``basis``, in parameter units) as
    named directions: each :func:`gauge_generators` member that ``J`` does not see, as
    long as they add to the span, then what is left by its largest components."""
    if len(basis) == 0:
        return []
    labels = parameter_labels(free)
    top = np.linalg.norm(J / scale, ord=2)
    named, span = [], np.zeros((0, len(labels)))
    for name, generator in gauge_generators(parameters, poses, free):
        scaled = generator * scale
        if np.linalg.norm((J / scale) @ scaled) > RANK_TOLERANCE * top * np.linalg.norm(scaled):
            continue
        unit = scaled / np.linalg.norm(scaled)
        trial = np.vstack([span, unit])
        if np.linalg.matrix_rank(trial, tol=1e-6) > len(span):
            span = trial
            named.append(Direction(name, generator / np.linalg.norm(generator), 0.0))
        if len(span) == len(basis):
            return named
    # what the named ones leave: the basis (scaled) minus its projection on their span
    scaled_basis = basis * scale
    if len(span):
        q, _ = np.linalg.qr(span.T)
        scaled_basis = scaled_basis - (scaled_basis @ q) @ q.T
    u, s, _ = np.linalg.svd(scaled_basis.T, full_matrices=False)
    for k in range(len(basis) - len(named)):
        v = u[:, k] / scale
        v /= np.linalg.norm(v)
        named.append(
            Direction(component_name(v, labels), v, float(values[min(k, len(values) - 1)]))
        )
    return named


# -- identification -------------------------------------------------------------------------
@dataclass
class IdentificationResult:
    """What :func:`identify` found. ``parameters``: the identified model; ``initial``: the
    one it started from; ``identifiability`` at the solution (covariance, std, singular
    values); ``residuals_before`` / ``residuals_after`` (N, 6, m): measured minus
    predicted readings; ``chi_square`` of the whitened residuals with ``dof`` = 6N - p
    degrees of freedom and its ``p_value`` (a test of the noise model)."""

    parameters: KinematicParameters
    initial: KinematicParameters
    free: tuple
    identifiability: Identifiability
    residuals_before: np.ndarray
    residuals_after: np.ndarray
    chi_square: float
    dof: int
    evaluations: int
    message: str

    @property
    def p_value(self) -> float:
        return float(chi_square.sf(self.chi_square, self.dof)) if self.dof > 0 else math.nan

    @property
    def std(self) -> np.ndarray:
        return self.identifiability.std

    @property
    def covariance(self) -> np.ndarray:
        return self.identifiability.covariance

    def summary(self) -> dict:
        """A JSON-ready digest (mm and um where a reader wants them)."""
        labels = self.identifiability.labels
        x, x0 = self.parameters.vector(self.free), self.initial.vector(self.free)
        return {
            "free": list(self.free),
            "poses": int(len(self.residuals_after)),
            "identifiability": self.identifiability.summary(),
            "residuals_um": {
                "before": _rms_max(self.residuals_before * 1e6),
                "after": _rms_max(self.residuals_after * 1e6),
            },
            "chi_square": self.chi_square,
            "dof": self.dof,
            "p_value": self.p_value,
            "evaluations": self.evaluations,
            "parameters": {
                label: {"initial": float(a), "identified": float(b), "std": float(s)}
                for label, a, b, s in zip(labels, x0, x, self.std)
            },
        }


def _rms_max(values: np.ndarray) -> dict:
    return {
        "rms": float(np.sqrt(np.mean(values**2))),
        "max": float(np.max(np.abs(values))),
        "rms_per_leg": np.sqrt(np.mean(values**2, axis=0)).tolist(),
    }


def check_pose_count(count: int, free=DEFAULT_FREE) -> None:
    """Refuse fewer poses than the parameters of ``free`` need (six residuals each)."""
    p = layout(free).size
    need = -(-p // LEGS)
    require(
        count >= need,
        "calibration poses",
        count,
        f">= {need}: {count} poses give {LEGS * count} leg-length residuals for {p} "
        "parameters (a well-conditioned design needs several times more)",
    )


def identify(
    measurements: Measurements, initial: KinematicParameters, free=DEFAULT_FREE
) -> IdentificationResult:
    """The parameters of the blocks ``free`` that best explain ``measurements`` (weighted
    least squares, whitened per pose; the others are held at ``initial``'s values).

    Refused before any iteration (ConfigurationError, one line): too few poses for the
    parameters, or a design that leaves a direction unidentifiable (named)."""
    free = check_blocks(free)
    check_pose_count(measurements.count, free)
    design = identifiability(initial, measurements, free)
    if not design.identifiable:
        raise ConfigurationError(design.refusal())
    x = initial.vector(free)
    before = measurements.readings - predicted_readings(initial, measurements.poses)
    evaluations, message = 0, ""
    for _ in range(WEIGHT_PASSES):
        current = initial.with_vector(x, free)
        W = residual_whiteners(
            model_terms(current, measurements.poses, blocks=()),
            measurements.instrument,
            measurements.reading_std,
        )
        solution = least_squares(
            _whitened_residuals,
            x,
            jac=_whitened_jacobian,
            args=(initial, measurements, free, W),
            method="lm",
            x_scale="jac",
            xtol=SOLVER_TOLERANCE,
            ftol=SOLVER_TOLERANCE,
            gtol=SOLVER_TOLERANCE,
        )
        x, evaluations, message = solution.x, evaluations + solution.nfev, solution.message
    identified = initial.with_vector(x, free)
    result_design = identifiability(identified, measurements, free)
    terms = model_terms(identified, measurements.poses, blocks=())
    W = residual_whiteners(terms, measurements.instrument, measurements.reading_std)
    after = measurements.readings - terms.readings
    whitened = np.einsum("nij,nj->ni", W, after)
    return IdentificationResult(
        identified,
        initial,
        free,
        result_design,
        before,
        after,
        float(np.sum(whitened**2)),
        LEGS * measurements.count - layout(free).size,
        int(evaluations),
        str(message),
    )


def _whitened_residuals(x, initial, measurements, free, W):
    readings = predicted_readings(initial.with_vector(x, free), measurements.poses)
    return np.einsum("nij,nj->ni", W, measurements.readings - readings).ravel()


def _whitened_jacobian(x, initial, measurements, free, W):
    terms = model_terms(initial.with_vector(x, free), measurements.poses, free)
    return -(W @ terms.jacobian(free)).reshape(-1, layout(free).size)


# -- what the parameters do to the pose -----------------------------------------------------
def pose_jacobian(parameters: KinematicParameters, poses) -> np.ndarray:
    """(N, 6, 6): the readings by the pose ``q = [x, y, z, roll, pitch, yaw]`` of U in L
    (the platform's Jacobian of paper Sec. 2 times the encoders' gains), for the joint
    centres of ``parameters`` (its instrument frames are not used)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    R = rotation_matrix(poses[:, 3:])
    Rb = np.einsum("nij,kj->nki", R, parameters.top_points)
    d = poses[:, None, :3] + Rb - parameters.base_points
    n = d / np.linalg.norm(d, axis=2, keepdims=True)
    J = np.concatenate([n, np.cross(Rb, n) @ euler_rate_matrix(poses[:, 3:])], axis=2)
    return (1.0 + parameters.scale_errors)[None, :, None] * J


def estimated_poses(parameters: KinematicParameters, readings, guess, iterations: int = 8):
    """The poses (N, 6) whose readings ``parameters`` predict to be ``readings`` (N, 6):
    what an estimator that knows ``parameters`` makes of them (Newton from ``guess``)."""
    q = np.array(np.atleast_2d(guess), dtype=float)
    frames = replace(parameters, base_frame=np.zeros(6), top_frame=np.zeros(6))
    for _ in range(iterations):
        residual = predicted_readings(frames, q) - readings
        q = q - np.linalg.solve(pose_jacobian(frames, q), residual[..., None])[..., 0]
    return q


def pose_error_covariance(
    parameters: KinematicParameters, covariance: np.ndarray, poses, free=DEFAULT_FREE
) -> np.ndarray:
    """(N, 6, 6): the covariance of the pose that an estimator knowing the identified
    parameters makes of exact readings at ``poses``, from the parameters' ``covariance``
    (first order: ``dq = -H_q^-1 H_theta dtheta``)."""
    frames = replace(parameters, base_frame=np.zeros(6), top_frame=np.zeros(6))
    H = model_terms(frames, poses, free).jacobian(free)
    K = np.linalg.solve(pose_jacobian(frames, poses), H)
    return K @ covariance @ np.swapaxes(K, 1, 2)
