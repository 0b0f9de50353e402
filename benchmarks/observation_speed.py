"""Speed of the observation model: the keypoint likelihood and the camera projection.

Run::

    python benchmarks/observation_speed.py [--particles 1000] [--repeats 200]

Prints, for 4 cameras x 15 joints:

* ``KeypointLikelihood.log_likelihood`` per call (single and double precision, with and
  without detection confidences) against the target of 2 ms for 1,000 particles;
* the numpy projection of the rig against ``cv2.projectPoints`` (one call per camera):
  time and the largest disagreement in pixels.

Timings are the minimum, median and 90th percentile of ``--repeats`` calls; the machine
is shared, so the minimum is the figure of the code and the tail that of the machine.

``OPENBLAS_CORETYPE`` is removed from this process's environment before numpy is imported
(it slows numpy on this machine); the script says so when it does.  Tests and CI leave it
alone.
"""
from __future__ import annotations

import os

# OpenBLAS reads it when numpy loads it, so it must go before the first numpy import.
_REMOVED_CORETYPE = os.environ.pop("OPENBLAS_CORETYPE", None)

import argparse  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from observations.camera import CameraRig  # noqa: E402
from observations.keypoints import DetectorNoise, KeypointLikelihood, simulate  # noqa: E402

POSE = np.array([
    [0.00, 0.95, 0.00], [0.10, 0.95, 0.00], [0.11, 0.52, 0.03], [0.12, 0.08, -0.02],
    [-0.10, 0.95, 0.00], [-0.11, 0.52, 0.03], [-0.12, 0.08, -0.02], [0.00, 1.45, 0.00],
    [0.00, 1.70, 0.02], [0.18, 1.43, 0.00], [0.22, 1.15, 0.02], [0.24, 0.90, 0.08],
    [-0.18, 1.43, 0.00], [-0.22, 1.15, 0.02], [-0.24, 0.90, 0.08],
])


def timings(fn, repeats: int) -> np.ndarray:
    """Seconds per call of ``fn`` over ``repeats`` calls (after two warm-up calls)."""
    fn()
    fn()
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def fmt(t: np.ndarray) -> str:
    ms = np.percentile(t, [0, 50, 90]) * 1e3
    return f"min {ms[0]:7.3f} ms   median {ms[1]:7.3f} ms   p90 {ms[2]:7.3f} ms"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args(argv)

    removed = _REMOVED_CORETYPE
    print("OPENBLAS_CORETYPE:", f"unset for this process (was {removed!r})" if removed else "not set")
    print(f"numpy {np.__version__}, OpenCV {cv2.__version__}, load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} cores")

    rng = np.random.default_rng(0)
    rig = CameraRig.default(4)
    noise = DetectorNoise()
    kp = simulate(POSE[None], rig, noise, rng)
    uv, vis, _ = kp.frame(0)
    N = args.particles
    joints = POSE + rng.normal(0, 0.05, (N, 15, 3))
    conf = rng.uniform(0.3, 1.0, vis.shape)

    print(f"\nKeypointLikelihood.log_likelihood: {N} particles x 15 joints x {len(rig)} cameras "
          f"(target <= 2 ms for 1000)")
    for dtype in ("float32", "float64"):
        lik = KeypointLikelihood.from_noise(rig, noise, dtype=dtype)
        print(f"  {dtype}              {fmt(timings(lambda: lik.log_likelihood(joints, uv, vis), args.repeats))}")
        print(f"  {dtype} + confidence {fmt(timings(lambda: lik.log_likelihood(joints, uv, vis, conf), args.repeats))}")
    lik32 = KeypointLikelihood.from_noise(rig, noise, dtype="float32")
    lik64 = KeypointLikelihood.from_noise(rig, noise, dtype="float64")
    diff = np.abs(lik32.log_likelihood(joints, uv, vis) - lik64.log_likelihood(joints, uv, vis))
    print(f"  float32 vs float64: max |difference| {diff.max():.2e} nats "
          f"(log-likelihoods around {np.median(lik64.log_likelihood(joints, uv, vis)):.0f})")
    for n in (100, 10_000):
        many = POSE + rng.normal(0, 0.05, (n, 15, 3))
        print(f"  float32, {n:6d} particles {fmt(timings(lambda: lik32.log_likelihood(many, uv, vis), max(20, args.repeats // 10)))}")

    points = joints.reshape(-1, 3)
    print(f"\nProjection of {points.shape[0]} points into {len(rig)} cameras")
    t_np = timings(lambda: rig.project(points), args.repeats // 2)
    cv_params = [cam.opencv() for cam in rig]

    def project_cv():
        return [cv2.projectPoints(points, *p)[0] for p in cv_params]

    t_cv = timings(project_cv, args.repeats // 2)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    t_cv1 = timings(project_cv, args.repeats // 2)
    cv2.setNumThreads(threads)
    X, Y, Z = np.ascontiguousarray(points.T, dtype=np.float32)
    t_hot = timings(lambda: rig._project_planes(X, Y, Z, reuse=True), args.repeats // 2)
    ours = rig.project(points)
    ref = np.stack([r.reshape(-1, 2) for r in project_cv()])
    print(f"  numpy float64 (CameraRig.project)   {fmt(t_np)}")
    print(f"  numpy float32 (likelihood hot path) {fmt(t_hot)}")
    print(f"  cv2.projectPoints x {len(rig)} ({threads} threads) {fmt(t_cv)}")
    print(f"  cv2.projectPoints x {len(rig)} (1 thread)  {fmt(t_cv1)}")
    best_cv = min(np.median(t_cv), np.median(t_cv1))
    print(f"  speed-up of numpy float64 over the faster OpenCV setting (medians): {best_cv / np.median(t_np):.1f}x")
    print(f"  max |numpy - OpenCV| = {np.abs(ours - ref).max():.2e} px "
          f"(distortion k1 = {', '.join(f'{c.dist[0]:.3f}' for c in rig)})")


if __name__ == "__main__":
    main()
