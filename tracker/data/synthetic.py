"""Procedural human motion: seeded subjects walking, running, jumping, waving, turning.

The generator is the built-in data of the demo and of fast tests.  It is a kinematic
puppet, not a simulation, but it is built to have the properties a motion prior and a
tracker care about (plausible joint ranges, smooth bone trajectories, feet that stay on
the ground); real recordings (:mod:`tracker.data.io`) stay the reference for every reported
figure.

**Subjects.**  :func:`make_subject` draws a stature between 1.5 and 1.95 m and bone
lengths as proportions of it (thigh 0.236 H, shin 0.248 H, spine 0.28 H, upper arm
0.172 H, ...: those of the shared corpus's skeletons under this body model's landmarks),
each varied by a few per cent per subject; the two hip bones are equal because the
pelvis joint is the hip centre.  A subject also has
a *style*: stride length and frequency, arm-swing amplitude, trunk lean, head tilt, arm
carriage, step width.

**Body frame.**  Bone directions are built directly in the body frame of
:mod:`tracker.body` (first axis forward, second up the spine, third to the right): the
spine is exactly ``(0, 1, 0)``, the left hip is ``(0, sin o, -cos o)`` for a pelvic
obliquity ``o`` (it lies in the plane ``x = 0``) and the right hip is its antipode.  The
hips-neck plane of the composed joints is then the plane of the frame's second and third
axes, so the root rotation ``R = Ry(yaw) Rz(-lean) Rx(roll)`` (Y-up world) given to
:func:`tracker.body.compose` *is* the body frame of the result, and
:func:`tracker.body.decompose` returns ``R``, the translation and the directions.

**Limbs.**  A leg is ``Rx(abduction) Rz(flexion)`` applied to "straight down", the knee a
hinge about the same lateral axis that only turns the shin backwards; an arm is
``Rx(abduction) Rz(flexion) Ry(rotation)`` and the elbow a hinge towards the arm's front.
Hinge angles pass through a smooth floor at 0 and a smooth ceiling at 150 deg.

**Walking, running, turning** are driven by the feet.  The pelvis follows a path at
``stride * frequency`` along a heading that wanders slowly (or turns at 30-50 deg/s, the
body leaning into the curve), with lateral sway over the supporting foot.  Each foot
lands ahead of the pelvis, stays flat, rolls on its ball after heel-off, and swings to the
next foothold along a cubic Hermite curve with a lift; the footholds are laid along the
path, so the stance foot is planted.  Inverse kinematics of the two-segment leg gives
hip flexion, abduction and knee flexion.  Walking sets the pelvis as high as the
supporting legs reach with a phase-dependent knee flexion (the inverted-pendulum vault,
a few centimetres of bob); running bounces on a spring-mass profile with a ballistic
flight between steps.  Cycle phase advances at a slowly varying
frequency; stride, foot roll and swing lift vary per cycle.

**Jumping and the arm actions** use keyframe curves of a cycle phase (monotone PCHIP,
C^1, no overshoot) for the joint angles; the pelvis height puts the lower ankle on the
ground (a soft minimum over the ankles) plus a ballistic arc in flight, and the pelvis
moves horizontally so that the supporting foot stays planted.  The same leg inverse
kinematics then holds both feet where they touched down, so that neither slides while
the legs crouch or the weight shifts.

Every angle gets low-pass filtered Gaussian noise (a Gaussian kernel of 0.1-1 s).  The
ground is the plane ``y = 0`` under the soles; the ankle joints stand ``ankle_height``
(about 4% of stature) above it.
"""
from __future__ import annotations

from collections.abc import Sequence as _Seq
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.ndimage import gaussian_filter1d

from tracker.body import BONE_INDEX, N_BONES, compose

__all__ = [
    "ACTIONS",
    "SyntheticSubject",
    "SyntheticMotion",
    "SyntheticSequence",
    "make_subject",
    "generate_motion",
    "generate",
    "make_corpus",
]

#: The actions :func:`generate` knows, in the order :func:`make_corpus` uses by default.
ACTIONS: tuple[str, ...] = ("walk", "run", "jump", "wave", "circles", "turn")

GRAVITY = 9.81  # m/s^2
_DEG = np.pi / 180.0

# Bone lengths as fractions of stature for this body model's landmarks (PROVENANCE.md of
# the shared corpus): the neck joint is the top of the thorax, the head joint the top of
# the neck, the wrist the end of the Acclaim radius (short of the anatomical wrist).  The
# values are the mean proportions of three of its skeletons (CMU 05 and 07, HDM05 bd),
# which agree with anthropometric tables (Drillis & Contini) where the landmarks match.
_PROPORTIONS = np.array([
    0.053,   # lhip: hip centre -> hip joint (half the inter-hip distance)
    0.236,   # lthigh
    0.248,   # lshin
    0.053,   # rhip
    0.236,   # rthigh
    0.248,   # rshin
    0.280,   # spine: hip centre -> top of the thorax
    0.105,   # head: top of the thorax -> top of the neck
    0.120,   # lclavicle: top of the thorax -> shoulder joint
    0.172,   # lupperarm
    0.100,   # lforearm
    0.120,   # rclavicle
    0.172,   # rupperarm
    0.100,   # rforearm
])
_ANKLE_HEIGHT = 0.039  # ankle joint above the sole, fraction of stature
_MIRROR = np.array([3, 4, 5, 0, 1, 2, 6, 7, 11, 12, 13, 8, 9, 10])  # left <-> right bones
_SIDE = np.array([1.0, -1.0])  # left, right: sign of the lateral rotations (left is -z)


@dataclass(frozen=True, eq=False)
class SyntheticSubject:
    """A procedural subject: skeleton and movement style.

    Attributes
    ----------
    name : str
    seed : int
        Entropy the subject was drawn from; :func:`generate` derives its default random
        stream from it and the action.
    stature : float
        Metres, in [1.5, 1.95].
    lengths : ndarray, shape (14,)
        Bone lengths in metres, in :data:`tracker.body.BONES` order.
    ankle_height : float
        Height of the ankle joints above the sole, metres.
    foot_length : float
        Ankle to the ball of the foot (horizontally), metres.
    walk_frequency, run_frequency : float
        Stride (two steps) frequency, Hz.
    walk_stride, run_stride : float
        Stride length, metres (speed = stride * frequency).
    step_width : float
        Lateral foot placement, in hip half-widths from the walking line.
    jump_period : float
        Duration of one jump (crouch, push-off, flight, landing, recovery), seconds.
    arm_swing : float
        Amplitude of the walking arm swing (shoulder flexion), radians.
    lean : float
        Forward trunk lean when standing or walking, radians.
    head_tilt : float
        Forward tilt of the head bone, radians.
    arm_abduction : float
        Resting abduction of the upper arms, radians.
    elbow_bend : float
        Resting elbow flexion, radians.
    knee_gain : float
        Scale of the knee flexion of a jump's crouch and landing.
    shoulder_elevation : float
        Elevation of the clavicles above the horizontal, radians.
    protraction : float
        Forward rotation of the clavicles (rounded shoulders), radians.
    hip_abduction : float
        Resting hip abduction, radians.
    """

    name: str
    seed: int
    stature: float
    lengths: np.ndarray = field(repr=False)
    ankle_height: float
    foot_length: float
    walk_frequency: float
    run_frequency: float
    walk_stride: float
    run_stride: float
    step_width: float
    jump_period: float
    arm_swing: float
    lean: float
    head_tilt: float
    arm_abduction: float
    elbow_bend: float
    knee_gain: float
    shoulder_elevation: float
    protraction: float
    hip_abduction: float

    @property
    def leg_length(self) -> float:
        """Hip joint to sole, metres (thigh + shin + ankle height)."""
        return float(self.lengths[1] + self.lengths[2] + self.ankle_height)


