"""The floor: a known ground plane and what people do on it.

A rig calibrated on the floor knows where the ground is (``y=0`` for the simulated rigs and
the mocap recordings, ``z=0`` for a z-up world).  People stand on it and stand nearly
upright, so the tracker's target can be multiplied by two densities of the body against it:

- :class:`AnkleHeight`: an ankle joint's height above the floor, a one-dimensional
  Gaussian mixture (a narrow component where the foot is on the floor, wider ones for
  steps, kicks and hops);
- :class:`TrunkTilt`: the trunk's direction (pelvis to neck) around the vertical, a
  mixture of von Mises-Fisher densities centred on up (upright, leaning, bent over).

:class:`Floor` is the plane; :class:`FloorModel` fits both densities on recordings and
wraps a keypoint likelihood in :class:`FloorLikelihood`, which adds each ankle's term to
that ankle's keypoint term and the trunk's to the neck's.  Each ankle is scored on its
own (the marginal density, not the lower of the two), so a term belongs to one joint and
a move of one leg rescores only its own; the filter's target becomes ``p(z | x)
p_floor(x)`` for every proposal, partitioned stage and move.

**Choices.**  Three components each, fitted by EM on both ankles and the trunk of every
frame of the training recordings, every subject weighted equally.  The recordings
disagree about where the ankle joint sits above the sole (6 to 9 cm for the CMU subjects,
10 to 12 cm for HDM05's), so an ankle component is never narrower than 2 cm.  A floor
given wrong by more than that biases the track: the density holds the ankles where it
says the floor is.

**Measured** (``docs/results/tracking.md``, "The floor").  With four clear views or two
it helps a little on average (0.3 and 0.9 mm); occluded it costs 1.6 mm, most on a
recording that bends down to the floor (an earlier gain occluded was the machine's
numerics, not the floor's: measured again, it went).  With one camera it does
not hold the depth it was meant to hold: at 8.5 m with the camera 1.5 m up the ankles'
rays are 9 degrees below the horizon, so 2 cm of ankle height is 15 cm along the ray,
weaker than the body's size in the image; the monocular track got worse with it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from scipy.special import logsumexp

from .coco import JOINT_NAMES

__all__ = ["Floor", "AnkleHeight", "TrunkTilt", "FloorModel", "FloorLikelihood", "ANKLES", "DEFAULT_ANKLE_HEIGHT",
           "DEFAULT_TRUNK_TILT"]

#: The ankle joints of the 15-joint body, whose heights the floor scores.
ANKLES = np.array([JOINT_NAMES.index("lankle"), JOINT_NAMES.index("rankle")])
#: The trunk's ends: its tilt from the vertical is scored on the neck's term.
PELVIS, NECK = JOINT_NAMES.index("pelvis"), JOINT_NAMES.index("neck")

_AXES = {"x": 0, "y": 1, "z": 2}
_SPEC = re.compile(r"^\s*([+-]?)([xyzXYZ])\s*=\s*([-+0-9.eE]+)\s*$")


@dataclass(frozen=True)
class Floor:
    """A horizontal ground plane of the world frame: ``sign * X[axis] = height`` with
    ``sign * X[axis]`` growing upwards.

    Parameters
    ----------
    axis : {0, 1, 2}
        The world axis that is vertical.
    height : float
        The floor's coordinate along the up direction ``sign * e_axis``, metres.
    sign : {1, -1}
        -1 where the axis points down (an OpenCV-style world with y down).
    """

    axis: int = 1
    height: float = 0.0
    sign: int = 1

    def __post_init__(self):
        if self.axis not in (0, 1, 2):
            raise ValueError(f"floor axis: expected 0, 1 or 2 (x, y, z), got {self.axis!r}")
        if self.sign not in (1, -1):
            raise ValueError(f"floor sign: expected 1 or -1, got {self.sign!r}")
        if not np.isfinite(self.height):
            raise ValueError(f"floor height: must be finite, got {self.height!r}")

    @classmethod
    def parse(cls, spec: str) -> "Floor":
        """``"y=0"``, ``"z=0.02"``, ``"-y=1.6"``: the world axis that points up, with a minus
        where the world's axis points down, and the floor's coordinate on that world
        axis, metres (``"-y=1.6"``: up is -y, the floor is the plane y = 1.6)."""
        m = _SPEC.match(str(spec))
        if m is None:
            raise ValueError(f"--floor: expected AXIS=HEIGHT such as y=0, z=0 or -y=1.5 (the world axis that "
                             f"points up and the floor's coordinate on it, metres), got {spec!r}")
        sign, axis, value = m.groups()
        try:
            height = float(value)
        except ValueError:
            raise ValueError(f"--floor: the height of {spec!r} is not a number") from None
        s = -1 if sign == "-" else 1
        return cls(_AXES[axis.lower()], s * height, s)

    def __str__(self) -> str:
        name = "xyz"[self.axis]
        return f"{'-' if self.sign < 0 else ''}{name}={self.sign * self.height:g}"

    @property
    def up(self) -> np.ndarray:
        """The unit up direction, ``(3,)``."""
        u = np.zeros(3)
        u[self.axis] = self.sign
        return u

    def heights(self, points: np.ndarray) -> np.ndarray:
        """Heights above the floor of points ``(..., 3)``, metres, ``(...)``."""
        return self.sign * np.asarray(points, float)[..., self.axis] - self.height

    def cos_tilt(self, joints: np.ndarray) -> np.ndarray:
        """Cosine of the trunk's angle (pelvis to neck) from the vertical, of poses ``(..., 15, 3)``."""
        j = np.asarray(joints, float)
        trunk = j[..., NECK, :] - j[..., PELVIS, :]
        norm = np.linalg.norm(trunk, axis=-1)
        return self.sign * trunk[..., self.axis] / np.where(norm > 0, norm, 1.0)


