"""The paper-claims machinery on hand-built results folders: verdict logic, the interpenetration
measurement, the report and `simbench claims --report-only`.

Folders here hold what `simbench run` writes (job.json, metrics.json with per-frame series) with
chosen values, for the real paper scenes (whose clocks the claims read from the scene specs).
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import simbench.cli as cli
from simbench.atomic import write_json, write_npz
from simbench.studies.claims import CLAIMS, Check, CheckStatus, VerdictStatus, decide, evaluate_claims
from simbench.studies.claims_report import render_claims_report
from simbench.studies.claims_results import load_study
from simbench.studies.claims import FlipSpec
from simbench.studies.claims_study import FlipJob, flip_jobs, run_flip_trials
from simbench.evaluation.evaluation import EvalConfig
from simbench.studies.flip_injection import FLIP_FILE, FlipOutcome, FlipStart, LimbRecovery, recovery_summary
from simbench.studies.interpenetration import Penetration, track_penetration, write_penetration
from simbench.layout import CLAIMS_DIR, FLIP_DIR, flip_dir, penetration_path
from simbench.runner import Outcome
from simbench.stats import wilson_interval
from simbench.sequence import GroundTruth, meta_json, write_ground_truth
from tracker.errors import InputError
from tracker.skeleton import SEGMENT_GROUPS, SKELETONS, Proportions

# Frames of the built-in scenes (fps x duration): the claims read the clock from the scene specs.
FRAMES = {"arm-clutter": 200, "body-pivot-clutter": 88, "body-complex-dark": 200}
CLAIM = {c.id: c for c in CLAIMS}


def metrics(T: int, *, err: float | np.ndarray = 20.0, tracked_frac: float = 1.0, first_lost: int | None = None,
            flip_rate: float = 0.0, mpjpe: float = 30.0, evals: float = 300.0) -> dict:
    return {"err": np.broadcast_to(np.asarray(err, float), (T,)), "metrics": {
        "mpjpe_root_mm": mpjpe, "pa_mpjpe_mm": mpjpe * 0.7, "tracked_frac": tracked_frac,
        "first_lost_frame": first_lost, "flip_rate": flip_rate, "cost_evals_mean": evals,
        "hypothesis_coverage": 1.0, "frame_time_median_s": 0.1}}


def add_job(root: Path, scene: str, seed: int, variant: str, m: dict, status: str = "ok") -> Path:
    job = root / scene / f"seed-{seed}" / variant
    write_json(job / "job.json", {"schema_version": 1, "scene": scene, "seed": seed, "variant": variant,
                                  "status": status, "error": None if status == "ok" else "RuntimeError: boom",
                                  "finished_at": f"t-{scene}-{seed}-{variant}", "sequence_dir": str(root / "none")})
    if status == "ok":
        write_json(job / "metrics.json", {"schema_version": 1, "metrics": m["metrics"],
                                          "per_frame": {"mpjpe_root_mm": [float(v) for v in m["err"]]}})
    return job


def study(root: Path):
    return load_study(root, recover_window=25)


def verdict(claim_id: str, root: Path):
    return CLAIM[claim_id].evaluate(study(root))


def check(status: CheckStatus) -> Check:
    return Check("s", "w", "r", status, (), "d")


# ---- pure pieces -----------------------------------------------------------------------------

@pytest.mark.parametrize("statuses, expected", [
    ((CheckStatus.PASS, CheckStatus.PASS), VerdictStatus.REPRODUCED),
    ((CheckStatus.PASS, CheckStatus.FAIL), VerdictStatus.PARTLY),
    ((CheckStatus.PASS, CheckStatus.NOT_RUN), VerdictStatus.PARTLY),
    ((CheckStatus.FAIL, CheckStatus.FAIL), VerdictStatus.NOT_REPRODUCED),
    ((CheckStatus.FAIL, CheckStatus.NOT_RUN), VerdictStatus.NOT_REPRODUCED),
    ((CheckStatus.NOT_RUN, CheckStatus.NOT_RUN), VerdictStatus.NOT_RUN),
])
def test_decide_aggregates_checks(statuses, expected):
    assert decide([check(s) for s in statuses])[0] is expected


# ---- verdicts on hand-built folders -----------------------------------------------------------

def test_css_whole_sequence_reproduced_partly_not_and_not_run(tmp_path):
    good, part, bad, empty = (tmp_path / n / "paper" for n in ("good", "part", "bad", "empty"))
    for scene, T in FRAMES.items():
        for seed in (0, 1):
            add_job(good, scene, seed, "css", metrics(T))
            lost = scene == "arm-clutter"
            add_job(part, scene, seed, "css", metrics(T, tracked_frac=0.5 if lost else 1.0,
                                                     first_lost=100 if lost else None))
            add_job(bad, scene, seed, "css", metrics(T, tracked_frac=0.3, first_lost=12))
            add_job(empty, scene, seed, "robust-single", metrics(T))
    assert verdict("css-tracks-whole-sequence", good).status is VerdictStatus.REPRODUCED
    v = verdict("css-tracks-whole-sequence", part)
    assert v.status is VerdictStatus.PARTLY
    assert {c.scene for c in v.checks if c.status is CheckStatus.FAIL} == {"arm-clutter"}
    assert verdict("css-tracks-whole-sequence", bad).status is VerdictStatus.NOT_REPRODUCED
    v = verdict("css-tracks-whole-sequence", empty)
    assert v.status is VerdictStatus.NOT_RUN
    assert all("no successful job of css" in c.detail for c in v.checks)


def test_a_failed_job_does_not_count_as_evidence(tmp_path):
    root = tmp_path / "paper"
    for scene, T in FRAMES.items():
        add_job(root, scene, 0, "css", metrics(T), status="ok" if scene != "arm-clutter" else "failed")
    v = verdict("css-tracks-whole-sequence", root)
    assert v.status is VerdictStatus.PARTLY
    assert {c.scene for c in v.checks if c.status is CheckStatus.NOT_RUN} == {"arm-clutter"}


def test_gaussian_single_early_loss_uses_the_scene_clock(tmp_path):
    early, late = tmp_path / "early" / "paper", tmp_path / "late" / "paper"
    for scene, T in FRAMES.items():
        for seed in (0, 1, 2):
            for root in (early, late):
                add_job(root, scene, seed, "css", metrics(T, tracked_frac=0.99 + 0.003 * seed))
            add_job(early, scene, seed, "gaussian-single", metrics(T, tracked_frac=0.1, first_lost=8 + seed))
            # lost at 80 % of the sequence: not early, though it tracks fewer frames than css
            add_job(late, scene, seed, "gaussian-single", metrics(T, tracked_frac=0.8, first_lost=int(0.8 * T)))
    v = verdict("gaussian-single-loses-track", early)
    assert v.status is VerdictStatus.REPRODUCED, [c.detail for c in v.checks]
    arm = next(c for c in v.checks if c.scene == "arm-clutter" and "early" in c.what)
    assert dict(arm.measured)["gaussian-single first lost (s)"].mean == pytest.approx(9 / 25)  # frames 8-10 at 25 fps
    v = verdict("gaussian-single-loses-track", late)
    assert v.status is VerdictStatus.PARTLY
    assert all(c.status is CheckStatus.FAIL for c in v.checks if "early" in c.what)


def test_robust_single_turn_checks(tmp_path):
    root = tmp_path / "paper"
    T = FRAMES["body-complex-dark"]  # 50 fps, turn 0.2-2.0 s: frames 10-99
    err = np.where(np.arange(T) < 10, 20.0, 100.0)
    for seed in (0, 1):
        add_job(root, "body-complex-dark", seed, "css", metrics(T, flip_rate=0.02 + 0.01 * seed))
        add_job(root, "body-complex-dark", seed, "robust-single",
                metrics(T, err=err, tracked_frac=0.3, first_lost=40 + seed, flip_rate=0.4 + 0.01 * seed))
    T = FRAMES["body-pivot-clutter"]  # 25 fps, pivot from 0.2 s (frame 5): lost at frame 2, before the turn
    for seed in (0, 1):
        add_job(root, "body-pivot-clutter", seed, "css", metrics(T, flip_rate=0.05))
        add_job(root, "body-pivot-clutter", seed, "robust-single",
                metrics(T, err=30.0, tracked_frac=0.0, first_lost=2, flip_rate=0.05))
    v = verdict("robust-single-fronto-parallel", root)
    by = {(c.scene, c.what): c for c in v.checks}
    dark = {w: c for (s, w), c in by.items() if s == "body-complex-dark"}
    assert all(c.status is CheckStatus.PASS for c in dark.values()), [c.detail for c in dark.values()]
    ratio = dict(dark["robust-single's error grows in the turn"].measured)["during / before"]
    assert ratio.mean == pytest.approx(5.0)
    pivot = {w: c.status for (s, w), c in by.items() if s == "body-pivot-clutter"}
    assert pivot == {"robust-single misreads limbs moving in depth (depth-sign flips)": CheckStatus.FAIL,
                     "robust-single loses track during the turn": CheckStatus.FAIL,
                     "robust-single's error grows in the turn": CheckStatus.FAIL}
    assert all(c.status is CheckStatus.NOT_RUN for c in v.checks if c.scene == "arm-clutter")
    assert v.status is VerdictStatus.PARTLY


def test_css_nosi_needs_current_interpenetration_measurements(tmp_path):
    root = tmp_path / "paper"
    for scene in ("body-pivot-clutter", "body-complex-dark"):
        T = FRAMES[scene]
        for seed in (0, 1):
            for variant, frac, tracked in (("css", 0.0, 1.0), ("css-nosi", 0.3 + 0.05 * seed, 0.4)):
                job = add_job(root, scene, seed, variant, metrics(T, tracked_frac=tracked))
                depth = np.where(np.arange(T) < frac * T, 0.05, 0.0)
                finished = json.loads((job / "job.json").read_text())["finished_at"]
                if not (scene == "body-complex-dark" and variant == "css-nosi" and seed == 1):
                    write_penetration(penetration_path(root, scene, seed, variant),
                                      Penetration(depth, depth, 0.01), finished)
                else:  # measured on an earlier run of the job: stale, so not evidence
                    write_penetration(penetration_path(root, scene, seed, variant),
                                      Penetration(depth, depth, 0.01), "an earlier run")
    v = verdict("css-nosi-interpenetrates", root)
    pivot = [c for c in v.checks if c.scene == "body-pivot-clutter"]
    assert [c.status for c in pivot] == [CheckStatus.PASS, CheckStatus.PASS]
    fracs = dict(pivot[0].measured)["css-nosi interpenetrating frames"]
    assert fracs.values == pytest.approx((np.ceil(0.3 * 88) / 88, np.ceil(0.35 * 88) / 88))
    dark = [c for c in v.checks if c.scene == "body-complex-dark"]
    assert [c.status for c in dark] == [CheckStatus.NOT_RUN, CheckStatus.PASS]
    assert v.status is VerdictStatus.PARTLY


def test_same_budget_comparison_refuses_a_css_that_spent_more(tmp_path):
    root = tmp_path / "paper"
    T = FRAMES["arm-clutter"]
    for seed in (0, 1, 2):
        add_job(root, "arm-clutter", seed, "css", metrics(T, mpjpe=40.0 + seed, evals=260.0))
        add_job(root, "arm-clutter", seed, "condensation", metrics(T, mpjpe=90.0 + seed, evals=300.0))
        add_job(root, "arm-clutter", seed, "apf", metrics(T, mpjpe=40.5 + seed, evals=300.0))  # within spread
        add_job(root, "arm-clutter", seed, "mht", metrics(T, mpjpe=95.0 + seed, evals=200.0))  # css spent more
    v = verdict("css-beats-baselines-same-budget", root)
    arm = {c.what: c.status for c in v.checks if c.scene == "arm-clutter"}
    assert arm == {"css beats condensation at the same budget": CheckStatus.PASS,
                   "css beats apf at the same budget": CheckStatus.FAIL,
                   "css beats mht at the same budget": CheckStatus.FAIL,
                   "css beats ss at the same budget": CheckStatus.NOT_RUN}
    assert v.status is VerdictStatus.PARTLY


def write_flip(root: Path, seed: int, variant: str, outcomes) -> None:
    limbs = [{"limb": ["r_shoulder", "r_elbow"] if i == 0 else ["r_elbow", "r_wrist"], "start": start,
              "outcome": outcome, "first_scored": 0, "frames_to_recover": frames}
             for i, (start, outcome, frames) in enumerate(outcomes)]
    write_json(flip_dir(root, "arm-clutter", seed, variant, 0) / FLIP_FILE,
               {"schema_version": 1, "variant": variant, "seed": seed, "limbs": limbs, "metrics": {}})


def test_flip_injection_claim(tmp_path):
    root = tmp_path / "paper"
    add_job(root, "arm-clutter", 0, "css", metrics(200))
    for seed in (0, 1):
        write_flip(root, seed, "css", [("injected", "recovered", 3), ("injected", "recovered", 5)])
        # css-kj: as often as the single-mode trackers (one limb each) and not faster than gaussian-single
        write_flip(root, seed, "css-kj", [("injected", "recovered", 4), ("injected", "not_recovered", None)])
        write_flip(root, seed, "robust-single", [("injected", "not_recovered", None), ("impossible", "no_trial", None)])
        write_flip(root, seed, "robust-single-limits", [("injected", "recovered", 40), ("injected", "not_recovered", None)])
        write_flip(root, seed, "gaussian-single", [("injected", "recovered", 2), ("injected", "not_recovered", None)])
    v = verdict("css-recovers-from-flips", root)
    got = {c.what.split(" recovers")[0] + " vs " + c.what.rsplit(" ", 1)[1]: c.status
           for c in v.checks if c.scene == "arm-clutter"}
    assert got == {"css vs gaussian-single": CheckStatus.PASS, "css vs robust-single": CheckStatus.PASS,
                   "css vs robust-single-limits": CheckStatus.PASS, "css-kj vs gaussian-single": CheckStatus.FAIL,
                   "css-kj vs robust-single": CheckStatus.PASS, "css-kj vs robust-single-limits": CheckStatus.PASS}
    rs = dict(next(c for c in v.checks if c.what.endswith(" robust-single")).measured)["robust-single recovered"]
    assert rs.n == 2  # the limb that could not be flipped is no evidence
    assert all(c.status is CheckStatus.NOT_RUN for c in v.checks if c.scene == "body-pivot-clutter")
    assert v.status is VerdictStatus.PARTLY


def test_flip_trial_limbs_read_back_as_written_and_unknown_outcomes_are_refused(tmp_path):
    limb = LimbRecovery(("r_elbow", "r_wrist"), FlipStart.INJECTED, FlipOutcome.MOTION, 0, 7, 5)
    assert LimbRecovery.from_json(json.loads(json.dumps(limb.to_json()))) == limb
    root = tmp_path / "paper"
    add_job(root, "arm-clutter", 0, "css", metrics(200))
    write_flip(root, 0, "css", [("injected", "recovered", 3)])
    (rec,) = study(root).flips
    assert (rec.scene, rec.seed, rec.variant) == ("arm-clutter", 0, "css")
    assert rec.limbs[0].outcome is FlipOutcome.RECOVERED and rec.limbs[0].frozen_frames_to_recover is None
    write_flip(root, 1, "css", [("injected", "mended", 3)])
    with pytest.raises(InputError) as exc:
        study(root)
    assert exc.value.source.endswith(f"seed-1/css/frame-0/{FLIP_FILE}")


# ---- interpenetration on the GT subject's MuJoCo model -----------------------------------------

def body30_sequence(root: Path, T: int) -> tuple[np.ndarray, int]:
    spec = SKELETONS["body30"]
    J, bodies = len(spec.joint_names), tuple(b.name for b in spec.bodies)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    joints = np.tile(np.linspace([0, -0.5, 3.0], [0.2, 0.5, 3.2], J), (T, 1, 1))
    write_json(root / "meta.json", meta_json(
        scene="toy-body", seed=0, fps=25.0, num_frames=T, image_size=(640, 480), K=K, T_cam_world=np.eye(4),
        body_model="body30", joint_names=spec.joint_names, dof_names=spec.dof_names, limbs=spec.limbs,
        renderer={"backend": "none"}, version="test"))
    props = Proportions()
    write_ground_truth(root, GroundTruth(
        qpos=np.zeros((T, spec.ndof)), joints_world=joints, joints_cam=joints, joints_2d=joints[..., :2],
        visible=np.ones((T, J), bool), stature=props.stature, length_scales=np.ones(len(SEGMENT_GROUPS)),
        flesh_scales=np.ones((len(bodies), 3)), dof_names=spec.dof_names, joint_names=spec.joint_names,
        body_names=bodies, group_names=SEGMENT_GROUPS))
    return joints, spec.dof_names.index("l_shoulder_abd")


def test_track_penetration_sees_an_arm_inside_the_pelvis(tmp_path):
    T = 4
    joints, abd = body30_sequence(tmp_path / "seq", T)
    x = np.zeros((T, 2, 30))
    x[..., 2] = 1.0
    x[2:, 1, abd] = -0.4  # frames 2-3: the second mode's left arm swung through the pelvis
    w = np.array([[0.9, 0.1]] * T)
    w[3, 1] = 0.001  # below w_min: not a live mode
    modes_j = np.stack([joints, joints + 0.1], axis=1)
    track = tmp_path / "track.npz"
    write_npz(track, schema_version=np.int64(1), joints_cam=joints, modes_x=x, modes_cov=np.tile(np.eye(30), (T, 2, 1, 1)),
              modes_w=w, modes_joints_cam=modes_j, cost=np.zeros((T, 2)), frame_time_s=np.ones(T),
              cost_evals=np.ones(T), variant=np.str_("toy"), config=np.str_("{}"))
    pen = track_penetration(track, tmp_path / "seq", w_min=0.01)
    assert pen.best_mode_m == pytest.approx(np.zeros(T), abs=1e-6)
    assert pen.any_mode_m[:2] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert pen.any_mode_m[2] > 0.05 and pen.any_mode_m[3] < 1e-6
    assert pen.any_mode_frac == 0.25 and pen.best_mode_frac == 0.0
    assert pen.max_mm > 50


# ---- the claims study's flip trials ---------------------------------------------------------------

def test_flip_trials_skip_finished_ones_and_report_a_failing_one(tmp_path):
    done = tmp_path / "done"
    write_json(done / FLIP_FILE, {"schema_version": 1, "limbs": []})
    made = []

    def generate(scene, out, seed):  # a sequence folder the tracker cannot read
        made.append((scene, seed))
        write_json(out / "meta.json", {"schema_version": 1})
        (out / "gt.npz").write_bytes(b"")

    jobs = tuple(FlipJob("arm-clutter", 0, "css", (("r_shoulder", "r_elbow"),), tmp_path / "seq", out, {},
                         EvalConfig()) for out in (done, tmp_path / "bad"))
    seen = []
    runs = run_flip_trials(jobs, workers=1, generate=generate, on_result=lambda r, n, total: seen.append((n, total)))
    assert made == [("arm-clutter", 0)]
    assert [(r.job.out_dir, r.outcome) for r in runs] == [(done, Outcome.SKIPPED), (tmp_path / "bad", Outcome.FAILED)]
    assert runs[1].error.startswith("InputError: ") and "\n" not in runs[1].error
    assert seen == [(1, 2), (2, 2)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["done", "seq"]  # no trial folder, no staging left


def test_flip_jobs_one_per_seed_variant_and_injection_frame(tmp_path):
    from simbench.suite import load_suite
    suite_file = tmp_path / "paper.toml"
    suite_file.write_text(SUITE)
    suite = load_suite(suite_file)
    spec = FlipSpec("arm-clutter", (("r_shoulder", "r_elbow"),), ("css", "robust-single"), 4, (0, 50))
    claim = next(c for c in CLAIMS if c.flips)
    jobs = flip_jobs(suite, tmp_path / "res", tmp_path / "seqs", (dataclasses.replace(claim, flips=(spec,)),))
    # the suite has two seeds: all of them, each with both variants at both frames
    assert [(j.seed, j.variant, j.at_frame) for j in jobs] == [
        (s, v, k) for s in (0, 1) for v in ("css", "robust-single") for k in (0, 50)]
    assert jobs[1].out_dir == flip_dir(tmp_path / "res", "arm-clutter", 0, "css", 50)
    assert len({j.out_dir for j in jobs}) == len(jobs)


def test_recovery_summary_counts_injected_limbs_only():
    def limb(start, outcome, frames=None, frozen=None):
        return LimbRecovery(("r_elbow", "r_wrist"), FlipStart(start), FlipOutcome(outcome), 0, frames, frozen)
    limbs = [limb("injected", "recovered", 4, 9), limb("injected", "recovered", 2), limb("injected", "motion", 7, 5),
             limb("injected", "not_recovered", None, 3), limb("already_flipped", "recovered", 1),
             limb("injected", "not_scored"), limb("impossible", "no_trial")]
    s = recovery_summary(limbs)
    # 4 trialled (R, R, M, NR): rate 2/4, motion 1/4, frozen right in 3 of 4, median of (4, 2)
    assert (s.trialled, s.recovered, s.motion) == (4, 2, 1)
    assert (s.rate, s.motion_share, s.frozen_rate, s.median_frames) == (0.5, 0.25, 0.75, 3.0)
    assert s.rate_ci == pytest.approx(wilson_interval(2, 4))
    empty = recovery_summary(limbs[-3:])
    assert empty.trialled == 0 and np.isnan(empty.rate) and np.isnan(empty.median_frames)


# ---- report and CLI -------------------------------------------------------------------------------

def full_folder(root: Path) -> None:
    rng = np.random.default_rng(7)
    variants = ("css", "css-kj", "css-nosi", "ss", "mht", "condensation", "apf", "robust-single",
                "robust-single-limits", "gaussian-single")
    for scene, T in FRAMES.items():
        for seed in (0, 1):
            for v in variants:
                add_job(root, scene, seed, v, metrics(T, err=rng.uniform(10, 90, T), mpjpe=rng.uniform(20, 90),
                                                       tracked_frac=rng.uniform(0.2, 1.0),
                                                       first_lost=int(rng.integers(1, T)), flip_rate=rng.uniform(0, 0.5)))
    add_job(root, "arm-clutter", 2, "css", metrics(200), status="failed")
    write_flip(root, 0, "css", [("injected", "recovered", 3), ("in_image_plane", "no_trial", None)])


def test_report_renders_every_claim_with_its_numbers(tmp_path):
    root = tmp_path / "paper"
    full_folder(root)
    res = study(root)
    verdicts = evaluate_claims(res)
    text = render_claims_report(res, verdicts)
    for claim, v in zip(CLAIMS, verdicts):
        assert claim.title in text and claim.statement[:60] in text
        assert f"**Verdict: {v.status.value}** ({v.reason})" in text
        for c in v.checks:
            assert c.detail.replace("|", "\\|") in text
            for label, s in c.measured:
                assert f"{label}: {s.text()}" in text
    css_arm = res.stat("arm-clutter", "css", "mpjpe_root_mm")
    assert f"| css | 2 (+1 failed) | 300 ± 0 | {css_arm.mean:.1f} ± {css_arm.sd:.1f} |" in text
    assert "arm-clutter seed 2 css: RuntimeError: boom" in text
    # 1 of 1 recovered: Wilson 95 % interval [0.21, 1.00]; no frozen measurement in this trial: 0.00
    assert "| arm-clutter | css | 1 | 1 | 1/1 | 3 | 1.00 [0.21, 1.00] | 0.00 | 0.00 | r_elbow-r_wrist: in_image_plane |" in text


SUITE = """schema_version = 1
name = "paper"
scenes = ["arm-clutter", "body-pivot-clutter", "body-complex-dark"]
seeds = [0, 1]
variants = ["css", "css-kj", "css-nosi", "ss", "mht", "condensation", "apf", "robust-single",
            "robust-single-limits", "gaussian-single"]
