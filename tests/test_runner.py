"""Runner mechanics with an injected fake generate/track pair: resumption, failures, Ray == local.

The fakes (module level, so they pickle to worker processes) write the contract's files with
the helpers of test_evaluation; the end-to-end test on the real ci-arm scene is marked slow.
"""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import simbench.cli as cli
from simbench.atomic import staging_dir
from simbench.data import builtin_path
from simbench.evaluation.evaluation import EvalConfig
from simbench.runner import JobFns, JobStatus, Outcome, is_finished, run_suite
from simbench.suite import load_suite
from test_evaluation import make_sequence, make_track
from tracker.errors import InputError

SCENES, VARIANTS = ("toy-arm", "toy-other"), ("good", "noisy", "boom", "die", "victim")
CALLS_ENV, BARRIER_ENV = "SIMBENCH_TEST_CALLS", "SIMBENCH_TEST_BARRIER"
PIDS_ENV = "SIMBENCH_TEST_PIDS"


def _count(name: str) -> None:
    calls = os.environ.get(CALLS_ENV)
    if calls:
        with open(Path(calls) / name, "a") as f:
            f.write("x")


def fake_generate(scene: str, out_dir: Path, seed: int) -> None:
    _count(f"generate-{scene}-seed-{seed}")
    with staging_dir(out_dir) as tmp:
        make_sequence(tmp, T=8, seed=seed, scene=scene)


def fake_scene_hash(scene: str) -> str:
    return f"fake-spec-of-{scene}"


def fake_scene_hash_v2(scene: str) -> str:
    return f"fake-spec-of-{scene}-edited"


def fake_track(seq_dir: Path, variant: str, out_path: Path, seed: int, overrides) -> None:
    _count(f"{seq_dir.parent.name}-{seq_dir.name}-{variant}")
    pids = os.environ.get(PIDS_ENV)
    if pids:  # tell the test which worker runs this job
        (Path(pids) / f"{variant}-{seed}.{os.getpid()}").touch()
    if variant == "die":  # the worker process dies, every time
        os.kill(os.getpid(), signal.SIGKILL)
    if variant == "victim" and pids and len(list(Path(pids).glob(f"victim-{seed}.*"))) == 1:
        time.sleep(60)  # the first attempt waits to be killed by the test
    barrier = os.environ.get(BARRIER_ENV)
    if barrier and (variant, seed) != ("good", 0):
        while not Path(barrier).exists():  # holds every job but the first until the test releases it
            time.sleep(0.02)
    if variant == "boom":
        raise RuntimeError("tracker exploded on purpose")
    gt = np.load(seq_dir / "gt.npz")["joints_cam"]
    noise = np.random.default_rng(seed).normal(scale=0.03 * overrides.get("scale", 1.0), size=gt.shape)
    make_track(out_path, gt + (noise if variant == "noisy" else 0.0), variant=variant)


FAKES = JobFns(generate=fake_generate, track=fake_track, scene_hash=fake_scene_hash)


def write_suite(tmp_path: Path, variants=("good", "noisy"), seeds=(0, 1), scenes=("toy-arm",), extra="") -> Path:
    path = tmp_path / "toy.toml"
    path.write_text(
        "schema_version = 1\n"
        f"scenes = {json.dumps(list(scenes))}\nseeds = {json.dumps(list(seeds))}\n"
        f"variants = {json.dumps(list(variants))}\n{extra}")
    return path


def load(path: Path):
    return load_suite(path, scenes=SCENES, variants=VARIANTS, check_overrides=lambda v, o: None)


def calls(dir_: Path) -> dict[str, int]:
    return {p.name: len(p.read_text()) for p in dir_.iterdir()}