def _weighted(values, sample_weight, what: str, noun: str, n_components: int) -> tuple[np.ndarray, np.ndarray]:
    """The finite ``values`` (flattened) of positive weight and their weights summed to 1,
    for an EM fit of ``n_components``; refuses weights that are not finite and
    non-negative, or fewer than ten values a component."""
    x = np.asarray(values, float).ravel()
    sw = np.ones_like(x) if sample_weight is None else np.asarray(sample_weight, float).ravel()
    if sw.shape != x.shape or np.any(~np.isfinite(sw)) or np.any(sw < 0):
        raise ValueError(f"sample_weight: expected {x.size} finite non-negative weights, got shape {sw.shape}")
    keep = np.isfinite(x) & (sw > 0)
    x, sw = x[keep], sw[keep] / sw[keep].sum()
    if x.size < 10 * n_components:
        raise ValueError(f"{what}: {x.size} finite {noun}, at least {10 * n_components} needed")
    return x, sw


def _mixture_weights(weights, who: str) -> None:
    """Refuses mixture weights that are not positive or do not sum to 1."""
    if not (np.all(np.isfinite(weights)) and np.all(weights > 0) and abs(weights.sum() - 1.0) < 1e-6):
        raise ValueError(f"{who}: weights must be positive and sum to 1, got {weights}")


