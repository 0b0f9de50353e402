"""Classical smoothing of triangulated 3D joint tracks with gaps.

The baseline a user runs after per-frame triangulation: ``points (T, J, 3)`` in metres,
with NaN where a frame's joint has no estimate.  A joint is *observed* at frame ``t``
when all three coordinates are finite, ``np.isfinite(points).all(-1)``; a partly finite
(or infinite) point counts as missing.  Every smoother returns a float array of the same
shape, finite wherever the joint was observed at least once and NaN for a joint never
observed.

Smoothers (registered by name in :data:`SMOOTHERS`, dispatched by :func:`smooth`):

* ``"none"``: the input, unchanged (a copy).
* ``"kalman"``: a causal constant-velocity Kalman filter per joint
  (:class:`filterpy.kalman.KalmanFilter`), state ``(x, y, z, vx, vy, vz)``,
  discrete white-noise acceleration.  The estimate at frame ``t`` uses measurements
  ``<= t`` only.  Through a gap the filter only predicts, so the estimate follows the
  constant-velocity extrapolation of the last update (also after the last observation:
  a trailing gap is extrapolated, not held).
* ``"rts"``: the offline Rauch-Tung-Striebel smoother on the same filter's output
  (:meth:`filterpy.kalman.KalmanFilter.rts_smoother`): every estimate uses the whole
  track, and an interior gap is bridged by the smoothed trajectory (for a straight track,
  a straight line between the two sides).
* ``"savgol"``: a Savitzky-Golay filter (:func:`scipy.signal.savgol_filter`) along time
  after filling the gaps: interior gaps linearly interpolated, edge gaps held at the
  nearest observation.

**Model** (:class:`ConstantVelocityNoise`).  With ``dt = 1 / fps`` each coordinate moves
as ``p' = p + v dt + a dt^2 / 2``, ``v' = v + a dt``, with an acceleration ``a`` constant
over a frame and independent across frames, ``a ~ N(0, sigma_acc^2)`` (m/s^2); i.e.
``F = [[I, dt I], [0, I]]`` and ``Q = sigma_acc^2 [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]``
(:func:`filterpy.common.Q_discrete_white_noise`).  A measurement is the position plus
``N(0, sigma_meas^2 I)`` (m).  The three axes and all joints share the parameters and
are independent.

**Initialisation.**  A joint's filter starts at its first observed frame ``t0`` with the
state ``(z_t0, 0)`` and covariance ``diag(sigma_meas^2 I, INITIAL_VELOCITY_STD^2 I)``: the
position is that measurement, the velocity is unknown (a broad zero-mean prior,
:data:`INITIAL_VELOCITY_STD` m/s).  The frames before ``t0`` have no estimate of their
own: they are *back-filled* with the estimate at ``t0`` (so those frames of the causal
filter use one measurement from their future).  A joint never observed stays NaN.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.signal import savgol_filter

__all__ = [
    "ConstantVelocityNoise",
    "INITIAL_VELOCITY_STD",
    "SMOOTHERS",
    "kalman",
    "rts",
    "savgol",
    "smooth",
]

#: Names accepted by :func:`smooth`.
SMOOTHERS = ("none", "kalman", "rts", "savgol")

#: Prior standard deviation (m/s) of each velocity component at a joint's first
#: observation.  Broad compared with human joint speeds, so that the velocity is
#: effectively set by the first few measurements.
INITIAL_VELOCITY_STD = 10.0


def positive(value, what: str) -> float:
    """``value`` as a float; a ``ValueError`` naming ``what`` unless it is a positive
    finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{what}: expected a positive number, got {value!r}")
    return v


def _check_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """Return ``points`` as a float array ``(T, J, 3)`` with ``T, J >= 1``."""
    try:
        p = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape (T, J, 3)") from None
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[0] < 1 or p.shape[1] < 1:
        raise ValueError(f"{name} must have shape (T, J, 3) with T, J >= 1, got {p.shape}")
    return p


def _check_noise(noise: object) -> "ConstantVelocityNoise":
    if not isinstance(noise, ConstantVelocityNoise):
        raise ValueError(
            f"noise must be a ConstantVelocityNoise, got {type(noise).__name__}"
        )
    return noise


