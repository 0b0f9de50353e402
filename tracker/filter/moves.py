"""Metropolis-Hastings rejuvenation of a particle cloud (resample-move).

Resampling copies the few particles the likelihood keeps, so after it the cloud holds a
handful of distinct poses.  :class:`ResampleMove` (Gilks and Berzuini, JRSS B 2001) moves
every particle by Metropolis-Hastings sweeps that leave its target invariant,

    p(z_t | x, r) p(x | x_{t-1}^i [, x_{t-2}^i]) p(r | r_{t-1}^i),

the likelihood times the transition from the particle's own past, which the filter's
weights already stand for: the weights stay as they are and the copies spread over the
posterior.  This is where a prior acts beyond proposing: every move is accepted by
likelihood *times prior density*.

One sweep, outward from the torso:

- with a tracked root (a root model, the particle's previous root known, no given root):
  a random walk on the root's translation, then one on its per-frame rotation vector
  (:meth:`ResampleMove.move_root`), and a swivel of the body frame about the spine with
  the bones turned back (:meth:`ResampleMove.swivel`);
- every bone with coordinates (:func:`move_blocks`; a bone with the bones tied to it), in
  waves (below): a random walk ``exp_x(s_b e)``, ``e`` standard normal on the bone's reduced
  coordinates (symmetric: the sphere's exp map of an isotropic tangent Gaussian), accepted
  with probability ``min(1, ratio)`` of likelihood times prior.  Only the keypoints below
  the bone change, so only those are rescored, and a prior with the local form of
  :mod:`priors.base` (a product over bones, or momentum on one) only evaluates the bone's
  factors at the candidate (its factors at the current directions are kept from move to
  move when no other move's bones enter them, :func:`own_factors`, else recomputed); any
  other prior is evaluated whole, so the kernel is exact for every prior.  Moves whose
  bones share their factors (the bones of a limb under a prior with one factor per limb)
  keep those factors at the current directions together (:func:`shared_factors`), and
  the prior is evaluated with the past fixed for the frame (:meth:`PoseModel.given_parts`:
  a geodesic mixture's pose part, which depends on the previous directions alone, is
  computed once per frame), with the values of the full evaluation to the digit.

**Waves.**  Bone moves that displace no keypoint in common and change no prior factor in
common (:func:`move_waves`: the bones of different limbs under a prior with one factor
per limb or per bone) are drawn together: their candidates are placed, projected and
scored in one call, then accepted or refused one move at a time, each by its own
keypoints and factors.  As each move's ratio reads nothing another move of its wave
changes, that is exactly the moves one after the other with their candidates drawn
first; a sweep costs one projection per wave instead of one per bone.  A prior evaluated
whole (one factor) keeps one move per wave.  The waves run breadth first (every limb's
first bone, then the next), where the moves one by one ran limb by limb; both leave the
target invariant, but at three sweeps the breadth-first order tracked worse
(docs/results/speed.md), so the presets run four or more.

The steps (one per bone move, radians; and the root moves' in units of the root model's
noise: translation, rotation, swivel) are adapted after the frame towards the acceptance
rate asked for, multiplied by ``exp(rate - target)``: the kernel is fixed within a frame
and chosen from earlier frames only.

The directions are the filter's own, made unit length by it: the filter runs the moves
within :func:`priors.manifold.assume_valid`, so the prior does not re-validate them at
every move.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from tracker.body import BONE_INDEX, JOINT_INDEX, SUBTREE_JOINTS
from tracker.filter.model import Frame, PoseModel
from tracker.filter.root import RootState, rotvec_between
from tracker.filter.state import ParticleState

__all__ = ["ResampleMove", "move_blocks", "move_waves", "own_factors", "shared_factors", "whole_order",
           "SWIVEL_JOINTS",
           "SWIVEL_KEPT_BONES", "log_haar"]

#: The joints a swivel of the body frame moves: the hips and the legs.
SWIVEL_JOINTS = np.array([JOINT_INDEX[j] for j in ("lhip", "lknee", "lankle", "rhip", "rknee", "rankle")])

#: The bones a swivel does not turn back: the hips and the spine, which the body frame fixes.
SWIVEL_KEPT_BONES = [BONE_INDEX["lhip"], BONE_INDEX["rhip"], BONE_INDEX["spine"]]


def move_blocks(model: PoseModel) -> list[tuple]:
    """``(bones, coordinates, joints, sub-manifold)`` of every bone move: one bone with
    coordinates (with the bones tied to it), its reduced coordinates, the joints it
    displaces, and the product of its bones alone (whose coordinates are those)."""
    from priors.factored import bone_groups

    m = model.manifold
    blocks = []
    for bones in bone_groups(m):
        js = np.unique(np.concatenate([SUBTREE_JOINTS[b] for b in bones]))
        blocks.append((np.asarray(bones), m.coordinates_of(bones), js, m.sub_product(bones)))
    return blocks


def own_factors(model: PoseModel, blocks: list[tuple]) -> bool:
    """Whether every move's prior factors read no bone another move changes, so that
    each move's factors can be kept from move to move instead of recomputed (a prior
    with the local form and ``factor_bones``)."""
    span = model.factor_bones
    if not (model.local and callable(span)):
        return False
    for i, (bones, *_) in enumerate(blocks):
        others = [b for j, (b, *_) in enumerate(blocks) if j != i]
        if others and np.intersect1d(np.asarray(span(bones), dtype=int), np.concatenate(others)).size:
            return False
    return True


def move_waves(model: PoseModel, blocks: list[tuple]) -> list[list[int]]:
    """The bone moves of a sweep grouped into waves of moves that can be drawn together
    (module docstring): the indices of ``blocks``, first fit in their order.

    Two moves share a wave only if they displace disjoint joints and, under a prior with
    the local form, change disjoint factors: disjoint :attr:`PoseModel.factor_groups`
    where the prior names them, else factors (:attr:`PoseModel.factor_bones`) that read
    none of the other move's bones.  A prior without the local form (one factor, the
    whole density) gives one move per wave.  The waves depend on the prior's structure
    only, not on which factors a sweep keeps from move to move.
    """
    if not model.local:
        return [[i] for i in range(len(blocks))]
    groups, span = model.factor_groups, model.factor_bones
    if groups is None and not callable(span):
        return [[i] for i in range(len(blocks))]
    keys = [set(groups(b)) if groups is not None else None for b, *_ in blocks]
    reads = [None if groups is not None else set(np.asarray(span(b), dtype=int).tolist()) for b, *_ in blocks]

    def apart(i: int, j: int) -> bool:
        (bi, _, ji, _), (bj, _, jj, _) = blocks[i], blocks[j]
        if np.intersect1d(ji, jj).size:
            return False
        if groups is not None:
            return not keys[i] & keys[j]
        return not (reads[i] & set(bj.tolist()) or reads[j] & set(bi.tolist()))

    waves: list[list[int]] = []
    for i in range(len(blocks)):
        for wave in waves:
            if all(apart(i, j) for j in wave):
                wave.append(i)
                break
        else:
            waves.append([i])
    return waves


def shared_factors(model: PoseModel, blocks: list[tuple]) -> list[int] | None:
    """For every move, the index of the set of prior factors it changes, moves that change
    the same factors sharing one (e.g. the bones of one limb under a prior with a factor
    per limb), or None.

    Needs a prior with the local form that names the factors of some bones
    (:attr:`PoseModel.factor_groups`), and any two moves changing either the same factors
    or none in common: then the factors of every set at the current directions are kept
    from move to move, replaced where a move of the set is accepted, instead of
    recomputed at every move.
    """
    groups = model.factor_groups
    if groups is None:
        return None
    keys = [tuple(groups(bones)) for bones, *_ in blocks]
    distinct = list(dict.fromkeys(keys))
    for i, a in enumerate(distinct):
        if any(set(a) & set(b) for b in distinct[i + 1:]):
            return None
    return [distinct.index(k) for k in keys]


def whole_order(model: PoseModel, blocks: list[tuple], shared: list[int]) -> list[int] | None:
    """The sets of :func:`shared_factors` in the order of the prior's factors, when every
    set is one factor and the sets hold all of them, or None.

    The whole density of the local form is then the running sum, from zero in that
    order, of the sets' factors (:meth:`priors.factored.FactoredGFMM.factor_groups`),
    which a move of all bones at once (the swivel) uses to keep every set's factor."""
    groups = model.factor_groups
    keys: dict[int, tuple] = {}
    for (bones, *_), k in zip(blocks, shared):
        keys[k] = tuple(groups(bones))
    every = tuple(groups(np.concatenate([b for b, *_ in blocks])))
    if any(len(v) != 1 for v in keys.values()) or sorted(v[0] for v in keys.values()) != list(every):
        return None
    return sorted(keys, key=lambda k: keys[k][0])