def _log_normal(h: np.ndarray, means: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    z = (h[..., None] - means) / sigmas
    return -0.5 * z * z - np.log(sigmas) - 0.5 * np.log(2.0 * np.pi)


class AnkleHeight:
    """A one-dimensional Gaussian mixture over an ankle's height above the floor (metres).

    Parameters
    ----------
    weights, means, sigmas : array_like of shape (K,), optional
        The mixture; set by :meth:`fit` when not given.
    n_components : int
        ``K`` of :meth:`fit`.
    min_sigma : float
        Lower bound of a fitted component's standard deviation, metres.
    """

    def __init__(self, weights=None, means=None, sigmas=None, n_components: int = 3, min_sigma: float = 0.02):
        if (weights is None) != (means is None) or (weights is None) != (sigmas is None):
            raise ValueError("AnkleHeight: give weights, means and sigmas together, or none of them")
        if not isinstance(n_components, (int, np.integer)) or n_components < 1:
            raise ValueError(f"n_components: expected a positive integer, got {n_components!r}")
        self.n_components = int(n_components)
        self.min_sigma = float(min_sigma)
        if weights is not None:
            self._set(weights, means, sigmas)

    def _set(self, weights, means, sigmas) -> None:
        w, m, s = (np.atleast_1d(np.asarray(a, float)) for a in (weights, means, sigmas))
        if not (w.shape == m.shape == s.shape and w.ndim == 1 and w.size >= 1):
            raise ValueError(f"AnkleHeight: weights, means and sigmas must be 1-D of one length, got "
                             f"{w.shape}, {m.shape}, {s.shape}")
        _mixture_weights(w, "AnkleHeight")
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(s)) and np.all(s > 0)):
            raise ValueError(f"AnkleHeight: means must be finite and sigmas positive, got {m}, {s}")
        self.weights_, self.means_, self.sigmas_ = w / w.sum(), m, s

    def fit(self, heights, sample_weight=None, rng: np.random.Generator | int = 0, max_iter: int = 500,
            tol: float = 1e-8) -> "AnkleHeight":
        """EM on heights ``(n,)`` (metres; NaN dropped), each weighted by ``sample_weight``
        (``(n,)``, non-negative; default equal), started at quantiles."""
        K = self.n_components
        h, sw = _weighted(heights, sample_weight, "AnkleHeight.fit", "heights", K)
        rng = np.random.default_rng(rng)
        order = np.argsort(h)
        cdf = np.cumsum(sw[order])
        means = h[order][np.searchsorted(cdf, (np.arange(K) + 0.5) / K).clip(0, h.size - 1)]
        means = means + 1e-4 * rng.standard_normal(K)
        sigmas = np.full(K, max(np.sqrt(sw @ (h - sw @ h) ** 2) / K, self.min_sigma))
        weights = np.full(K, 1.0 / K)
        last = -np.inf
        for _ in range(max_iter):
            logp = _log_normal(h, means, sigmas) + np.log(weights)
            norm = logsumexp(logp, axis=1)
            resp = np.exp(logp - norm[:, None]) * sw[:, None]
            nk = resp.sum(axis=0) + 1e-12
            weights = nk / nk.sum()
            means = resp.T @ h / nk
            sigmas = np.maximum(np.sqrt(np.einsum("nk,nk->k", resp, (h[:, None] - means) ** 2) / nk), self.min_sigma)
            ll = float(sw @ norm)
            if ll - last < tol:
                break
            last = ll
        order = np.argsort(means)
        self._set(weights[order], means[order], sigmas[order])
        return self

    def log_density(self, heights) -> np.ndarray:
        """``log p(h)`` of heights of any shape."""
        if not hasattr(self, "weights_"):
            raise RuntimeError("AnkleHeight: not fitted; call fit() or give weights, means and sigmas")
        h = np.asarray(heights, float)
        return logsumexp(_log_normal(h, self.means_, self.sigmas_) + np.log(self.weights_), axis=-1)

    def to_dict(self) -> dict:
        return {"weights": self.weights_.tolist(), "means": self.means_.tolist(), "sigmas": self.sigmas_.tolist()}

    def __repr__(self) -> str:
        if not hasattr(self, "weights_"):
            return f"AnkleHeight(n_components={self.n_components})"
        parts = ", ".join(f"{w:.2f} N({1e3 * m:.0f} mm, {1e3 * s:.0f} mm)"
                          for w, m, s in zip(self.weights_, self.means_, self.sigmas_))
        return f"AnkleHeight({parts})"


def _log_vmf_norm(kappa: np.ndarray) -> np.ndarray:
    """``log C(kappa)`` of the von Mises-Fisher density on S^2, ``kappa / (4 pi sinh kappa)``,
    stable for large ``kappa`` (and 1 / 4 pi at 0)."""
    k = np.maximum(np.asarray(kappa, float), 1e-12)
    return np.log(k) - np.log(2.0 * np.pi) - k - np.log1p(-np.exp(-2.0 * k))