def test_killed_suite_resumes_without_redoing_finished_jobs(tmp_path, monkeypatch):
    """Run the suite in a child process, SIGKILL it once one job is done, then rerun here."""
    (tmp_path / "calls").mkdir()
    suite_file = write_suite(tmp_path)
    suite = load(suite_file)
    root = tmp_path / "results" / "toy"
    env = {**os.environ, CALLS_ENV: str(tmp_path / "calls"), BARRIER_ENV: str(tmp_path / "release")}
    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
              "from pathlib import Path\nfrom test_runner import FAKES, load\nfrom simbench.runner import run_suite\n"
              f"run_suite(load(Path({str(suite_file)!r})), {str(tmp_path / 'results')!r}, "
              f"sequences={str(tmp_path / 'seqs')!r}, workers=1, fns=FAKES)\n")
    child = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True)
    first = root / "toy-arm" / "seed-0" / "good" / "job.json"
    try:
        deadline = time.monotonic() + 60
        while not first.exists() and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert first.exists(), "the first job never finished"
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
    assert [j for j in suite.jobs() if is_finished(root / j.key)] == [suite.jobs()[0]]
    before = first.read_text()
    # The killed in-flight job left at most a hidden staging folder, never a job.json.
    assert not (root / "toy-arm" / "seed-0" / "noisy" / "job.json").exists()

    (tmp_path / "release").touch()
    monkeypatch.setenv(CALLS_ENV, str(tmp_path / "calls"))
    seen = []
    summary = run_suite(suite, tmp_path / "results", sequences=tmp_path / "seqs", workers=2, fns=FAKES,
                        on_result=lambda r, n, t: seen.append((r.job, r.outcome, n, t)))
    assert [r.outcome for r in summary.results] == [Outcome.SKIPPED] + [Outcome.DONE] * 3
    assert [n for _, _, n, _ in seen] == [1, 2, 3, 4] and seen[0][1] is Outcome.SKIPPED
    assert first.read_text() == before
    assert all(is_finished(root / j.key) for j in suite.jobs())
    # Every tracker ran once in all, but the one that may have been in flight when killed.
    n_calls = calls(tmp_path / "calls")
    assert n_calls.pop("toy-arm-seed-0-noisy") in (1, 2)
    assert n_calls.pop("generate-toy-arm-seed-0") == 1 and n_calls.pop("generate-toy-arm-seed-1") == 1
    assert n_calls == {"toy-arm-seed-0-good": 1, "toy-arm-seed-1-good": 1, "toy-arm-seed-1-noisy": 1}


def test_failing_job_is_recorded_and_the_others_complete(tmp_path):
    suite = load(write_suite(tmp_path, variants=("good", "boom"), seeds=(3,)))
    summary = run_suite(suite, tmp_path / "results", sequences=tmp_path / "seqs", workers=2, fns=FAKES)
    by_variant = {r.job.variant: r for r in summary.results}
    assert by_variant["good"].outcome is Outcome.DONE
    assert by_variant["boom"].outcome is Outcome.FAILED
    job_dir = tmp_path / "results" / "toy" / "toy-arm" / "seed-3"
    rec = json.loads((job_dir / "boom" / "job.json").read_text())
    assert rec["status"] == JobStatus.FAILED.value
    assert rec["error"] == "RuntimeError: tracker exploded on purpose"
    assert not (job_dir / "boom" / "track.npz").exists()
    good = json.loads((job_dir / "good" / "job.json").read_text())
    assert good["status"] == "ok" and {"track_s", "generate_s"} <= set(good["timings"])
    assert json.loads((job_dir / "good" / "metrics.json").read_text())["metrics"]["mpjpe_mm"] == 0.0
    # A rerun retries the failed job only.
    again = run_suite(suite, tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FAKES)
    assert [r.outcome for r in again.results] == [Outcome.SKIPPED, Outcome.FAILED]