@dataclass(frozen=True)
class ConstantVelocityNoise:
    """Per-joint constant-velocity model noise, shared by all joints and axes.

    Parameters
    ----------
    sigma_acc : float
        Standard deviation of the white acceleration, m/s^2: each frame the velocity
        changes by ``a dt`` and the position by ``a dt^2 / 2``, ``a ~ N(0, sigma_acc^2)``
        per axis, ``dt = 1 / fps``.
    sigma_meas : float
        Standard deviation of the measurement noise per axis, m.

    Raises
    ------
    ValueError
        If either is not a positive finite number.
    """

    sigma_acc: float
    sigma_meas: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma_acc", positive(self.sigma_acc, "sigma_acc"))
        object.__setattr__(
            self, "sigma_meas", positive(self.sigma_meas, "sigma_meas")
        )

    @classmethod
    def fit(
        cls, tracks: Iterable[np.ndarray], fps: float, sigma_meas: float
    ) -> "ConstantVelocityNoise":
        """Estimate ``sigma_acc`` from the second differences of clean joint tracks.

        Under the model, the second difference of a position,
        ``d2_t = p_{t+1} - 2 p_t + p_{t-1} = (a_{t-1} + a_t) dt^2 / 2``, has variance
        ``sigma_acc^2 dt^4 / 2``, so
        ``sigma_acc = sqrt(2 mean(d2^2)) / dt^2`` (the mean of squares about zero, the
        model's acceleration being zero-mean), pooled over all tracks, joints, axes and
        every frame whose two neighbours are observed too.

        Parameters
        ----------
        tracks : iterable of ndarray
            Training tracks, each ``(T, J, 3)`` in metres at ``fps`` (``T`` and ``J`` may
            differ between tracks); NaN marks missing points.  They are taken as
            noise-free: measurement noise in them would add ``6 sigma_meas^2`` to the
            variance of ``d2`` and inflate the estimate.
        fps : float
            Frame rate of the tracks, Hz.
        sigma_meas : float
            Measurement noise (m) of the model to build; stored as is.

        Returns
        -------
        ConstantVelocityNoise

        Raises
        ------
        ValueError
            If a track has the wrong shape, ``fps`` or ``sigma_meas`` is not positive,
            no frame has two observed neighbours, or every second difference is zero.
        """
        fps = positive(fps, "fps")
        sigma_meas = positive(sigma_meas, "sigma_meas")
        if isinstance(tracks, np.ndarray) and tracks.ndim == 3:
            raise ValueError(
                "tracks must be an iterable of (T, J, 3) arrays, got a single array; "
                "wrap it in a list"
            )
        dt = 1.0 / fps
        total, count = 0.0, 0
        for i, track in enumerate(tracks):
            p = _check_points(track, name=f"tracks[{i}]")
            if p.shape[0] < 3:
                continue
            d2 = p[2:] - 2.0 * p[1:-1] + p[:-2]
            ok = np.isfinite(d2).all(-1)
            total += float(np.sum(d2[ok] ** 2))
            count += 3 * int(ok.sum())
        if count == 0:
            raise ValueError(
                "tracks: no frame with two observed neighbours, cannot estimate sigma_acc"
            )
        if total == 0.0:
            raise ValueError(
                "tracks: every second difference is zero (no acceleration); "
                "sigma_acc must be positive"
            )
        sigma_acc = np.sqrt(2.0 * total / count) / dt**2
        return cls(sigma_acc=float(sigma_acc), sigma_meas=sigma_meas)


# --------------------------------------------------------------------------------------
# Kalman filter and RTS smoother


