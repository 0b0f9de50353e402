"""Smoothing of joint tracks with gaps: Kalman, RTS, Savitzky-Golay, noise fitting."""
import numpy as np
import pytest

from tracker.baseline import smoothing as sm
from tracker.baseline.smoothing import ConstantVelocityNoise

FPS = 30.0
SIGMA = 0.01  # measurement noise, m


def rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


def straight_track(n_frames=300, n_joints=15, seed=0):
    """Constant-velocity joints: random start (m) and velocity (m/s), ``(T, J, 3)``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / FPS
    start = rng.normal(scale=0.3, size=(n_joints, 3))
    vel = rng.normal(scale=1.0, size=(n_joints, 3))
    return start + t[:, None, None] * vel


def simulate_white_acceleration(sigma_acc, n_frames, n_joints, rng):
    """Tracks from the filter's own model: acceleration constant over a frame, i.i.d."""
    dt = 1.0 / FPS
    a = rng.normal(scale=sigma_acc, size=(n_frames - 1, n_joints, 3))
    v0 = rng.normal(scale=0.5, size=(n_joints, 3))
    v = v0 + np.concatenate([np.zeros((1, n_joints, 3)), np.cumsum(a * dt, axis=0)])
    steps = v[:-1] * dt + a * dt**2 / 2
    p0 = rng.normal(scale=0.3, size=(1, n_joints, 3))
    return np.concatenate([p0, p0 + np.cumsum(steps, axis=0)])


def reference_filter(z, fps, noise, smoothed):
    """Frame-by-frame constant-velocity Kalman filter (and RTS) of one joint ``(T, 3)``,
    written out independently of the module (and of filterpy)."""
    dt = 1.0 / fps
    i3, o3 = np.eye(3), np.zeros((3, 3))
    F = np.block([[i3, dt * i3], [o3, i3]])
    H = np.hstack([i3, o3])
    q = noise.sigma_acc**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    Q = np.kron(q, i3)
    R = noise.sigma_meas**2 * i3
    ok = np.isfinite(z).all(-1)
    t0 = int(np.flatnonzero(ok)[0])
    x = np.concatenate([z[t0], np.zeros(3)])
    P = np.diag([noise.sigma_meas**2] * 3 + [sm.INITIAL_VELOCITY_STD**2] * 3)
    xs, Ps = [x], [P]
    for t in range(t0 + 1, len(z)):
        x, P = F @ x, F @ P @ F.T + Q
        if ok[t]:
            K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
            x, P = x + K @ (z[t] - H @ x), (np.eye(6) - K @ H) @ P
        xs.append(x)
        Ps.append(P)
    xs = np.array(xs)
    if smoothed:
        for k in range(len(xs) - 2, -1, -1):
            Pp = F @ Ps[k] @ F.T + Q
            G = Ps[k] @ F.T @ np.linalg.inv(Pp)
            xs[k] = xs[k] + G @ (xs[k + 1] - F @ xs[k])
            Ps[k] = Ps[k] + G @ (Ps[k + 1] - Pp) @ G.T
    out = np.empty((len(z), 3))
    out[t0:] = xs[:, :3]
    out[:t0] = out[t0]
    return out


@pytest.fixture
def noise():
    return ConstantVelocityNoise(sigma_acc=0.5, sigma_meas=SIGMA)


# --------------------------------------------------------------------------------------
# accuracy on constant-velocity tracks


def test_noisy_straight_track_kalman_beats_raw_and_rts_beats_kalman(noise):
    true = straight_track()
    z = true + np.random.default_rng(1).normal(scale=SIGMA, size=true.shape)
    k = sm.kalman(z, FPS, noise)
    r = sm.rts(z, FPS, noise)
    later = slice(30, None)  # past the start-up of the filter
    raw_err = rms((z - true)[later])
    k_err = rms((k - true)[later])
    r_err = rms((r - true)[later])
    assert raw_err == pytest.approx(SIGMA, rel=0.05)
    assert k_err < 0.6 * raw_err
    assert r_err < 0.7 * k_err