class SyntheticMotion(NamedTuple):
    """The generator's output before forward kinematics (see :func:`tracker.body.compose`)."""

    rotation: np.ndarray     # (T, 3, 3) body frame, world coordinates
    translation: np.ndarray  # (T, 3) hip centre, metres
    directions: np.ndarray   # (T, 14, 3) unit bone directions in the body frame
    lengths: np.ndarray      # (14,) metres


@dataclass
class SyntheticSequence:
    """Stand-in with the fields of ``tracker.data.io.Sequence`` (used if that is unavailable)."""

    positions: np.ndarray  # (T, 15, 3) metres
    fps: float
    subject: str
    action: str
    name: str
    source: str


def _sequence_type() -> type:
    try:
        from tracker.data.io import Sequence  # the project's recording type, when present
    except ImportError:
        return SyntheticSequence
    return Sequence


# ---------------------------------------------------------------------------
# subjects


def _as_rng(seed_or_rng: Any, what: str) -> tuple[np.random.Generator, int]:
    """A Generator and an integer seed describing it, from an int, SeedSequence or Generator."""
    if isinstance(seed_or_rng, np.random.Generator):
        seed = int(seed_or_rng.integers(2**63))
        return np.random.default_rng(seed), seed
    if isinstance(seed_or_rng, np.random.SeedSequence):
        seed = int(seed_or_rng.generate_state(2, np.uint64)[0] >> np.uint64(1))
        return np.random.default_rng(seed), seed
    if isinstance(seed_or_rng, (int, np.integer)) and not isinstance(seed_or_rng, bool):
        if seed_or_rng < 0:
            raise ValueError(f"{what} must be a non-negative integer, got {seed_or_rng}")
        return np.random.default_rng(int(seed_or_rng)), int(seed_or_rng)
    raise ValueError(f"{what} must be an int, a numpy SeedSequence or a numpy Generator, "
                     f"got {type(seed_or_rng).__name__}")


def make_subject(seed_or_rng: int | np.random.Generator | np.random.SeedSequence,
                 name: str | None = None) -> SyntheticSubject:
    """Draw a subject: stature, bone lengths and movement style.

    Parameters
    ----------
    seed_or_rng : int, SeedSequence or Generator
        Source of randomness.  The same integer always gives the same subject.
    name : str, optional
        Default ``"synth_<seed>"`` (two digits at least) for an integer seed, else
        ``"synth"``.

    Returns
    -------
    SyntheticSubject
    """
    rng, seed = _as_rng(seed_or_rng, "seed_or_rng")
    if name is None:
        name = f"synth_{seed:02d}" if isinstance(seed_or_rng, (int, np.integer)) else "synth"
    stature = float(np.clip(rng.normal(1.72, 0.10), 1.5, 1.95))
    # proportions vary a few per cent per segment, left and right alike (plus 0.5% asymmetry)
    shared = np.exp(0.035 * rng.standard_normal(N_BONES))
    shared = 0.5 * (shared + shared[_MIRROR])
    asym = np.exp(0.005 * rng.standard_normal(N_BONES))
    lengths = stature * _PROPORTIONS * shared * asym
    lengths[BONE_INDEX["rhip"]] = lengths[BONE_INDEX["lhip"]]  # pelvis = hip centre
    lengths.setflags(write=False)
    ankle_height = stature * _ANKLE_HEIGHT * float(np.exp(0.05 * rng.standard_normal()))
    leg = lengths[1] + lengths[2] + ankle_height
    # pendulum scaling: a longer leg swings more slowly
    walk_f = 0.93 * np.sqrt(0.92 / leg) * rng.uniform(0.92, 1.08)
    return SyntheticSubject(
        name=name,
        seed=seed,
        stature=stature,
        lengths=lengths,
        ankle_height=float(ankle_height),
        foot_length=float(stature * 0.09 * np.exp(0.05 * rng.standard_normal())),
        walk_frequency=float(walk_f),
        run_frequency=float(walk_f * rng.uniform(1.45, 1.6)),
        walk_stride=float(stature * rng.uniform(0.72, 0.82)),
        run_stride=float(stature * rng.uniform(1.1, 1.3)),
        step_width=float(rng.uniform(0.8, 1.2)),
        jump_period=float(rng.uniform(1.6, 2.2)),
        arm_swing=float(rng.uniform(15.0, 32.0) * _DEG),
        lean=float(rng.uniform(2.0, 10.0) * _DEG),
        head_tilt=float(rng.uniform(-4.0, 10.0) * _DEG),
        arm_abduction=float(rng.uniform(3.0, 10.0) * _DEG),
        elbow_bend=float(rng.uniform(10.0, 28.0) * _DEG),
        knee_gain=float(rng.uniform(0.85, 1.15)),
        shoulder_elevation=float(rng.uniform(4.0, 16.0) * _DEG),
        protraction=float(rng.uniform(0.0, 10.0) * _DEG),
        hip_abduction=float(rng.uniform(1.0, 5.0) * _DEG),
    )


# ---------------------------------------------------------------------------
# signal helpers


def _curve(knots: _Seq[tuple[float, float]], unit: float = _DEG) -> PchipInterpolator:
    """A C^1 periodic curve of the phase (period 1) through keyframes (phase, value).

    Values are multiplied by ``unit`` (default: degrees to radians).
    """
    s = np.array([k[0] for k in knots], dtype=float)
    v = np.array([k[1] for k in knots], dtype=float) * unit
    if s[-1] == 1.0:            # the keyframe at 1 repeats the one at 0
        s, v = s[:-1], v[:-1]
    tiled_s = np.concatenate([s - 1.0, s, s + 1.0, [2.0]])
    tiled_v = np.concatenate([v, v, v, v[:1]])
    return PchipInterpolator(tiled_s, tiled_v)


def _at(curve: PchipInterpolator, phase: np.ndarray) -> np.ndarray:
    return curve(np.mod(phase, 1.0))


# Running: a leg is on the ground over phase [0, 0.35] of its stride; between steps
# both feet are off the ground.
_RUN_STANCE = 0.35
# Jumping: crouch, push off (take-off at 0.45), fly, land (at 0.65), absorb, stand.
_JUMP_TAKEOFF, _JUMP_LANDING = 0.45, 0.65
_JUMP_HIP = _curve([(0.0, 3), (0.06, 3), (0.18, 28), (0.3, 52), (0.38, 28), (0.45, 8),
                    (0.49, 3), (0.57, 12), (0.65, 18), (0.74, 45), (0.86, 12), (0.95, 3),
                    (1.0, 3)])
