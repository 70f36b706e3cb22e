"""Piecewise 7th-order polynomials in x, y, z and yaw: evaluation and a C2-continuous fit of a reference.

The representation is the one the Crazyflie high-level commander flies (``struct poly4d``): pieces
of ``duration_s`` each with eight ascending power-basis coefficients per axis in the piece's *local*
time ``τ ∈ [0, duration]``, ``p(τ) = c0 + c1 τ + … + c7 τ⁷``, axes ``x, y, z`` (m) and ``yaw`` (rad).

The fit (:func:`fit_piecewise`) is a constrained least squares per piece: at both ends of a piece
the polynomial takes the reference's own position, velocity and acceleration (so consecutive pieces
agree in position, velocity and acceleration at their common knot: C2 continuity by construction),
and the two coefficients left free per axis minimise the squared error over the reference samples
inside the piece. Knots are placed greedily: each piece is made as long as the worst position error
allows (binary search), which is the fewest pieces for a given tolerance; pieces an upload has room
for are then spent on lowering the tolerance. Every error is measured on the float32-rounded
coefficients the vehicle stores.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
DEGREE = 7
COEFFICIENTS = DEGREE + 1
AXES = ("x", "y", "z", "yaw")
CHECK_RATE_HZ = 1000.0
"""Rate of the samples a fit is made and checked on (lowered for very long flights, see ``MAX_SAMPLES``)."""
MAX_SAMPLES = 400_000
"""Most reference samples one fit uses (a 400 s flight at 1 kHz)."""
SPARE_FLOOR_M = 1e-5
"""Lowest tolerance spare pieces are spent on: below it float32 rounding dominates the error."""
SEARCH_SAMPLES = 1000
"""Most samples per piece while searching for knots (the final pieces use every sample)."""
SEARCH_MARGIN = 0.95
"""Share of the tolerance the knot search allows, leaving room for what lies between samples and
for the thinned search's misjudgements, so that final pieces are rarely split."""
MIN_PIECE_SAMPLES = 12
"""Fewest samples inside a piece (the least squares needs more than the two free coefficients)."""

# End constraints on the scaled coefficients d_k = c_k h^k, k = 3..7 (s = τ/h ∈ [0, 1]):
# position, velocity · h and acceleration · h² at s = 1.
_POWERS = np.arange(3, COEFFICIENTS, dtype=float)
_END = np.vstack([np.ones(5), _POWERS, _POWERS * (_POWERS - 1.0)])
_END_PINV = np.linalg.pinv(_END)
_NULL = np.linalg.svd(_END)[2][3:].T  # (5, 2): the two directions the end constraints leave free


def _horner(coefficients: Array, tau: Array, dtype: type = np.float64) -> Array:
    """``sum_k c_k tau^k`` (S, 4) for coefficients (S or 1, 4, K), by Horner's rule in ``dtype`` arithmetic."""
    c = np.asarray(coefficients).astype(dtype)
    x = np.asarray(tau).astype(dtype)[:, None]
    out = np.zeros((x.shape[0], c.shape[1]), dtype=dtype)
    for k in range(c.shape[2] - 1, -1, -1):
        out = out * x + c[:, :, k]
    return out.astype(np.float64)