def test_noise_free_straight_track_is_reproduced():
    true = straight_track(n_frames=200)
    noise = ConstantVelocityNoise(sigma_acc=1.0, sigma_meas=SIGMA)
    for fn in (sm.kalman, sm.rts):
        est = fn(true, FPS, noise)
        # the zero-mean velocity prior biases the first frames; it is forgotten
        # geometrically
        np.testing.assert_allclose(est[60:], true[60:], rtol=0, atol=1e-9)
        assert np.abs(est[:5] - true[:5]).max() < 1e-3


def test_filters_match_a_written_out_reference_with_gaps(noise):
    true = straight_track(n_frames=120, n_joints=3, seed=2)
    z = true + np.random.default_rng(3).normal(scale=SIGMA, size=true.shape)
    z[:7, 0] = np.nan  # leading gap: back-filled
    z[40:55, 1] = np.nan  # interior gap
    z[90:, 2] = np.nan  # trailing gap: extrapolated
    z[20, 2, 1] = np.nan  # one coordinate missing: the point is missing
    for fn, smoothed in ((sm.kalman, False), (sm.rts, True)):
        est = fn(z, FPS, noise)
        for j in range(3):
            ref = reference_filter(z[:, j], FPS, noise, smoothed)
            np.testing.assert_allclose(est[:, j], ref, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------------------
# gaps


def test_causal_estimate_in_a_hole_is_the_constant_velocity_prediction(noise):
    true = straight_track(n_frames=200)
    z = true + np.random.default_rng(4).normal(scale=SIGMA, size=true.shape)
    z[100:110] = np.nan
    k, cov = sm.kalman(z, FPS, noise, return_covariance=True)
    hole = k[100:110]
    assert np.isfinite(hole).all()
    # equal steps from the last update at frame 99 through the hole: a straight line
    steps = np.diff(k[99:110], axis=0)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)
    # and exactly what the filter predicts with no measurement after frame 99
    z_cut = z.copy()
    z_cut[100:] = np.nan
    np.testing.assert_allclose(hole, sm.kalman(z_cut, FPS, noise)[100:110], atol=1e-12)
    # the step is the filter's velocity, close to the true one
    np.testing.assert_allclose(steps[0], true[1] - true[0], atol=2e-3)
    # the uncertainty grows through the hole and shrinks at the next measurement
    trace = np.trace(cov[:, 0], axis1=-2, axis2=-1)
    assert np.all(np.diff(trace[99:110]) > 0)
    assert trace[110] < trace[109]


def test_rts_interpolates_a_hole_in_a_linear_track(noise):
    true = straight_track(n_frames=200)
    z = true + np.random.default_rng(5).normal(scale=SIGMA, size=true.shape)
    z[100:110, :5] = np.nan
    r = sm.rts(z, FPS, noise)
    k = sm.kalman(z, FPS, noise)
    assert np.isfinite(r[100:110]).all()
    r_hole = rms((r - true)[100:110, :5])
    k_hole = rms((k - true)[100:110, :5])
    assert r_hole < SIGMA
    assert r_hole < 0.6 * k_hole
    # noise-free: the hole is bridged by the line itself
    r_clean = sm.rts(np.where(np.isfinite(z), true, np.nan), FPS, noise)
    np.testing.assert_allclose(r_clean[100:110], true[100:110], atol=1e-8)


def test_leading_gap_is_back_filled_and_unseen_joint_stays_nan(noise):
    true = straight_track(n_frames=80, n_joints=3)
    z = true.copy()
    z[:12, 1] = np.nan
    z[:, 2] = np.nan
    for method in ("kalman", "rts", "savgol"):
        est = sm.smooth(z, method, FPS, noise)
        assert np.isfinite(est[:, :2]).all(), method
        assert np.isnan(est[:, 2]).all(), method
        if method != "savgol":
            np.testing.assert_array_equal(est[:12, 1], np.broadcast_to(est[12, 1], (12, 3)))
    _, cov = sm.kalman(z, FPS, noise, return_covariance=True)
    assert cov.shape == (80, 3, 3, 3)
    assert np.isnan(cov[:, 2]).all() and np.isfinite(cov[:, :2]).all()