[eval]
recover_window = 25
"""


def test_cli_report_only_writes_the_report_atomically(tmp_path, capsys):
    full_folder(tmp_path / "results" / "paper")
    suite = tmp_path / "paper.toml"
    suite.write_text(SUITE)
    report = tmp_path / "results" / "paper-claims.md"
    report.write_text("an older report")
    before = sorted(p.name for p in (tmp_path / "results").iterdir())
    rc = cli.main(["claims", "--suite", str(suite), "--results", str(tmp_path / "results"), "--report-only"])
    assert rc == 0
    text = report.read_text()
    assert text.startswith("# The paper's claims, reproduced") and all(c.title in text for c in CLAIMS)
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == before  # no temp file left beside it
    out = capsys.readouterr().out
    assert all(f"{c.id}: " in out for c in CLAIMS) and f"wrote {report}" in out
    # nothing ran: no sequence was generated and no flip trial was started
    assert not (tmp_path / "runs").exists() and not (tmp_path / "results" / "paper" / CLAIMS_DIR / FLIP_DIR / "arm-clutter" / "seed-1").exists()


def test_cli_bad_suite_path_is_one_error_exit_2(tmp_path, capsys):
    rc = cli.main(["claims", "--suite", str(tmp_path / "missing.toml"), "--results", str(tmp_path / "r"),
                   "--report-only"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "missing.toml" in err[0] and "file" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "r").exists()


def test_cli_report_only_without_results_is_an_input_error(tmp_path, capsys):
    suite = tmp_path / "paper.toml"
    suite.write_text(SUITE)
    rc = cli.main(["claims", "--suite", str(suite), "--results", str(tmp_path / "nothing"), "--report-only"])
    assert rc == 2 and "results folder" in capsys.readouterr().err
    assert not (tmp_path / "nothing" / "paper-claims.md").exists()


def test_report_names_a_built_in_suite_relative_to_the_project(tmp_path):
    import simbench
    from simbench.suite import load_suite
    root = tmp_path / "paper"
    full_folder(root)
    res = study(root)
    built_in = load_suite(Path(simbench.__file__).parent / "data" / "suites" / "paper.toml")
    text = render_claims_report(res, evaluate_claims(res), suite=built_in)
    assert "suite `simbench/data/suites/paper.toml`" in text
    elsewhere = tmp_path / "mine.toml"
    elsewhere.write_text(Path(built_in.path).read_text())
    text = render_claims_report(res, evaluate_claims(res), suite=load_suite(elsewhere))
    assert f"suite `{elsewhere}`" in text
