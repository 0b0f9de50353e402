"""What the benchmark scripts share: the corpus location and the BLAS switch."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def corpus_root() -> Path:
    """The shared corpus (``$KINETRACK_DATA`` or ``../shared/data/mocap``); exit if absent."""
    from tracker.data.io import default_data_root

    root = default_data_root()
    if root is None or not root.is_dir():
        sys.exit(f"no corpus at {root or ROOT.parent / 'shared' / 'data' / 'mocap'} (set KINETRACK_DATA)")
    return root


def reexec_without_coretype(script: str) -> None:
    """Run ``script`` again with ``OPENBLAS_CORETYPE`` and ``OPENBLAS_L2_SIZE`` unset (and
    say so), dropping ``--fast-blas`` from its arguments; return if neither is set."""
    if "OPENBLAS_CORETYPE" not in os.environ and "OPENBLAS_L2_SIZE" not in os.environ:
        return
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    print("re-running with OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset", flush=True)
    argv = [a for a in sys.argv[1:] if a != "--fast-blas"]
    os.execve(sys.executable, [sys.executable, script] + argv, env)


def held_out_fold(subjects: str, train_subjects, fps: float = 30.0):
    """The recordings of a fold: ``(seqs, train, tests)``, every corpus recording, the
    training subjects' recordings prepared at ``fps``, and the first recording of each
    held-out subject of the comma list ``subjects`` prepared at ``fps``; exit naming a
    subject with no recording or one that is also trained on."""
    from tracker.data.dataset import prepare, select_subjects
    from tracker.data.io import load_corpus

    seqs = load_corpus(corpus_root())
    train = [prepare(s, fps) for s in select_subjects(seqs, list(train_subjects))]
    tests = []
    for subject in subjects.split(","):
        first = next((s for s in seqs if s.subject == subject), None)
        if first is None:
            sys.exit(f"--subjects: no recording of {subject} in the corpus")
        if subject in train_subjects:
            sys.exit(f"--subjects: {subject} is a training subject")
        tests.append(prepare(first, fps))
    return seqs, train, tests


def multi_camera_scenarios(text: str) -> list[str]:
    """``--scenarios``: a comma list of the scenarios with two cameras or more; exit naming a bad one."""
    from tracker.data.simulation import SCENARIOS

    scenarios = text.split(",")
    for sc in scenarios:
        if sc not in SCENARIOS or SCENARIOS[sc].cameras < 2:
            sys.exit(f"--scenarios: {sc!r} is not one of "
                     f"{', '.join(k for k, v in SCENARIOS.items() if v.cameras > 1)}")
    return scenarios


def add_run_options(ap, test=("cmu_135",), recordings: int = 6, seeds: int = 1) -> None:
    """The options of :func:`simulated_runs` on ``ap``: ``--test`` subjects, their first
    ``--recordings``, ``--frames``, ``--seeds`` and the ``--scenarios`` (two cameras or more)."""
    ap.add_argument("--test", nargs="+", default=list(test))
    ap.add_argument("--recordings", type=int, default=recordings)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", type=int, default=seeds)
    ap.add_argument("--scenarios", default="multiview,occluded,twoview")


def simulated_runs(seqs, subjects, recordings: int, scenarios, seeds: int, frames: int | None, fps: float = 30.0):
    """The detections every command simulates, run by run: for each subject of
    ``subjects``, each scenario, each of its first ``recordings`` recordings and seeds
    ``0 .. seeds - 1``, ``(scenario, prepared recording, seed, keypoints, rig, noise,
    truth)``, ``frames`` frames (None: all); exit naming a subject with no recording."""
    from tracker.data.dataset import prepare
    from tracker.data.simulation import SCENARIOS, simulated_detections

    for subject in subjects:
        recs = [s for s in seqs if s.subject == subject][:recordings]
        if not recs:
            sys.exit(f"--test {subject}: no such subject in the corpus")
        for sc in scenarios:
            for rec in recs:
                test = prepare(rec, fps)
                for seed in range(seeds):
                    prep, kp, rig, noise = simulated_detections(test, SCENARIOS[sc], seed, frames)
                    yield sc, test, seed, kp, rig, noise, prep.positions[: kp.n_frames]
