"""Lost-track detection and recovery from the detections.

A particle filter that has lost the person stays lost: its particles sit where the
likelihood is flat (every keypoint scored as an outlier), and nothing pulls them back.
:class:`DetectionReseeder` watches the estimate and, when it has lost the person,
re-seeds part of the particles from a pose triangulated in that frame.

**Lost.**  The reprojection error of the frame's estimate, the median over the visible
detections of all cameras of the pixel distance between a detection and the projection of
its estimated joint (a median, so that the outliers of a detector do not count), above
``threshold_px`` for ``patience`` frames in a row.  A frame with fewer than ``min_seen``
visible detections says nothing and keeps the count.

**Re-seeding.**  The frame's detections are triangulated robustly (RANSAC over camera
pairs, :func:`observations.triangulation.triangulate`); joints not triangulated, or whose
bones are more than 40 % off the track's skeleton, are taken from the estimate; the pose
is decomposed into a root and bone directions (:func:`tracker.body.decompose`), and a
share ``fraction`` of the particles (drawn at random) is replaced by it, with the cloud's
mean velocities, at rest for a second-order prior (:func:`reseed`).  All weights are then
made equal.  This is a restart, not an importance sampling step: at a re-seeded frame the
weights do not stand for the model's posterior (the same holds of any filter restarted
from data); the frame is marked ``reseeded`` in the output.  After a re-seed the count
starts again, and no re-seed follows within ``patience`` frames.

One camera gives no triangulation: :meth:`DetectionReseeder.pose` returns ``None`` and
the track goes on unchanged (the lost frames stay marked ``lost``).
:class:`MonocularReseeder` re-seeds a one-camera track instead from the pose-library
search and PnP of the frame's detections (:func:`tracker.filter.monocular.initialise_monocular`
on that frame alone, the track's estimate among the candidates), placed at the PnP root.
"""
from __future__ import annotations

import numpy as np

from tracker.body import BONE_CHILDREN, BONE_PARENTS, decompose, recentre_pelvis
from tracker.filter.root import RootState
from tracker.filter.state import ParticleState

__all__ = ["DetectionReseeder", "MonocularReseeder", "reseed"]


def reseed(particles: ParticleState, pose, fraction: float, rng: np.random.Generator) -> ParticleState:
    """A share ``fraction`` of the particles (drawn at random, at least one) replaced by
    ``pose``.

    Parameters
    ----------
    particles : ParticleState
    pose : (rotation (3, 3), translation (3,), directions (B, 3))
        The pose to re-seed from (:meth:`DetectionReseeder.pose`).
    fraction : float
        In (0, 1].
    rng : numpy.random.Generator

    Returns
    -------
    ParticleState
        New arrays: the replaced particles hold ``pose`` with the cloud's mean velocities
        (``omega``, ``velocity``), their past is the pose itself (at rest for a
        second-order prior), and their previous root is kept.
    """
    n = particles.n
    m = max(1, int(round(fraction * n)))
    idx = rng.choice(n, size=m, replace=False)
    rot, trans, d = pose
    r = particles.root
    root = RootState(r.rotation.copy(), r.translation.copy(), r.omega.copy(), r.velocity.copy(), r.previous)
    root.rotation[idx], root.translation[idx] = rot, trans
    root.omega[idx], root.velocity[idx] = root.omega.mean(axis=0), root.velocity.mean(axis=0)
    out = particles.copy().with_root(root)
    out.directions[idx] = d
    out.previous[idx] = d
    out.before[idx] = d
    return out


