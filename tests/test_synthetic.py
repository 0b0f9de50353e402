"""The procedural motion generator: determinism, body-model consistency, plausibility."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tracker import body

from tracker.data import synthetic
from tracker.data.synthetic import ACTIONS, generate, generate_motion, make_corpus, make_subject

FPS = 30.0
SECONDS = 6.0
SUBJECTS = (0, 1, 2, 3)
J = body.JOINT_INDEX
B = body.BONE_INDEX


@pytest.fixture(scope="module")
def subjects():
    return {i: make_subject(i) for i in SUBJECTS}


@pytest.fixture(scope="module")
def motions(subjects):
    """(subject index, action) -> (subject, SyntheticMotion, positions (T, 15, 3))."""
    out = {}
    for i, s in subjects.items():
        for a in ACTIONS:
            m = generate_motion(s, a, SECONDS, FPS)
            out[i, a] = (s, m, body.compose(m.rotation, m.translation, m.directions, m.lengths))
    return out


def angle(u, v):
    return np.degrees(np.arccos(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0)))


def heading(rotation):
    """Unwrapped heading (radians) of the body frame's forward axis about world Y."""
    fwd = rotation[:, :, 0]
    return np.unwrap(np.arctan2(-fwd[:, 2], fwd[:, 0]))


def foot_height(positions, subject):
    """Ankle heights above their standing height, ``(T, 2)`` metres (0 = foot flat)."""
    return positions[:, [J["lankle"], J["rankle"]], 1] - subject.ankle_height


# -- subjects -------------------------------------------------------------------------


def test_subjects_are_seeded_and_differ():
    a, b, c = make_subject(7), make_subject(7), make_subject(8)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    style = [{k: v for k, v in vars(x).items() if k != "lengths"} for x in (a, b)]
    assert style[0] == style[1]
    assert np.abs(a.lengths - c.lengths).max() > 0.005
    assert a.name == "synth_07" and a.seed == 7
    g1, g2 = make_subject(np.random.default_rng(3)), make_subject(np.random.default_rng(3))
    np.testing.assert_array_equal(g1.lengths, g2.lengths)


def test_subject_skeletons_are_adult_and_symmetric():
    statures = []
    for seed in range(40):
        s = make_subject(seed)
        statures.append(s.stature)
        assert 1.5 <= s.stature <= 1.95
        assert s.lengths.shape == (body.N_BONES,) and np.all(s.lengths > 0)
        assert s.lengths[B["lhip"]] == s.lengths[B["rhip"]]
        for left, right in (("lthigh", "rthigh"), ("lshin", "rshin"), ("lupperarm", "rupperarm"),
                            ("lforearm", "rforearm"), ("lclavicle", "rclavicle")):
            assert abs(s.lengths[B[left]] / s.lengths[B[right]] - 1) < 0.03
        # the leg (hip joint to sole) is about half the stature
        assert 0.45 < s.leg_length / s.stature < 0.6
    assert np.ptp(statures) > 0.15   # the seeds span a range of heights


# -- corpus and determinism -------------------------------------------------------------


def test_corpus_is_deterministic_named_and_shaped():
    a = make_corpus(n_subjects=2, seconds=2.0, seed=5)
    b = make_corpus(n_subjects=2, seconds=2.0, seed=5)
    c = make_corpus(n_subjects=2, seconds=2.0, seed=6)
    assert len(a) == 2 * len(ACTIONS)
    assert [s.name for s in a] == [f"synth_{i:02d}_{act}" for i in range(2) for act in ACTIONS]
    assert [s.subject for s in a] == [f"synth_{i:02d}" for i in range(2) for _ in ACTIONS]
    assert [s.action for s in a] == list(ACTIONS) * 2
    for x, y, z in zip(a, b, c):
        assert x.positions.shape == (60, body.N_JOINTS, 3)
        assert x.fps == FPS and x.source == "synthetic"
        assert np.all(np.isfinite(x.positions))
        np.testing.assert_array_equal(x.positions, y.positions)
        assert np.abs(x.positions - z.positions).max() > 0.05