class TrunkTilt:
    """A density of the trunk's direction (pelvis to neck) on the sphere, given the up
    direction: a mixture of von Mises-Fisher components all centred on up,

        p(u) = sum_k w_k C(kappa_k) exp(kappa_k cos tau),   cos tau = u . up,

    a density on S^2 (integrating to 1 over directions), so a particle's weight is
    multiplied by a proper factor.  People stand and walk nearly upright (a concentrated
    component) and bend, crouch and lie down at times (wide ones).

    Parameters
    ----------
    weights, kappas : array_like of shape (K,), optional
        The mixture; set by :meth:`fit` when not given.
    n_components : int
        ``K`` of :meth:`fit`.
    """

    def __init__(self, weights=None, kappas=None, n_components: int = 3):
        if (weights is None) != (kappas is None):
            raise ValueError("TrunkTilt: give weights and kappas together, or neither")
        if not isinstance(n_components, (int, np.integer)) or n_components < 1:
            raise ValueError(f"n_components: expected a positive integer, got {n_components!r}")
        self.n_components = int(n_components)
        if weights is not None:
            self._set(weights, kappas)

    def _set(self, weights, kappas) -> None:
        w, k = (np.atleast_1d(np.asarray(a, float)) for a in (weights, kappas))
        if not (w.shape == k.shape and w.ndim == 1 and w.size >= 1):
            raise ValueError(f"TrunkTilt: weights and kappas must be 1-D of one length, got {w.shape}, {k.shape}")
        _mixture_weights(w, "TrunkTilt")
        if not (np.all(np.isfinite(k)) and np.all(k >= 0)):
            raise ValueError(f"TrunkTilt: kappas must be finite and non-negative, got {k}")
        self.weights_, self.kappas_ = w / w.sum(), k

    def fit(self, cos_tilt, sample_weight=None, max_iter: int = 500, tol: float = 1e-9) -> "TrunkTilt":
        """EM on ``cos tau`` values ``(n,)`` (NaN dropped), each weighted by
        ``sample_weight`` (default equal).  The M-step's ``kappa`` solves ``coth kappa -
        1 / kappa = rbar`` (the component's mean ``cos tau``) by the approximation
        ``rbar (3 - rbar^2) / (1 - rbar^2)`` refined by Newton steps."""
        K = self.n_components
        c, sw = _weighted(cos_tilt, sample_weight, "TrunkTilt.fit", "directions", K)
        c = np.clip(c, -1.0, 1.0)
        kappas = np.geomspace(100.0, 1.0, K)
        weights = np.full(K, 1.0 / K)
        last = -np.inf
        for _ in range(max_iter):
            logp = _log_vmf_norm(kappas) + kappas * c[:, None] + np.log(weights)
            norm = logsumexp(logp, axis=1)
            resp = np.exp(logp - norm[:, None]) * sw[:, None]
            nk = resp.sum(axis=0) + 1e-300
            weights = nk / nk.sum()
            rbar = np.clip(resp.T @ c / nk, 1e-6, 1.0 - 1e-9)
            kappas = rbar * (3.0 - rbar**2) / (1.0 - rbar**2)
            for _ in range(3):    # Newton on A(kappa) = coth kappa - 1 / kappa = rbar
                a = 1.0 / np.tanh(kappas) - 1.0 / kappas
                e = np.exp(-2.0 * kappas)
                da = 1.0 / kappas**2 - 4.0 * e / (1.0 - e) ** 2         # 1 / k^2 - 1 / sinh^2 k
                kappas = np.maximum(kappas - (a - rbar) / np.maximum(da, 1e-12), 1e-6)
            ll = float(sw @ norm)
            if ll - last < tol:
                break
            last = ll
        order = np.argsort(-kappas)
        self._set(weights[order], kappas[order])
        return self

    def log_density(self, cos_tilt) -> np.ndarray:
        """``log p(u)`` of directions given by ``cos tau`` of any shape."""
        if not hasattr(self, "weights_"):
            raise RuntimeError("TrunkTilt: not fitted; call fit() or give weights and kappas")
        c = np.asarray(cos_tilt, float)[..., None]
        return logsumexp(_log_vmf_norm(self.kappas_) + self.kappas_ * c + np.log(self.weights_), axis=-1)

    def to_dict(self) -> dict:
        return {"weights": self.weights_.tolist(), "kappas": self.kappas_.tolist()}

    def __repr__(self) -> str:
        if not hasattr(self, "weights_"):
            return f"TrunkTilt(n_components={self.n_components})"
        parts = ", ".join(f"{w:.2f} vMF({k:.1f}, ~{np.degrees(np.arccos(max(-1.0, 1.0 - 1.0 / max(k, 1e-9)))):.0f} deg)"
                          for w, k in zip(self.weights_, self.kappas_))
        return f"TrunkTilt({parts})"