# --------------------------------------------------------------------------------------
# causality


def test_kalman_is_causal_and_rts_is_not(noise):
    true = straight_track(n_frames=150)
    z = true + np.random.default_rng(6).normal(scale=SIGMA, size=true.shape)
    z2 = z.copy()
    z2[100:] += np.random.default_rng(7).normal(scale=0.05, size=z2[100:].shape)
    z2[120:130] = np.nan
    k1, k2 = sm.kalman(z, FPS, noise), sm.kalman(z2, FPS, noise)
    np.testing.assert_array_equal(k1[:100], k2[:100])
    assert np.abs(k1[100:] - k2[100:]).max() > 1e-3
    r1, r2 = sm.rts(z, FPS, noise), sm.rts(z2, FPS, noise)
    assert np.abs(r1[95:100] - r2[95:100]).min() > 0
    assert np.abs(r1[:100] - r2[:100]).max() > 1e-4


# --------------------------------------------------------------------------------------
# Savitzky-Golay


def quadratic_track(n_frames, n_joints=4, seed=8):
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / FPS
    c0, c1, c2 = rng.normal(size=(3, n_joints, 3))
    return c0 + c1 * t[:, None, None] + c2 * t[:, None, None] ** 2


@pytest.mark.parametrize("n_frames", [100, 5, 4, 3])
def test_savgol_preserves_a_quadratic(n_frames):
    q = quadratic_track(n_frames)
    # the window (9) is clipped to the track when it is shorter
    np.testing.assert_allclose(sm.savgol(q, window=9, order=2), q, rtol=0, atol=1e-10)


def test_savgol_smooths_noise_and_not_a_quadratic():
    q = quadratic_track(200)
    z = q + np.random.default_rng(9).normal(scale=SIGMA, size=q.shape)
    assert rms(sm.savgol(z, window=15, order=2) - q) < 0.6 * rms(z - q)


def test_savgol_fills_gaps():
    lin = straight_track(n_frames=60, n_joints=3)
    z = lin.copy()
    z[20:30, 0] = np.nan  # interior: interpolated linearly, so exact for a line
    z[:10, 1] = np.nan  # leading: held at frame 10's value
    z[50:, 2] = np.nan  # trailing: held at frame 49's value
    s = sm.savgol(z, window=5, order=2)
    assert np.isfinite(s).all()
    np.testing.assert_allclose(s[:, 0], lin[:, 0], atol=1e-10)
    np.testing.assert_allclose(s[:8, 1], np.broadcast_to(lin[10, 1], (8, 3)), atol=1e-10)
    np.testing.assert_allclose(s[52:, 2], np.broadcast_to(lin[49, 2], (8, 3)), atol=1e-10)
    # a quadratic with a gap: filled, and close to the curve
    q = quadratic_track(60)
    zq = q.copy()
    zq[25:32] = np.nan
    sq = sm.savgol(zq, window=9, order=2)
    assert np.isfinite(sq).all()
    assert np.abs(sq - q).max() < 0.05
    np.testing.assert_allclose(sq[:15], q[:15], atol=1e-10)  # far from the gap


# --------------------------------------------------------------------------------------
# noise fitting