@dataclasses.dataclass(frozen=True)
class PiecewisePolynomial:
    """Piecewise 7th-order polynomial trajectory in x, y, z (m) and yaw (rad).

    Attributes
    ----------
    durations_s : ndarray (P,)
        Duration of each piece (s).
    coefficients : ndarray (P, 4, 8)
        Ascending power-basis coefficients per piece and axis (x, y, z, yaw), local time in seconds.
    start_s : float
        Time the first piece starts (s); before it the trajectory holds its first point, after the
        last piece its last point (at rest), as the Crazyflie's high-level commander does.
    """

    durations_s: Array
    coefficients: Array
    start_s: float = 0.0

    def __post_init__(self) -> None:
        durations = np.asarray(self.durations_s, dtype=float).reshape(-1)
        coefficients = np.asarray(self.coefficients, dtype=float)
        if coefficients.shape != (durations.size, len(AXES), COEFFICIENTS):
            raise ValueError(f"coefficients must have shape ({durations.size}, 4, 8), got {coefficients.shape}")
        if durations.size == 0 or np.any(~(durations > 0)):
            raise ValueError("a piecewise polynomial needs at least one piece, each of positive duration")
        object.__setattr__(self, "durations_s", durations)
        object.__setattr__(self, "coefficients", coefficients)

    @property
    def pieces(self) -> int:
        """Number of pieces."""
        return int(self.durations_s.size)

    @property
    def knots_s(self) -> Array:
        """Piece boundaries (P + 1,) (s), from ``start_s`` to the end."""
        return self.start_s + np.concatenate([[0.0], np.cumsum(self.durations_s)])

    @property
    def duration_s(self) -> float:
        """Total duration of the pieces (s)."""
        return float(np.sum(self.durations_s))

    @property
    def end_s(self) -> float:
        """Time the last piece ends (s)."""
        return float(self.knots_s[-1])

    def float32(self) -> PiecewisePolynomial:
        """The same trajectory with durations and coefficients rounded to float32 (what a Crazyflie stores)."""
        return PiecewisePolynomial(self.durations_s.astype(np.float32).astype(float),
                                   self.coefficients.astype(np.float32).astype(float), self.start_s)

    def evaluate(self, t_s: Array, derivative: int = 0, float32: bool = False) -> Array:
        """Value or time derivative (0 position, 1 velocity, 2 acceleration, 3 jerk) at times ``t_s``.

        Parameters
        ----------
        t_s : ndarray (S,)
            Times (s). Outside ``[start_s, end_s]`` the first / last point is held (derivatives zero).
        derivative : int
            Order of the time derivative, 0 to 7.
        float32 : bool
            Evaluate as a Crazyflie does: float32 coefficients, local time and arithmetic.

        Returns
        -------
        ndarray (S, 4)
            x, y, z (m, m/s, …) and yaw (rad, rad/s, …).
        """
        if not 0 <= derivative <= DEGREE:
            raise ValueError(f"derivative must be 0 to {DEGREE}, got {derivative}")
        t = np.asarray(t_s, dtype=float).reshape(-1)
        knots = self.knots_s
        k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, self.pieces - 1)
        tau = np.clip(t - knots[k], 0.0, self.durations_s[k])
        c = self.coefficients[k]  # (S, 4, 8)
        # coefficients of the derivative: c_j · j!/(j-d)! for j >= d
        j = np.arange(derivative, COEFFICIENTS)
        falling = np.array([math.perm(int(i), derivative) for i in j], dtype=float)
        if float32:
            c = c.astype(np.float32)
        out = _horner(c[:, :, derivative:] * falling, tau, np.float32 if float32 else np.float64)
        if derivative > 0:
            outside = (t < knots[0]) | (t > knots[-1])
            out[outside] = 0.0
        return out

    def boundary_jumps(self) -> Array:
        """Largest jump (4,) of position, velocity, acceleration and jerk norms (x, y, z) across the knots."""
        if self.pieces == 1:
            return np.zeros(4)
        knots = self.knots_s[1:-1]
        jumps = np.zeros(4)
        for d in range(4):
            left = self._piece_end_values(d)[:-1, :3]
            right = self.coefficients[1:, :3, d] * math.factorial(d)
            jumps[d] = float(np.max(np.linalg.norm(left - right, axis=1))) if knots.size else 0.0
        return jumps

    def _piece_end_values(self, derivative: int) -> Array:
        """Each piece's ``derivative`` at its own end (P, 4)."""
        h = self.durations_s
        j = np.arange(derivative, COEFFICIENTS)
        falling = np.array([math.perm(int(i), derivative) for i in j], dtype=float)
        powers = h[:, None] ** (j - derivative)[None, :]  # (P, J)
        return np.einsum("paj,pj->pa", self.coefficients[:, :, derivative:] * falling, powers)

    def rows(self) -> Array:
        """Crazyflie table rows (P, 33): ``duration, x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7``."""
        return np.column_stack([self.durations_s, self.coefficients.reshape(self.pieces, -1)])

    @classmethod
    def from_rows(cls, rows: Array, start_s: float = 0.0) -> PiecewisePolynomial:
        """Inverse of :meth:`rows`.

        Parameters
        ----------
        rows : array_like, shape (P, 33) or (33,)
            Crazyflie table rows ``duration, x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7`` (s, m, rad,
            ascending powers of local time in s).
        start_s : float, optional
            Time the first piece starts (s).

        Returns
        -------
        PiecewisePolynomial

        Raises
        ------
        ValueError
            If a row does not have 33 numbers, or a duration is not positive.
        """
        rows = np.atleast_2d(np.asarray(rows, dtype=float))
        if rows.shape[1] != 1 + len(AXES) * COEFFICIENTS:
            raise ValueError(f"a Crazyflie trajectory row has 33 numbers, got {rows.shape[1]}")
        return cls(rows[:, 0], rows[:, 1:].reshape(-1, len(AXES), COEFFICIENTS), start_s)

    def split(self, pieces_per_part: int) -> list[PiecewisePolynomial]:
        """Consecutive parts of at most ``pieces_per_part`` pieces each (one per upload).

        Parameters
        ----------
        pieces_per_part : int
            Most pieces per part, positive (not checked here: :func:`sim_core.flight.crazyflie.build_uploads`
            does).

        Returns
        -------
        list of PiecewisePolynomial
            The parts in order, each starting (``start_s``) where the one before it ends; the last may
            hold fewer pieces.
        """
        knots = self.knots_s
        return [PiecewisePolynomial(self.durations_s[i:i + pieces_per_part], self.coefficients[i:i + pieces_per_part],
                                    float(knots[i]))
                for i in range(0, self.pieces, pieces_per_part)]


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A fitted trajectory and how well it matches the reference.

    Attributes
    ----------
    polynomial : PiecewisePolynomial
        The fit (float64 coefficients; :meth:`PiecewisePolynomial.float32` is what a Crazyflie stores).
    max_position_error_m : float
        Worst distance between fit and reference anywhere in the flight, evaluated as a Crazyflie does
        (float32 coefficients, time and arithmetic): the largest at the check samples plus a bound on
        what lies between them (``h²/4`` times the largest acceleration difference, ``h`` the sample
        spacing, plus the float32 rounding seen at the samples).
    max_position_error_float64_m : float
        The same with the float64 coefficients.
    max_yaw_error_rad : float
        Worst yaw difference.
    tolerance_m : float
        The position tolerance the knots were placed for (at most the requested one).
    check_rate_hz : float
        Rate of the samples the errors are measured on.
    boundary_jumps : ndarray (4,)
        Largest position (m), velocity (m/s), acceleration (m/s²) and jerk (m/s³) jump at a knot
        (float64 coefficients; the first three are rounding only).
    """

    polynomial: PiecewisePolynomial
    max_position_error_m: float
    max_position_error_float64_m: float
    max_yaw_error_rad: float
    tolerance_m: float
    check_rate_hz: float
    boundary_jumps: Array


class FitError(ValueError):
    """The reference cannot be fitted within the tolerance with the pieces allowed."""


@dataclasses.dataclass
class _Samples:
    t: Array          # (S,) times, start at 0
    value: Array      # (S, 4) x, y, z, yaw (yaw unwrapped)
    rate: Array       # (S, 4) velocity, yaw rate
    accel: Array      # (S, 4) acceleration, yaw acceleration


def _fit_piece(s: _Samples, i: int, j: int, float64_error: bool = True,
               max_samples: int | None = None) -> tuple[Array, float, float, float]:
    """Fit samples i..j (inclusive); returns coefficients (4, 8), position errors (float32, float64), yaw error.

    Without ``float64_error`` the float64 error is not computed (NaN) and the float32 one is the
    largest at the samples: the knot search needs no more. With it, the float32 error is a bound
    for the whole piece, between the samples too (see :class:`FitResult`). ``max_samples`` thins the samples evenly (both ends kept) for a faster, approximate
    search; final pieces are fitted and checked on every sample.
    """
    h = s.t[j] - s.t[i]
    rows = slice(i, j + 1)
    if max_samples is not None and j - i + 1 > max_samples:
        rows = np.unique(np.append(np.arange(i, j + 1, (j - i) // (max_samples - 1)), j))
    d = np.zeros((COEFFICIENTS, len(AXES)))
    d[0] = s.value[i]
    d[1] = s.rate[i] * h
    d[2] = 0.5 * s.accel[i] * h * h
    end = np.vstack([s.value[j] - d[0] - d[1] - d[2], s.rate[j] * h - d[1] - 2.0 * d[2], s.accel[j] * h * h - 2.0 * d[2]])
    particular = _END_PINV @ end  # (5, 4)
    tau = s.t[rows] - s.t[i]
    value = s.value[rows]
    sc = tau / h
    basis = sc[:, None] ** _POWERS[None, :]  # (n, 5)
    target = value - d[0] - sc[:, None] * d[1] - (sc * sc)[:, None] * d[2] - basis @ particular
    free, *_ = np.linalg.lstsq(basis @ _NULL, target, rcond=None)
    d[3:] = particular + _NULL @ free
    coefficients = (d / (h ** np.arange(COEFFICIENTS))[:, None]).T  # (4, 8)
    error32 = _horner(coefficients[None], tau, np.float32) - value
    pos32 = math.sqrt(float(np.max(np.einsum("ij,ij->i", error32[:, :3], error32[:, :3]))))
    pos64 = math.nan
    if float64_error:
        fit64 = _horner(coefficients[None], tau, np.float64)
        error64 = fit64[:, :3] - value[:, :3]
        pos64 = math.sqrt(float(np.max(np.einsum("ij,ij->i", error64, error64))))
        # Between two samples h apart the error strays from their chord by at most h²/8 · max|e''|
        # (doubled for the sampled maximum), and float32 rounding by about what the samples show.
        falling = np.array([k * (k - 1) for k in range(2, COEFFICIENTS)], dtype=float)
        accel = _horner((coefficients[:, 2:] * falling)[None], tau, np.float64)[:, :3] - s.accel[rows][:, :3]
        spacing = float(np.max(np.diff(tau))) if tau.size > 1 else 0.0
        rounding = float(np.max(np.linalg.norm(error32[:, :3] - error64, axis=1)))
        pos32 += 0.25 * spacing**2 * float(np.max(np.linalg.norm(accel, axis=1))) + rounding
    yaw = float(np.max(np.abs(error32[:, 3])))
    return coefficients, pos32, pos64, yaw


def _greedy(s: _Samples, tolerance_m: float, yaw_tolerance_rad: float, max_pieces: int,
            min_samples: int) -> list[tuple[int, int]] | None:
    """Knots (sample index pairs) making each piece as long as the tolerance allows; None past ``max_pieces``."""
    last = s.t.size - 1
    pieces: list[tuple[int, int]] = []
    i = 0

    def fits(j: int) -> bool:
        _, pos, _, yaw = _fit_piece(s, i, j, float64_error=False, max_samples=SEARCH_SAMPLES)
        return pos <= SEARCH_MARGIN * tolerance_m and yaw <= SEARCH_MARGIN * yaw_tolerance_rad

    while i < last:
        if len(pieces) >= max_pieces:
            return None
        good = min(i + min_samples - 1, last)
        if not fits(good):
            return None
        step, bad = min_samples, None
        while good < last:  # grow geometrically until a length fails or the samples end
            trial = min(good + step, last)
            if not fits(trial):
                bad = trial
                break
            good, step = trial, 2 * step
        if bad is not None:
            while bad - good > 1:  # bisect between the last length that fits and the first that fails
                mid = (good + bad) // 2
                if fits(mid):
                    good = mid
                else:
                    bad = mid
        if 0 < last - good < min_samples - 1:  # leave no stub too short to fit: split the rest in two
            good = max(i + (last - i) // 2, i + 1)
        pieces.append((i, good))
        i = good
    return pieces


def reference_samples(sample: Callable[[Array], Array], start_s: float, duration_s: float,
                      rate_hz: float = CHECK_RATE_HZ) -> tuple[Array, Array]:
    """Times (S,) and reference samples (S, 15) on the check grid: ``start_s`` + k / rate, and the end.

    Parameters
    ----------
    sample : callable
        ``sample(t (S,)) -> (S, 15)`` reference samples (:mod:`sim_core.trajectories.base` layout).
    start_s : float
        Reference time the grid starts at (s).
    duration_s : float
        Length of the grid (s), positive and finite; its end is always a sample.
    rate_hz : float, optional
        Grid rate (Hz); lowered when needed so that there are at most ``MAX_SAMPLES`` samples.

    Returns
    -------
    t : ndarray, shape (S,)
        Reference times (s), from ``start_s`` to ``start_s + duration_s``.
    samples : ndarray, shape (S, 15)
        ``sample(t)`` as float.

    Raises
    ------
    FitError
        If ``duration_s`` is not positive and finite.
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise FitError(f"duration must be positive and finite, got {duration_s}")
    rate = min(rate_hz, (MAX_SAMPLES - 1) / duration_s)
    count = int(math.floor(duration_s * rate + 1e-9))
    t = np.arange(count + 1) / rate
    if duration_s - t[-1] > 1e-9:
        t = np.append(t, duration_s)
    else:
        t[-1] = duration_s
    return start_s + t, np.asarray(sample(start_s + t), dtype=float)


