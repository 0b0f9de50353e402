"""The Python API: the README's example as written, a live stream stepped frame by frame
giving the numbers of a whole track, cameras matched by name, the output files, the checks."""
import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from observations import CameraRig, Keypoints2D
from observations.keypoints import Keypoints2D as BaseKeypoints2D
from tracker import Tracker, presets
from tracker.api import START_FRAMES, START_LIMIT, builtin_prior
from tracker.estimates import TrackEstimates

README = Path(__file__).resolve().parents[1] / "README.md"

#: The README's Python example, exactly as it is to be shown there.
README_EXAMPLE = """\
from tracker import Tracker, load_sequence, presets
from observations import CameraRig, Keypoints2D
tracker = Tracker.from_preset("recommended", rig=CameraRig.load("rig.toml"))
result = tracker.track(Keypoints2D.load("detections/"), rrd="run.rrd")
result.save("track.npz"); print(result.summary())
"""

N_FRAMES = 24


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A procedural walk's simulated detections written as a user's files, and a small prior."""
    from tracker.data.dataset import prepare
    from tracker.data.simulation import write_simulation
    from tracker.data.synthetic import generate, make_corpus, make_subject
    from tracker.data.simulation import SCENARIOS

    root = tmp_path_factory.mktemp("sim")
    rec = prepare(generate(make_subject(11), "walk", 1.5, 30.0, np.random.default_rng(0)), 30.0)
    write_simulation(rec, SCENARIOS["multiview"], 0, root, N_FRAMES)
    train = [prepare(s, 30.0) for s in make_corpus(n_subjects=2, seconds=2.0)]
    prior = presets.fit_prior("local", train)
    rig = CameraRig.load(root / "rig.toml")
    return root, rig, prior, train


def _tracker(sim, **kw):
    _, rig, prior, _ = sim
    return Tracker.from_preset("recommended", rig=rig, prior=prior, n_particles=20, moves=2, verbose=0, **kw)


def _user_folder(sim, where: Path) -> None:
    """``rig.toml`` and ``detections/`` (the COCO files alone), as a user would have them."""
    root = sim[0]
    shutil.copy(root / "rig.toml", where / "rig.toml")
    (where / "detections").mkdir()
    for name in sim[1].names:
        shutil.copy(root / f"{name}.json", where / "detections" / f"{name}.json")


def test_the_readme_example_runs_as_written(sim, tmp_path, monkeypatch, capsys):
    _user_folder(sim, tmp_path)
    # a small recommended preset keeps the test fast; the example itself is unchanged
    fast = presets.get("recommended").replace(prior="local", tail=None, n_particles=20, moves=1)
    monkeypatch.setitem(presets.PRESETS, "recommended", fast)
    monkeypatch.setenv("KINETRACK_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    runs = []
    for _ in range(2):                   # the shipped prior, the same track twice
        exec(compile(README_EXAMPLE, "README.md", "exec"), {})
        runs.append(TrackEstimates.load(tmp_path / "track.npz"))
    out = capsys.readouterr().out
    assert f"{N_FRAMES} frames, preset recommended: prior local" in out and "frames/s" in out
    assert (tmp_path / "run.rrd").stat().st_size > 0
    assert not (tmp_path / "cache" / "priors").exists()      # the shipped prior: nothing fitted
    assert np.array_equal(runs[0].joints, runs[1].joints)
    assert runs[0].meta["preset"] == "recommended" and runs[0].joints.shape == (N_FRAMES, 15, 3)


def test_the_readme_shows_this_example():
    text = README.read_text()
    if "Tracker.from_preset" not in text:
        pytest.skip("the README does not show the Python API yet")
    assert README_EXAMPLE in text


def test_stepping_gives_the_track_to_the_last_digit(sim):
    root, rig, _, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig)
    tracker = _tracker(sim)
    whole = tracker.track(kp).result
    steps = [tracker.step(kp.frame(k)) for k in range(kp.n_frames)]
    assert all(s is None for s in steps[:START_FRAMES - 1])
    assert [s.frame for s in steps[START_FRAMES - 1:]] == list(range(START_FRAMES - 1, N_FRAMES))
    assert tracker.started
    stepped = tracker.result().result
    for name in ("estimates", "best", "spread", "ess", "log_evidence", "degenerate", "reseeded", "acceptance",
                 "reprojection_px", "root_observed", "lengths"):
        assert np.array_equal(getattr(whole, name), getattr(stepped, name), equal_nan=True), name
    assert whole.n_resamples == stepped.n_resamples
    for s in steps[START_FRAMES - 1:]:
        assert np.array_equal(s.joints, whole.estimates[s.frame]) and s.ess == whole.ess[s.frame]
    # a stream yields every frame, the start's together, in order
    streamed = list(tracker.reset().stream(kp.frame(k) for k in range(kp.n_frames)))
    assert [e.frame for e in streamed] == list(range(N_FRAMES))
    assert np.array_equal(np.stack([e.joints for e in streamed]), whole.estimates)


def test_frames_in_every_form_give_the_same_track(sim):
    root, rig, _, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig)
    tuples = _tracker(sim)
    arrays = _tracker(sim)
    for k in range(12):
        uv, vis, conf = kp.frame(k)
        a = tuples.step((uv, vis, conf))
        b = arrays.step(np.concatenate([np.where(vis[..., None], uv, np.nan), conf[..., None]], axis=-1))
        assert (a is None) == (b is None)
        if a is not None:
            assert np.array_equal(a.joints, b.joints)
    with pytest.raises(ValueError, match=r"frame: expected uv \(4, 15, 2\)"):
        tuples.step(np.zeros((3, 15, 2)))


def test_cameras_are_matched_to_the_rig_by_name(sim, tmp_path):
    root, rig, _, _ = sim
    _user_folder(sim, tmp_path)
    named = Keypoints2D.load(root, camera_names=rig)
    unnamed = Keypoints2D.load(tmp_path / "detections")            # sorted order, named by file
    assert isinstance(unnamed, BaseKeypoints2D) and set(unnamed.camera_names) == set(rig.names)
    reverse = named.camera_names[::-1]
    shuffled = Keypoints2D(named.uv[::-1], named.visible[::-1], named.confidence[::-1], named.settings, reverse)
    want = _tracker(sim).track(named).result.estimates
    for kp in (unnamed, shuffled, root):                             # a path is read with the rig's names
        assert np.array_equal(_tracker(sim).track(kp).result.estimates, want)
    other = Keypoints2D(named.uv, named.visible, named.confidence, {}, ["a", "b", "c", "d"])
    with pytest.raises(ValueError, match=r"cameras \['a', 'b', 'c', 'd'\] do not match the rig's cameras"):
        _tracker(sim).track(other)
    with pytest.raises(ValueError, match="not a UTF-8 JSON|rig"):       # rig.json is no camera's file
        Keypoints2D.load(root)


def test_keypoints_load_reads_every_source(sim, tmp_path):
    root, rig, _, _ = sim
    kp = Keypoints2D.load(root / f"{rig.names[0]}.json")
    assert kp.n_cameras == 1 and kp.camera_names == (rig.names[0],)
    full = Keypoints2D.load(root, camera_names=rig.names)
    path = full.save(tmp_path / "kp.npz")
    again = Keypoints2D.load(path)
    assert type(again) is Keypoints2D and np.array_equal(again.uv, full.uv, equal_nan=True)
    with pytest.raises(FileNotFoundError):
        Keypoints2D.load(tmp_path / "missing")


def test_the_result_files_and_summary(sim, tmp_path):
    root, rig, _, _ = sim
    result = _tracker(sim).track(root, truth=root / "truth.npz")
    est = TrackEstimates.load(result.save(tmp_path / "track.npz"))
    assert np.array_equal(est.joints, result.joints)
    assert est.meta["preset"] == "recommended" and est.meta["prior"] == "local (given)"
    assert est.meta["source"] == str(root)
    assert result.save(tmp_path / "track.csv").read_text().startswith("frame,time_s,ess")
    assert result.write_bvh(tmp_path / "track.bvh").stat().st_size > 0
    text = result.summary()
    assert f"{N_FRAMES} frames" in text and "MPJPE" in text and "re-seeded" in text and "ms CPU" in text
    m = result.metrics()
    assert m["mpjpe_mm"] < 150 and m["frames"] == N_FRAMES and m["cpu_ms_per_frame"] > 0
    smoothed = _tracker(sim, smooth="rts").track(root)
    assert smoothed.result.smoothed is not None and np.array_equal(smoothed.joints, smoothed.result.smoothed)
    assert TrackEstimates.load(smoothed.save(tmp_path / "s.npz")).meta["smoothed"] == "rts"


def test_the_api_refuses_with_the_command_lines_messages(sim):
    _, rig, prior, _ = sim
    with pytest.raises(ValueError, match="unknown preset 'fastest'; choose from recommended, realtime, accurate, paper"):
        Tracker.from_preset("fastest", rig=rig)
    with pytest.raises(ValueError, match="argument --moves: must be at least 0, got -1"):
        Tracker.from_preset("recommended", rig=rig, moves=-1)
    with pytest.raises(ValueError, match="argument --tail: must be in"):
        Tracker.from_preset("recommended", rig=rig, tail=1.0)
    with pytest.raises(ValueError, match="prior: unknown prior 'limb'"):
        Tracker(rig, "limb")
    with pytest.raises(ValueError, match="rig: tracking needs a CameraRig of two cameras or more"):
        Tracker(CameraRig(list(rig)[:1]), prior)
    with pytest.raises(ValueError, match="noise_px"):
        Tracker(rig, prior, noise_px=-1)
    with pytest.raises(ValueError, match="no frames tracked yet"):
        Tracker(rig, prior).result()


def test_a_prior_name_or_file_takes_the_preset(sim, tmp_path):
    root, rig, prior, train = sim
    named = Tracker(rig, "local", preset="realtime", verbose=0)
    assert named.preset.prior == "local" and named.preset.tail is None and named.prior is None
    named.fit(train)
    assert type(named.prior_).__name__ == "LocalDiffusion" and named.root_model_.sigma_translation_ is not None
    assert named.track(root).n_frames == N_FRAMES
    path = prior.save(tmp_path / "local.npz")
    wide = Tracker(rig, path, preset=presets.get("realtime").replace(prior="local", tail=None, inflation=3.0))
    wide.track(root)
    assert wide.prior_.inflation == 3.0 and prior.inflation == 1.0


def test_a_start_waits_for_the_skeleton_and_gives_up(sim):
    _, rig, prior, _ = sim
    tracker = Tracker(rig, prior, preset=presets.get("realtime").replace(prior="local", tail=None))
    blind = np.full((len(rig), 15, 2), np.nan)
    for _ in range(START_LIMIT - 1):
        assert tracker.step(blind) is None
    with pytest.raises(ValueError, match=f"no start in the first {START_LIMIT} frames: cannot measure the skeleton"):
        tracker.step(blind)
    with pytest.raises(ValueError, match="the track has not started"):
        tracker.result()


def test_the_built_in_prior_is_fitted_once(tmp_path, monkeypatch):
    monkeypatch.setenv("KINETRACK_CACHE", str(tmp_path))
    preset = presets.get("realtime").replace(prior="local", tail=None, inflation=2.0)
    told = []
    first = builtin_prior(preset, say=told.append)
    second = builtin_prior(preset, say=told.append)
    assert len(told) == 1 and len(list((tmp_path / "priors").glob("*.npz"))) == 1
    assert first.inflation == second.inflation == 2.0
    x = np.asarray(first.manifold_.reference)[None].repeat(5, axis=0)
    assert np.array_equal(first.sample(x, np.random.default_rng(0)), second.sample(x, np.random.default_rng(0)))
    monkeypatch.setenv("KINETRACK_CACHE", "off")
    builtin_prior(preset, say=told.append)
    assert len(told) == 2


def test_the_filter_steps_as_it_runs(sim):
    """``ParticleFilter.run`` is ``start`` and one ``step`` per frame: the same numbers."""
    from tracker.body import BodyModel
    from tracker.filter.particle import ParticleFilter
    from tracker.filter.initialise import initialise_multiview
    from tracker.pipeline import default_root_model
    from observations.keypoints import KeypointLikelihood

    root, rig, prior, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig)
    start = initialise_multiview(kp, rig, 5.0)
    lik = KeypointLikelihood(rig, 5.0, 0.05)

    def make():
        return ParticleFilter(prior, lik, BodyModel(start.lengths), 30, root_model=default_root_model(),
                              proposal="partitioned", moves=2)

    ran = make().run(kp, start.state, np.random.default_rng(4), keep_history=True)
    pf = make()
    state = pf.start(start.state, np.random.default_rng(4), keep_history=True, n_frames=kp.n_frames)
    records = [pf.step(state, *kp.frame(k)) for k in range(kp.n_frames)]
    stepped = pf.result(state, records)
    for name in ("estimates", "best", "spread", "ess", "log_evidence", "acceptance", "degenerate", "reseeded"):
        assert np.array_equal(getattr(ran, name), getattr(stepped, name), equal_nan=True), name
    assert np.array_equal(ran.history.joints, stepped.history.joints)
    with pytest.raises(ValueError, match="the particle history was started for"):
        pf.step(state, *kp.frame(0))
    with pytest.raises(ValueError, match="keep_history: the particle history needs n_frames"):
        pf.start(start.state, np.random.default_rng(0), keep_history=True)


def test_the_shipped_prior_serves_the_presets_of_its_kind(sim, tmp_path, monkeypatch):
    """A shipped prior (``priors.pretrained``; here a small limb prior stands in for the
    file) is used, with the preset's width, for a preset of its prior at its frame rate,
    and for no other."""
    from priors import pretrained
    from tracker.api import shipped_prior

    train = sim[3]
    path = presets.fit_prior("limbs", train, max_components=2).save(tmp_path / "limbs_cmu_30fps.npz")
    monkeypatch.setitem(pretrained.SHIPPED, "limbs", path)
    monkeypatch.delitem(pretrained.SHIPPED, "local")
    limbs = presets.Preset("limbs", "a test's", prior="limbs", tail=0.2, inflation=3.0, n_particles=20,
                           proposal="partitioned", moves=1)
    got = shipped_prior(limbs)
    assert (got.tail_weight, got.inflation) == (0.2, 3.0)
    assert shipped_prior(limbs, fps=60.0) is None
    assert shipped_prior(presets.get("recommended").replace(prior="local", tail=None)) is None
    tracker = Tracker(sim[1], preset=limbs, verbose=0)
    assert tracker.track(sim[0]).n_frames == N_FRAMES and type(tracker.prior_).__name__ == "FactoredGFMM"


def test_forward_backward_smoothing_tracks_the_frames_again_in_reverse(sim):
    """``smooth="forward-backward"``: the command line's path and the API's each run the
    filter again on the frames last first and combine the two; the result is the same for
    the same seed, better than the causal track on the walk, and lined up with it (the
    backward track turned back to forward time: a misaligned mean would be worse than
    either); a stream, which keeps no detections, refuses it."""
    from tracker.pipeline import forward_backward, reversed_in_time, track_detections
    from observations.keypoints import KeypointLikelihood

    root, rig, prior, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig.names)
    truth = np.load(root / "truth.npz")["joints"][:N_FRAMES]
    lik = KeypointLikelihood(rig, 5.0, 0.02)

    def run(seed):
        return track_detections(kp, rig, prior, likelihood=lik, sigma_px=5.0, n_particles=20, moves=2, seed=seed,
                                smooth="forward-backward").result

    a, b, c = run(0), run(0), run(1)
    assert np.array_equal(a.smoothed, b.smoothed) and not np.array_equal(a.smoothed, c.smoothed)
    err = lambda x: np.linalg.norm(x - truth, axis=-1).mean()   # noqa: E731
    assert err(a.smoothed) < err(a.estimates), (err(a.smoothed), err(a.estimates))
    # the combination lines the backward track up frame by frame
    back = track_detections(reversed_in_time(kp), rig, prior, likelihood=lik, sigma_px=5.0, n_particles=20,
                            moves=2, seed=3).result
    mixed, spread = forward_backward(a, back, 30.0)
    assert mixed.shape == a.estimates.shape and spread.shape == a.spread.shape
    assert err(mixed) < max(err(a.estimates), err(back.estimates[::-1]))
    unturned = dataclasses.replace(back, estimates=back.estimates[::-1], spread=back.spread[::-1])
    assert err(forward_backward(a, unturned, 30.0)[0]) > 1.5 * err(mixed)   # lined up the wrong way
    # the API, whole sequence and stream
    api = _tracker(sim, smooth="forward-backward").track(root, truth=root / "truth.npz")
    assert api.result.smoothed is not None and np.array_equal(api.joints, api.result.smoothed)
    assert "smoothed (forward-backward)" in api.summary()
    live = _tracker(sim, smooth="forward-backward")
    for k in range(kp.n_frames):
        live.step(kp.frame(k))
    with pytest.raises(ValueError, match="forward-backward.*reverse time.*Tracker.track"):
        live.result()


def test_a_causal_track_of_a_take_is_the_stream(sim):
    """The command line's causal path over a whole take (:func:`tracker.pipeline.track_detections`,
    no smoother) is the API's stream: the same start from the first frames and the same
    skeleton measured as the frames come, so the same estimates to the bit; an offline
    track measures the skeleton from every frame instead."""
    from tracker.pipeline import track_detections

    root, rig, prior, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig.names)
    api = _tracker(sim)
    live = api.track(root)
    p, (fitted, root_model) = api.preset, api._fitted()
    common = dict(likelihood=api._likelihood, sigma_px=api._sigma_px, root_model=root_model,
                  n_particles=p.n_particles, seed=api.seed, proposal=p.proposal, moves=p.moves,
                  anneal_layers=p.anneal, fps=api.fps)
    res = track_detections(kp, rig, fitted, **common).result
    np.testing.assert_array_equal(res.estimates, live.result.estimates)
    np.testing.assert_array_equal(res.frame_lengths, live.result.frame_lengths)
    assert len(np.unique(res.frame_lengths, axis=0)) > 2                      # measured as the frames came
    offline = track_detections(kp, rig, fitted, smooth="rts", **common).result
    assert len(np.unique(offline.frame_lengths, axis=0)) == 1


def test_a_causal_track_reads_no_later_detection(sim):
    """Scrambling every detection after frame 15 leaves a causal track's frames 0..15
    exactly as they were, the filter's, the refined and the bones alike (the start reads
    the first eight frames); an offline track's skeleton reads every frame, so its
    early frames change."""
    from tracker.pipeline import track_detections
    from observations.keypoints import KeypointLikelihood

    root, rig, prior, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig.names)
    uv = kp.uv.copy()
    uv[:, 16:] += np.random.default_rng(4).normal(0.0, 15.0, uv[:, 16:].shape)
    scrambled = Keypoints2D(uv, kp.visible)
    lik = KeypointLikelihood(rig, 5.0, 0.02)
    run = lambda k, smooth: track_detections(k, rig, prior, likelihood=lik, sigma_px=5.0, n_particles=20,  # noqa: E731
                                             moves=2, seed=0, smooth=smooth).result
    for smooth in (None, "window"):
        a, b = run(kp, smooth), run(scrambled, smooth)
        np.testing.assert_array_equal(a.estimates[:16], b.estimates[:16])
        np.testing.assert_array_equal(a.frame_lengths[:16], b.frame_lengths[:16])
        assert not np.array_equal(a.estimates[16:], b.estimates[16:])
        if smooth:
            np.testing.assert_array_equal(a.smoothed[:16], b.smoothed[:16])
    a, b = run(kp, "rts"), run(scrambled, "rts")
    assert not np.array_equal(a.estimates[:16], b.estimates[:16])


def test_window_refines_each_frame_as_it_comes(sim):
    """``smooth="window"``: the filter's estimate of each frame refined by the causal
    skeleton fit, live and over the whole sequence alike (what :meth:`Tracker.step`
    returns is the track's ``joints``), the same as the command line's path (the fit of
    :func:`tracker.window_fit.window_fit` over the filter's track), closer to the truth
    than the filter's own estimate, and refused with one camera."""
    from tracker.pipeline import track_detections
    from tracker.causal_skeleton import CausalSkeleton
    from tracker.filter.initialise import initialise_causal
    from tracker.window_fit import WindowFit, window_fit
    from observations.keypoints import KeypointLikelihood

    root, rig, prior, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig.names)
    truth = np.load(root / "truth.npz")["joints"][:N_FRAMES]
    lik = KeypointLikelihood(rig, 5.0, 0.02)
    res = track_detections(kp, rig, prior, likelihood=lik, sigma_px=5.0, n_particles=20, moves=2, seed=0,
                           smooth="window").result
    np.testing.assert_array_equal(res.smoothed, window_fit(res.estimates, kp, lik, 30.0, res.frame_lengths))
    err = lambda x: np.linalg.norm(x - truth, axis=-1).mean()   # noqa: E731
    assert err(res.smoothed) < 0.9 * err(res.estimates), (err(res.smoothed), err(res.estimates))
    whole = _tracker(sim, smooth="window").track(root, truth=root / "truth.npz")
    assert not np.array_equal(whole.joints, whole.result.estimates)
    assert err(whole.joints) < err(whole.result.estimates)
    live = _tracker(sim, smooth="window")
    stepped = [e for e in live.stream(kp.frame(k) for k in range(kp.n_frames))]
    np.testing.assert_array_equal(np.stack([e.joints for e in stepped]), whole.joints)
    np.testing.assert_array_equal(live.result().joints, whole.joints)
    # a lag of 2: each estimate two frames late, the last two at the end, the same over the sequence
    lagged = _tracker(sim, smooth="window:2")
    out = [lagged.step(kp.frame(k)) for k in range(kp.n_frames)]
    frames = [e.frame for e in out if e is not None]
    assert frames == list(range(START_FRAMES - 1 - 2, kp.n_frames - 2))       # the start's, then t - 2
    again = _tracker(sim, smooth="window:2")
    whole = again.track(root)
    np.testing.assert_array_equal(lagged.result().joints, whole.joints)
    # as the docstring says: the fit of the filter's estimates, its bones the lengths measured
    # so far from the frames' detections and the filter's estimates of the frames before
    start = initialise_causal(kp, rig, again._sigma_px)
    skeleton = CausalSkeleton(again._likelihood, 30.0, again._sigma_px, start.lengths)
    fit, out = WindowFit(again._likelihood, 30.0, start.lengths, lag=2), []
    for k in range(kp.n_frames):
        uv, visible, confidence = again._frame(kp.frame(k))
        fit.lengths = skeleton.see(uv, visible, confidence)
        np.testing.assert_array_equal(fit.lengths, whole.result.frame_lengths[k])
        out.append(fit.update(whole.result.estimates[k], uv, visible, confidence))
        skeleton.tracked(whole.result.estimates[k])
    np.testing.assert_array_equal(whole.joints, np.concatenate([np.stack(out[2:]), fit.flush()]))
    assert skeleton.fits == [15] and whole.result.frame_lengths[-1].tolist() == skeleton.lengths.tolist()
    assert err(whole.joints) < err(_tracker(sim, smooth="window").track(root).joints)
    one = CameraRig([rig[0]])
    with pytest.raises(ValueError, match="--smooth window.*two cameras or more"):
        track_detections(Keypoints2D(kp.uv[:1], kp.visible[:1]), one, prior, likelihood=KeypointLikelihood(one, 5.0),
                         sigma_px=5.0, n_particles=20, smooth="window")


def test_bundle_smoothing_fits_the_skeleton_to_the_forward_backward_track(sim):
    """``smooth="bundle"``: the forward-backward estimate refined by the skeleton fit,
    on the command line's path and the API's alike (the same seed, the same result);
    it is closer to the truth than the forward-backward estimate it starts from, and its
    bones keep one length over the take; a stream, which keeps no detections, and one
    camera are refused."""
    from tracker.body import BONE_CHILDREN, BONE_PARENTS
    from tracker.pipeline import track_detections
    from observations.keypoints import KeypointLikelihood

    root, rig, prior, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig.names)
    truth = np.load(root / "truth.npz")["joints"][:N_FRAMES]
    lik = KeypointLikelihood(rig, 5.0, 0.02)

    def run(smooth):
        return track_detections(kp, rig, prior, likelihood=lik, sigma_px=5.0, n_particles=20, moves=2, seed=0,
                                smooth=smooth).result

    fb, bundled = run("forward-backward"), run("bundle")
    assert np.array_equal(fb.estimates, bundled.estimates)          # the same filter, then the fit
    err = lambda x: np.linalg.norm(x - truth, axis=-1).mean()   # noqa: E731
    assert err(bundled.smoothed) < 0.9 * err(fb.smoothed), (err(bundled.smoothed), err(fb.smoothed))
    lengths = np.linalg.norm(bundled.smoothed[:, BONE_CHILDREN] - bundled.smoothed[:, BONE_PARENTS], axis=-1)
    assert np.delete(lengths.std(0), 6).max() < 0.005                  # every bone but the spine
    api = _tracker(sim, smooth="bundle").track(root, truth=root / "truth.npz")
    again = _tracker(sim, smooth="bundle").track(root)
    assert np.array_equal(api.joints, again.joints) and "smoothed (bundle)" in api.summary()
    live = _tracker(sim, smooth="bundle")
    for k in range(kp.n_frames):
        live.step(kp.frame(k))
    with pytest.raises(ValueError, match="bundle.*reverse time.*Tracker.track"):
        live.result()
    one = CameraRig([rig[0]])
    with pytest.raises(ValueError, match="--smooth bundle.*two cameras or more"):
        track_detections(Keypoints2D(kp.uv[:1], kp.visible[:1]), one, prior, likelihood=KeypointLikelihood(one, 5.0),
                         sigma_px=5.0, n_particles=20, smooth="bundle")


def test_a_floor_multiplies_the_likelihood_and_bad_text_is_refused(sim):
    """``floor="y=0"`` (the simulated rig's floor) wraps the likelihood and changes the
    track; the same seed gives the same floored track again."""
    from observations.floor import FloorLikelihood

    root, rig, _, _ = sim
    kp = Keypoints2D.load(root, camera_names=rig)
    plain, floored = _tracker(sim), _tracker(sim, floor="y=0")
    assert isinstance(floored._likelihood, FloorLikelihood) and not isinstance(plain._likelihood, FloorLikelihood)
    a, b = floored.track(kp).result, _tracker(sim, floor="y=0").track(kp).result
    c = plain.track(kp).result
    np.testing.assert_array_equal(a.estimates, b.estimates)
    assert a.estimates.shape == c.estimates.shape and not np.array_equal(a.estimates, c.estimates)
    with pytest.raises(ValueError, match="AXIS=HEIGHT"):
        _tracker(sim, floor="up=0")