class DetectionReseeder:
    """Watches the estimate for a lost track and gives a pose to re-seed from.

    Parameters
    ----------
    rig : CameraRig
    lengths : (14,) the track's bone lengths (metres)
    threshold_px : float
        Median reprojection error of a lost frame (pixels).
    patience : int
        Lost frames in a row before a re-seed.
    fraction : float
        Share of the particles replaced, in (0, 1].
    inlier_px : float or (15,)
        Reprojection threshold of the triangulation's inliers.
    min_seen : int
        Visible detections a frame needs to be judged.
    """

    def __init__(self, rig, lengths, threshold_px: float = 25.0, patience: int = 3, fraction: float = 0.5,
                 inlier_px=15.0, min_seen: int = 6) -> None:
        if not (np.isfinite(threshold_px) and threshold_px > 0):
            raise ValueError(f"lost-track threshold_px must be positive, got {threshold_px}")
        if int(patience) < 1:
            raise ValueError(f"lost-track patience must be at least 1 frame, got {patience}")
        if not 0.0 < float(fraction) <= 1.0:
            raise ValueError(f"re-seeded fraction must be in (0, 1], got {fraction}")
        self.rig = rig
        self.lengths = np.asarray(lengths, float)
        self.threshold_px = float(threshold_px)
        self.patience = int(patience)
        self.fraction = float(fraction)
        self.inlier_px = inlier_px
        self.min_seen = int(min_seen)
        self._count = 0
        self.last_error_px = float("nan")

    def error_px(self, estimate: np.ndarray, uv, visible) -> float:
        """Median reprojection error (pixels) of ``estimate (15, 3)``; NaN with fewer than
        ``min_seen`` visible detections."""
        from observations.triangulation import reprojection_error

        err = reprojection_error(self.rig, estimate[None], np.asarray(uv, float)[:, None],
                                 np.asarray(visible, bool)[:, None])
        err = err[np.isfinite(err)]
        return float(np.median(err)) if err.size >= self.min_seen else float("nan")

    def lost(self, estimate: np.ndarray, uv, visible, confidence=None) -> bool:
        """Whether this frame ends ``patience`` lost frames in a row (then the count starts
        again).  ``confidence (C, 15)`` is not used by this test (the median reprojection
        error counts every visible detection); a subclass may use it."""
        e = self.last_error_px = self.error_px(estimate, uv, visible)
        if np.isnan(e):
            return False
        self._count = self._count + 1 if e > self.threshold_px else 0
        if self._count >= self.patience:
            self._count = -self.patience        # no re-seed within the next patience frames
            return True
        return False

    def pose(self, estimate: np.ndarray, uv, visible, confidence=None):
        """``(rotation (3, 3), translation (3,), directions (14, 3))`` of the frame's
        triangulated pose, gaps from ``estimate``; ``None`` with one camera or no body
        frame."""
        if len(self.rig) < 2:
            return None
        from observations.triangulation import triangulate

        tri = triangulate(self.rig, np.asarray(uv, float), np.asarray(visible, bool), confidence,
                          threshold_px=self.inlier_px)
        p = np.where(tri.valid[:, None], tri.points, np.nan)
        length = np.linalg.norm(p[BONE_CHILDREN] - p[BONE_PARENTS], axis=-1)
        good = np.abs(length - self.lengths) <= 0.4 * self.lengths        # NaN: False
        ok = np.zeros(len(p), bool)
        for b, (a, c) in enumerate(zip(BONE_PARENTS, BONE_CHILDREN)):
            if good[b]:
                ok[a] = ok[c] = True
        if ok.sum() < 6:
            return None
        p = np.where(ok[:, None], p, estimate)
        try:
            rot, trans, dirs, _ = decompose(recentre_pelvis(p[None]), "the re-seeding pose")
        except ValueError:
            return None
        return rot[0], trans[0], dirs[0]


