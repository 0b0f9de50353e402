"""Fit time and peak memory of :class:`priors.gfmm.GeodesicMixture` against N.

The data are pose-velocity pairs on the kinematic prior's manifold
``(S^1 x (S^2)^11) x R^23`` (dimension 46): bone directions ``x_t`` and velocities
``30 log_{x_t}(x_{t+1})`` (the paper's velocity scale), fitted with one covariance block
per bone holding its pose and velocity coordinates (12 blocks of size 2 or 4), from
``--k0`` components.  By default the pairs come from the shared motion capture at 30 Hz
(``--data``, default ``../shared/data/mocap`` or ``$KINETRACK_DATA``), subsampled at random
without replacement; ``--synthetic`` draws them instead from a known block mixture on the
same manifold.  ``--peer`` fits instead the authors' kind of case, 4 tangent Gaussians
on (S^2)^3 (full covariances, dimension 6), drawn here with a known seed
(:func:`peer_points`; not the authors' own points), with the mixture's default settings
but ``K0 = --k0``; it prints whether the 4 clusters were recovered and the log-likelihood
of the generating mixture on the same points (``truth``; :func:`peer_truth_loglik`), the
yardstick of this draw since the authors' points and their fit's 6120 are not available.  Every N runs in a fresh subprocess, so the peak
resident memory (``ru_maxrss``) is that of one fit.  Times are CPU seconds of the fit
(``time.process_time``, all threads; the machine is shared) and wall seconds; the last
line is the scaling exponent ``a`` of ``CPU ~ N^a``, fitted by least squares in log-log.

    python benchmarks/gfmm_fit.py [--n 5000 10000 20000] [--k0 50] [--fps 30] [--synthetic]
    python benchmarks/gfmm_fit.py --n 40000 --fps 60      # 40k pairs need the 60 Hz corpus
    python benchmarks/gfmm_fit.py --peer                  # 4 clusters on (S^2)^3

``OPENBLAS_CORETYPE`` is removed from the environment of the fits (it slows numpy here).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VELOCITY_SCALE = 30.0


def joint_manifold(pm):
    """The pose x velocity product over the pose manifold ``pm``, and one coordinate group
    per bone (its pose and velocity coordinates)."""
    from priors.manifold import Euclidean, ProductManifold

    bones = pm.coordinate_bones
    groups = [np.concatenate([np.flatnonzero(bones == b), np.flatnonzero(bones == b) + pm.dim])
              for b in np.unique(bones)]
    return ProductManifold([pm, Euclidean(pm.dim)]), groups


def real_pairs(data: Path, out: Path, fps: float = 30.0) -> int:
    """Pose pairs of the whole corpus at ``fps``, saved to ``out``; returns their number."""
    import warnings

    from tracker.data.dataset import pose_pairs, prepare
    from tracker.data.io import load_corpus

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # truncated last frames are reported by the loader
        seqs = load_corpus(data)
    pairs = pose_pairs([prepare(s, fps) for s in seqs])
    np.savez(out, poses=pairs.poses, next_poses=pairs.next_poses)
    return len(pairs.poses)


def synthetic_pairs(n: int, true_k: int = 12, seed: int = 0):
    """``n`` flat points from a known ``true_k``-component block mixture on the joint manifold."""
    from tracker.body import pose_manifold

    pm = pose_manifold()
    joint, groups = joint_manifold(pm)
    rng = np.random.default_rng(seed)
    d = pm.dim
    base = joint.join([pm.reference[None], np.zeros((1, d))])
    mus = joint.exp(np.concatenate([rng.normal(scale=0.35, size=(true_k, d)),
                                    rng.normal(scale=0.5, size=(true_k, d))], 1), base)
    chol = np.zeros((true_k, 2 * d, 2 * d))
    for g in groups:
        a = rng.normal(size=(true_k, g.size, g.size)) * 0.06
        chol[:, g[:, None], g[None, :]] = np.linalg.cholesky(
            a @ np.swapaxes(a, 1, 2) + 0.004 * np.eye(g.size))
    lab = rng.choice(true_k, n, p=rng.dirichlet(np.full(true_k, 5.0)))
    v = np.einsum("nij,nj->ni", chol[lab], rng.standard_normal((n, 2 * d)))
    X = np.empty((n, joint.ambient_dim))
    for k in range(true_k):
        i = lab == k
        X[i] = joint.exp(v[i], mus[k][None])
    return X, joint, groups


#: Weights of the four clusters of :func:`peer_points`.
PEER_WEIGHTS = (0.25, 0.25, 0.25, 0.25)


def peer_points(n: int, seed: int = 0):
    """``n`` flat points (n, 9) from 4 tangent Gaussians on (S^2)^3, the manifold, the
    true means (4, 9) and the true covariances (4, 6, 6) (in the coordinates of the
    manifold's log map at each mean).

    Means: the frame references (the three coordinate axes) moved by ``N(0, 0.6^2)``
    tangent offsets per coordinate (1.1-2.3 rad between means); covariances ``A A^T +
    0.01 I`` with ``A_ij ~ N(0, 0.08^2)`` (0.15-0.3 rad per coordinate), full; weights
    :data:`PEER_WEIGHTS`.  Labels are drawn per point.
    """
    from priors.manifold import BoneSpheres, ProductManifold, tangent_basis

    ref = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    spheres = BoneSpheres(ref, tangent_basis(ref), np.eye(6))
    flat = ProductManifold([spheres])
    rng = np.random.default_rng(seed)
    k = len(PEER_WEIGHTS)
    mus = spheres.exp(rng.normal(scale=0.6, size=(k, 6)), np.broadcast_to(ref, (k, 3, 3))).reshape(k, 9)
    a = rng.normal(scale=0.08, size=(k, 6, 6))
    chol = np.linalg.cholesky(a @ np.swapaxes(a, 1, 2) + 0.01 * np.eye(6))
    lab = rng.choice(k, size=n, p=PEER_WEIGHTS)
    v = np.einsum("nij,nj->ni", chol[lab], rng.standard_normal((n, 6)))
    X = np.empty((n, 9))
    for c in range(k):
        i = lab == c
        X[i] = flat.exp(v[i], mus[c][None])
    return X, spheres, mus, chol @ np.swapaxes(chol, 1, 2)


def peer_truth_loglik(X: np.ndarray, spheres, mus: np.ndarray, covs: np.ndarray) -> float:
    """Log-likelihood of the generating mixture of :func:`peer_points` at ``X``: the
    tangent-Gaussian density of the mixture itself (``log sum_k w_k N(log_{mu_k} x; 0,
    Sigma_k)``), the convention of :meth:`priors.gfmm.GeodesicMixture.score_samples`, so a
    fit that found the clusters scores at least this on its own training points (by about
    half its parameter count, the maximum-likelihood gain)."""
    from priors.manifold import ProductManifold

    flat = ProductManifold([spheres])
    comp = []
    for w, mu, cov in zip(PEER_WEIGHTS, mus, covs):
        v = flat.log(X, np.broadcast_to(mu, X.shape))
        _, logdet = np.linalg.slogdet(cov)
        maha = np.einsum("ni,ij,nj->n", v, np.linalg.inv(cov), v)
        comp.append(np.log(w) - 0.5 * (maha + logdet + v.shape[1] * np.log(2.0 * np.pi)))
    return float(np.logaddexp.reduce(np.stack(comp, 1), axis=1).sum())


def one_peer(n: int, k0: int) -> dict:
    from priors.gfmm import GeodesicMixture

    X, spheres, mus, covs = peer_points(n)
    t, c = time.perf_counter(), time.process_time()
    g = GeodesicMixture(spheres, max_components=k0, random_state=0, verbose=1).fit(X)
    cpu, sec = time.process_time() - c, time.perf_counter() - t
    # recovered: one fitted mean within 0.1 rad of every true mean
    d = spheres.dist(g.means_.reshape(-1, 1, 3, 3), mus.reshape(1, -1, 3, 3))
    found = g.n_components_ == len(mus) and bool(np.all(d.min(axis=0) < 0.1))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"n": n, "k0": k0, "seconds": sec, "cpu_seconds": cpu, "peak_rss_mb": rss,
            "n_components": g.n_components_, "rounds": len(g.history_), "em_iterations": g.n_iter_,
            "mean_loglik": g.log_likelihood_ / n, "loglik": g.log_likelihood_, "recovered": found,
            "truth_loglik": peer_truth_loglik(X, spheres, mus, covs)}


def one(n: int, k0: int, pairs: str | None) -> dict:
    from priors.gfmm import GeodesicMixture
    from tracker.body import fitted_pose_manifold

    if pairs:
        d = np.load(pairs)
        rng = np.random.default_rng(0)
        idx = np.sort(rng.choice(len(d["poses"]), n, replace=False))
        x, y = d["poses"][idx], d["next_poses"][idx]
        pm = fitted_pose_manifold(d["poses"])
        joint, groups = joint_manifold(pm)
        X = joint.join([x, VELOCITY_SCALE * pm.log(y, x)])
    else:
        X, joint, groups = synthetic_pairs(n)
    t, c = time.perf_counter(), time.process_time()
    g = GeodesicMixture(joint, max_components=k0, covariance="block", groups=groups,
                        random_state=0, verbose=1).fit(X)
    cpu, sec = time.process_time() - c, time.perf_counter() - t
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"n": n, "k0": k0, "seconds": sec, "cpu_seconds": cpu, "peak_rss_mb": rss,
            "n_components": g.n_components_, "rounds": len(g.history_), "em_iterations": g.n_iter_,
            "mean_loglik": g.log_likelihood_ / n, "loglik": g.log_likelihood_}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[5000, 10000, 20000])
    ap.add_argument("--k0", type=int, default=50)
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--fps", type=float, default=30.0,
                    help="working rate of the corpus (30 Hz: about 23,700 pairs; 60 Hz about twice that)")
    ap.add_argument("--synthetic", action="store_true")
    ap.add_argument("--peer", action="store_true",
                    help="4 clusters on (S^2)^3 (peer_points), the mixture's default settings")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--pairs", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(one_peer(a.one, a.k0) if a.peer else one(a.one, a.k0, a.pairs)))
        return
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    with tempfile.TemporaryDirectory() as tmp:
        extra: list[str] = ["--peer"] if a.peer else []
        ns = a.n
        if a.peer:
            print("4 tangent Gaussians on (S^2)^3, full covariances, seed 0")
        elif not a.synthetic:
            data = a.data or Path(os.environ.get("KINETRACK_DATA", ROOT / ".." / "shared" / "data" / "mocap"))
            if not data.is_dir():
                raise SystemExit(f"{data}: no motion capture folder (pass --data or --synthetic)")
            path = Path(tmp) / "pairs.npz"
            total = real_pairs(data, path, a.fps)
            print(f"{total} pose pairs at {a.fps:g} Hz from {data.resolve()}")
            if any(n > total for n in ns):
                print(f"(N above {total} skipped)")
            ns = [n for n in ns if n <= total]
            extra = ["--pairs", str(path)]
        print(f"{'N':>7} {'K0':>4} {'K':>4} {'rounds':>6} {'EM it':>6} {'CPU s':>8} {'wall s':>8} "
              f"{'peak MB':>8} {'loglik':>11} {'loglik/pt':>10}" + ("  recovered    truth" if a.peer else ""))
        rows = []
        for n in ns:
            out = subprocess.run([sys.executable, __file__, "--one", str(n), "--k0", str(a.k0), *extra],
                                 env=env, capture_output=True, text=True)
            if out.returncode:
                sys.stderr.write(out.stderr)
                raise SystemExit(out.returncode)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(r)
            print(f"{r['n']:>7} {r['k0']:>4} {r['n_components']:>4} {r['rounds']:>6} "
                  f"{r['em_iterations']:>6} {r['cpu_seconds']:>8.1f} {r['seconds']:>8.1f} "
                  f"{r['peak_rss_mb']:>8.0f} {r['loglik']:>11.1f} {r['mean_loglik']:>10.3f}"
                  + (f"  {'yes' if r['recovered'] else 'no':>9} {r['truth_loglik']:>8.1f}" if a.peer else ""),
                  flush=True)
        if len(rows) > 1:
            ln, lt = np.log([r["n"] for r in rows]), np.log([r["cpu_seconds"] for r in rows])
            print(f"scaling exponent (CPU ~ N^a over N = {', '.join(str(r['n']) for r in rows)}): "
                  f"a = {np.polyfit(ln, lt, 1)[0]:.2f}")


if __name__ == "__main__":
    main()