def test_sub_corpus_agrees_with_full_corpus():
    full = make_corpus(n_subjects=2, seconds=2.0, seed=1)
    runs = make_corpus(n_subjects=2, actions=("run",), seconds=2.0, seed=1)
    for r in runs:
        match = [s for s in full if s.name == r.name]
        np.testing.assert_array_equal(match[0].positions, r.positions)


def test_generate_default_stream_and_explicit_rng(subjects):
    s = subjects[0]
    p1 = generate(s, "walk", 2.0).positions
    p2 = generate(s, "walk", 2.0).positions
    np.testing.assert_array_equal(p1, p2)
    q1 = generate(s, "walk", 2.0, rng=np.random.default_rng(1)).positions
    q2 = generate(s, "walk", 2.0, rng=np.random.default_rng(2)).positions
    assert np.abs(q1 - q2).max() > 0.05
    np.testing.assert_array_equal(q1, generate(s, "walk", 2.0, rng=1).positions)
    assert generate(s, "jump", 1.5, fps=120.0).positions.shape == (180, body.N_JOINTS, 3)


def test_returns_the_project_sequence_type(subjects):
    io = pytest.importorskip("tracker.data.io")
    seq = generate(subjects[0], "wave", 1.0)
    assert isinstance(seq, io.Sequence)
    fields = {f.name for f in dataclasses.fields(synthetic.SyntheticSequence)}
    assert fields <= {f.name for f in dataclasses.fields(io.Sequence)}


@pytest.mark.parametrize("kwargs, word", [
    ({"action": "moonwalk"}, "action"),
    ({"seconds": 0.0}, "seconds"),
    ({"seconds": float("nan")}, "seconds"),
    ({"fps": -30.0}, "fps"),
    ({"seconds": 0.01}, "frames"),
    ({"rng": "seven"}, "rng"),
])
def test_bad_arguments_are_refused(subjects, kwargs, word):
    args = {"action": "walk", "seconds": 1.0, "fps": 30.0} | kwargs
    with pytest.raises(ValueError, match=word):
        generate(subjects[0], **args)


@pytest.mark.parametrize("kwargs, word", [
    ({"n_subjects": 0}, "n_subjects"), ({"actions": ("walk", "fly")}, "action"),
    ({"seed": -1}, "seed"), ({"seconds": -1.0}, "seconds")])
def test_bad_corpus_arguments_are_refused(kwargs, word):
    with pytest.raises(ValueError, match=word):
        make_corpus(**kwargs)


# -- the body model -------------------------------------------------------------------


