"""Fit time of the limb prior against scikit-learn's per-bone mixtures, on the same pairs.

The limb prior is :class:`priors.factored.FactoredGFMM` with the settings of ``kinetrack
fit --prior limbs`` (``tracker.presets.LIMB_PARAMS``: one geodesic mixture per limb, K0 = 30,
full covariances, Ledoit-Wolf, floor 1e-4, EM tolerance 1e-5); scikit-learn's is
:class:`priors.tangent_gmm.TangentGMMPrior` as ``kinetrack fit --prior sklearn`` builds it
(one ``GaussianMixture`` per bone, K = 20).  Both are fitted, one after the other in one
process, on the pose pairs of the recordings chosen (default: the whole shared corpus at
30 Hz, about 24,000 pairs), with the same seed.  ``--priors`` adds ``factored`` (one
geodesic mixture per bone, ``tracker.presets.FACTORED_PARAMS``).

Times are CPU seconds of the fit (``time.process_time``, all threads: the machine is
shared, and CPU time does not count the waits for other jobs) and wall seconds; the last
line gives the limb prior's CPU time over scikit-learn's.  Both fits run with their
thread pools (BLAS, OpenMP) held to one thread (``threadpoolctl``), so that CPU time
counts work rather than threads spinning while another job holds the other core
(scikit-learn's per-bone mixtures on the whole corpus: 115 s of CPU time with its
default threads beside another job, 20 s on one thread); ``--all-threads`` leaves the
pools alone.

    python benchmarks/fit_speed.py                              # whole corpus, 30 Hz
    python benchmarks/fit_speed.py --subjects cmu_05 hdm05_bd   # the recordings of some subjects
    python benchmarks/fit_speed.py --priors limbs sklearn factored
"""
from __future__ import annotations

import argparse
import time
import warnings

from _common import corpus_root


def make(kind: str, fps: float, seed: int):
    from tracker import body
    from tracker.presets import FACTORED_PARAMS, LIMB_PARAMS

    if kind in ("limbs", "factored"):
        from priors.factored import FactoredGFMM

        params = LIMB_PARAMS if kind == "limbs" else FACTORED_PARAMS
        return FactoredGFMM(body.fitted_pose_manifold, random_state=seed, fps=fps, **params)
    from priors.tangent_gmm import TangentGMMPrior

    return TangentGMMPrior(body.fitted_pose_manifold, n_components=20, structure="bone", random_state=seed,
                           fps=fps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", nargs="+", help="recordings of these subjects only (default: all)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--priors", nargs="+", default=["limbs", "sklearn"],
                    choices=["limbs", "sklearn", "factored"])
    ap.add_argument("--all-threads", action="store_true", help="leave BLAS and OpenMP thread pools alone")
    a = ap.parse_args()
    from threadpoolctl import threadpool_limits

    from tracker.data.dataset import pose_pairs, prepare
    from tracker.data.io import load_corpus

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # truncated last frames are reported by the loader
        seqs = load_corpus(corpus_root(), a.subjects)
    pairs = pose_pairs([prepare(s, a.fps) for s in seqs])
    subjects = sorted({s.subject for s in seqs})
    print(f"{len(pairs.poses)} pose pairs at {a.fps:g} Hz from {len(seqs)} recordings of "
          f"{', '.join(subjects)}", flush=True)
    print(f"{'prior':<10} {'K':>5} {'CPU s':>8} {'wall s':>8}")
    cpu = {}
    for kind in a.priors:
        prior = make(kind, a.fps, a.seed)
        t, c = time.perf_counter(), time.process_time()
        with warnings.catch_warnings(), threadpool_limits(None if a.all_threads else 1):
            warnings.simplefilter("ignore")  # scikit-learn's and EM's convergence notes
            prior.fit(pairs.poses, pairs.next_poses)
        cpu[kind], wall = time.process_time() - c, time.perf_counter() - t
        print(f"{kind:<10} {prior.n_components_:>5} {cpu[kind]:>8.1f} {wall:>8.1f}", flush=True)
    if "limbs" in cpu and "sklearn" in cpu:
        print(f"limb prior / scikit-learn per bone, CPU: {cpu['limbs'] / cpu['sklearn']:.2f}x")


if __name__ == "__main__":
    main()