def _make_filter(fps: float, noise: ConstantVelocityNoise) -> KalmanFilter:
    """A constant-velocity :class:`KalmanFilter` for one joint (state not initialised)."""
    dt = 1.0 / fps
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.F = np.block([[np.eye(3), dt * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    kf.Q = Q_discrete_white_noise(
        dim=2, dt=dt, var=noise.sigma_acc**2, block_size=3, order_by_dim=False
    )
    kf.R = noise.sigma_meas**2 * np.eye(3)
    return kf


def _run(
    points: np.ndarray, fps: float, noise: ConstantVelocityNoise, smoothed: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Filter (or smooth) every joint; return positions ``(T, J, 3)`` and their
    covariances ``(T, J, 3, 3)``, back-filled before each joint's first observation."""
    p = _check_points(points)
    fps = positive(fps, "fps")
    noise = _check_noise(noise)
    n_frames, n_joints, _ = p.shape
    observed = np.isfinite(p).all(-1)
    out = np.full(p.shape, np.nan)
    cov = np.full((n_frames, n_joints, 3, 3), np.nan)
    x0_cov = np.diag([noise.sigma_meas**2] * 3 + [INITIAL_VELOCITY_STD**2] * 3)
    for j in range(n_joints):
        seen = np.flatnonzero(observed[:, j])
        if seen.size == 0:
            continue
        t0 = int(seen[0])
        kf = _make_filter(fps, noise)
        kf.x = np.concatenate([p[t0, j], np.zeros(3)])
        kf.P = x0_cov.copy()
        xs, ps = kf.x[None].copy(), kf.P[None].copy()
        if t0 + 1 < n_frames:
            zs = [p[t, j] if observed[t, j] else None for t in range(t0 + 1, n_frames)]
            means, covs, _, _ = kf.batch_filter(zs)
            xs = np.concatenate([xs, means])
            ps = np.concatenate([ps, covs])
            if smoothed:
                xs, ps, _, _ = kf.rts_smoother(xs, ps)
        out[t0:, j] = xs[:, :3]
        cov[t0:, j] = ps[:, :3, :3]
        out[:t0, j] = out[t0, j]
        cov[:t0, j] = cov[t0, j]
    return out, cov


def kalman(
    points: np.ndarray,
    fps: float,
    noise: ConstantVelocityNoise,
    *,
    return_covariance: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Causal constant-velocity Kalman filter of each joint track.

    One :class:`filterpy.kalman.KalmanFilter` per joint (see the module docstring for the
    model and the initialisation), run with ``batch_filter`` (predict, then update; a
    missing measurement is passed as ``None``, so through a gap the estimate is the
    constant-velocity prediction from the last update, and a trailing gap is
    extrapolated).  The estimate at frame ``t`` depends only on measurements up to ``t``,
    except that frames before a joint's first observation are back-filled with the
    estimate there.

    Parameters
    ----------
    points : ndarray, shape (T, J, 3)
        Triangulated joints, metres; NaN (any non-finite coordinate) marks a missing point.
    fps : float
        Frame rate, Hz (``dt = 1 / fps``).
    noise : ConstantVelocityNoise
        Model noise (``sigma_acc`` m/s^2, ``sigma_meas`` m).
    return_covariance : bool, optional
        Also return the posterior covariance of each returned position.

    Returns
    -------
    ndarray, shape (T, J, 3)
        Filtered positions, metres; NaN for joints never observed.
    ndarray, shape (T, J, 3, 3)
        Only with ``return_covariance``: position covariances, m^2 (the first
        observation's covariance for back-filled frames, NaN for joints never observed).

    Raises
    ------
    ValueError
        If ``points`` is not ``(T, J, 3)``, ``fps`` is not positive or ``noise`` is not a
        :class:`ConstantVelocityNoise`.
    """
    out, cov = _run(points, fps, noise, smoothed=False)
    return (out, cov) if return_covariance else out


def rts(points: np.ndarray, fps: float, noise: ConstantVelocityNoise) -> np.ndarray:
    """Offline Rauch-Tung-Striebel smoothing of each joint track.

    The forward pass is :func:`kalman`'s filter; filterpy's
    ``KalmanFilter.rts_smoother`` then runs backwards from the joint's last frame, so
    every estimate uses all measurements.  An interior gap is bridged by the smoothed
    constant-velocity trajectory (straight across for a straight track); a trailing gap
    is extrapolated from the last observations; frames before the first observation are
    back-filled with the smoothed estimate there.

    Parameters
    ----------
    points : ndarray, shape (T, J, 3)
        Triangulated joints, metres; NaN (any non-finite coordinate) marks a missing point.
    fps : float
        Frame rate, Hz.
    noise : ConstantVelocityNoise
        Model noise (``sigma_acc`` m/s^2, ``sigma_meas`` m).

    Returns
    -------
    ndarray, shape (T, J, 3)
        Smoothed positions, metres; NaN for joints never observed.

    Raises
    ------
    ValueError
        As :func:`kalman`.
    """
    out, _ = _run(points, fps, noise, smoothed=True)
    return out


# --------------------------------------------------------------------------------------
# Savitzky-Golay


def _fill_gaps(p: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Linear interpolation over interior gaps, edge gaps held at the nearest value."""
    out = p.copy()
    t = np.arange(p.shape[0])
    for j in range(p.shape[1]):
        ok = observed[:, j]
        if ok.all() or not ok.any():
            continue
        for k in range(3):
            # np.interp holds the end values outside the observed range
            out[:, j, k] = np.interp(t, t[ok], p[ok, j, k])
    out[:, ~observed.any(0)] = np.nan
    return out


def savgol(points: np.ndarray, window: int = 9, order: int = 2) -> np.ndarray:
    """Savitzky-Golay smoothing of each joint track after filling its gaps.

    Gaps are filled first: interior gaps by linear interpolation between the observed
    frames on either side, gaps at the start or end held at the first or last observed
    value.  Then :func:`scipy.signal.savgol_filter` (``mode="interp"``: the edge frames
    are taken from a polynomial fitted to the first or last window) runs along time on
    every coordinate.  A polynomial of degree ``<= order`` is reproduced exactly.  The
    estimates in the gaps are the smoothed filled values.  Offline, non-causal.

    Parameters
    ----------
    points : ndarray, shape (T, J, 3)
        Triangulated joints, metres; NaN (any non-finite coordinate) marks a missing point.
    window : int, optional
        Window length in frames, odd and ``> order``.  If longer than the track it is
        clipped to the longest odd length ``<= T`` (which must still exceed ``order``).
    order : int, optional
        Degree of the local polynomial, ``>= 0``.

    Returns
    -------
    ndarray, shape (T, J, 3)
        Smoothed positions, metres; NaN for joints never observed.

    Raises
    ------
    ValueError
        If ``points`` is not ``(T, J, 3)`` or too short for ``order``, ``window`` is not
        an odd integer ``> order``, or ``order`` is not an integer ``>= 0``.
    """
    p = _check_points(points)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
        raise ValueError(f"order must be an integer >= 0, got {order!r}")
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)):
        raise ValueError(f"window must be an odd integer > order, got {window!r}")
    if window % 2 == 0 or window <= order:
        raise ValueError(f"window must be an odd integer > order ({order}), got {window}")
    n_frames = p.shape[0]
    window = int(min(window, n_frames if n_frames % 2 else n_frames - 1))
    if window <= order:
        raise ValueError(
            f"points: a track of {n_frames} frames is too short for order {order} "
            f"(needs at least {order + 1 if order % 2 == 0 else order + 2} frames)"
        )
    observed = np.isfinite(p).all(-1)
    filled = _fill_gaps(p, observed)
    seen = observed.any(0)
    out = np.full(p.shape, np.nan)
    if seen.any():
        out[:, seen] = savgol_filter(
            filled[:, seen], window_length=window, polyorder=order, axis=0, mode="interp"
        )
    return out


# --------------------------------------------------------------------------------------
# dispatch


def smooth(
    points: np.ndarray,
    method: str,
    fps: float,
    noise: ConstantVelocityNoise | None = None,
    **kw,
) -> np.ndarray:
    """Smooth joint tracks with the smoother named ``method``.

    Parameters
    ----------
    points : ndarray, shape (T, J, 3)
        Triangulated joints, metres; NaN marks a missing point.
    method : str
        One of :data:`SMOOTHERS`: ``"none"`` (a copy of ``points``), ``"kalman"``
        (:func:`kalman`), ``"rts"`` (:func:`rts`) or ``"savgol"`` (:func:`savgol`).
    fps : float
        Frame rate, Hz (checked for every method; unused by ``"none"`` and ``"savgol"``).
    noise : ConstantVelocityNoise, optional
        Required by ``"kalman"`` and ``"rts"``.
    **kw
        Passed to the smoother (``window``, ``order`` for ``"savgol"``;
        ``return_covariance`` for ``"kalman"``).

    Returns
    -------
    ndarray, shape (T, J, 3)
        Smoothed positions (for ``"kalman"`` with ``return_covariance=True``, the tuple
        :func:`kalman` returns).

    Raises
    ------
    ValueError
        If ``method`` is unknown, ``noise`` is missing for a Kalman method, or the
        arguments are invalid for the smoother.
    TypeError
        If ``kw`` holds an argument the smoother does not take.
    """
    if not isinstance(method, str) or method not in SMOOTHERS:
        raise ValueError(f"method must be one of {SMOOTHERS}, got {method!r}")
    p = _check_points(points)
    fps = positive(fps, "fps")
    if method == "none":
        if kw:
            raise TypeError(f"method 'none' takes no options, got {sorted(kw)}")
        return p.copy()
    if method == "savgol":
        return savgol(p, **kw)
    if noise is None:
        raise ValueError(f"noise is required for method {method!r}")
    fn = kalman if method == "kalman" else rts
    return fn(p, fps, noise, **kw)
