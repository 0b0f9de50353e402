"""The command line: outputs of compare and demo-like runs, and errors before any work."""
import json
from pathlib import Path

import numpy as np
import pytest

from tracker.app.cli import main
from tracker.data.io import save_npz
from tracker.data.synthetic import generate, make_subject

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    path = tmp_path_factory.mktemp("seq") / "walk.npz"
    seq = generate(make_subject(11), "walk", 2.0, 30.0, np.random.default_rng(0))
    save_npz(seq, path)
    return path


def test_compare_writes_all_three_outputs(tmp_path):
    out = tmp_path / "cmp"
    rc = main(["compare", "--train", "synth_00", "synth_01", "--test", "synth_02", "--priors",
               "diffusion,gfmm", "--particles", "20,40", "--scenarios", "multiview,twoview",
               "--seeds", "2", "--frames", "12", "--max-test", "1", "--max-components", "3",
               "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    assert len(res["runs"]) == 2 * 2 * 2 * 2
    assert set(res["summary"]) == {"multiview", "twoview"}
    assert res["config"]["oracle_root"] is False and not any(r["oracle_root"] for r in res["runs"])
    assert all(np.isfinite(r["mpjpe_mm"]) for r in res["runs"])
    assert "| gfmm | 40 |" in (out / "results.md").read_text()
    assert (out / "mpjpe_vs_particles.png").stat().st_size > 1000
    # a later run with --first-seed adds seeds: its seed 1 is the first run's seed 1
    more = tmp_path / "more"
    assert main(["compare", "--train", "synth_00", "synth_01", "--test", "synth_02", "--priors", "diffusion",
                 "--particles", "20", "--scenarios", "twoview", "--seeds", "1", "--first-seed", "1",
                 "--frames", "12", "--max-test", "1", "--out", str(more)]) == 0
    [row] = json.loads((more / "results.json").read_text())["runs"]
    [same] = [r for r in res["runs"] if (r["prior"], r["particles"], r["scenario"], r["seed"])
              == ("diffusion", 20, "twoview", 1)]
    assert row["seed"] == 1 and row["mpjpe_mm"] == same["mpjpe_mm"]
    assert main(["compare", "--train", "synth_00", "--test", "synth_01", "--first-seed", "-1",
                 "--out", str(more)]) == 2


def test_compare_reports_the_oracle_root_apart(tmp_path, capsys):
    """One camera's detections are tracked; with --oracle-root the rows carry the
    ablation's label, so they are never read as tracking results."""
    base = ["compare", "--train", "synth_00", "--test", "synth_02", "--priors", "diffusion", "--particles",
            "20", "--scenarios", "monocular", "--seeds", "1", "--frames", "12", "--max-test", "1", "--moves", "1"]
    assert main(base + ["--out", str(tmp_path / "a")]) == 0
    tracked = json.loads((tmp_path / "a" / "results.json").read_text())
    assert [r["prior"] for r in tracked["runs"]] == ["diffusion"] and tracked["runs"][0]["oracle_root"] is False
    assert main(base + ["--oracle-root", "--out", str(tmp_path / "b")]) == 0
    res = json.loads((tmp_path / "b" / "results.json").read_text())
    assert [r["prior"] for r in res["runs"]] == ["diffusion (oracle root)"]
    assert res["runs"][0]["oracle_root"] is True and res["config"]["oracle_root"] is True


def test_track_writes_json_and_rrd(tmp_path, sequence, capsys):
    rc = main(["track", str(sequence), "--prior", "local", "--particles", "30", "--frames", "10",
               "--json", str(tmp_path / "t.json"), "--rrd", str(tmp_path / "t.rrd")])
    assert rc == 0
    rec = json.loads((tmp_path / "t.json").read_text())
    assert rec["frames"] == 10 and rec["mpjpe_mm"] > 0
    assert (tmp_path / "t.rrd").stat().st_size > 1000
    assert "MPJPE" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--particles", "0"], "particles"),
    (["--json", "/nonexistent-dir/x.json"], "does not exist"),
    (["--prior", "magic"], "--prior"),
    (["--inflation", "0"], "inflation"),
    (["--proposal", "partitioned", "--anneal", "2"], "does not combine"),
    (["--anneal", "-1"], "--anneal"),
    (["--moves", "-1"], "--moves"),
    (["--prior", "local+moment"], "+momentum"),
    (["--prior", "local+momentum", "--momentum-reset", "1.5"], "--momentum-reset"),
    (["--prior", "factored", "--tail", "1"], "argument --tail: must be in [0, 1), got 1"),
    (["--seed", "-1"], "argument --seed: must be at least 0, got -1"),
    (["--frames", "-3"], "argument --frames: must be at least 2, got -3"),
    (["--particles", "10000000000"], "--particles 10000000000: tracking needs about"),
    (["--fps", "nan"], "argument --fps: must be a finite number"),
    (["--dropout", "1"], "argument --dropout: must be in [0, 1)"),
    (["--prior", "local", "--tail", "0.1"], "only the products of mixtures"),
])
def test_track_refuses_bad_arguments_before_work(sequence, args, message, capsys):
    base = ["track", str(sequence), "--prior", "local", "--frames", "5"]
    # later options override earlier ones
    assert main(base + args) == 2
    assert message in capsys.readouterr().err