_JUMP_KNEE = _curve([(0.0, 4), (0.06, 4), (0.18, 38), (0.3, 78), (0.38, 45), (0.45, 12),
                     (0.49, 6), (0.57, 20), (0.65, 24), (0.74, 75), (0.86, 24), (0.95, 4),
                     (1.0, 4)])
_JUMP_LEAN = _curve([(0.0, 2), (0.06, 2), (0.18, 12), (0.3, 30), (0.38, 22), (0.45, 6),
                     (0.55, 4), (0.65, 8), (0.74, 28), (0.86, 10), (0.95, 2), (1.0, 2)])
_JUMP_ARM = _curve([(0.0, 5), (0.06, 5), (0.18, -18), (0.29, -35), (0.37, 5), (0.45, 70),
                    (0.55, 120), (0.65, 100), (0.75, 0), (0.86, 5), (1.0, 5)])
_JUMP_ELBOW = _curve([(0.0, 15), (0.06, 15), (0.3, 25), (0.45, 15), (0.6, 15), (0.7, 35),
                      (0.8, 40), (0.92, 15), (1.0, 15)])


def _noise(rng: np.random.Generator, n: int, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    """Unit-variance Gaussian noise ``(n, *shape)`` low-passed by a Gaussian of ``sigma`` frames."""
    sigma = max(float(sigma), 0.5)
    pad = int(4 * sigma) + 1
    w = rng.standard_normal((n + 2 * pad,) + shape)
    f = gaussian_filter1d(w, sigma, axis=0, mode="nearest")[pad:pad + n]
    return f * np.sqrt(2.0 * np.sqrt(np.pi) * sigma)  # sum of squared kernel = 1/(2 sqrt(pi) s)


def _soft_floor(x: np.ndarray, lo: float, width: float) -> np.ndarray:
    return lo + width * np.logaddexp(0.0, (x - lo) / width)


def _soft_ceiling(x: np.ndarray, hi: float, width: float) -> np.ndarray:
    return hi - width * np.logaddexp(0.0, (hi - x) / width)


def _hinge_range(x: np.ndarray, hi_deg: float) -> np.ndarray:
    """Smoothly confine a hinge angle (radians) to ``(0, hi)``."""
    return _soft_ceiling(_soft_floor(x, 0.0, 2.0 * _DEG), hi_deg * _DEG, 4.0 * _DEG)


def _smootherstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


def _bouts(rng: np.random.Generator, t: np.ndarray, ramp: float = 0.6,
           active: tuple[float, float] = (2.5, 4.5),
           rest: tuple[float, float] = (0.8, 2.0)) -> tuple[np.ndarray, np.ndarray]:
    """Activity ``b(t)`` in [0, 1] (raise, hold, lower, rest, ...) and the bout index ``(T,)``."""
    b = np.zeros_like(t)
    idx = np.zeros(t.shape, dtype=int)
    start = rng.uniform(0.2, 0.8)
    k = 0
    while start < t[-1]:
        end = start + 2 * ramp + rng.uniform(*active)
        b += _smootherstep((t - start) / ramp) * (1.0 - _smootherstep((t - end + ramp) / ramp))
        idx[t >= start] = k
        start = end + rng.uniform(*rest)
        k += 1
    return np.clip(b, 0.0, 1.0), idx


# ---------------------------------------------------------------------------
# controls: the anatomical angles of one action


@dataclass
class _Controls:
    """Angles in radians, ``(T,)`` or ``(T, 2)`` with columns left, right."""

    yaw: np.ndarray                 # heading about world Y
    lean: np.ndarray                # trunk pitch forward
    roll: np.ndarray                # trunk roll to the right
    obliquity: np.ndarray           # left hip above the right
    head_pitch: np.ndarray
    head_roll: np.ndarray
    girdle_twist: np.ndarray        # shoulder girdle about the spine (left shoulder back)
    clavicle_elevation: np.ndarray  # (T, 2)
    thigh: np.ndarray               # (T, 2) thigh from the world vertical, forward positive
    hip_abduction: np.ndarray       # (T, 2)
    knee: np.ndarray                # (T, 2) flexion
    arm_flexion: np.ndarray         # (T, 2)
    arm_abduction: np.ndarray       # (T, 2)
    arm_rotation: np.ndarray        # (T, 2) humeral external rotation
    elbow: np.ndarray               # (T, 2) flexion
    flight: np.ndarray              # (T,) height of the ballistic arc, metres (0 on ground)
    airborne: np.ndarray            # (T,) bool
    advance: np.ndarray             # (T,) extra displacement along the heading, metres
    # gaits: the pelvis path and ankle targets are designed, the legs solved by IK
    translation: np.ndarray | None = None    # (T, 3) hip centre, metres
    ankle_targets: np.ndarray | None = None  # (T, 2, 3) world ankle positions, metres
    hip_flexion: np.ndarray | None = None    # (T, 2) thigh flexion in the body frame


def _standing(subject: SyntheticSubject, n: int, fps: float,
              rng: np.random.Generator) -> _Controls:
    """A subject standing at ease with small postural sway; actions overwrite parts."""
    sway = 0.12 * fps
    shift = 2.0 * _DEG * _noise(rng, n, (), 0.8 * fps)  # weight shift between the legs
    # both feet stay planted: the legs share their flexion noise (a shared sag of both
    # knees moves both ankles alike) up to a small difference
    sag = _noise(rng, n, (), 0.3 * fps)[:, None] + 0.1 * _noise(rng, n, (2,), 0.3 * fps)
    return _Controls(
        yaw=rng.uniform(0, 2 * np.pi) + 3.0 * _DEG * _noise(rng, n, (), 1.0 * fps),
        lean=subject.lean + 1.5 * _DEG * _noise(rng, n, (), 0.5 * fps),
        roll=1.0 * _DEG * _noise(rng, n, (), 0.5 * fps),
        obliquity=1.0 * _DEG * _noise(rng, n, (), 0.5 * fps) + 0.5 * shift,
        head_pitch=subject.head_tilt + 3.0 * _DEG * _noise(rng, n, (), 0.4 * fps),
        head_roll=2.0 * _DEG * _noise(rng, n, (), 0.4 * fps),
        girdle_twist=1.5 * _DEG * _noise(rng, n, (), sway),
        clavicle_elevation=subject.shoulder_elevation + 1.5 * _DEG * _noise(rng, n, (2,), sway),
        thigh=2.0 * _DEG + 1.5 * _DEG * sag,
        hip_abduction=subject.hip_abduction + np.stack([shift, -shift], axis=1)
        + 0.3 * _DEG * _noise(rng, n, (2,), sway),
        knee=_hinge_range(5.0 * _DEG + 2.5 * _DEG * sag, 150.0),
        arm_flexion=2.0 * _DEG - subject.lean + 3.0 * _DEG * _noise(rng, n, (2,), 0.3 * fps),
        arm_abduction=subject.arm_abduction + 2.0 * _DEG * _noise(rng, n, (2,), 0.3 * fps),
        arm_rotation=4.0 * _DEG * _noise(rng, n, (2,), 0.3 * fps),
        elbow=subject.elbow_bend + 3.0 * _DEG * _noise(rng, n, (2,), 0.3 * fps),
        flight=np.zeros(n),
        airborne=np.zeros(n, dtype=bool),
        advance=np.zeros(n),
    )


def _phase(rng: np.random.Generator, n: int, fps: float, frequency: float,
           variation: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    """Cycle phase ``(T,)`` (cycles) advancing at a slowly varying frequency, and the frequency."""
    f = frequency * (1.0 + variation * _noise(rng, n, (), 1.5 * fps))
    return rng.uniform(0.0, 1.0) + np.cumsum(f) / fps, f


def _running_bounce(phase: np.ndarray, freq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertical pelvis motion of running (metres, 0 at touch-down) and the airborne mask.

    Per step, stance (duration ``T_s``) is a spring-like dip ``-A sin(pi t / T_s)`` and
    flight (``T_f``) a ballistic arc ``v0 tau - g tau^2 / 2`` with ``v0 = g T_f / 2``;
    ``A = v0 T_s / pi`` matches the velocities at touch-down and take-off, so the path is
    C^1 (the acceleration jumps at the impacts, as it does in running).
    """
    stance = 2.0 * _RUN_STANCE                      # fraction of a step on the ground
    s = np.mod(2.0 * phase, 1.0)                     # step phase
    f = 2.0 * freq                                   # steps per second
    ts, tf = stance / f, (1.0 - stance) / f
    v0 = 0.5 * GRAVITY * tf
    amp = v0 * ts / np.pi
    tau = (s - stance) / f
    air = s >= stance
    bounce = np.where(air, v0 * tau - 0.5 * GRAVITY * tau * tau, -amp * np.sin(np.pi * s / stance))
    return bounce, air


@dataclass(frozen=True)
class _GaitStyle:
    """Foot placement of a gait (fractions of the stride cycle; contact at phase 0)."""

    duty: float          # fraction of the cycle a foot is on the ground
    heel_off: float      # phase at which the heel rises (the foot then rolls on its ball)
    roll: float          # foot rotation about the ball at toe-off, radians
    clearance: float     # swing lift of the ankle, fraction of the leg length
    knee_contact: float  # knee flexion at touch-down, radians
    reach: float         # foot lands this far ahead of the flat-foot midpoint, strides
    sway: float          # lateral pelvis sway towards the supporting foot, metres


_WALK = _GaitStyle(duty=0.62, heel_off=0.30, roll=60.0 * _DEG, clearance=0.07,
                   knee_contact=5.0 * _DEG, reach=0.03, sway=0.02)
_RUN = _GaitStyle(duty=_RUN_STANCE, heel_off=0.17, roll=40.0 * _DEG, clearance=0.22,
                  knee_contact=20.0 * _DEG, reach=0.03, sway=0.008)
# Walking: knee flexion of a supporting leg (loading response, then extension); the
# pelvis is as high as the supporting legs allow with it.
_WALK_SUPPORT_KNEE = _curve([(0.0, 5), (0.12, 16), (0.28, 9), (0.42, 5), (0.5, 3),
                             (0.62, 1), (0.8, 3), (1.0, 5)])
# Slack (metres) granted to a leg's bound: none while it supports, a little in pre-swing
# so that the pelvis hands over to the leading leg gradually, plenty in swing.
_WALK_SLACK = _curve([(0.0, 0), (0.5, 0), (0.6, 0.04), (0.64, 0.1), (0.7, 0.5), (0.92, 0.5),
                      (0.97, 0.05), (1.0, 0)], unit=1.0)


_SWING_REACH = 0.88  # fraction of the swing after which the foot only descends


def _leg_span(lengths: np.ndarray, knee: float) -> float:
    """Hip-to-ankle distance of a leg with the given knee flexion, metres."""
    lt, ls = lengths[1], lengths[2]
    return float(np.sqrt(lt * lt + ls * ls + 2.0 * lt * ls * np.cos(knee)))


def _hermite(q: np.ndarray, p0: np.ndarray, m0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Cubic Hermite from ``p0`` (tangent ``m0``) to ``p1`` (tangent 0), ``q`` in [0, 1]."""
    q = q[..., None]
    q2, q3 = q * q, q * q * q
    return (2 * q3 - 3 * q2 + 1) * p0 + (q3 - 2 * q2 + q) * m0 + (3 * q2 - 2 * q3) * p1


def _foot_targets(phase: np.ndarray, t: np.ndarray, path: np.ndarray, heading: np.ndarray,
                  stride: np.ndarray, lateral: float, g: _GaitStyle,
                  subject: SyntheticSubject, rng: np.random.Generator, fps: float) -> np.ndarray:
    """World ankle trajectory ``(T, 3)`` of one leg: planted, rolling on the ball, swinging.

    The foot lands (phase 0 of each cycle) ``x_c`` ahead of the pelvis and ``lateral``
    to its right, stays flat until ``heel_off``, then rotates about its ball until toe-off
    (``duty``); the swing is a cubic Hermite from the toe-off position and velocity to the
    next foothold (arriving at rest) plus a lift ``clearance * bump(q)``.
    """
    k0 = int(np.floor(phase[0]))
    ks = np.arange(k0, int(np.floor(phase[-1])) + 2)
    tk = np.interp(ks, phase, t)                              # contact times
    psi = np.interp(tk, t, heading)
    fwd = np.stack([np.cos(psi), np.zeros_like(psi), -np.sin(psi)], axis=1)
    right = np.stack([np.sin(psi), np.zeros_like(psi), np.cos(psi)], axis=1)
    up = np.array([0.0, 1.0, 0.0])
    xc = np.interp(tk, t, stride) * (0.5 * g.heel_off + g.reach)
    hold = np.stack([np.interp(tk, t, path[:, 0]), np.full_like(tk, subject.ankle_height),
                     np.interp(tk, t, path[:, 2])], axis=1) + xc[:, None] * fwd \
        + lateral * right
    lb, ha = subject.foot_length, subject.ankle_height
    r, psi0 = np.hypot(lb, ha), np.arctan2(ha, lb)
    ball = hold + lb * fwd - ha * up
    roll = g.roll * np.clip(1.0 + 0.08 * rng.standard_normal(len(ks)), 0.7, 1.3)
    lift = g.clearance * subject.leg_length * np.clip(1.0 + 0.15 * rng.standard_normal(len(ks)),
                                                      0.6, 1.4)
    k = np.floor(phase).astype(int) - k0
    u = phase - np.floor(phase)
    # stance: flat, then rolling on the ball (rotation grows as x^2: C^1 at heel-off)
    x = np.clip((u - g.heel_off) / (g.duty - g.heel_off), 0.0, 1.0)
    ang = psi0 + roll[k] * x * x
    stance = ball[k] + r * (-np.cos(ang)[:, None] * fwd[k] + np.sin(ang)[:, None] * up)
    # swing: from the toe-off position and velocity to the next foothold
    ang1 = psi0 + roll[k]
    p0 = ball[k] + r * (-np.cos(ang1)[:, None] * fwd[k] + np.sin(ang1)[:, None] * up)
    dp = r * (np.sin(ang1)[:, None] * fwd[k] + np.cos(ang1)[:, None] * up)
    m0 = dp * (2.0 * roll[k] * (1.0 - g.duty) / (g.duty - g.heel_off))[:, None]
    q = np.clip((u - g.duty) / (1.0 - g.duty), 0.0, 1.0)
    # the foot arrives over its foothold before it comes down (last 12% of the swing)
    qh = np.clip(q / _SWING_REACH, 0.0, 1.0)
    vertical = _hermite(q, p0, m0, hold[k + 1])
    swing = _hermite(qh, p0, m0 * _SWING_REACH, hold[k + 1])
    swing[:, 1] = vertical[:, 1]
    bump = q * q * (1.0 - q) ** 3 / 0.03456                      # peak 1 at q = 0.4
    wobble = 0.01 * _noise(rng, len(t), (3,), 0.1 * fps) * (np.sin(np.pi * qh) ** 2)[:, None]
    swing = swing + (lift[k] * bump)[:, None] * up + wobble
    return np.where((u < g.duty)[:, None], stance, swing)


def _gait(subject: SyntheticSubject, n: int, fps: float, rng: np.random.Generator,
          kind: str, turn_rate: float = 0.0) -> _Controls:
    """Walking or running (on a curve if ``turn_rate``, rad/s): pelvis path and footholds.

    The legs are left to inverse kinematics (:func:`_solve_legs`).  The sequence is
    simulated with one and a half strides of margin at both ends, so the first and last
    footholds exist, then cropped.
    """
    run = kind == "run"
    g = _RUN if run else _WALK
    freq0 = subject.run_frequency if run else subject.walk_frequency
    stride0 = subject.run_stride if run else subject.walk_stride
    pad = int(np.ceil(1.5 * fps / freq0)) + 2
    m = n + 2 * pad
    t = (np.arange(m) - pad) / fps
    c = _standing(subject, m, fps, rng)
    phase, freq = _phase(rng, m, fps, freq0)
    stride = stride0 * (1.0 + 0.04 * _noise(rng, m, (), 1.5 * fps))
    ph = np.stack([phase, phase + 0.5], axis=1)            # left, right leg phase
    w = 2 * np.pi * ph
    cycle = fps / freq0                                     # frames per stride
    swing = subject.arm_swing * (1.6 if run else 1.0) * (1.0 + 0.08 * _noise(rng, m, (2,), cycle))
    # an arm swings forward with the opposite leg (its own leg's phase 0.5), about a
    # direction slightly behind the world vertical
    c.lean = c.lean + (6.0 * _DEG if run else 0.0)
    swing_angle = -swing * np.cos(w)
    arm0 = (-10.0 if run else -5.0) * _DEG - c.lean[:, None]
    c.arm_flexion = arm0 + swing_angle + 2.0 * _DEG * _noise(rng, m, (2,), 0.1 * fps)
    elbow0, gain = (70.0 * _DEG, 0.3) if run else (subject.elbow_bend, 0.45)
    c.elbow = _hinge_range(elbow0 + gain * (swing_angle + swing)
                           + 3.0 * _DEG * _noise(rng, m, (2,), 0.12 * fps), 150.0)
    c.arm_abduction = (subject.arm_abduction + (4.0 * _DEG if run else 0.0)
                       + 1.5 * _DEG * _noise(rng, m, (2,), 0.2 * fps))
    # the pelvis turns with the forward leg, the shoulder girdle against it
    wl = w[:, 0]
    pelvis_yaw = -4.0 * _DEG * np.cos(wl)
    c.girdle_twist = 8.0 * _DEG * (swing[:, 0] / (25.0 * _DEG)) * np.cos(wl) + c.girdle_twist
    c.obliquity = 3.0 * _DEG * np.sin(wl) + 1.0 * _DEG * _noise(rng, m, (), 0.15 * fps)
    c.lean = c.lean + 1.0 * _DEG * np.cos(2 * wl)
    # heading: slow wander, or a turn at a slowly varying rate
    if turn_rate:
        rate = turn_rate * (1.0 + 0.25 * _noise(rng, m, (), 1.0 * fps))
    else:
        rate = 2.5 * _DEG * _noise(rng, m, (), 1.0 * fps)
    heading = c.yaw[pad] + (np.cumsum(rate) - np.sum(rate[:pad + 1])) / fps
    c.yaw = heading + pelvis_yaw
    speed = stride * freq
    c.roll = c.roll - np.arctan(speed * rate / GRAVITY)   # lean into the turn
    fwd = np.stack([np.cos(heading), -np.sin(heading)], axis=1)
    right = np.stack([np.sin(heading), np.cos(heading)], axis=1)
    xz = np.cumsum(speed[:, None] * fwd, axis=0) / fps
    xz = xz - xz[pad] - g.sway * np.sin(wl)[:, None] * right   # sway over the stance foot
    c.translation = np.stack([xz[:, 0], np.zeros(m), xz[:, 1]], axis=1)
    lateral = subject.lengths[BONE_INDEX["lhip"]] * subject.step_width
    c.ankle_targets = np.stack([
        _foot_targets(ph[:, i], t, c.translation, heading, stride, side * lateral, g,
                      subject, rng, fps)
        for i, side in enumerate((-1.0, 1.0))], axis=1)
    if run:
        # touch-down with the knee at knee_contact, then the spring-mass bounce
        xc = stride0 * (0.5 * g.heel_off + g.reach)
        span_c = _leg_span(subject.lengths, g.knee_contact)
        h_contact = np.sqrt(max(span_c ** 2 - xc ** 2, 0.25 * span_c ** 2))
        bounce, c.airborne = _running_bounce(phase, freq)
        c.translation[:, 1] = subject.ankle_height + h_contact + bounce
    else:
        height = _support_height(c, subject.lengths, _at(_WALK_SUPPORT_KNEE, ph),
                                 _at(_WALK_SLACK, ph))
        # soften the hand-over between the legs (the knees take up the few millimetres)
        c.translation[:, 1] = gaussian_filter1d(height, 0.04 * fps, mode="nearest")
    return _crop(c, pad, n)


def _support_height(c: _Controls, lengths: np.ndarray, knee: np.ndarray, slack: np.ndarray,
                    width: float = 0.01) -> np.ndarray:
    """Pelvis height ``(T,)``: the highest the supporting legs reach their ankles with ``knee``.

    For each leg the hip joint may be at most the span of a leg flexed by ``knee (T, 2)``
    from its ankle target, plus ``slack (T, 2)`` metres (large for a swinging leg); the
    pelvis takes a soft minimum (``width`` metres) over the legs, so the supporting leg
    (or both, in double support) sets it: the inverted-pendulum vault of walking.
    """
    rot = _root_rotation(c)
    lt = lengths[[BONE_INDEX["lthigh"], BONE_INDEX["rthigh"]]]
    ls = lengths[[BONE_INDEX["lshin"], BONE_INDEX["rshin"]]]
    span = np.sqrt(lt * lt + ls * ls + 2.0 * lt * ls * np.cos(knee))            # (T, 2)
    hips = c.translation[:, None] + np.einsum("tij,tsj->tsi", rot, _hip_vectors(c, lengths))
    gap = c.ankle_targets - hips
    room = span * span - gap[..., 0] ** 2 - gap[..., 2] ** 2
    lift = hips[..., 1] - c.translation[:, 1:2]          # hip joint above the hip centre
    # a leg that cannot reach its target at any height (a foot in the air) does not bind
    h = np.where(room > 0, c.ankle_targets[..., 1] - lift + np.sqrt(np.maximum(room, 0.0)),
                 10.0) + slack
    return -width * np.logaddexp(-h[:, 0] / width, -h[:, 1] / width)


def _hip_vectors(c: _Controls, lengths: np.ndarray) -> np.ndarray:
    """Hip-centre-to-hip-joint vectors in the body frame, ``(T, 2, 3)``."""
    ob = c.obliquity
    lhip = np.stack([np.zeros_like(ob), np.sin(ob), -np.cos(ob)], axis=-1)
    return np.stack([lhip, -lhip], axis=1) * lengths[BONE_INDEX["lhip"]]


def _root_rotation(c: _Controls) -> np.ndarray:
    """Body frame ``Ry(yaw) Rz(-lean) Rx(roll)``, ``(T, 3, 3)``."""
    return _ry(c.yaw) @ _rz(-c.lean) @ _rx(c.roll)


def _crop(c: _Controls, start: int, n: int) -> _Controls:
    for f in fields(c):
        v = getattr(c, f.name)
        if isinstance(v, np.ndarray):
            setattr(c, f.name, v[start:start + n])
    return c


def _solve_legs(c: _Controls, rot: np.ndarray, lengths: np.ndarray) -> None:
    """Hip flexion, abduction and knee flexion that put the ankles on their targets.

    In the body frame the leg ``Rx(s abd) [Lt (sin th, -cos th, 0) + Ls (sin(th - k),
    -cos(th - k), 0)]`` reaches the hip-to-ankle vector ``D``: the abduction turns ``D``
    into the sagittal plane, the law of cosines gives the knee, and the thigh lies the
    angle ``alpha`` in front of ``D`` (the knee bends forwards only).  Out-of-reach targets
    are softly clamped to the leg's span (the ankle then falls a few millimetres short).
    """
    lt = lengths[[BONE_INDEX["lthigh"], BONE_INDEX["rthigh"]]]
    ls = lengths[[BONE_INDEX["lshin"], BONE_INDEX["rshin"]]]
    hips = c.translation[:, None] + np.einsum("tij,tsj->tsi", rot, _hip_vectors(c, lengths))
    d = np.einsum("tji,tsj->tsi", rot, c.ankle_targets - hips)                   # body frame
    b = np.arctan2(-d[..., 2], -d[..., 1])
    c.hip_abduction = _SIDE * b
    y = -np.hypot(d[..., 1], d[..., 2])
    span = np.hypot(d[..., 0], y)
    far = lt + ls - 0.0005
    near = np.sqrt(lt * lt + ls * ls + 2 * lt * ls * np.cos(140.0 * _DEG))
    span = _soft_floor(_soft_ceiling(span, far, 0.001), near, 0.01)
    cos_knee = (span * span - lt * lt - ls * ls) / (2 * lt * ls)
    c.knee = np.arccos(np.clip(cos_knee, -1.0, 1.0))
    cos_alpha = (lt * lt + span * span - ls * ls) / (2 * lt * span)
    c.hip_flexion = np.arctan2(d[..., 0], -y) + np.arccos(np.clip(cos_alpha, -1.0, 1.0))


def _jump(subject: SyntheticSubject, n: int, fps: float, rng: np.random.Generator) -> _Controls:
    c = _standing(subject, n, fps, rng)
    t = np.arange(n) / fps
    s = np.zeros(n)          # jump phase; 0 while standing between jumps
    dur = np.ones(n)         # duration of the current jump, seconds
    hop = np.zeros(n)        # forward displacement, metres
    turn = np.zeros(n)       # heading change, radians
    start = rng.uniform(0.1, 0.6)
    done_hop = done_turn = 0.0
    while start < t[-1]:
        d = subject.jump_period * float(np.clip(1.0 + 0.08 * rng.standard_normal(), 0.8, 1.2))
        inside = (t >= start) & (t < start + d)
        u = (t - start) / d
        s[inside] = u[inside]
        dur[inside] = d
        step, dpsi = rng.uniform(0.0, 0.35), rng.normal(0.0, 15.0 * _DEG)
        after = t >= start
        hop[after] = done_hop + step * _smootherstep((u[after] - _JUMP_TAKEOFF)
                                                     / (_JUMP_LANDING - _JUMP_TAKEOFF))
        turn[after] = done_turn + dpsi * _smootherstep((u[after] - _JUMP_TAKEOFF)
                                                       / (_JUMP_LANDING - _JUMP_TAKEOFF))
        done_hop += step
        done_turn += dpsi
        start += d + rng.uniform(0.0, 0.6)
    height = np.clip(1.0 + 0.08 * _noise(rng, n, (), fps), 0.8, 1.2)  # jump effort
    ss = np.stack([s, s], axis=1)
    eff = height[:, None]
    c.thigh = c.thigh + _at(_JUMP_HIP, ss) * eff
    c.knee = _hinge_range(c.knee + _at(_JUMP_KNEE, ss) * eff * subject.knee_gain, 150.0)
    c.lean = c.lean + _at(_JUMP_LEAN, s) * height
    c.arm_flexion = c.arm_flexion + _at(_JUMP_ARM, ss) * np.sqrt(eff)
    c.elbow = _hinge_range(c.elbow + _at(_JUMP_ELBOW, ss), 150.0)
    c.arm_abduction = c.arm_abduction + 0.1 * np.abs(c.arm_flexion)
    c.head_pitch = c.head_pitch - 0.3 * _at(_JUMP_LEAN, s)  # eyes stay level-ish
    c.airborne = (s > _JUMP_TAKEOFF) & (s < _JUMP_LANDING)
    tau = (s - _JUMP_TAKEOFF) * dur
    tf = (_JUMP_LANDING - _JUMP_TAKEOFF) * dur
    c.flight = np.where(c.airborne, 0.5 * GRAVITY * tau * (tf - tau), 0.0)
    c.advance = hop
    c.yaw = c.yaw + turn
    return c


def _wave(subject: SyntheticSubject, n: int, fps: float, rng: np.random.Generator) -> _Controls:
    c = _standing(subject, n, fps, rng)
    t = np.arange(n) / fps
    b, _ = _bouts(rng, t)
    which = rng.choice(3, p=[0.25, 0.6, 0.15])             # left, right, both
    arms = {0: [0], 1: [1], 2: [0, 1]}[int(which)]
    f = rng.uniform(1.6, 2.4) * (1.0 + 0.05 * _noise(rng, n, (), fps))
    wph = 2 * np.pi * np.cumsum(f) / fps
    amp = 1.0 + 0.15 * _noise(rng, n, (), 1.0 * fps)
    act = {
        "arm_flexion": np.full(n, rng.uniform(5.0, 25.0) * _DEG),
        "arm_abduction": np.full(n, rng.uniform(100.0, 125.0) * _DEG),
        "arm_rotation": 80.0 * _DEG + 22.0 * _DEG * amp * np.sin(wph),
        "elbow": rng.uniform(60.0, 80.0) * _DEG + 22.0 * _DEG * amp * np.sin(wph + 0.6),
    }
    for k, v in act.items():
        arr = getattr(c, k)
        for a in arms:
            arr[:, a] = (1.0 - b) * arr[:, a] + b * v
    c.elbow = _hinge_range(c.elbow, 150.0)
    raise_ = np.clip(c.arm_abduction - 60.0 * _DEG, 0.0, None)
    c.clavicle_elevation = c.clavicle_elevation + 0.25 * raise_
    return c


def _circles(subject: SyntheticSubject, n: int, fps: float, rng: np.random.Generator) -> _Controls:
    c = _standing(subject, n, fps, rng)
    t = np.arange(n) / fps
    b, bout = _bouts(rng, t)
    direction = rng.choice([-1.0, 1.0], size=int(bout.max()) + 1)[bout]
    f = rng.uniform(0.7, 1.3) * (1.0 + 0.05 * _noise(rng, n, (), fps))
    theta = 2 * np.pi * np.cumsum(direction * f) / fps
    radius = rng.uniform(20.0, 40.0) * _DEG * (1.0 + 0.1 * _noise(rng, n, (), fps))
    th = np.stack([theta, theta], axis=1)
    bb = b[:, None]
    raised = rng.uniform(75.0, 90.0) * _DEG
    c.arm_flexion = (1.0 - bb) * c.arm_flexion + bb * (radius[:, None] * np.cos(th))
    c.arm_abduction = (1.0 - bb) * c.arm_abduction + bb * (raised + radius[:, None] * np.sin(th))
    c.elbow = _hinge_range((1.0 - bb) * c.elbow + bb * (8.0 * _DEG + 0.2 * c.elbow), 150.0)
    c.arm_rotation = (1.0 - bb) * c.arm_rotation
    raise_ = np.clip(c.arm_abduction - 60.0 * _DEG, 0.0, None)
    c.clavicle_elevation = c.clavicle_elevation + 0.25 * raise_
    return c


def _controls(subject: SyntheticSubject, action: str, n: int, fps: float,
              rng: np.random.Generator) -> _Controls:
    if action in ("walk", "run"):
        return _gait(subject, n, fps, rng, action)
    if action == "turn":
        rate = rng.uniform(30.0, 50.0) * _DEG * rng.choice([-1.0, 1.0])
        return _gait(subject, n, fps, rng, "walk", turn_rate=rate)
    if action == "jump":
        return _jump(subject, n, fps, rng)
    if action == "wave":
        return _wave(subject, n, fps, rng)
    return _circles(subject, n, fps, rng)


# ---------------------------------------------------------------------------
# assembly: angles -> body-frame directions -> root motion


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(a.shape + (3, 3))


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(a.shape + (3, 3))


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(a.shape + (3, 3))


def _directions(c: _Controls, protraction: float) -> np.ndarray:
    """Bone directions ``(T, 14, 3)`` in the body frame from the controls."""
    n = c.yaw.shape[0]
    d = np.empty((n, N_BONES, 3))
    ob = c.obliquity
    d[:, BONE_INDEX["lhip"]] = np.stack([np.zeros(n), np.sin(ob), -np.cos(ob)], axis=-1)
    d[:, BONE_INDEX["rhip"]] = -d[:, BONE_INDEX["lhip"]]
    d[:, BONE_INDEX["spine"]] = (0.0, 1.0, 0.0)
    hp, hr = c.head_pitch, c.head_roll
    d[:, BONE_INDEX["head"]] = np.stack([np.sin(hp) * np.cos(hr), np.cos(hp) * np.cos(hr),
                                         np.sin(hr)], axis=-1)
    down = np.array([0.0, -1.0, 0.0])
    # legs: flexion about the lateral axis, then abduction about the forward axis; the
    # knee turns the shin back about the same lateral axis (a hinge)
    # thigh angle relative to the trunk
    flex = c.thigh + c.lean[:, None] if c.hip_flexion is None else c.hip_flexion
    abd = _rx(_SIDE * c.hip_abduction)        # (T, 2, 3, 3)
    thigh = np.einsum("tsij,tsj->tsi", abd @ _rz(flex), np.broadcast_to(down, (n, 2, 3)))
    shin = np.einsum("tsij,tsj->tsi", abd @ _rz(flex - c.knee), np.broadcast_to(down, (n, 2, 3)))
    # arms: Q = Rx(abduction) Rz(flexion) Ry(rotation); the elbow turns the forearm about
    # Q's lateral axis, towards Q's forward axis
    q = _rx(_SIDE * c.arm_abduction) @ _rz(c.arm_flexion) @ _ry(_SIDE * c.arm_rotation)
    upper = np.einsum("tsij,j->tsi", q, down)
    e = c.elbow
    fore_local = np.stack([np.sin(e), -np.cos(e), np.zeros_like(e)], axis=-1)
    fore = np.einsum("tsij,tsj->tsi", q, fore_local)
    # clavicles: lateral, elevated, turned about the spine (girdle twist, protraction)
    el = c.clavicle_elevation
    rho = c.girdle_twist[:, None] - _SIDE * protraction
    clav = np.stack([-_SIDE * np.cos(el) * np.sin(rho), np.sin(el),
                     -_SIDE * np.cos(el) * np.cos(rho)], axis=-1)
    for s, side in enumerate(("l", "r")):
        d[:, BONE_INDEX[f"{side}thigh"]] = thigh[:, s]
        d[:, BONE_INDEX[f"{side}shin"]] = shin[:, s]
        d[:, BONE_INDEX[f"{side}clavicle"]] = clav[:, s]
        d[:, BONE_INDEX[f"{side}upperarm"]] = upper[:, s]
        d[:, BONE_INDEX[f"{side}forearm"]] = fore[:, s]
    return d


def _root_translation(relative: np.ndarray, c: _Controls, subject: SyntheticSubject,
                      fps: float) -> np.ndarray:
    """Hip-centre trajectory ``(T, 3)`` that keeps the supporting foot planted."""
    ankles = relative[:, [3, 6]]                             # (T, 2, 3) from the hip centre
    width = 0.003                                            # metres
    y = ankles[..., 1]
    softmin = -width * np.logaddexp(-y[:, 0] / width, -y[:, 1] / width)
    height = subject.ankle_height - softmin + c.flight
    # the lower foot supports (both, when level): the soft minimum's weights
    weights = np.exp(-(y - y.min(axis=1, keepdims=True)) / width)
    weights /= weights.sum(axis=1, keepdims=True)
    rel_vel = np.gradient(ankles[..., [0, 2]], axis=0) * fps          # (T, 2, 2)
    vel = -np.einsum("ts,tsk->tk", weights, rel_vel)
    if c.airborne.any() and not c.airborne.all():
        ground = ~c.airborne
        idx = np.arange(len(vel))
        for k in range(2):
            vel[c.airborne, k] = np.interp(idx[c.airborne], idx[ground], vel[ground, k])
    heading = c.yaw
    fwd = np.stack([np.cos(heading), -np.sin(heading)], axis=1)     # world (x, z)
    vel = vel + np.gradient(c.advance)[:, None] * fps * fwd
    xz = np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * (vel[1:] + vel[:-1]), axis=0) / fps])
    return np.stack([xz[:, 0], height, xz[:, 1]], axis=1)


