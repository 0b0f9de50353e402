"""Offline smoothing of a particle track: forward filtering, backward smoothing.

The filter's estimate of frame ``t`` uses the detections up to ``t``.  Offline, the later
frames say more: a pose whose continuation fits the next detections badly was less
likely than the filter thought.  The marginal particle smoother (FFBSm; Doucet, Godsill
and Andrieu 2000, Sec. 3.4) reweights every frame's filter particles by the backward
recursion

    w_{t|T}^i = w_t^i  sum_j  w_{t+1|T}^j  f(x_{t+1}^j | x_t^i) / sum_k w_t^k f(x_{t+1}^j | x_t^k),

with ``w_{T|T} = w_T`` and ``f`` the transition density of the filter's own model: the
motion prior's closed-form ``log_prob`` of the bone directions (the GFMM's conditional
``p(v | x)``, exactly what the recursion needs; for a second-order prior the particle's
own previous directions enter as its past) times the root model's
:meth:`tracker.filter.root.ConstantVelocityRoot.log_transition`.  The smoothed estimate is the
``w_{t|T}``-weighted mean of frame ``t``'s particles.  It costs ``N^2`` transition
densities a frame.

**The root's velocity.**  The root model is constant-velocity: a particle's velocity is
the difference from its own ancestor's position, so the pair ``(x_t^i, x_{t+1}^j)`` of
two unrelated particles has no consistent velocity at ``t + 1``.  The transition density
used here is that of the next *position and orientation* given particle ``i``'s whole
state (position, orientation and their velocities), with the next rotation vector
recomputed from ``i``'s rotation, ``omega_ij = Log(R_{t+1}^j R_t^{i T})``; particle
``j``'s own velocity enters only its transition to ``t + 2``.  This is the usual
approximation for models with a velocity state: exact for the pose prior, approximate
for the root.

Deterministic: the smoother draws no random numbers, so a filter run fixed by its seed
gives one smoothed track.
"""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from tracker.filter.model import declared
from tracker.filter.records import ParticleHistory
from tracker.filter.root import ConstantVelocityRoot, RootState, rotvec_between

__all__ = ["smooth_marginal", "transition_matrix"]


def transition_matrix(prior, root_model: ConstantVelocityRoot | None, hist: ParticleHistory, t: int,
                      chunk: int = 20000) -> np.ndarray:
    """``log f(x_{t+1}^j | x_t^i)`` for every pair, ``(N_next, N)`` (module docstring).

    ``root_model`` None: the root is not part of the state (a given root), only the pose
    prior counts.
    """
    n = hist.weights.shape[1]
    i = np.tile(np.arange(n), n)              # the earlier particle of each pair
    j = np.repeat(np.arange(n), n)            # the later one
    out = np.empty(n * n)
    second = declared(prior, "order") == 2
    for a in range(0, n * n, chunk):
        ii, jj = i[a:a + chunk], j[a:a + chunk]
        x, y = hist.directions[t, ii], hist.directions[t + 1, jj]
        lp = (prior.log_prob(x, y, previous=hist.previous[t, ii]) if second else prior.log_prob(x, y))
        if root_model is not None:
            prev = RootState(hist.rotation[t, ii], hist.translation[t, ii], hist.omega[t, ii],
                             hist.velocity[t, ii])
            om = rotvec_between(hist.rotation[t, ii], hist.rotation[t + 1, jj])
            nxt = RootState(hist.rotation[t + 1, jj], hist.translation[t + 1, jj], om,
                            hist.translation[t + 1, jj] - hist.translation[t, ii])
            lp = lp + root_model.log_transition(prev, nxt)
        out[a:a + chunk] = lp
    return out.reshape(n, n)


def smooth_marginal(prior, root_model: ConstantVelocityRoot | None, hist: ParticleHistory,
                    progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The FFBSm smoothed track of a filter run (module docstring).

    Returns
    -------
    joints : ``(T, 15, 3)`` the smoothed estimate
    spread : ``(T, 15)`` metres, each joint's weighted spread about it
    weights : ``(T, N)`` the smoothing weights ``w_{t|T}``
    """
    from priors.manifold import assume_valid

    T, n = hist.weights.shape
    logw = np.log(np.maximum(hist.weights, 1e-300))
    smooth = np.empty_like(logw)
    smooth[-1] = logw[-1]
    with assume_valid():                 # the filter's own unit directions
        for t in range(T - 2, -1, -1):
            lf = transition_matrix(prior, root_model, hist, t)                   # (j, i)
            lf = np.where(np.isfinite(lf), lf, -np.inf)
            denom = logsumexp(logw[t][None, :] + lf, axis=1)                     # (j,)
            ok = np.isfinite(denom)
            if not ok.any():             # no particle of t leads to t + 1: keep the filter's weights
                smooth[t] = logw[t]
                continue
            terms = smooth[t + 1][ok, None] + lf[ok] - denom[ok, None]           # (j, i)
            s = logw[t] + logsumexp(terms, axis=0)
            smooth[t] = s - logsumexp(s)
            if progress is not None:
                progress(T - 1 - t, T - 1)
    w = np.exp(smooth)
    w /= w.sum(axis=1, keepdims=True)
    joints = np.einsum("tn,tnjd->tjd", w, hist.joints)
    d = hist.joints - joints[:, None]
    spread = np.sqrt(np.einsum("tn,tnj->tj", w, np.einsum("tnjd,tnjd->tnj", d, d)))
    return joints, spread, w