def test_track_refuses_short_sequence_and_foreign_model(tmp_path, capsys):
    seq = generate(make_subject(3), "walk", 1.0, 30.0, np.random.default_rng(0))
    short = tmp_path / "short.npz"
    save_npz(type(seq)(seq.positions[:1], seq.fps, "s", "walk", "short"), short)
    assert main(["track", str(short), "--prior", "local"]) == 2
    assert "at least 2 frames" in capsys.readouterr().err
    from priors.diffusion import GaussianDiffusion
    from priors.manifold import BoneSpheres, tangent_basis

    ref = np.array([[0.0, 1.0, 0.0]])
    foreign = GaussianDiffusion(BoneSpheres(ref, tangent_basis(ref), np.eye(2), names=("tail",)))
    x = np.repeat(ref[None], 10, axis=0)
    foreign.fit(x, x)
    foreign.save(tmp_path / "tail.npz")
    long = tmp_path / "long.npz"
    save_npz(seq, long)
    assert main(["track", str(long), "--prior", str(tmp_path / "tail.npz")]) == 2
    assert "skeleton" in capsys.readouterr().err


def test_compare_refuses_unknown_scenario_and_overlap(tmp_path, capsys):
    assert main(["compare", "--train", "synth_00", "--test", "synth_00", "--out", str(tmp_path)]) == 2
    assert "both --train and --test" in capsys.readouterr().err
    assert main(["compare", "--train", "synth_00", "--test", "synth_01", "--scenarios", "underwater",
                 "--out", str(tmp_path)]) == 2
    assert "underwater" in capsys.readouterr().err


@pytest.mark.skipif(not DATA.is_dir(), reason="shared corpus not present at ../shared/data/mocap")
def test_data_info_on_a_real_file(capsys):
    assert main(["data", "info", str(DATA / "cmu_131" / "131_01.amc")]) == 0
    out = capsys.readouterr().out
    assert "frames 994" in out and "fps 120" in out and "dimension 23" in out


def test_track_inflation_widens_the_prior(tmp_path, sequence):
    # the same seed: an inflated prior draws other particles, so the estimates differ
    runs = {}
    for f in ("1", "9"):
        out = tmp_path / f"t{f}.json"
        assert main(["track", str(sequence), "--prior", "local", "--particles", "30", "--frames", "8",
                     "--inflation", f, "--json", str(out)]) == 0
        runs[f] = json.loads(out.read_text())["mpjpe_mm"]
    assert runs["1"] != runs["9"]


@pytest.mark.filterwarnings("ignore::priors.gfmm.ConvergenceWarning")   # two components, a few EM rounds
@pytest.mark.parametrize("prior", ["factored", "limbs", "sklearn", "sklearn-limbs"])
def test_track_with_a_tailed_product_prior(tmp_path, sequence, prior):
    runs = {}
    for tail in ("0", "0.2"):
        out = tmp_path / f"f{tail}.json"
        assert main(["track", str(sequence), "--prior", prior, "--train", "synth_00", "--particles", "20",
                     "--max-components", "2", "--frames", "6", "--tail", tail, "--proposal", "bootstrap",
                     "--moves", "0", "--json", str(out)]) == 0
        rec = json.loads(out.read_text())
        assert rec["frames"] == 6 and np.isfinite(rec["mpjpe_mm"])
        runs[tail] = rec["mpjpe_mm"]
    assert runs["0"] != runs["0.2"]          # the tail draws other particles from the same seed


