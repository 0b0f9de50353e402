"""The body model: decomposition, forward kinematics, invariances and the pose manifold."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tracker import body
from priors.manifold import normalize


def random_bodies(rng, t=20):
    """Joint positions from random directions near a rest pose (pelvis = hip centre)."""
    m = body.pose_manifold()
    base = np.broadcast_to(m.reference, (t, body.N_BONES, 3))
    dirs = m.exp(0.4 * rng.normal(size=(t, m.dim)), base)
    lengths = np.array([0.1, 0.45, 0.42, 0.1, 0.45, 0.42, 0.5, 0.25, 0.18, 0.3, 0.27, 0.18, 0.3, 0.27])
    rot = Rotation.random(t, random_state=rng.integers(1 << 31)).as_matrix()
    trans = rng.normal(size=(t, 3))
    return body.compose(rot, trans, dirs, lengths), (rot, trans, dirs, lengths)


def test_joint_and_bone_tables_are_consistent():
    assert body.N_JOINTS == 15 and body.N_BONES == 14
    assert all(p < i for i, p in enumerate(body.PARENTS) if p >= 0)
    assert body.PARENTS[body.JOINT_INDEX["lwrist"]] == body.JOINT_INDEX["lelbow"]
    assert body.BONE_KINDS.count("s2") == 11


def test_decompose_inverts_compose():
    rng = np.random.default_rng(0)
    pos, (rot, trans, dirs, lengths) = random_bodies(rng)
    R, t, d, L = body.decompose(pos)
    np.testing.assert_allclose(R, rot, atol=1e-12)
    np.testing.assert_allclose(t, trans, atol=1e-12)
    np.testing.assert_allclose(d, dirs, atol=1e-12)
    np.testing.assert_allclose(L, np.broadcast_to(lengths, L.shape), atol=1e-12)
    np.testing.assert_allclose(body.compose(R, t, d, L), pos, atol=1e-12)


def test_root_rotation_is_a_rotation_and_axes_match_the_paper():
    rng = np.random.default_rng(1)
    pos, _ = random_bodies(rng)
    R, t, d, _ = body.decompose(pos)
    np.testing.assert_allclose(np.einsum("tji,tjk->tik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # second axis along hip centre -> neck; first axis normal to the hips-neck plane
    up = normalize(pos[:, 7] - pos[:, 0])
    np.testing.assert_allclose(R[:, :, 1], up, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ti,ti->t", R[:, :, 0], pos[:, 1] - pos[:, 4]), 0, atol=1e-12)
    # the spine is fixed, the left hip is on the plane's circle, the right hip its antipode
    np.testing.assert_allclose(d[:, body.BONE_INDEX["spine"]], np.broadcast_to([0, 1, 0], (len(d), 3)))
    np.testing.assert_allclose(d[:, body.BONE_INDEX["lhip"], 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(d[:, body.BONE_INDEX["rhip"]], -d[:, body.BONE_INDEX["lhip"]])


def test_directions_invariant_to_rigid_motion():
    rng = np.random.default_rng(2)
    pos, _ = random_bodies(rng)
    q = Rotation.random(random_state=3).as_matrix()
    moved = pos @ q.T + np.array([1.5, -2.0, 0.3])
    d0 = body.decompose(pos).directions
    d1 = body.decompose(moved).directions
    np.testing.assert_allclose(d1, d0, atol=1e-12)


def test_manifold_dimension_and_ties():
    m = body.pose_manifold()
    assert m.dim == 23
    rng = np.random.default_rng(4)
    base = np.broadcast_to(m.reference, (30, 14, 3))
    # small enough that the hip line stays within 90 degrees of the body's side axis,
    # the range in which positions determine the body frame's orientation
    x = m.exp(0.25 * rng.normal(size=(30, 23)), base)
    v = 0.15 * rng.normal(size=(30, 23))
    y = m.exp(v, x)
    li, ri, si = (body.BONE_INDEX[b] for b in ("lhip", "rhip", "spine"))
    np.testing.assert_allclose(y[:, ri], -y[:, li], atol=1e-12)
    np.testing.assert_allclose(y[:, li, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(y[:, si], np.broadcast_to([0, 1, 0], (30, 3)), atol=1e-12)
    np.testing.assert_allclose(m.log(y, x), v, atol=1e-9)
    # a pose produced by the manifold decomposes to itself
    pos = body.compose(np.broadcast_to(np.eye(3), (30, 3, 3)), np.zeros((30, 3)), y, np.full(14, 0.3))
    np.testing.assert_allclose(body.decompose(pos).directions, y, atol=1e-12)


def test_recentre_pelvis_and_subject_lengths():
    rng = np.random.default_rng(5)
    pos, (_, _, _, lengths) = random_bodies(rng)
    shifted = pos.copy()
    shifted[:, 0] += 0.05
    with pytest.raises(ValueError, match="hip centre"):
        body.decompose(shifted)
    np.testing.assert_allclose(body.recentre_pelvis(shifted), pos, atol=1e-12)
    L = body.decompose(pos).lengths
    np.testing.assert_allclose(body.subject_lengths(L), lengths, atol=1e-12)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda p: p[:, :14], "shape"),
        (lambda p: p[:0], "empty"),
        (lambda p: np.where(np.arange(len(p))[:, None, None] == 3, np.nan, p), "frame 3"),
        (lambda p: np.where(np.arange(len(p))[:, None, None] == 2, np.inf, p), "frame 2"),
    ],
)
def test_bad_positions_are_refused(mutate, message):
    pos, _ = random_bodies(np.random.default_rng(6))
    with pytest.raises(ValueError, match=message):
        body.decompose(mutate(pos))


def test_zero_length_bone_is_refused():
    pos, _ = random_bodies(np.random.default_rng(7))
    pos[4, body.JOINT_INDEX["lwrist"]] = pos[4, body.JOINT_INDEX["lelbow"]]
    with pytest.raises(ValueError, match="frame 4.*lforearm"):
        body.decompose(pos)


def test_partition_stages_score_every_joint_once_and_move_whole_subtrees():
    stages = body.partition_stages()
    scored = np.concatenate([js for st in stages for _, _, js in st])
    assert sorted(scored.tolist()) == list(range(body.N_JOINTS))
    np.testing.assert_array_equal(stages[0][0][1], np.arange(body.N_BONES))
    depth_of = {}
    for k, st in enumerate(stages[1:], start=1):
        for name, moved, js in st:
            b = body.BONE_INDEX[name]
            np.testing.assert_array_equal(js, [body.BONE_CHILDREN[b]])
            # a group's parent joint is placed by an earlier stage
            parent = body.BONE_PARENTS[b]
            assert parent in {0, 1, 4, 7} or depth_of[parent] < k
            depth_of[int(body.BONE_CHILDREN[b])] = k
            # the moved bones are the bone and everything hanging from it
            below = set(moved.tolist()) - {b}
            for c in below:
                chain, j = [], body.BONE_PARENTS[c]
                while j != 0 and j != body.BONE_PARENTS[b]:
                    chain.append(j)
                    j = body.PARENTS[j]
                assert body.BONE_CHILDREN[b] in chain
    np.testing.assert_array_equal(body.descendants(body.BONE_INDEX["lclavicle"]),
                                  [body.BONE_INDEX[x] for x in ("lclavicle", "lupperarm", "lforearm")])
    np.testing.assert_array_equal(body.descendants(body.BONE_INDEX["rforearm"]), [body.BONE_INDEX["rforearm"]])


def test_moving_some_bones_shifts_the_joints_below_them_as_forward_kinematics_does():
    rng = np.random.default_rng(8)
    joints, (rot, trans, dirs, lengths) = random_bodies(rng)
    model = body.BodyModel(lengths)
    m = body.pose_manifold()
    for bones in ([body.BONE_INDEX["lthigh"]], [0, 3], [body.BONE_INDEX["lupperarm"], body.BONE_INDEX["rforearm"]]):
        new = dirs.copy()
        new[:, bones] = m.exp(0.3 * rng.normal(size=(len(dirs), m.dim)), dirs)[:, bones]
        moved = model.moved_joints(rot, joints, dirs, new, bones)
        np.testing.assert_allclose(moved, model.joints(rot, trans, new), atol=1e-12)
        assert np.any(np.abs(moved - joints) > 1e-3)