def test_suite_overrides_and_eval_reach_the_job(tmp_path):
    suite = load(write_suite(tmp_path, variants=("noisy",), seeds=(0,),
                             extra="[eval]\nrecover_window = 4\n[overrides.noisy]\nscale = 0.0\n"))
    run_suite(suite, tmp_path / "r", sequences=tmp_path / "s", workers=1, fns=FAKES)
    doc = json.loads((tmp_path / "r/toy/toy-arm/seed-0/noisy/metrics.json").read_text())
    assert doc["config"]["recover_window"] == 4
    assert doc["metrics"]["mpjpe_mm"] == 0.0   # scale 0 removed the noise


@pytest.mark.parametrize("body, field", [
    ('scenes = ["nope"]\nseeds = [0]\nvariants = ["good"]', "scenes"),
    ('scenes = ["toy-arm"]\nseeds = [0]\nvariants = ["good", "css-typo"]', "variants"),
    ('scenes = ["toy-arm"]\nseeds = [-1]\nvariants = ["good"]', "seeds"),
    ('scenes = ["toy-arm"]\nseeds = [0]\nvariants = ["good"]\ncolour = 1', "colour"),
    ('scenes = ["toy-arm"]\nseeds = [0]\nvariants = ["good"]\n[eval]\nwindow = 3', "eval.window"),
    ('scenes = ["toy-arm"]\nseeds = [0]\nvariants = ["good"]\n[overrides.noisy]\na = 1', "overrides.noisy"),
])
def test_bad_suite_is_one_error_naming_file_and_field(tmp_path, body, field):
    path = tmp_path / "bad.toml"
    path.write_text("schema_version = 1\n" + body + "\n")
    with pytest.raises(InputError) as err:
        load(path)
    assert err.value.source == str(path) and err.value.field == field
    assert "\n" not in str(err.value)