def test_track_with_the_partitioned_proposal(tmp_path, sequence, capsys):
    runs = {}
    for proposal in ("bootstrap", "partitioned"):
        out = tmp_path / f"{proposal}.json"
        assert main(["track", str(sequence), "--prior", "local", "--particles", "40", "--frames", "20",
                     "--proposal", proposal, "--json", str(out), "--rrd", str(tmp_path / f"{proposal}.rrd")]) == 0
        runs[proposal] = json.loads(out.read_text())
        assert (tmp_path / f"{proposal}.rrd").stat().st_size > 1000
    assert "ESS per group of bones" in capsys.readouterr().out
    assert runs["partitioned"]["n_resamples"] == 20
    assert runs["partitioned"]["ess_mean"] > runs["bootstrap"]["ess_mean"]


def test_compare_chooses_each_priors_inflation_on_validation_subjects(tmp_path):
    out = tmp_path / "tuned"
    rc = main(["compare", "--train", "synth_00", "synth_01", "--test", "synth_02", "--validate", "synth_03",
               "--tune-inflation", "1,6", "--tune-particles", "20", "--tune-seeds", "2", "--max-validate", "2",
               "--priors", "diffusion,local",
               "--particles", "20", "--scenarios", "multiview", "--seeds", "1", "--frames", "10",
               "--max-test", "1", "--proposal", "partitioned", "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    chosen = res["config"]["inflation"]
    val = res["config"]["validation"]
    # two recordings of the validation subject (--max-validate), one of the test subject
    assert len(val["recordings"]) == 2 and all(r.startswith("synth_03") for r in val["recordings"])
    assert res["config"]["tests"] == [t for t in res["config"]["tests"] if t.startswith("synth_02")]
    assert len(res["config"]["tests"]) == 1
    assert val["seeds"] == 2
    for kind in ("diffusion", "local"):
        errs = val["mpjpe_mm"][kind]["multiview"]
        assert set(errs) == {"1.0", "6.0"}
        # the chosen value is the one of lower validation error, and the test runs use it
        assert chosen[kind]["multiview"] == float(min(errs, key=errs.get))
        assert {r["inflation"] for r in res["runs"] if r["prior"] == kind} == {chosen[kind]["multiview"]}


@pytest.mark.parametrize("extra, message", [
    (["--validate", "synth_02", "--tune-inflation", "1,2"], "also in --train or --test"),
    (["--tune-inflation", "1,2"], "go together"),
    (["--validate", "synth_03", "--tune-inflation", "1,0"], "inflation"),
    (["--validate", "synth_03", "--tune-inflation", "1,2", "--inflation", "2"], "exclude"),
    (["--validate", "synth_03", "--tune-inflation", "1,2", "--tune-seeds", "0"], "--tune-seeds"),
    (["--validate", "synth_03", "--tune-inflation", "1,2", "--max-validate", "0"], "--max-validate"),
])
def test_compare_refuses_bad_tuning_before_work(tmp_path, extra, message, capsys):
    base = ["compare", "--train", "synth_00", "--test", "synth_02", "--out", str(tmp_path)]
    assert main(base + extra) == 2
    assert message in capsys.readouterr().err


def test_tuning_interrupted_makes_no_choice(monkeypatch):
    from tracker.app import tracking

    def stops_early(priors, tests, scenarios, particles, seeds, **kw):
        raise KeyboardInterrupt       # what run_grid raises on Ctrl-C, after saving what finished

    monkeypatch.setattr(tracking, "run_grid", stops_early)
    with pytest.raises(KeyboardInterrupt):
        tracking.tune_inflation({"local": object()}, [object()], ["multiview"], [1, 2], 20)


def test_tuning_averages_the_validation_seeds(monkeypatch):
    from tracker.app import tracking

    # seed 0 alone prefers 1; averaged over both seeds, 2 is better
    error = {(1.0, 0): 10.0, (1.0, 1): 40.0, (2.0, 0): 12.0, (2.0, 1): 14.0}
    asked = []

    def fake(priors, tests, scenarios, particles, seeds, inflation=None, **kw):
        asked.append(seeds)
        f = set(inflation.values()).pop()
        return [{"prior": "local", "scenario": "multiview", "inflation": f, "seed": s,
                 "mpjpe_mm": error[(f, s)]} for s in range(seeds) for _ in tests]

    monkeypatch.setattr(tracking, "run_grid", fake)
    chosen, errors = tracking.tune_inflation({"local": object()}, [object()], ["multiview"], [1, 2], 20, seeds=2)
    assert asked == [2, 2]
    assert errors[("local", "multiview")] == {1.0: 25.0, 2.0: 13.0}
    assert chosen[("local", "multiview")] == 2.0
    chosen, _ = tracking.tune_inflation({"local": object()}, [object()], ["multiview"], [1, 2], 20)
    assert chosen[("local", "multiview")] == 1.0
    with pytest.raises(ValueError, match="seeds"):
        tracking.tune_inflation({"local": object()}, [object()], ["multiview"], [1, 2], 20, seeds=0)


def test_second_order_priors_side_by_side(tmp_path, sequence, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--train", "synth_00", "synth_01", "--test", "synth_02", "--priors",
                 "local,local+momentum", "--particles", "30", "--scenarios", "multiview", "--seeds", "1",
                 "--frames", "10", "--max-test", "1", "--momentum-reset", "0.5", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert {r["prior"] for r in res["runs"]} == {"local", "local+momentum"}
    assert res["config"]["momentum_reset"] == {"local+momentum": 0.5}
    assert "| local+momentum | 30 |" in (out / "results.md").read_text()
    rec = tmp_path / "t.json"
    assert main(["track", str(sequence), "--prior", "local+momentum", "--train", "synth_00", "--particles", "30",
                 "--frames", "8", "--momentum-reset", "fit", "--json", str(rec)]) == 0
    assert "with momentum" in capsys.readouterr().err
    assert np.isfinite(json.loads(rec.read_text())["mpjpe_mm"])


def test_track_and_compare_with_moves(tmp_path, sequence, capsys):
    rec = tmp_path / "m.json"
    assert main(["track", str(sequence), "--prior", "local", "--particles", "30", "--frames", "12",
                 "--proposal", "partitioned", "--moves", "2", "--json", str(rec)]) == 0
    assert "moves: 2 sweeps per frame, acceptance" in capsys.readouterr().out
    got = json.loads(rec.read_text())
    assert 0.0 < got["move_acceptance"] < 1.0
    out = tmp_path / "cmp"
    assert main(["compare", "--train", "synth_00", "synth_01", "--test", "synth_02", "--priors", "local",
                 "--particles", "20", "--scenarios", "multiview", "--seeds", "1", "--frames", "6",
                 "--max-test", "1", "--moves", "1", "--jobs", "2", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["config"]["moves"] == 1
    assert all(0.0 < r["move_acceptance"] < 1.0 for r in res["runs"])


def test_fit_saves_a_second_order_prior_that_track_reads(tmp_path, sequence, capsys):
    model = tmp_path / "m.npz"
    assert main(["fit", "--subjects", "synth_00", "synth_01", "--prior", "local+momentum",
                 "--momentum-reset", "0.4", "--out", str(model)]) == 0
    assert "with momentum" in capsys.readouterr().err
    from priors.persist import load_prior

    prior = load_prior(model)
    assert prior.kind == "local+momentum" and prior.reset_ == 0.4
    rec = tmp_path / "t.json"
    assert main(["track", str(sequence), "--prior", str(model), "--particles", "30", "--frames", "8",
                 "--proposal", "partitioned", "--moves", "1", "--json", str(rec)]) == 0
    assert np.isfinite(json.loads(rec.read_text())["mpjpe_mm"])
    # the preset's tail, not asked for, is dropped for a model without one, and the settings say so
    first = capsys.readouterr().err.splitlines()[0]
    assert "tail 0.1" not in first and "the preset's tail is not used" in first, first
    # a saved model without a tail refuses --tail instead of ignoring it
    assert main(["track", str(sequence), "--prior", str(model), "--frames", "8", "--tail", "0.1"]) == 2
    assert "no prior here is one" in capsys.readouterr().err
    assert main(["fit", "--prior", "magic", "--out", str(tmp_path / "s.npz")]) == 2
    assert "cannot fit and save" in capsys.readouterr().err
    assert main(["fit", "--prior", "local+momentum", "--momentum-reset", "2", "--out",
                 str(tmp_path / "s.npz")]) == 2
    assert "--momentum-reset" in capsys.readouterr().err
    assert not (tmp_path / "s.npz").exists()


@pytest.mark.filterwarnings("ignore::priors.gfmm.ConvergenceWarning")   # two components, a few EM rounds
def test_fit_saves_the_limb_prior_with_its_groups(tmp_path):
    from priors.persist import load_prior
    from tracker import body

    model = tmp_path / "limbs.npz"
    assert main(["fit", "--subjects", "synth_00", "--prior", "limbs", "--max-components", "2",
                 "--out", str(model)]) == 0
    prior = load_prior(model, bones=body.BONES)
    assert [g for g, _ in prior.parts_] == body.limb_groups()
    arm = [body.BONE_INDEX[b] for b in ("lclavicle", "lupperarm", "lforearm")]
    assert prior.parts_[4][1].manifold_.dim == 6
    np.testing.assert_array_equal(prior.factor_bones([body.BONE_INDEX["lforearm"]]), arm)


@pytest.mark.filterwarnings("ignore::priors.gfmm.ConvergenceWarning")   # few components, few EM rounds
def test_demo_runs_end_to_end_on_a_small_setting(tmp_path):
    """The README's first command, small: every output written."""
    out = tmp_path / "demo"
    assert main(["demo", "--particles", "20", "--frames", "8", "--max-components", "3", "--subsample", "0.3",
                 "--out", str(out)]) == 0
    for name in ("loglik.md", "results.json", "results.md", "mpjpe_vs_particles.png", "detections.md"):
        assert (out / name).stat().st_size > 0, name
    assert list(out.glob("*.rrd")), "no Rerun recording"
    assert "| ransac+bundle |" in (out / "detections.md").read_text()
    assert "|   the same, refined as each frame comes (window, causal) |" in (out / "detections.md").read_text()


def test_simulate_then_track_the_files_with_no_recording(tmp_path, sequence, capsys):
    """The real-input path end to end: simulate writes a rig (JSON and TOML), one COCO file
    per camera and the truth; track reads the folder and the TOML rig with no recording,
    scores against --truth only, and writes the estimates, BVH and TRC."""
    from tracker.estimates import TrackEstimates, read_trc
    from tracker.data.io import load_bvh

    sim = tmp_path / "sim"
    assert main(["simulate", str(sequence), "--scenario", "multiview", "--seed", "3", "--frames", "30",
                 "--out", str(sim)]) == 0
    assert {p.name for p in sim.iterdir()} == {"rig.json", "rig.toml", "truth.npz"} | {
        f"cam{i}.json" for i in range(4)}
    hint = capsys.readouterr().out.split("track them with: ")[1].split("   (")[0]     # a command that runs
    assert hint == f"kinetrack track --keypoints {sim} --rig {sim / 'rig.toml'} --truth {sim / 'truth.npz'}"
    base = ["track", "--keypoints", str(sim), "--rig", str(sim / "rig.toml"), "--prior", "local",
            "--train", "synth_00", "--particles", "40", "--proposal", "partitioned", "--moves", "2"]
    rc = main(base + ["--estimates", str(tmp_path / "t.csv"), "--bvh", str(tmp_path / "t.bvh"),
                      "--trc", str(tmp_path / "t.trc"), "--json", str(tmp_path / "t.json")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "root tracked from the detections" in out and "MPJPE" not in out      # no truth: no score
    assert (tmp_path / "t.csv").read_text().count("\n") == 31
    assert load_bvh(tmp_path / "t.bvh").positions.shape == (30, 15, 3)
    joints, fps, names = read_trc(tmp_path / "t.trc")
    assert joints.shape == (30, 15, 3) and fps == 30.0
    rec = json.loads((tmp_path / "t.json").read_text())
    assert rec["frames"] == 30 and "mpjpe_mm" not in rec
    # with the truth the same track is scored, and --smooth adds the offline track
    assert main(base + ["--truth", str(sim / "truth.npz"), "--smooth", "rts",
                        "--estimates", str(tmp_path / "s.npz")]) == 0
    out = capsys.readouterr().out
    assert "MPJPE" in out and "smoothed (rts)" in out
    est = TrackEstimates.load(tmp_path / "s.npz")
    assert est.meta["smoothed"] == "rts" and est.joints.shape == (30, 15, 3)
    # the simulated rig's floor is y = 0: the same detections tracked with it
    assert main(base + ["--truth", str(sim / "truth.npz"), "--floor", "y=0", "--json", str(tmp_path / "f.json")]) == 0
    assert json.loads((tmp_path / "f.json").read_text())["mpjpe_mm"] < 100.0


@pytest.mark.parametrize("args, message", [
    (["--keypoints", "K"], "--keypoints and --rig go together"),
    (["SEQ", "--keypoints", "K", "--rig", "R"], "not both"),
    (["SEQ", "--truth", "T"], "--truth scores real detections"),
    ([], "nothing to track"),
    (["SEQ", "--height", "1.7"], "--height sets the skeleton of a one-camera track"),
    (["SEQ", "--floor", "w=1"], "argument --floor: expected AXIS=HEIGHT"),
    (["SEQ", "--floor", "y=0", "--oracle-root"], "--floor shapes the tracked root"),
    (["SEQ", "--cameras", "1", "--smooth", "bundle"], "--smooth bundle fits the skeleton to the detections of two"),
    (["SEQ", "--cameras", "1", "--smooth", "window"], "--smooth window fits the skeleton to the detections of two"),
    (["SEQ", "--cameras", "1", "--smooth", "window:2"], "--smooth window:2 fits the skeleton to the detections of"),
    (["SEQ", "--smooth", "window:12"], "argument --smooth: 'window:12': the lag is a number of frames from 1 to 9"),
])
def test_track_refuses_contradictory_inputs(args, message, sequence, capsys):
    args = [str(sequence) if a == "SEQ" else a for a in args]
    assert main(["track", *args, "--prior", "local"]) == 2
    assert message in capsys.readouterr().err


def test_compare_puts_the_triangulation_baselines_beside_the_priors(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--train", "synth_00", "--test", "synth_02", "--priors", "local", "--particles", "20",
                 "--scenarios", "multiview,twoview", "--seeds", "1", "--frames", "10", "--max-test", "1",
                 "--baselines", "triangulation", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    names = {r["prior"] for r in res["runs"]}
    assert names == {"local", "ransac", "ransac+kalman", "ransac+window", "ransac+rts", "ransac+savgol",
                     "ransac+bundle"}
    assert all(r["particles"] == 0 for r in res["runs"] if r.get("baseline"))
    md = (out / "results.md").read_text()
    assert "| ransac+rts | - |" in md and "| local | 20 |" in md
    assert main(["compare", "--train", "synth_00", "--test", "synth_02", "--baselines", "kalman",
                 "--out", str(tmp_path / "bad")]) == 2          # argparse names the option and the choices
    assert "argument --baselines: unknown baseline(s) ['kalman']" in capsys.readouterr().err
    assert main(["compare", "--train", "synth_00", "--test", "synth_02", "--scenarios", "multiview,monocular",
                 "--smooth", "bundle", "--out", str(tmp_path / "bad")]) == 2
    assert "--scenarios monocular has 1: use --smooth forward-backward" in capsys.readouterr().err


def test_compare_reports_a_causal_refinement_as_causal(tmp_path):
    """``--smooth window`` refines each frame as it comes: its rows are named "refined",
    not "smoothed", and are not marked offline."""
    out = tmp_path / "cmp"
    assert main(["compare", "--train", "synth_00", "--test", "synth_02", "--priors", "local", "--particles", "20",
                 "--scenarios", "multiview", "--seeds", "1", "--frames", "12", "--max-test", "1",
                 "--smooth", "window", "--out", str(out)]) == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    refined = [r for r in runs if r["prior"] == "local (refined: window)"]
    assert len(refined) == 1 and refined[0]["offline"] is False
    assert "| local (refined: window) | 20 |" in (out / "results.md").read_text()


@pytest.mark.parametrize("prior", ["sklearn", "sklearn-limbs+momentum"])
def test_every_prior_track_accepts_can_be_saved_by_fit(tmp_path, sequence, prior):
    """The scikit-learn baseline saves and loads like the others: the same densities, and
    a track from the file gives the digits of a track fitting it anew."""
    from priors.persist import load_prior
    from tracker import body
    from tracker.data.dataset import pose_pairs, prepare
    from tracker.data.synthetic import make_corpus

    model = tmp_path / "m.npz"
    assert main(["fit", "--prior", prior, "--subjects", "synth_00", "--out", str(model)]) == 0
    loaded = load_prior(model, bones=body.BONES)
    from priors.base import fitted_frame_rate

    assert fitted_frame_rate(loaded) == 30.0
    pairs = pose_pairs([prepare(s, 30.0) for s in make_corpus(seconds=8.0, fps=30.0)[6:7]])
    fresh = tmp_path / "again.npz"
    loaded.save(fresh)
    again = load_prior(fresh, bones=body.BONES)
    if prior == "sklearn":
        np.testing.assert_array_equal(loaded.log_prob(pairs.poses, pairs.next_poses),
                                      again.log_prob(pairs.poses, pairs.next_poses))
        run = ["track", str(sequence), "--particles", "20", "--frames", "6", "--train", "synth_00", "--json"]
        assert main(run + [str(tmp_path / "a.json"), "--prior", str(model)]) == 0   # same root model
        assert main(run + [str(tmp_path / "b.json"), "--prior", "sklearn"]) == 0
        a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
        assert a["mpjpe_mm"] == b["mpjpe_mm"]