class MonocularReseeder(DetectionReseeder):
    """:class:`DetectionReseeder` for one camera: the same test for a lost track, and a
    re-seeding pose from the frame's detections by search and PnP.

    The candidates are the pose library (:func:`tracker.filter.monocular.candidate_library`)
    and the estimate's own body-frame pose; each is fitted to the frame's detections by
    robust PnP and the best-scoring one is placed at its PnP root
    (:func:`tracker.filter.monocular.initialise_monocular` with ``frames=1``).  One frame
    puts the root 20-30 cm off along the camera ray, which is what a lost track needs:
    the lost tracks it is for are metres off.

    A track that drifts along the camera ray can go on fitting its image (an upright body
    too far looks like a bent one near), so the reprojection test rarely fires with one
    camera.  Every ``depth_every`` frames the frame's own search and PnP is made and the
    estimate's root compared with it along the ray; ``depth_checks`` checks in a row more
    than ``depth_tolerance`` metres off on the same side say lost too (:meth:`lost`).
    Measured (``benchmarks/monocular.py --priors local,limbs --root-proposals none``,
    cmu_131 and hdm05_bk, 150 frames, seeds 0 and 1, means of the four runs; root-aligned
    MPJPE, mean depth error, frames per CPU second): without the check 137.7 mm / 0.90 m /
    9.0 (per-bone diffusion) and 147.7 / 0.94 / 9.2 (limb prior); every 10 frames, 3
    checks, 0.75 m: 133.5 / 0.78 / 7.8 and 146.5 / 0.97 / 8.1; every 5 frames, 2 checks,
    0.5 m (the defaults): 132.7 / 0.59 / 6.9 and 133.1 / 0.73 / 7.0 (the limb prior refitted
    by later code: 146.8 / 0.64; ``docs/results/tracking.md``, "One camera").  A search
    costs about 0.2 s of CPU.

    Parameters as :class:`DetectionReseeder`'s (``inlier_px`` unused), and ``camera``,
    the rig's camera to fit; ``depth_every`` (None: no depth check), ``depth_checks``,
    ``depth_tolerance`` (metres) as above.
    """

    def __init__(self, rig, lengths, threshold_px: float = 25.0, patience: int = 3, fraction: float = 0.5,
                 min_seen: int = 6, camera: int = 0, depth_every: int | None = 5, depth_checks: int = 2,
                 depth_tolerance: float = 0.5) -> None:
        super().__init__(rig, lengths, threshold_px, patience, fraction, min_seen=min_seen)
        if depth_every is not None and int(depth_every) < 1:
            raise ValueError(f"depth_every must be at least 1 frame (or None), got {depth_every}")
        if int(depth_checks) < 1 or not (np.isfinite(depth_tolerance) and depth_tolerance > 0):
            raise ValueError(f"depth_checks must be at least 1 and depth_tolerance positive, got {depth_checks}, "
                             f"{depth_tolerance}")
        self.camera = int(camera)
        self.depth_every = None if depth_every is None else int(depth_every)
        self.depth_checks = int(depth_checks)
        self.depth_tolerance = float(depth_tolerance)
        self._frame = 0
        self._offsets: list[float] = []
        self._fit = None

    def lost(self, estimate: np.ndarray, uv, visible, confidence=None) -> bool:
        """As :meth:`DetectionReseeder.lost`; with ``depth_every``, also lost when the
        estimate's root is more than ``depth_tolerance`` metres off along the camera ray
        from the frame's own search and PnP (weighted by ``confidence``, as
        :meth:`pose`) in each of the last ``depth_checks`` checks, made every
        ``depth_every`` frames (a track that drifts along the ray while its image still
        fits)."""
        if super().lost(estimate, uv, visible, confidence):
            self._offsets.clear()
            return True
        self._frame += 1
        if self.depth_every is None or self._frame % self.depth_every:
            return False
        fit = self.pose(estimate, uv, visible, confidence)
        if fit is None:
            return False
        cam = self.rig[self.camera].position
        ray = fit[1] - cam
        ray /= np.linalg.norm(ray)
        self._offsets = (self._offsets + [float((np.asarray(estimate)[0] - fit[1]) @ ray)])[-self.depth_checks:]
        if len(self._offsets) == self.depth_checks and min(abs(o) for o in self._offsets) > self.depth_tolerance \
                and len({np.sign(o) for o in self._offsets}) == 1:
            self._offsets.clear()
            self._fit = fit
            return True
        return False

    def pose(self, estimate: np.ndarray, uv, visible, confidence=None):
        """``(rotation, translation, directions)`` of the best candidate fitted to the
        frame's detections; ``None`` where nothing can be fitted."""
        if self._fit is not None:
            fit, self._fit = self._fit, None
            return fit
        from observations.keypoints import Keypoints2D
        from tracker.filter.monocular import candidate_library, initialise_monocular

        uv = np.asarray(uv, float)
        conf = None if confidence is None else np.asarray(confidence, float)[:, None]
        kp = Keypoints2D(uv[:, None], np.asarray(visible, bool)[:, None], conf)
        try:
            _, _, own, _ = decompose(recentre_pelvis(np.asarray(estimate, float)[None]), "the estimate")
            cand = np.concatenate([candidate_library(), own])
        except ValueError:
            cand = candidate_library()
        try:
            st = initialise_monocular(kp, self.rig, self.lengths, cand, frames=1, camera=self.camera,
                                      velocity="none").state
        except ValueError:
            return None
        return st.rotation, st.translation, st.directions