def test_decompose_returns_the_generated_root_and_directions(motions):
    for (i, a), (s, m, p) in motions.items():
        assert np.all(np.isfinite(p)), (i, a)
        d = body.decompose(p, f"{i} {a}")
        np.testing.assert_allclose(d.rotation, m.rotation, atol=1e-9, err_msg=f"{i} {a}")
        np.testing.assert_allclose(d.translation, m.translation, atol=1e-9, err_msg=f"{i} {a}")
        np.testing.assert_allclose(d.directions, m.directions, atol=1e-9, err_msg=f"{i} {a}")
        np.testing.assert_allclose(body.compose(d.rotation, d.translation, d.directions,
                                                d.lengths), p, atol=1e-9)
        # root rotations are proper rotations
        eye = np.einsum("tji,tjk->tik", m.rotation, m.rotation)
        np.testing.assert_allclose(eye, np.broadcast_to(np.eye(3), eye.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(m.rotation), 1.0, atol=1e-12)


def test_bone_lengths_constant_within_and_different_between_subjects(motions, subjects):
    for (i, a), (s, m, p) in motions.items():
        lengths = body.decompose(p).lengths
        assert np.ptp(lengths, axis=0).max() < 1e-9, (i, a)
        np.testing.assert_allclose(lengths[0], s.lengths, rtol=1e-9)
    per_subject = np.array([subjects[i].lengths for i in SUBJECTS])
    gaps = [np.abs(per_subject[i] - per_subject[j]).max()
            for i in range(len(SUBJECTS)) for j in range(i)]
    assert min(gaps) > 0.005


def test_synthetic_poses_admit_tangent_frames(motions):
    dirs = np.concatenate([m.directions for _, m, _ in motions.values()])
    manifold = body.fitted_pose_manifold(dirs)
    manifold.check_frames(dirs)   # raises if a pose visits a frame's antipode


# -- joint ranges and smoothness ---------------------------------------------------------


def test_knees_and_elbows_stay_in_range(motions):
    for (i, a), (s, m, p) in motions.items():
        d = m.directions
        for side in "lr":
            knee = angle(d[:, B[f"{side}thigh"]], d[:, B[f"{side}shin"]])
            elbow = angle(d[:, B[f"{side}upperarm"]], d[:, B[f"{side}forearm"]])
            assert 0.0 <= knee.min() and knee.max() <= 150.0, (i, a, side)
            assert 0.0 <= elbow.min() and elbow.max() <= 160.0, (i, a, side)


def test_knees_bend_backwards_and_elbows_forwards_in_gaits(motions):
    right = np.array([0.0, 0.0, 1.0])        # the body frame's lateral axis
    for (i, a), (s, m, p) in motions.items():
        d = m.directions
        for side in "lr":
            # thigh x shin is minus sin(flexion) times the knee's hinge axis, which is
            # the lateral axis turned by the (small) hip abduction: the shin swings back
            knee = np.cross(d[:, B[f"{side}thigh"]], d[:, B[f"{side}shin"]]) @ right
            assert knee.max() < 1e-9, (i, a, side)
            if a in ("walk", "run", "turn"):
                # with the arm hanging, the elbow bends the forearm forwards
                elbow = np.cross(d[:, B[f"{side}upperarm"]], d[:, B[f"{side}forearm"]]) @ right
                assert elbow.min() > -1e-9, (i, a, side)
        # a real flexion takes place in the gaits and the jump
        if a in ("walk", "run", "jump", "turn"):
            assert angle(d[:, B["lthigh"]], d[:, B["lshin"]]).max() > 50.0, (i, a)


def test_motion_is_smooth(motions):
    for (i, a), (s, m, p) in motions.items():
        speed = np.linalg.norm(np.diff(p, axis=0), axis=-1) * FPS
        assert speed.max() < 15.0, (i, a, speed.max())                # m/s
        omega = np.radians(angle(m.directions[1:], m.directions[:-1])) * FPS
        assert omega.max() < 25.0, (i, a, omega.max())                # rad/s
        # no frame-to-frame jumps: accelerations stay below 20 g
        acc = np.linalg.norm(np.diff(p, 2, axis=0), axis=-1) * FPS ** 2
        assert acc.max() < 200.0, (i, a, acc.max())


def test_motion_is_smooth_at_a_high_frame_rate(subjects):
    # sampled ten times finer, per-frame steps shrink about tenfold: nothing jumps
    for a in ACTIONS:
        m = generate_motion(subjects[1], a, 3.0, fps=300.0)
        p = body.compose(m.rotation, m.translation, m.directions, m.lengths)
        speed = np.linalg.norm(np.diff(p, axis=0), axis=-1) * 300.0
        assert speed.max() < 15.0, (a, speed.max())


# -- the ground ------------------------------------------------------------------------


def test_feet_stay_on_the_ground_when_walking(motions):
    for (i, a), (s, m, p) in motions.items():
        h = foot_height(p, s)
        assert h.min() > -0.005, (i, a, h.min())                  # never below the floor
        assert abs(h.min()) < 0.02, (i, a)                        # and it is reached
        if a in ("walk", "turn", "wave", "circles"):
            # some foot is always (nearly) on the ground: no flight
            assert h.min(axis=1).max() < 0.06, (i, a, h.min(axis=1).max())


def test_planted_feet_do_not_slide(motions):
    for (i, a), (s, m, p) in motions.items():
        ankles = p[:, [J["lankle"], J["rankle"]]]
        h = foot_height(p, s)
        flat = (h[1:-1] < 0.002) & (h[2:] < 0.002) & (h[:-2] < 0.002)
        v = np.linalg.norm(np.gradient(ankles[..., [0, 2]], axis=0), axis=-1)[1:-1] * FPS
        assert flat.mean() > 0.05, (i, a)
        assert np.percentile(v[flat], 95) < 0.05, (i, a)         # m/s
        assert v[flat].max() < 0.2, (i, a)


# -- the actions differ ------------------------------------------------------------------


def ground_speed(p):
    return np.linalg.norm(np.diff(p[:, J["pelvis"], [0, 2]], axis=0), axis=-1).mean() * FPS


def test_walk_and_run_speeds(motions):
    for i in SUBJECTS:
        walk = ground_speed(motions[i, "walk"][2])
        run = ground_speed(motions[i, "run"][2])
        assert 0.8 < walk < 1.9, (i, walk)
        assert 2.0 < run < 5.0, (i, run)
        assert run > 1.6 * walk
        for a in ("wave", "circles"):
            assert ground_speed(motions[i, a][2]) < 0.2, (i, a)


def test_gaits_move_along_the_body_frames_forward_axis(motions):
    for i in SUBJECTS:
        for a in ("walk", "run", "turn"):
            _, m, p = motions[i, a]
            v = np.diff(p[:, J["pelvis"]], axis=0)[:, [0, 2]]
            fwd = m.rotation[:-1, :, 0][:, [0, 2]]
            cos = np.sum(v * fwd, axis=1) / (np.linalg.norm(v, axis=1) * np.linalg.norm(fwd, axis=1))
            assert np.median(cos) > 0.95, (i, a)


def test_running_has_flight_and_walking_does_not(motions):
    for i in SUBJECTS:
        s, _, run = motions[i, "run"]
        _, _, walk = motions[i, "walk"]
        assert (foot_height(run, s).min(axis=1) > 0.01).mean() > 0.05
        assert (foot_height(walk, s).min(axis=1) > 0.06).mean() == 0.0


def test_jumps_leave_the_ground(motions):
    for i in SUBJECTS:
        s, _, p = motions[i, "jump"]
        both_up = foot_height(p, s).min(axis=1) > 0.05
        assert both_up.sum() >= 3, i                              # a flight phase
        pelvis = p[:, J["pelvis"], 1]
        standing = np.median(motions[i, "wave"][2][:, J["pelvis"], 1])
        assert pelvis.max() > standing + 0.08                     # up in the air
        assert pelvis.min() < standing - 0.1                      # after a crouch


def test_turns_change_heading(motions):
    for i in SUBJECTS:
        turn = heading(motions[i, "turn"][1].rotation)
        walk = heading(motions[i, "walk"][1].rotation)
        assert np.degrees(abs(turn[-1] - turn[0])) > 90.0, i
        assert np.degrees(np.ptp(walk)) < 0.5 * np.degrees(abs(turn[-1] - turn[0])), i


def test_arm_actions_raise_the_arms(motions):
    for i in SUBJECTS:
        for a in ACTIONS:
            _, _, p = motions[i, a]
            wrists = p[:, [J["lwrist"], J["rwrist"]], 1]
            above = (wrists.max(axis=1) > p[:, J["head"], 1]).mean()
            if a == "wave":
                assert above > 0.2, (i, a)
            elif a in ("walk", "run", "turn"):
                assert above == 0.0, (i, a)
        d = motions[i, "circles"][1].directions
        # both upper arms near the horizontal at once (elevation above 60 deg)
        lifted = (d[:, [B["lupperarm"], B["rupperarm"]], 1] > -0.5).all(axis=1)
        assert lifted.mean() > 0.2, i


def test_standing_height_matches_stature(motions):
    for i in SUBJECTS:
        s, _, p = motions[i, "wave"]
        ratio = np.median(p[:, J["head"], 1]) / s.stature
        assert 0.85 < ratio < 0.95, (i, ratio)