def _planted(ankles: np.ndarray, airborne: np.ndarray, ankle_height: float,
             fps: float, release: float = 0.1) -> np.ndarray:
    """Ankle targets ``(T, 2, 3)``: planted where they land, free in flight.

    On the ground an ankle is held where it touched down (at ``ankle_height``); after
    take-off the target returns to the designed trajectory ``ankles`` over ``release``
    seconds, so the residual slip of the designed legs never slides a foot.
    """
    n = len(ankles)
    idx = np.arange(n)
    ground = ~airborne
    start = ground & ~np.concatenate([[False], ground[:-1]])
    first = np.maximum.accumulate(np.where(start, idx, 0))
    held = ankles[first].copy()
    held[..., 1] = ankle_height
    # the last planted position, carried into the following flight
    last_ground = np.maximum.accumulate(np.where(ground, idx, -1))
    carried = held[np.maximum(last_ground, 0)]
    since = (idx - last_ground) / fps
    w = _smootherstep(since / release)[:, None, None]
    flying = (1.0 - w) * carried + w * ankles
    out = np.where(ground[:, None, None], held, flying)
    out[last_ground < 0] = ankles[last_ground < 0]       # airborne from the first frame
    return out


# ---------------------------------------------------------------------------
# public API


def _check_action(action: str) -> str:
    if action not in ACTIONS:
        raise ValueError(f"action must be one of {list(ACTIONS)}, got {action!r}")
    return action