#: The ankle-height mixture fitted on both ankles of every frame of the shared training
#: recordings of ``benchmarks/presets.py`` (cmu_05, cmu_07, cmu_55, cmu_64, cmu_87,
#: hdm05_bd, hdm05_dg) at 30 frames/s, each subject weighted equally (HDM05's recordings
#: are most of the frames); ``python benchmarks/floor.py`` prints it.
DEFAULT_ANKLE_HEIGHT = {"weights": [0.6512, 0.2979, 0.0509], "means": [0.0934, 0.1617, 0.723],
                        "sigmas": [0.0237, 0.0546, 0.4815]}
#: The trunk-tilt mixture fitted on the same recordings the same way.
DEFAULT_TRUNK_TILT = {"weights": [0.4368, 0.4408, 0.1224], "kappas": [219.0463, 28.0081, 1.3286]}


class FloorLikelihood:
    """A keypoint likelihood times the floor's densities (module docstring): each ankle's
    height above the floor and the trunk's tilt from the vertical.

    ``per_keypoint`` adds each ankle's ``log p(h)`` to that ankle's term of the first
    camera, and the trunk's ``log p(u)`` to the neck's (the neck moves whenever the
    trunk turns, and a sum over cameras, as the filter takes it, counts each once);
    ``log_likelihood`` adds them all, divided by the temperature like the rest.  Every
    other attribute is the wrapped likelihood's.

    Parameters
    ----------
    likelihood : KeypointLikelihood or alike
    floor : Floor
    ankle_height : AnkleHeight or False, optional
        Default :data:`DEFAULT_ANKLE_HEIGHT`; False leaves the ankles' heights out.
    trunk_tilt : TrunkTilt or False, optional
        Default :data:`DEFAULT_TRUNK_TILT`; False leaves the trunk's tilt out.
    """

    def __init__(self, likelihood, floor: Floor, ankle_height: AnkleHeight | None | bool = None,
                 trunk_tilt: TrunkTilt | None | bool = None):
        if not isinstance(floor, Floor):
            raise ValueError(f"floor: expected a Floor, got {type(floor).__name__}")
        self.base = likelihood
        self.floor = floor
        self.ankle_height = AnkleHeight(**DEFAULT_ANKLE_HEIGHT) if ankle_height is None else ankle_height or None
        self.trunk_tilt = TrunkTilt(**DEFAULT_TRUNK_TILT) if trunk_tilt is None else trunk_tilt or None
        self._scored = np.array(([*ANKLES] if self.ankle_height else []) + ([NECK] if self.trunk_tilt else []), int)

    def __getattr__(self, name):
        if name == "base":  # not yet set (copy, unpickling)
            raise AttributeError(name)
        return getattr(self.base, name)

    def floor_terms(self, joints: np.ndarray, select=None) -> tuple[np.ndarray, np.ndarray]:
        """The floor's terms of poses ``(N, 15, 3)``: the joints they belong to (those of
        ``select``, all for None, that carry one) and their values ``(N, len(joints))``."""
        j = np.asarray(joints, float)
        owners = self._scored if select is None else self._scored[np.isin(self._scored, select)]
        out = np.zeros((j.shape[0], owners.size))
        for k, joint in enumerate(owners):
            if joint == NECK:
                out[:, k] = self.trunk_tilt.log_density(self.floor.cos_tilt(j))
            else:
                out[:, k] = self.ankle_height.log_density(self.floor.heights(j[:, joint]))
        return owners, out

    def per_keypoint(self, joints, uv, visible, confidence=None, select=None) -> np.ndarray:
        terms = self.base.per_keypoint(joints, uv, visible, confidence=confidence, select=select)
        owners, values = self.floor_terms(joints, select)
        if owners.size:
            cols = np.arange(terms.shape[2]) if select is None else np.asarray(select, int)
            where = np.array([np.flatnonzero(cols == o)[0] for o in owners])
            terms[:, 0, where] += values
        return terms

    def log_likelihood(self, joints, uv, visible, confidence=None, temperature: float = 1.0) -> np.ndarray:
        ll = self.base.log_likelihood(joints, uv, visible, confidence=confidence, temperature=temperature)
        return ll + self.floor_terms(joints)[1].sum(axis=1) / temperature

    def __repr__(self) -> str:
        return f"FloorLikelihood({self.base!r}, floor {self.floor}, {self.ankle_height!r}, {self.trunk_tilt!r})"


