"""Fixtures shared by several test modules."""
import numpy as np
import pytest


@pytest.fixture(scope="session")
def walk_and_wave():
    """Two procedural recordings of one subject (walk, wave; 4 s at 30 Hz), prepared."""
    from tracker.data.dataset import prepare
    from tracker.data.synthetic import generate, make_subject

    subj = make_subject(4)
    return [prepare(generate(subj, a, 4.0, 30.0, np.random.default_rng(i)), None)
            for i, a in enumerate(["walk", "wave"])]


@pytest.fixture(scope="module")
def rig():
    """The simulation's four-camera rig (:func:`tracker.data.simulation.capture_rig`);
    modules that track through another rig define their own."""
    from tracker.data.simulation import capture_rig

    return capture_rig(4)


@pytest.fixture(scope="module")
def walk(walk_and_wave):
    """The procedural walk of :func:`walk_and_wave`, centred in the capture volume."""
    from tracker.data.simulation import centred

    return centred(walk_and_wave[0])


class FlatLikelihood:
    """A likelihood that says nothing: every log-likelihood and keypoint term is zero."""

    def log_likelihood(self, joints, uv, visible, confidence=None, temperature=1.0):
        return np.zeros(len(joints))

    def per_keypoint(self, joints, uv, visible, confidence=None, select=None):
        return np.zeros((len(joints), len(uv), 15 if select is None else len(select)))


@pytest.fixture(scope="session")
def flat_likelihood():
    """:class:`FlatLikelihood`: under it a proposal's weighted particles must give the model's distribution."""
    return FlatLikelihood()


@pytest.fixture(scope="module")
def local_prior(walk_and_wave):
    """Per-bone diffusion fitted on :func:`walk_and_wave`."""
    from priors.diffusion import LocalDiffusion
    from tracker import body
    from tracker.data.dataset import pose_pairs

    pairs = pose_pairs(walk_and_wave)
    return LocalDiffusion(body.fitted_pose_manifold).fit(pairs.poses, pairs.next_poses)