def _frames(seconds: float, fps: float) -> int:
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive number, got {seconds}")
    n = int(round(seconds * fps))
    if n < 2:
        raise ValueError(f"seconds * fps must give at least 2 frames, got {seconds} s at {fps} Hz")
    return n


def _action_key(action: str) -> int:
    """A spawn key for an action that depends on its name only (never 0: subjects use 0)."""
    return int.from_bytes(action.encode(), "little")


def _action_rng(subject: SyntheticSubject, action: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(subject.seed,
                                                        spawn_key=(_action_key(action),)))


def generate_motion(subject: SyntheticSubject, action: str, seconds: float,
                    fps: float = 30.0,
                    rng: np.random.Generator | int | None = None) -> SyntheticMotion:
    """Root motion, bone directions and lengths of one synthetic performance.

    Parameters
    ----------
    subject : SyntheticSubject
    action : str
        One of :data:`ACTIONS`.
    seconds : float
        Duration; the sequence has ``round(seconds * fps)`` frames.
    fps : float
        Frame rate, Hz.
    rng : Generator or int, optional
        Source of randomness.  Default: a stream derived from ``subject.seed`` and the
        action, so the same subject always performs an action the same way.

    Returns
    -------
    SyntheticMotion
        ``rotation (T, 3, 3)``, ``translation (T, 3)`` metres, ``directions (T, 14, 3)``
        in the body frame, ``lengths (14,)`` metres; ``tracker.body.compose`` of these
        gives the joints and ``tracker.body.decompose`` of the joints gives them back.
    """
    _check_action(action)
    n = _frames(seconds, fps)
    if rng is None:
        rng = _action_rng(subject, action)
    elif not isinstance(rng, np.random.Generator):
        rng = _as_rng(rng, "rng")[0]
    c = _controls(subject, action, n, float(fps), rng)
    rot = _root_rotation(c)
    lengths = np.asarray(subject.lengths, dtype=float)
    if c.ankle_targets is not None:
        _solve_legs(c, rot, lengths)
    d = _directions(c, subject.protraction)
    if c.translation is None:
        relative = compose(rot, np.zeros((n, 3)), d, lengths)
        c.translation = _root_translation(relative, c, subject, float(fps))
        c.ankle_targets = _planted(relative[:, [3, 6]] + c.translation[:, None], c.airborne,
                                   subject.ankle_height, float(fps))
        _solve_legs(c, rot, lengths)
        d = _directions(c, subject.protraction)
    return SyntheticMotion(rot, c.translation, d, lengths.copy())


