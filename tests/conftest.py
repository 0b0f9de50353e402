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