def test_bad_suite_on_the_cli_exits_2_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('schema_version = 1\nscenes = ["no-such-scene"]\nseeds = [0]\nvariants = ["x"]\n')
    assert cli.main(["run", str(path), "--results", str(tmp_path / "results")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "scenes" in err[0]
    assert not (tmp_path / "results").exists()


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (extra 'ray')")
def test_ray_executor_matches_local(tmp_path):
    suite = load(write_suite(tmp_path, variants=("good", "noisy", "boom"), seeds=(0,)))
    local = run_suite(suite, tmp_path / "local", sequences=tmp_path / "seqs", workers=2, fns=FAKES)
    ray_ = run_suite(suite, tmp_path / "ray", sequences=tmp_path / "seqs", executor="ray", workers=2, fns=FAKES)
    assert [r.outcome for r in ray_.results] == [r.outcome for r in local.results]
    for job in suite.jobs():
        a, b = (tmp_path / d / "toy" / job.key for d in ("local", "ray"))
        assert json.loads((a / "job.json").read_text())["error"] == json.loads((b / "job.json").read_text())["error"]
        if job.variant != "boom":
            assert json.loads((a / "metrics.json").read_text()) == json.loads((b / "metrics.json").read_text())


def test_shipped_suites_name_registered_scenes_and_variants():
    ci, paper = (load_suite(builtin_path("suites", n)) for n in ("ci", "paper"))
    assert ci.name == "ci" and "ci-arm" in ci.scenes and "css" in ci.variants
    assert len(paper.jobs()) == len(paper.scenes) * len(paper.seeds) * len(paper.variants)


# The slow tests cut the tracker's budget: they check the real pipeline's plumbing and metrics,
# the accuracy of the full-budget CI suite is gated by gates/ci.toml.
FAST_CSS = '[overrides.css]\nbudget = { evals_per_frame = 300 }\n'


@pytest.fixture(scope="module")
def ci_arm_sequences(tmp_path_factory):
    """The sequence cache holding the real ci-arm scene, seed 0 (generated once for this module)."""
    from simbench.layout import sequence_dir
    from simbench.runner import cache_record, run_generate
    seqs = tmp_path_factory.mktemp("ci-arm") / "seqs"
    run_generate(JobFns(), "ci-arm", sequence_dir(seqs, "ci-arm", 0), 0, cache_record(JobFns(), "ci-arm", 0))
    return seqs


@pytest.mark.slow
def test_real_ci_arm_job_end_to_end(ci_arm_sequences, tmp_path):
    """Track the real ci-arm sequence with CSS through run_suite, then report and gate it."""
    suite = load_suite(write_suite(tmp_path, variants=("css",), seeds=(0,), scenes=("ci-arm",), extra=FAST_CSS))
    summary = run_suite(suite, tmp_path / "results", sequences=ci_arm_sequences, workers=1)
    (res,) = summary.results
    assert res.outcome is Outcome.DONE, res.record["error"]
    job = tmp_path / "results/toy/ci-arm/seed-0/css"
    doc = json.loads((job / "metrics.json").read_text())
    m = doc["metrics"]
    assert doc["num_frames"] == 40 and doc["variant"] == "css" and 0.0 <= m["tracked_frac"] <= 1.0
    assert 0 < m["pa_mpjpe_mm"] <= m["mpjpe_root_mm"] + 1e-6 and m["reproj_px"] > 0
    assert json.loads(np.load(job / "track.npz")["config"].item())["budget"]["evals_per_frame"] == 300
    assert cli.main(["report", str(tmp_path / "results/toy")]) == 0
    assert (tmp_path / "results/toy/plots/frames_ci-arm.png").is_file()
    gates = tmp_path / "gates.toml"
    gates.write_text('schema_version = 1\n[[gate]]\nmetric = "mpjpe_root_mm"\nmax = 0.001\n')
    assert cli.main(["gate", str(tmp_path / "results/toy"), "--gates", str(gates)]) == 1


@pytest.mark.slow
def test_flip_injection_trial_on_ci_arm(ci_arm_sequences, tmp_path):
    """Start CSS (without joint limits) with the upper arm and forearm on the wrong side in depth."""
    from simbench.studies.flip_injection import FlipOutcome, FlipStart, run_flip_trial
    from simbench.layout import sequence_dir
    seq = sequence_dir(ci_arm_sequences, "ci-arm", 0)
    limbs = [("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist")]
    # ci-arm's forearm starts only ~5% of its length out of the image plane: score from 2%.
    trial = run_flip_trial(seq, "css-nolimits", limbs, tmp_path / "trial", seed=0,
                           eval_config=EvalConfig(min_dz_frac=0.02),
                           overrides={"budget": {"evals_per_frame": 300}})
    doc = json.loads((tmp_path / "trial" / "flip_trial.json").read_text())
    assert [tuple(l["limb"]) for l in doc["limbs"]] == limbs
    gt0 = np.load(seq / "gt.npz")["joints_cam"][0]
    names = trial.evaluation.joint_names
    for rec in trial.limbs:
        p, c = names.index(rec.limb[0]), names.index(rec.limb[1])
        if rec.start in (FlipStart.INJECTED, FlipStart.ALREADY_FLIPPED):  # the start is on the wrong side
            start_dz = trial.start_joints_cam[c, 2] - trial.start_joints_cam[p, 2]
            assert np.sign(start_dz) != np.sign(gt0[c, 2] - gt0[p, 2])
    # (On ci-arm the initialization already has the upper arm on the wrong side; the forearm's
    # one-hinge flip cannot reach its mirror image.)
    assert any(rec.outcome is not FlipOutcome.NO_TRIAL for rec in trial.limbs)
    for rec, state in zip(trial.limbs, (trial.evaluation.flips.state[:, list(trial.evaluation.limbs).index(l)]
                                        for l in limbs)):
        if rec.outcome is FlipOutcome.RECOVERED:
            assert state[rec.frames_to_recover] == 0 and not (state[: rec.frames_to_recover] == 0).any()
    with pytest.raises(InputError):
        run_flip_trial(seq, "css", [("r_elbow", "neck")], tmp_path / "bad", seed=0)
    assert not (tmp_path / "bad").exists()


def test_variant_tracker_builds_problem_and_tracker_from_one_config(ci_arm_sequences):
    """The variant's objective settings reach its problem, its algorithm's tracker runs on it, and a
    start state replaces the initialization's best hypothesis only."""
    from simbench.layout import sequence_dir
    from simbench.track_output import variant_tracker
    from tracker.search import ALGORITHMS
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import load_variant

    seq = load_sequence_input(sequence_dir(ci_arm_sequences, "ci-arm", 0))
    config = load_variant("css", {"objective": {"flow_sigma": 3.0}})
    tracker = variant_tracker(seq, config, seed=0, prefetch=False)
    assert type(tracker) is ALGORITHMS[config.algorithm].tracker
    assert tracker.problem.config == config.objective and tracker.problem.config.flow_sigma == 3.0
    init = tracker.problem.initial_state()
    start = init.x + 0.01
    started = variant_tracker(seq, config, seed=0, prefetch=False, start_at=start)
    assert np.array_equal(started.problem.initial_state().x, start)
    np.testing.assert_array_equal(started.problem.initial_state().cov, init.cov)
    assert np.array_equal(started.step(0).estimate_x, start)


def test_problem_from_frame_reads_the_sequence_from_frame_k(ci_arm_sequences):
    """from_frame(k): frame t is the sequence's frame k + t; a tracker's first frame is the given start."""
    from simbench.layout import sequence_dir
    from simbench.seeding import rng as seeded_rng
    from simbench.track_output import image_problem
    from tracker.problem import InitialState
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import build_tracker, load_variant

    config = load_variant("robust-single-limits")
    problem = image_problem(load_sequence_input(sequence_dir(ci_arm_sequences, "ci-arm", 0)), config.objective, seed=0)
    init = problem.initial_state()
    start = InitialState(init.x + 0.01, init.cov)
    k = 7
    later = problem.from_frame(k, start)
    assert (later.num_frames, later.first_frame, later.initial_state()) == (problem.num_frames - k, k, start)
    assert later.with_initial_state(init).first_frame == k and later.from_frame(2, start).first_frame == k + 2
    for t in (0, 1, 5):
        a, b = later.features(t), problem.features(k + t)
        assert np.array_equal(a.flow, b.flow) and np.array_equal(a.edge, b.edge)
        x = init.x + 0.02 * t
        assert later.objective(t, init.x).cost(x) == problem.objective(k + t, init.x).cost(x)
    assert not np.array_equal(problem.features(k).flow, problem.features(k + 1).flow)
    first = build_tracker(config, later, seeded_rng(0, "tracker")).step(0)
    assert np.array_equal(first.estimate_x, start.x)
    with pytest.raises(ValueError):
        problem.from_frame(problem.num_frames, start)


@pytest.mark.slow
def test_flip_injected_mid_sequence_on_ci_arm(ci_arm_sequences, tmp_path):
    """A flip at frame k: frames before k are the unflipped run's, the estimate at k has the limb wrong."""
    from simbench.layout import sequence_dir
    from simbench.studies.flip_injection import FlipOutcome, FlipStart, run_flip_trial
    from simbench.track_output import track_to_file
    seq = sequence_dir(ci_arm_sequences, "ci-arm", 0)
    limbs = [("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist")]
    from simbench.evaluation.metrics import depth_sign_right, scored_limbs
    normal = np.load(track_to_file(seq, "css", tmp_path / "normal.npz", seed=0))
    gt = np.load(seq / "gt.npz")["joints_cam"]
    names = [str(n) for n in np.load(seq / "gt.npz")["joint_names"]]
    upper_arm = np.array([[names.index("r_shoulder"), names.index("r_elbow")]])
    # The injection frame: the first from 2 on where the unflipped run has the upper arm on the
    # right side and the true upper arm is well out of the image plane, so it can be put wrong.
    ready = (scored_limbs(gt, upper_arm, min_dz_frac=0.2) & depth_sign_right(normal["joints_cam"], gt, upper_arm))[:, 0]
    k = 2 + int(np.flatnonzero(ready[2:])[0])
    trial = run_flip_trial(seq, "css", limbs, tmp_path / "trial", seed=0, at_frame=k,
                           eval_config=EvalConfig(min_dz_frac=0.02))
    flipped = np.load(tmp_path / "trial" / "track.npz")
    assert flipped["joints_cam"].shape == normal["joints_cam"].shape  # the whole sequence
    assert np.array_equal(flipped["joints_cam"][:k], normal["joints_cam"][:k])
    assert np.array_equal(flipped["cost_evals"][:k], normal["cost_evals"][:k])
    assert np.array_equal(flipped["joints_cam"][k], trial.start_joints_cam)
    assert json.loads((tmp_path / "trial" / "flip_trial.json").read_text())["at_frame"] == k
    injected = [rec for rec in trial.limbs if rec.start is FlipStart.INJECTED]
    assert ("r_shoulder", "r_elbow") in [tuple(rec.limb) for rec in injected]
    for rec in injected:
        p, c = names.index(rec.limb[0]), names.index(rec.limb[1])
        est, true = flipped["joints_cam"][k], gt[k]
        assert np.sign(est[c, 2] - est[p, 2]) != np.sign(true[c, 2] - true[p, 2])
        assert np.sign(normal["joints_cam"][k][c, 2] - normal["joints_cam"][k][p, 2]) == np.sign(true[c, 2] - true[p, 2])
        state = trial.evaluation.flips.state[k:, list(trial.evaluation.limbs).index(rec.limb)]
        if rec.outcome in (FlipOutcome.RECOVERED, FlipOutcome.MOTION):  # counted from frame k
            assert state[rec.frames_to_recover] == 0 and state[0] == 1


# --- faults: dead workers, a second runner, stale staging, a wrong cached sequence ---------------

def _job(root: Path, key: str) -> dict:
    return json.loads((root / key / "job.json").read_text())


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != ".lock"}


def test_a_worker_that_dies_fails_only_its_job_after_one_retry(tmp_path, monkeypatch):
    (tmp_path / "calls").mkdir()
    monkeypatch.setenv(CALLS_ENV, str(tmp_path / "calls"))
    suite = load(write_suite(tmp_path, variants=("good", "die", "noisy"), seeds=(0, 1)))
    t0 = time.monotonic()
    summary = run_suite(suite, tmp_path / "results", sequences=tmp_path / "seqs", workers=2, fns=FAKES)
    assert time.monotonic() - t0 < 120
    by_key = {r.job.key: r.outcome for r in summary.results}
    assert by_key == {j.key: Outcome.FAILED if j.variant == "die" else Outcome.DONE for j in suite.jobs()}
    root = tmp_path / "results" / "toy"
    for seed in (0, 1):
        rec = _job(root, f"toy-arm/seed-{seed}/die")
        assert rec["status"] == "failed" and rec["attempt"] == 2
        assert rec["error"].startswith("WorkerDied:") and "signal 9" in rec["error"]
        assert _job(root, f"toy-arm/seed-{seed}/good")["attempt"] == 1
    n = calls(tmp_path / "calls")
    assert n["toy-arm-seed-0-die"] == n["toy-arm-seed-1-die"] == 2       # retried once, in a fresh worker
    assert n["toy-arm-seed-0-good"] == n["toy-arm-seed-1-noisy"] == 1


def test_a_worker_killed_from_outside_is_retried_and_finished_jobs_survive(tmp_path, monkeypatch):
    """SIGKILL the worker running one job while the others run: only that job is redone."""
    import threading
    pids = tmp_path / "pids"
    pids.mkdir()
    monkeypatch.setenv(PIDS_ENV, str(pids))
    suite = load(write_suite(tmp_path, variants=("good", "victim", "noisy"), seeds=(0,)))
    root = tmp_path / "results" / "toy"
    box = {}
    runner = threading.Thread(target=lambda: box.setdefault("summary", run_suite(
        suite, tmp_path / "results", sequences=tmp_path / "seqs", workers=2, fns=FAKES)))
    runner.start()
    deadline = time.monotonic() + 60
    while not list(pids.glob("victim-0.*")) and time.monotonic() < deadline:
        time.sleep(0.05)
    (victim,) = pids.glob("victim-0.*")
    while not (root / "toy-arm/seed-0/good/job.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    done_before = _tree_bytes(root / "toy-arm/seed-0/good")
    os.kill(int(victim.suffix[1:]), signal.SIGKILL)
    runner.join(timeout=60)
    assert not runner.is_alive()
    summary = box["summary"]
    assert [r.outcome for r in summary.results] == [Outcome.DONE] * 3
    assert _job(root, "toy-arm/seed-0/victim")["attempt"] == 2
    assert len(list(pids.glob("victim-0.*"))) == 2           # two different worker processes
    assert _tree_bytes(root / "toy-arm/seed-0/good") == done_before


def test_a_failure_never_overwrites_a_finished_job(tmp_path):
    from simbench.layout import sequence_dir
    from simbench.runner import _Task, write_failure
    suite = load(write_suite(tmp_path, variants=("good",), seeds=(0,)))
    run_suite(suite, tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FAKES)
    job = suite.jobs()[0]
    job_dir = tmp_path / "results" / "toy" / job.key
    before = _tree_bytes(job_dir)
    task = _Task("toy", job, job_dir, sequence_dir(tmp_path / "seqs", job.scene, job.seed), {}, EvalConfig(), FAKES)
    rec = write_failure(task, RuntimeError("late news of a dead worker"))
    assert rec["status"] == "ok" and _tree_bytes(job_dir) == before


HOLD_LOCK = """
import fcntl, json, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o666)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, json.dumps({"pid": os.getpid(), "host": "here", "started_at": "now"}).encode())
print("locked", flush=True)
time.sleep(60)
"""


def test_a_second_run_on_a_locked_results_folder_exits_2_naming_the_holder(tmp_path, capsys, monkeypatch):
    suite_file = write_suite(tmp_path, variants=("good",), seeds=(0,))
    root = tmp_path / "results" / "toy"
    root.mkdir(parents=True)
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(root / ".lock")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        monkeypatch.setattr("simbench.suite.load_suite", lambda p: load(Path(p)))  # the toy registry
        assert cli.main(["run", str(suite_file), "--results", str(tmp_path / "results"),
                         "--sequences", str(tmp_path / "seqs"), "--workers", "1"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"pid {holder.pid}" in err[0] and str(root) in err[0]
        assert sorted(p.name for p in root.iterdir()) == [".lock"]   # nothing else written
        assert not (tmp_path / "seqs").exists()
    finally:
        holder.kill()
        holder.wait()
    # The holder is dead: its lock (the file still names it) is taken over.
    assert f'"pid": {holder.pid}' in (root / ".lock").read_text()
    summary = run_suite(load(suite_file), tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FAKES)
    assert [r.outcome for r in summary.results] == [Outcome.DONE]
    assert json.loads((root / ".lock").read_text())["pid"] == os.getpid()


def test_stale_staging_is_removed_and_a_killed_parent_takes_its_workers_along(tmp_path):
    """SIGKILL only the run's process: its worker exits too; the next run sweeps the leftovers."""
    pids = tmp_path / "pids"
    pids.mkdir()
    suite_file = write_suite(tmp_path, variants=("victim",), seeds=(0,))
    env = {**os.environ, PIDS_ENV: str(pids)}
    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
              "from pathlib import Path\nfrom test_runner import FAKES, load\nfrom simbench.runner import run_suite\n"
              f"run_suite(load(Path({str(suite_file)!r})), {str(tmp_path / 'results')!r}, "
              f"sequences={str(tmp_path / 'seqs')!r}, workers=1, fns=FAKES)\n")
    child = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not list(pids.glob("victim-0.*")) and time.monotonic() < deadline:
            time.sleep(0.05)
        (marker,) = pids.glob("victim-0.*")
        worker = int(marker.suffix[1:])
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        deadline = time.monotonic() + 10
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(worker), "the worker outlived its parent"
    finally:
        with __import__("contextlib").suppress(ProcessLookupError):
            os.killpg(child.pid, signal.SIGKILL)
    seed_dir = tmp_path / "results" / "toy" / "toy-arm" / "seed-0"
    leftovers = [p for p in seed_dir.iterdir() if p.name.startswith(".")]
    assert leftovers and all(p.name.endswith(".partial") for p in leftovers)   # the killed job's staging
    fake = seed_dir / ".good.copied.partial"
    fake.mkdir()
    (fake / "job.json").write_text("{}")
    summary = run_suite(load(suite_file), tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FAKES)
    assert [r.outcome for r in summary.results] == [Outcome.DONE]
    assert sorted(p.name for p in seed_dir.iterdir()) == ["victim"]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its dead parent's reaper) counts as gone
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(") ")[-1][0] != "Z"


@pytest.mark.parametrize("fault", ["wrong_seed", "spec_changed", "no_record"])
def test_a_cached_sequence_that_does_not_match_is_regenerated(tmp_path, monkeypatch, fault):
    (tmp_path / "calls").mkdir()
    monkeypatch.setenv(CALLS_ENV, str(tmp_path / "calls"))
    suite = load(write_suite(tmp_path, variants=("good",), seeds=(0, 1)))
    seqs = tmp_path / "seqs"
    run_suite(suite, tmp_path / "r1", sequences=seqs, workers=1, fns=FAKES)
    fns = FAKES
    if fault == "wrong_seed":   # seed 1's folder (with its cache record) copied over seed 0's
        import shutil
        shutil.rmtree(seqs / "toy-arm/seed-0")
        shutil.copytree(seqs / "toy-arm/seed-1", seqs / "toy-arm/seed-0")
    elif fault == "spec_changed":
        fns = JobFns(generate=fake_generate, track=fake_track, scene_hash=fake_scene_hash_v2)
    else:
        (seqs / "toy-arm/seed-0/cache.json").unlink()
    run_suite(suite, tmp_path / "r2", sequences=seqs, workers=1, fns=fns)
    n = calls(tmp_path / "calls")
    assert n["generate-toy-arm-seed-0"] == 2
    assert n["generate-toy-arm-seed-1"] == (2 if fault == "spec_changed" else 1)
    for seed in (0, 1):
        doc = json.loads((tmp_path / f"r2/toy/toy-arm/seed-{seed}/good/metrics.json").read_text())
        assert doc["seed"] == seed
        assert json.loads((seqs / f"toy-arm/seed-{seed}/meta.json").read_text())["seed"] == seed
    assert not [p for p in (seqs / "toy-arm").iterdir() if p.name.startswith(".")]


def test_real_scene_hash_is_stable_across_processes_and_follows_the_spec(tmp_path):
    from simbench.generation.spec_hash import real_scene_hash
    from simbench.generation.scenes import scene_path
    here = real_scene_hash("ci-arm")
    there = subprocess.run([sys.executable, "-c", "from simbench.generation.spec_hash import real_scene_hash as h; "
                            "print(h('ci-arm'))"], capture_output=True, text=True, check=True).stdout.strip()
    assert here == there and here != real_scene_hash("ci-body")
    text = scene_path("ci-arm").read_text()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "c").mkdir()
    same, spaced, edited = (tmp_path / d / "ci-arm.toml" for d in "abc")
    same.write_text(text)
    spaced.write_text(text + "\n")                       # a byte change that means nothing
    assert "\nfps = 25\n" in text
    edited.write_text(text.replace("\nfps = 25\n", "\nfps = 24\n", 1))
    assert real_scene_hash(str(same)) == real_scene_hash(str(spaced)) != real_scene_hash(str(edited))