def fit_piecewise(sample: Callable[[Array], Array], duration_s: float, *, start_s: float = 0.0,
                  max_error_m: float = 0.005, max_yaw_error_rad: float = 1e-3, pieces_per_upload: int = 31,
                  max_pieces: int = 31 * 32, check_rate_hz: float = CHECK_RATE_HZ,
                  use_spare_pieces: bool = True, reserved_pieces: int = 0) -> FitResult:
    """Fit a piecewise 7th-order polynomial, C2-continuous, to a reference's position and yaw.

    Parameters
    ----------
    sample : callable
        ``sample(t (S,)) -> (S, 15)`` reference samples (:mod:`sim_core.trajectories.base` layout:
        position, velocity, acceleration, yaw, yaw rate, …), e.g. a trajectory's ``sample``.
    duration_s : float
        Length of the flight to fit (s), from ``start_s``.
    start_s : float
        Reference time the fit starts at (s).
    max_error_m : float
        Worst position error allowed (m), anywhere in the flight as flown in float32 (see :class:`FitResult`).
    max_yaw_error_rad : float
        Worst yaw error allowed (rad).
    pieces_per_upload : int
        Pieces one upload holds (31 fill a Crazyflie's 4 KB trajectory memory).
    max_pieces : int
        Most pieces in all.
    check_rate_hz : float
        Rate of the samples the fit uses and is checked on.
    use_spare_pieces : bool
        Spend the room left in the last upload on a lower error (fewer pieces otherwise).
    reserved_pieces : int
        Pieces of the uploads kept free for other pieces flown with the fit (transitions from and to rest).

    Returns
    -------
    FitResult

    Raises
    ------
    FitError
        When no fit within the tolerance has at most ``max_pieces`` pieces (e.g. a reference that jumps).
    """
    if not max_error_m > 0:
        raise FitError(f"max_error_m must be positive, got {max_error_m}")
    t, ref = reference_samples(sample, start_s, duration_s, check_rate_hz)
    if not np.all(np.isfinite(ref[:, :11])):
        raise FitError("the reference has non-finite samples")
    rate = (t.size - 1) / duration_s
    value = np.column_stack([ref[:, 0:3], np.unwrap(ref[:, 9])])
    yaw_rate = ref[:, 10]
    yaw_accel = np.gradient(yaw_rate, t) if t.size > 1 else np.zeros_like(yaw_rate)
    samples = _Samples(t - start_s, value, np.column_stack([ref[:, 3:6], yaw_rate]),
                       np.column_stack([ref[:, 6:9], yaw_accel]))
    min_samples = min(MIN_PIECE_SAMPLES, t.size)
    knots = _greedy(samples, max_error_m, max_yaw_error_rad, max_pieces, min_samples)
    if knots is None:
        raise FitError(f"no fit within {max_error_m * 1000:g} mm (yaw {max_yaw_error_rad:g} rad) with at most "
                       f"{max_pieces} pieces of at least {min_samples} samples at {rate:g} Hz; the reference "
                       "may jump or bend faster than 7th-order pieces can follow")
    tolerance = max_error_m
    if use_spare_pieces:
        room = pieces_per_upload * math.ceil((len(knots) + reserved_pieces) / pieces_per_upload) - reserved_pieces
        low, high = math.log(min(SPARE_FLOOR_M, max_error_m)), math.log(max_error_m)
        for _ in range(8):  # bisect log(tolerance) for the lowest that still fits the uploads
            mid = 0.5 * (low + high)
            trial = _greedy(samples, math.exp(mid), max_yaw_error_rad, room, min_samples)
            if trial is None:
                low = mid
            else:
                high, knots, tolerance = mid, trial, math.exp(mid)
    coefficients, err32, err64, yaw_err = [], 0.0, 0.0, 0.0
    pending = list(reversed(knots))
    final: list[tuple[int, int]] = []
    while pending:  # every sample checked: a piece the thinned search misjudged is split in two
        i, j = pending.pop()
        c, e32, e64, ey = _fit_piece(samples, i, j)
        if (e32 > max_error_m or ey > max_yaw_error_rad) and j - i >= 2 * (min_samples - 1):
            pending += [(i + (j - i) // 2, j), (i, i + (j - i) // 2)]
            continue
        final.append((i, j))
        coefficients.append(c)
        err32, err64, yaw_err = max(err32, e32), max(err64, e64), max(yaw_err, ey)
    knots = final
    durations = np.array([samples.t[j] - samples.t[i] for i, j in knots])
    poly = PiecewisePolynomial(durations, np.array(coefficients), start_s)
    # the fit is judged on the evaluated whole (piece lookup included), not only piece by piece
    flown = poly.evaluate(t, float32=True)
    err32 = max(err32, float(np.max(np.linalg.norm(flown[:, :3] - value[:, :3], axis=1))))
    yaw_err = max(yaw_err, float(np.max(np.abs(flown[:, 3] - value[:, 3]))))
    if err32 > max_error_m or yaw_err > max_yaw_error_rad:  # pieces too short to split further
        raise FitError(f"no fit within {max_error_m * 1000:g} mm (yaw {max_yaw_error_rad:g} rad): the best has "
                       f"{err32 * 1000:.4g} mm (yaw {yaw_err:.3g} rad) with pieces of {min_samples} samples at "
                       f"{rate:g} Hz; the reference may jump or bend faster than 7th-order pieces can follow")
    return FitResult(poly, err32, err64, yaw_err, tolerance, float(rate), poly.boundary_jumps())


TRANSITION_ACCELERATION_M_S2 = 0.25
"""Mean acceleration of a transition between rest and a moving start or end (m/s²)."""
MIN_TRANSITION_S = 2.0
"""Shortest transition (s)."""
AT_REST_M_S = 1e-3
"""Speeds (and accelerations in m/s²) below this count as rest: no transition is needed."""


def transition_piece(start: Array, end: Array, duration_s: float) -> Array:
    """The 7th-order piece (4, 8) joining two states in ``duration_s``.

    Parameters
    ----------
    start, end : ndarray (4, 4)
        Per axis (x, y, z, yaw): value, first, second and third derivative at the piece's start / end.
    duration_s : float
        Piece duration (s).

    Returns
    -------
    ndarray (4, 8)
        Ascending coefficients in local time: position, velocity, acceleration and jerk match both
        ends (so the piece joins C3 to what it connects).
    """
    h = float(duration_s)
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    c = np.zeros((len(AXES), COEFFICIENTS))
    c[:, :4] = start / np.array([1.0, 1.0, 2.0, 6.0])
    k = np.arange(4, COEFFICIENTS)
    rows = np.array([[math.perm(int(j), d) * h ** (j - d) for j in k] for d in range(4)])  # (4 derivs, 4 coeffs)
    known = np.array([[sum(math.perm(j, d) * c[a, j] * h ** (j - d) for j in range(d, 4)) for d in range(4)]
                      for a in range(len(AXES))])
    c[:, 4:] = np.linalg.solve(rows, (end - known).T).T
    return c


def _state(poly: PiecewisePolynomial, t_s: float) -> Array:
    """Value and derivatives 1-3 (4 axes, 4) at ``t_s``."""
    return np.column_stack([poly.evaluate(np.array([t_s]), d)[0] for d in range(4)])


def transition_duration(speed_m_s: float) -> float:
    """Duration of a transition between rest and ``speed_m_s`` (s).

    Parameters
    ----------
    speed_m_s : float
        Speed at the moving end (m/s).

    Returns
    -------
    float
        ``max(MIN_TRANSITION_S, 2 v / TRANSITION_ACCELERATION_M_S2)`` (s): the time to reach ``v`` at the
        mean acceleration :data:`TRANSITION_ACCELERATION_M_S2`, doubled, and at least
        :data:`MIN_TRANSITION_S`.
    """
    return max(MIN_TRANSITION_S, 2.0 * speed_m_s / TRANSITION_ACCELERATION_M_S2)


def with_transitions(poly: PiecewisePolynomial) -> tuple[PiecewisePolynomial, dict[str, float]]:
    """The trajectory with a piece from rest before it and one to rest after it, where it starts or ends moving.

    A flight stack reaches the start point at rest (``go_to``, a position hold) and holds the end
    point after the last piece; a trajectory that starts or ends moving would see a velocity step
    there. The lead-in starts at rest at ``p0 − v0 T / 2`` (at the start's yaw) and reaches the
    trajectory's position, velocity, acceleration and jerk, and yaw with its derivatives, at its
    start in ``T`` (:func:`transition_duration`); the lead-out mirrors it at the end.

    Parameters
    ----------
    poly : PiecewisePolynomial
        The trajectory (lab m, rad). An end counts as moving when its speed or acceleration norm exceeds
        :data:`AT_REST_M_S`.

    Returns
    -------
    PiecewisePolynomial
        Lead-in (if any), the pieces, lead-out (if any); ``start_s`` moves back by the lead-in.
    dict
        ``lead_in_s``, ``lead_out_s`` (0 without), ``start_speed_m_s``, ``end_speed_m_s``.
    """
    first, last = _state(poly, poly.start_s), _state(poly, poly.end_s)
    # evaluate() zeroes derivatives outside the pieces; take the end's from inside the last piece
    h = poly.durations_s[-1]
    c = poly.coefficients[-1]
    for d in range(1, 4):
        j = np.arange(d, COEFFICIENTS)
        falling = np.array([math.perm(int(i), d) for i in j], dtype=float)
        last[:, d] = (c[:, d:] * falling) @ (h ** (j - d))
    info = {"start_speed_m_s": float(np.linalg.norm(first[:3, 1])), "end_speed_m_s": float(np.linalg.norm(last[:3, 1])),
            "lead_in_s": 0.0, "lead_out_s": 0.0}
    durations, coefficients = [list(poly.durations_s)], [list(poly.coefficients)]
    moving = lambda s: np.linalg.norm(s[:3, 1]) > AT_REST_M_S or np.linalg.norm(s[:3, 2]) > AT_REST_M_S
    start_s = poly.start_s
    if moving(first):
        t_in = transition_duration(info["start_speed_m_s"])
        rest = np.zeros((len(AXES), 4))
        rest[:, 0] = first[:, 0]
        rest[:3, 0] -= 0.5 * t_in * first[:3, 1]
        end = first  # joins position, velocity, acceleration and jerk, yaw's too
        durations.insert(0, [t_in])
        coefficients.insert(0, [transition_piece(rest, end, t_in)])
        info["lead_in_s"], start_s = t_in, poly.start_s - t_in
    if moving(last):
        t_out = transition_duration(info["end_speed_m_s"])
        rest = np.zeros((len(AXES), 4))
        rest[:, 0] = last[:, 0]
        rest[:3, 0] += 0.5 * t_out * last[:3, 1]
        begin = last
        durations.append([t_out])
        coefficients.append([transition_piece(begin, rest, t_out)])
        info["lead_out_s"] = t_out
    flat_d = np.concatenate([np.asarray(d, dtype=float) for d in durations])
    flat_c = np.concatenate([np.asarray(c, dtype=float).reshape(-1, len(AXES), COEFFICIENTS) for c in coefficients])
    return PiecewisePolynomial(flat_d, flat_c, start_s), info