def log_haar(w: np.ndarray) -> np.ndarray:
    """Log of the Haar density of SO(3) in rotation-vector coordinates, ``2 (1 - cos|w|) /
    |w|^2`` (1 at the identity), ``(N,)``."""
    a = np.linalg.norm(w, axis=-1)
    return np.log(np.where(a > 1e-8, 2.0 * (1.0 - np.cos(a)) / np.maximum(a, 1e-8) ** 2, 1.0))


class ResampleMove:
    """Metropolis-Hastings sweeps over every particle's bones and root (module docstring).

    Parameters
    ----------
    model : PoseModel
        Its prior needs ``log_prob`` and a manifold, its likelihood ``per_keypoint``.
    sweeps : int
        Sweeps per frame.
    acceptance : float
        Acceptance rate the steps are adapted to.

    Attributes
    ----------
    blocks : list of tuple or None
        The bone moves of a sweep (:func:`move_blocks`), once :meth:`prepare` ran.
    own : bool
        Whether each move's prior factors are kept from move to move (:func:`own_factors`).
    shared : list of int or None
        Without :attr:`own`: the set of factors of every move (:func:`shared_factors`),
        whose values at the current directions are kept from move to move; None: each
        move recomputes its factors at the current directions.
    whole : list of int or None
        With :attr:`shared`: the sets in the prior's order when every set is one factor
        and together they are the density (:func:`whole_order`), so the swivel's density
        is summed from its sets' factors, which are then kept.
    waves : list of list of int or None
        The moves drawn together (:func:`move_waves`), once :meth:`prepare` ran.
    """

    def __init__(self, model: PoseModel, sweeps: int, acceptance: float = 0.3) -> None:
        self.model = model
        self.sweeps = int(sweeps)
        self.acceptance = float(acceptance)
        self.blocks: list[tuple] | None = None
        self.own = False
        self.shared: list[int] | None = None
        self.whole: list[int] | None = None
        self.waves: list[list[int]] | None = None
        self._wave_plans: list[tuple] = []

    def prepare(self, blocks: list[tuple] | None = None, own: bool | None = None) -> None:
        """Fix the bone moves (default :func:`move_blocks`), whether their factors are
        their own (default :func:`own_factors`) and, if not, the factors they share
        (:func:`shared_factors`)."""
        self.blocks = move_blocks(self.model) if blocks is None else blocks
        self.own = own_factors(self.model, self.blocks) if own is None else bool(own)
        self.shared = None if self.own else shared_factors(self.model, self.blocks)
        self.whole = None if self.shared is None else whole_order(self.model, self.blocks, self.shared)
        self.waves = move_waves(self.model, self.blocks)
        self._wave_plans = [self._plan(wave) for wave in self.waves]

    def _plan(self, wave: list[int]) -> tuple:
        """What a wave's draw needs: its bones (sorted) and their sub-product, the move of
        every coordinate of the draw (whose step scales it), the joints it displaces, and
        every move's columns among those joints."""
        m = self.model.manifold
        bones = np.sort(np.concatenate([self.blocks[i][0] for i in wave]))
        cols = m.coordinates_of(bones)
        owner = np.empty(cols.size, dtype=int)
        for k, i in enumerate(wave):
            owner[np.searchsorted(cols, self.blocks[i][1])] = k
        js = np.concatenate([self.blocks[i][2] for i in wave])
        starts = np.cumsum([0] + [self.blocks[i][2].size for i in wave])
        return (bones, m.sub_product(bones), owner, js,
                [np.arange(a, b) for a, b in zip(starts[:-1], starts[1:])])

    def move(self, particles: ParticleState, frame: Frame, rng: np.random.Generator, steps: np.ndarray,
             root_step: np.ndarray | None = None, fixed_root: bool = False):
        """Move every particle by :attr:`sweeps` sweeps (module docstring).

        Parameters
        ----------
        particles : ParticleState
        frame : Frame
        rng : numpy.random.Generator
        steps : ndarray, shape (M,)
            The random-walk step of every bone move (radians); adapted in place.
        root_step : ndarray, shape (3,), or None
            The root moves' steps in units of the root model's noise (translation,
            rotation, swivel); adapted in place.  Needed with a tracked root.
        fixed_root : bool
            The root is given: it is not moved.

        Returns
        -------
        particles : ParticleState
            The moved particles.
        joints : ndarray, shape (N, 15, 3)
            Their joints.
        ll : ndarray, shape (N,)
            Their whole-body log-likelihoods.
        rate : ndarray, shape (M,)
            The acceptance rate of every bone move.
        """
        model, n = self.model, particles.n
        root = particles.root
        joints = model.joints(particles)
        terms = model.keypoint_terms(joints, frame)                       # (N, J)
        local = model.local
        past = particles.previous, particles.before
        parts_of = model.given_parts(*past)        # the prior's factors, the past fixed for the frame
        dirs = particles.directions.copy()
        parts = parts_of(dirs)
        lp = model.combine(parts)
        accepted = np.zeros(len(self.blocks))
        move_root = model.root_model is not None and root.previous is not None and not fixed_root
        root_accepted = np.zeros(3)
        own = [parts_of(dirs, b) for b, *_ in self.blocks] if self.own else None
        slot = self.shared if local and not own else None
        if slot is not None:                       # the factors of every set, at the current directions
            first = {k: self.blocks[i][0] for i, k in reversed(list(enumerate(slot)))}
            held = [parts_of(dirs, first[k]) for k in range(len(first))]
        for _ in range(self.sweeps):
            if move_root:
                for part in (0, 1):
                    root, joints, terms, ok = self.move_root(root, joints, terms, frame, rng, part, root_step)
                    root_accepted[part] += np.mean(ok)
                sets = None if slot is None or self.whole is None else [first[k] for k in self.whole]
                swivelled, joints, terms, lp, parts, ok, turned = self._swivel(
                    ParticleState(root, dirs, *past), joints, terms, lp, parts, frame, rng, root_step, parts_of, sets)
                root, dirs = swivelled.root, swivelled.directions
                root_accepted[2] += np.mean(ok)
                if own and ok.any():
                    for i, (b, *_) in enumerate(self.blocks):
                        own[i][ok] = model.transition_parts(dirs[ok], past[0][ok], past[1][ok], b)
                if slot is not None and ok.any():
                    if turned is None:
                        held = [parts_of(dirs, first[k]) for k in range(len(first))]
                    else:
                        for k, value in zip(self.whole, turned):
                            held[k] = np.where(ok[:, None], value, held[k])
            for wave, (wbones, wsub, owner, wjs, columns) in zip(self.waves, self._wave_plans):
                cand = dirs.copy()
                scale = steps[np.asarray(wave)][owner]
                cand[:, wbones] = wsub.exp(scale * rng.standard_normal((n, owner.size)), dirs[:, wbones])
                cj = model.body.moved_joints(root.rotation, joints, dirs, cand, wbones)
                wct = model.keypoint_terms(cj, frame, select=wjs)
                for i, cols_i in zip(wave, columns):   # each move by its own keypoints and factors
                    bones, _, js, _ = self.blocks[i]
                    ct = wct[:, cols_i]
                    if local:
                        new = parts_of(cand, bones)
                        old = own[i] if own else (held[slot[i]] if slot is not None else parts_of(dirs, bones))
                        cparts = parts - old + new
                    else:
                        cparts = parts_of(cand)
                    clp = model.combine(cparts)
                    log_a = np.nan_to_num(ct.sum(axis=1) - terms[:, js].sum(axis=1) + clp - lp, nan=-np.inf)
                    ok = np.log(rng.random(n)) < log_a
                    dirs[np.ix_(ok, bones)] = cand[np.ix_(ok, bones)]
                    joints[np.ix_(ok, js)] = cj[np.ix_(ok, js)]
                    lp[ok], parts[ok] = clp[ok], cparts[ok]
                    terms[np.ix_(ok, js)] = ct[ok]
                    if own:
                        own[i][ok] = new[ok]
                    elif slot is not None:
                        held[slot[i]][ok] = new[ok]
                    accepted[i] += np.mean(ok)
        rate = accepted / self.sweeps
        steps *= np.exp(rate - self.acceptance)
        np.clip(steps, 1e-4, 0.5, out=steps)
        if move_root:
            root_step *= np.exp(root_accepted / self.sweeps - self.acceptance)
            np.clip(root_step, 1e-2, 1e2, out=root_step)
        return ParticleState(root, dirs, *past), joints, terms.sum(axis=1), rate

    def move_root(self, root: RootState, joints: np.ndarray, terms: np.ndarray, frame: Frame,
                  rng: np.random.Generator, part: int, root_step: np.ndarray):
        """One Metropolis-Hastings move of every particle's root, the bone directions kept.

        A random walk on one of the root model's own variables (``part`` 0: the
        translation; 1: the per-frame rotation vector ``omega``, the rotation being
        ``Exp(omega) R_{t-1}``; the velocity follows as ``t - t_{t-1}``), of
        ``root_step[part]`` times the model's noise, accepted by the whole-body
        likelihood times the root model's transition density
        (:meth:`tracker.filter.root.ConstantVelocityRoot.log_transition`) from the particle's
        own previous root: the target the weights stand for is left invariant.  The two
        parts are moved in turn with steps adapted on their own (a translation and a
        turn of the body are constrained by the keypoints very differently).  Every
        keypoint depends on the root, so all are rescored.

        Parameters
        ----------
        root : RootState
            With ``previous``.
        joints : ndarray, shape (N, 15, 3)
        terms : ndarray, shape (N, 15)
            The per-keypoint terms of ``joints`` (:meth:`PoseModel.keypoint_terms`).
        frame : Frame
        rng : numpy.random.Generator
        part : {0, 1}
        root_step : ndarray, shape (3,)

        Returns
        -------
        root, joints, terms, ok
            The moved root, its joints and terms, and the accepted mask ``(N,)``.
        """
        model = self.model
        n = len(joints)
        rm, prev = model.root_model, root.previous
        s = root_step[part]
        if part == 0:
            dt, om = s * rm.sigma_translation_ * rng.standard_normal((n, 3)), root.omega
        else:
            dt, om = np.zeros((n, 3)), root.omega + s * rm.sigma_rotation_ * rng.standard_normal((n, 3))
        rot = Rotation.from_rotvec(om).as_matrix() @ prev.rotation
        cand = RootState(rot, root.translation + dt, om, root.velocity + dt, prev)
        # joints move rigidly with the root: x' = R' R^T (x - t) + t'
        rel = np.einsum("nij,nkj->nik", rot, root.rotation)
        cj = np.einsum("nij,nkj->nki", rel, joints - root.translation[:, None]) + cand.translation[:, None]
        ct = model.keypoint_terms(cj, frame)
        log_a = (ct.sum(axis=1) - terms.sum(axis=1) + model.log_root_transition(prev, cand)
                 - model.log_root_transition(prev, root))
        ok = np.log(rng.random(n)) < np.nan_to_num(log_a, nan=-np.inf)
        new = RootState(np.where(ok[:, None, None], cand.rotation, root.rotation),
                        np.where(ok[:, None], cand.translation, root.translation),
                        np.where(ok[:, None], cand.omega, root.omega),
                        np.where(ok[:, None], cand.velocity, root.velocity), prev)
        joints = np.where(ok[:, None, None], cj, joints)
        terms = np.where(ok[:, None], ct, terms)
        return new, joints, terms, ok

    def swivel(self, particles: ParticleState, joints: np.ndarray, terms: np.ndarray, lp: np.ndarray,
               parts: np.ndarray, frame: Frame, rng: np.random.Generator, root_step: np.ndarray,
               parts_of: Callable[..., np.ndarray] | None = None):
        """One Metropolis-Hastings move that turns every particle's body frame about its
        spine and turns its bones back, so that only the hips swing.

        The body frame is fixed by the hips and the neck; the hips are the loosest
        keypoints, so the turn of the frame about the spine is the least certain part of
        the root, and a frame turned by ``theta`` with every bone direction turned back by
        ``-theta`` (all but :data:`SWIVEL_KEPT_BONES`, which the frame fixes) leaves every
        joint in place but the hips and the legs hanging from them.  The plain root move
        turns the whole body and is refused by the limbs' keypoints; this one moves along
        the ridge of the likelihood, where the prior (the limbs' directions in the body
        frame and their velocities) decides.  ``theta ~ N(0, s^2)``, ``s = root_step[2]
        sigma_rotation`` of the root model.  The map is its own inverse at ``-theta`` and
        preserves the measure of the bone directions (rotations of each sphere) and the
        Haar measure of the rotation; in the rotation-vector coordinates ``omega`` of the
        root model the Jacobian is ``h(omega) / h(omega')`` with the Haar density ``h``
        (:func:`log_haar`), which enters the acceptance.

        Parameters
        ----------
        particles : ParticleState
            With the root's ``previous``.
        joints : ndarray, shape (N, 15, 3)
        terms : ndarray, shape (N, 15)
        lp : ndarray, shape (N,)
            The prior's log-density of the particles' directions.
        parts : ndarray, shape (N, C)
            Its factors (:meth:`PoseModel.particle_parts`).
        frame : Frame
        rng : numpy.random.Generator
        root_step : ndarray, shape (3,)
        parts_of : callable, optional
            The prior's factors of directions of these particles
            (:meth:`PoseModel.given_parts` of their past); default
            :meth:`PoseModel.transition_parts`.

        Returns
        -------
        particles, joints, terms, lp, parts, ok
            The moved particles, their joints, keypoint terms, prior log-density and
            factors, and the accepted mask ``(N,)``.
        """
        return self._swivel(particles, joints, terms, lp, parts, frame, rng, root_step, parts_of)[:6]

    def _swivel(self, particles: ParticleState, joints: np.ndarray, terms: np.ndarray, lp: np.ndarray,
                parts: np.ndarray, frame: Frame, rng: np.random.Generator, root_step: np.ndarray,
                parts_of: Callable[..., np.ndarray] | None = None, sets: list | None = None):
        """:meth:`swivel`, and with ``sets`` (the bones of every factor set in the order of
        :attr:`whole`) the density summed from their factors at the turned directions,
        which it also returns (else None) as a seventh item."""
        model = self.model
        root, dirs = particles.root, particles.directions
        n = len(dirs)
        rm, prev = model.root_model, root.previous
        theta = root_step[2] * rm.sigma_rotation_ * rng.standard_normal(n)
        c, s_ = np.cos(theta), np.sin(theta)
        turn = np.zeros((n, 3, 3))
        turn[:, 0, 0], turn[:, 0, 2], turn[:, 1, 1], turn[:, 2, 0], turn[:, 2, 2] = c, s_, 1.0, -s_, c
        rot = np.einsum("nij,njk->nik", root.rotation, turn)               # R' = R Ry(theta)
        om = rotvec_between(prev.rotation, rot)
        cand = RootState(rot, root.translation, om, root.velocity, prev)
        cdirs = np.einsum("nji,nbj->nbi", turn, dirs)                      # Ry(theta)^T d
        cdirs[:, SWIVEL_KEPT_BONES] = dirs[:, SWIVEL_KEPT_BONES]
        cj = model.body.joints(rot, root.translation, cdirs)
        js = SWIVEL_JOINTS
        ct = model.keypoint_terms(cj, frame, select=js)
        turned = None
        if parts_of is None:
            cparts = model.transition_parts(cdirs, particles.previous, particles.before)
        elif sets is None:
            cparts = parts_of(cdirs)
        else:                                        # the running sum of the factors, as the prior's own
            turned = [parts_of(cdirs, bones) for bones in sets]
            cparts = np.zeros((n, 1))
            for value in turned:
                cparts += value
        clp = model.combine(cparts)
        log_a = (ct.sum(axis=1) - terms[:, js].sum(axis=1) + clp - lp + model.log_root_transition(prev, cand)
                 - model.log_root_transition(prev, root) + log_haar(root.omega) - log_haar(om))
        ok = np.log(rng.random(n)) < np.nan_to_num(log_a, nan=-np.inf)
        new = RootState(np.where(ok[:, None, None], rot, root.rotation), root.translation,
                        np.where(ok[:, None], om, root.omega), root.velocity, prev)
        dirs = np.where(ok[:, None, None], cdirs, dirs)
        joints = np.where(ok[:, None, None], cj, joints)
        terms = terms.copy()
        terms[np.ix_(ok, js)] = ct[ok]
        return (ParticleState(new, dirs, particles.previous, particles.before), joints, terms,
                np.where(ok, clp, lp), np.where(ok[:, None], cparts, parts), ok, turned)