@dataclass
class FloorModel:
    """The floor and its two densities, ready to multiply a likelihood by
    (:meth:`wrap`); :meth:`fit` fits both densities on recordings.

    Parameters
    ----------
    floor : Floor
    ankle_height : AnkleHeight or False, optional
    trunk_tilt : TrunkTilt or False, optional
        As :class:`FloorLikelihood`'s.
    """

    floor: Floor
    ankle_height: AnkleHeight | None | bool = None
    trunk_tilt: TrunkTilt | None | bool = None

    @classmethod
    def of(cls, value) -> "FloorModel | None":
        """None, a :class:`FloorModel`, a :class:`Floor` or its text (``"y=0"``) as a
        model (the default densities for the last two)."""
        if value is None or isinstance(value, FloorModel):
            return value
        if isinstance(value, Floor):
            return cls(value)
        if isinstance(value, str):
            return cls(Floor.parse(value))
        raise ValueError(f"floor: expected AXIS=HEIGHT text, a Floor or a FloorModel, got {type(value).__name__}")

    @classmethod
    def fit(cls, recordings, floor: Floor | None = None, groups=None, n_components: int = 3) -> "FloorModel":
        """Both densities fitted on joint positions ``(T_i, 15, 3)`` of recordings whose
        floor is ``floor`` (default ``y = 0``), each frame of both ankles and the trunk;
        with ``groups`` (one label per recording, e.g. the subject) every group weighs
        the same in the fit whatever its number of frames."""
        floor = Floor() if floor is None else floor
        recordings = [np.asarray(r, float) for r in recordings]
        if not recordings:
            raise ValueError("FloorModel.fit: no recordings")
        groups = list(range(len(recordings))) if groups is None else list(groups)
        if len(groups) != len(recordings):
            raise ValueError(f"groups: {len(groups)} labels for {len(recordings)} recordings")
        frames: dict = {}
        for g, r in zip(groups, recordings):
            frames[g] = frames.get(g, 0) + r.shape[0]
        w = np.concatenate([np.full(r.shape[0], 1.0 / frames[g]) for g, r in zip(groups, recordings)])
        heights = np.concatenate([floor.heights(r[:, ANKLES]) for r in recordings])       # (T, 2)
        ankle = AnkleHeight(n_components=n_components).fit(heights.ravel(), sample_weight=np.repeat(w, 2))
        tilt = TrunkTilt(n_components=n_components).fit(
            np.concatenate([floor.cos_tilt(r) for r in recordings]), sample_weight=w)
        return cls(floor, ankle, tilt)

    def wrap(self, likelihood) -> FloorLikelihood:
        """``likelihood`` times the floor's densities."""
        return FloorLikelihood(likelihood, self.floor, self.ankle_height, self.trunk_tilt)