def generate(subject: SyntheticSubject, action: str, seconds: float, fps: float = 30.0,
             rng: np.random.Generator | int | None = None):
    """One synthetic recording: joint positions of ``subject`` performing ``action``.

    Parameters are those of :func:`generate_motion`.

    Returns
    -------
    tracker.data.io.Sequence
        (or :class:`SyntheticSequence`, with the same fields, where ``tracker.data.io`` has no
        ``Sequence``): ``positions (T, 15, 3)`` metres, Y up, ground at ``y = 0`` under the
        soles; ``fps``; ``subject`` = ``subject.name``; ``action``; ``name`` =
        ``"<subject>_<action>"``; ``source`` = ``"synthetic"``.
    """
    m = generate_motion(subject, action, seconds, fps, rng)
    positions = compose(m.rotation, m.translation, m.directions, m.lengths)
    return _sequence_type()(positions=positions, fps=float(fps), subject=subject.name,
                            action=action, name=f"{subject.name}_{action}",
                            source="synthetic")


def make_corpus(n_subjects: int = 6, actions: _Seq[str] = ACTIONS, seconds: float = 8.0,
                fps: float = 30.0, seed: int = 0) -> list:
    """Several subjects performing several actions; deterministic for a seed.

    Subject ``i`` is named ``synth_<ii>`` and drawn from ``SeedSequence(seed,
    spawn_key=(i, 0))``; its performance of an action from a key that depends on the
    action's name, not on the order of ``actions``, so sub-corpora agree with the full one.

    Returns
    -------
    list of Sequence
        Subject-major: ``[s0 a0, s0 a1, ..., s1 a0, ...]``.
    """
    if isinstance(n_subjects, bool) or not isinstance(n_subjects, (int, np.integer)) \
            or n_subjects < 1:
        raise ValueError(f"n_subjects must be a positive integer, got {n_subjects!r}")
    if isinstance(actions, str):
        actions = (actions,)
    for a in actions:
        _check_action(a)
    _frames(seconds, fps)
    _as_rng(seed, "seed")
    out = []
    for i in range(int(n_subjects)):
        subj = make_subject(np.random.SeedSequence(int(seed), spawn_key=(i, 0)),
                            name=f"synth_{i:02d}")
        for a in actions:
            ss = np.random.SeedSequence(int(seed), spawn_key=(i, _action_key(a)))
            out.append(generate(subj, a, seconds, fps, np.random.default_rng(ss)))
    return out