def test_fit_recovers_the_acceleration_std():
    rng = np.random.default_rng(10)
    sigma_acc = 3.0
    tracks = [simulate_white_acceleration(sigma_acc, 200, 15, rng) for _ in range(6)]
    tracks[0][50:60, 3] = np.nan  # gaps are skipped
    fitted = ConstantVelocityNoise.fit(tracks, FPS, sigma_meas=0.02)
    assert fitted.sigma_acc == pytest.approx(sigma_acc, rel=0.1)
    assert fitted.sigma_meas == 0.02
    # the fps sets the units: the same positions read at twice the rate mean 4x the
    # acceleration
    assert ConstantVelocityNoise.fit(tracks, 2 * FPS, 0.02).sigma_acc == pytest.approx(
        4 * fitted.sigma_acc
    )
    # a constant-velocity track has (up to rounding) no acceleration
    assert ConstantVelocityNoise.fit([straight_track(50)], FPS, 0.02).sigma_acc < 1e-9


def test_fit_rejects_tracks_without_any_acceleration():
    with pytest.raises(ValueError, match="tracks.*sigma_acc"):
        ConstantVelocityNoise.fit([np.zeros((50, 3, 3))], FPS, 0.02)


# --------------------------------------------------------------------------------------
# dispatch and argument checks


def test_smooth_dispatches(noise):
    z = straight_track(n_frames=40, n_joints=2)
    z[10:14, 0] = np.nan
    assert sm.SMOOTHERS == ("none", "kalman", "rts", "savgol")
    none = sm.smooth(z, "none", FPS)
    np.testing.assert_array_equal(none, z)
    assert none is not z
    np.testing.assert_array_equal(sm.smooth(z, "kalman", FPS, noise), sm.kalman(z, FPS, noise))
    np.testing.assert_array_equal(sm.smooth(z, "rts", FPS, noise), sm.rts(z, FPS, noise))
    np.testing.assert_array_equal(
        sm.smooth(z, "savgol", FPS, window=5, order=1), sm.savgol(z, window=5, order=1)
    )
    with pytest.raises(ValueError, match=r"method.*'none', 'kalman', 'rts', 'savgol'"):
        sm.smooth(z, "butterworth", FPS, noise)
    with pytest.raises(ValueError, match="noise"):
        sm.smooth(z, "rts", FPS)


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda z, n: sm.kalman(z[:, 0], FPS, n), "points"),
        (lambda z, n: sm.rts(z[..., :2], FPS, n), "points"),
        (lambda z, n: sm.savgol(z[:0]), "points"),
        (lambda z, n: sm.kalman(z, 0.0, n), "fps"),
        (lambda z, n: sm.rts(z, -30.0, n), "fps"),
        (lambda z, n: sm.smooth(z, "none", float("nan")), "fps"),
        (lambda z, n: sm.kalman(z, FPS, (0.5, 0.01)), "noise"),
        (lambda z, n: ConstantVelocityNoise(0.0, 0.01), "sigma_acc"),
        (lambda z, n: ConstantVelocityNoise(1.0, -0.01), "sigma_meas"),
        (lambda z, n: sm.savgol(z, window=8), "window"),
        (lambda z, n: sm.savgol(z, window=3, order=3), "window"),
        (lambda z, n: sm.savgol(z, window=5.0), "window"),
        (lambda z, n: sm.savgol(z, order=-1), "order"),
        (lambda z, n: sm.savgol(z[:2], window=9, order=2), "points"),
        (lambda z, n: ConstantVelocityNoise.fit([z], 0.0, 0.01), "fps"),
        (lambda z, n: ConstantVelocityNoise.fit([z], FPS, 0.0), "sigma_meas"),
        (lambda z, n: ConstantVelocityNoise.fit([z, z[:, 0]], FPS, 0.01), r"tracks\[1\]"),
        (lambda z, n: ConstantVelocityNoise.fit(z, FPS, 0.01), "tracks"),
        (lambda z, n: ConstantVelocityNoise.fit([z[:2]], FPS, 0.01), "tracks"),
    ],
)
def test_bad_arguments_raise_naming_them(noise, call, name):
    z = straight_track(n_frames=20, n_joints=2)
    with pytest.raises(ValueError, match=name):
        call(z, noise)
