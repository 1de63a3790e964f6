"""Property-based fuzzing of every input file the CLI reads (hypothesis; default tier, no GL).

Scene TOML (`simbench generate`), suite TOML (`simbench run`), gates TOML (`simbench gate`),
meta.json and init.json (`simbench track`, `simbench eval`) and track.npz (`simbench eval`) are
generated as mutations of a valid document: values replaced by wrong types, NaN / Infinity,
huge or negative numbers, keys deleted or added, containers swapped; raw text truncated or given
non-UTF-8 bytes; NPZ arrays recast to other dtypes and shapes. Each is run through
`simbench.cli.main` in process, and every outcome must be the error contract of docs/design.md
('Conventions'): exit 0, or exit 2
with exactly one non-empty line on stderr (naming the file) and no traceback; and nothing left
behind on failure (the folder tree byte for byte as before), only the expected file on success.

Work that validation does not need is stubbed, so the tier stays fast: `generate` plans the
sequence (motion, subject, camera checks) but renders nothing; `track` stops where the tracker
would start (after every check of the sequence folder); `run` validates the suite but runs no job.
`gate` and `eval` run for real.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import math
import shutil
import tempfile
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import simbench.cli as cli
from simbench.runner import RunSummary, run_suite
from test_evaluation import make_sequence, make_track
from test_runner import FAKES, load, write_suite
from test_sequence_input import _write_sequence

# derandomize: the same examples on every run, so CI cannot go red by the luck of a draw (a new
# failure is found by running with --hypothesis-seed=N, then kept as an explicit example).
_FUZZ = settings(deadline=None, database=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                      HealthCheck.function_scoped_fixture])


def fuzz(n: int) -> settings:
    """Hypothesis settings of one fuzz test: n examples, no deadline (the machine is shared)."""
    return settings(_FUZZ, max_examples=n)
DELETE = object()  # a mutation that removes the key


# --- the contract -----------------------------------------------------------------------------------

def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of `simbench ARGV` run in process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def tree(root: Path) -> dict[str, str]:
    """Every path under `root` -> sha256 of its bytes ('dir' for folders)."""
    return {str(p.relative_to(root)): "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))}


def assert_contract(rc: int, err: str, *, names: tuple[str, ...], ok: tuple[int, ...] = (0,)) -> None:
    """Exit `ok`, or 2 with one non-empty line on stderr naming one of `names`, never a traceback."""
    assert "Traceback" not in err, err
    assert rc in (*ok, 2), f"exit {rc}: {err}"
    if rc == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].strip(), f"not one line: {err!r}"
        assert any(n in lines[0] for n in names), f"the line names none of {names}: {lines[0]}"


def assert_left(before: dict, after: dict, rc: int, expected_new: set[str] = frozenset()) -> None:
    """Nothing changed on failure; on success only `expected_new` paths were added."""
    if rc != 0:
        assert after == before, f"left behind: {sorted(set(after) ^ set(before))}"
    else:
        assert {k: v for k, v in after.items() if k in before} == before
        assert set(after) - set(before) <= set(expected_new), sorted(set(after) - set(before))


# --- mutation strategies ------------------------------------------------------------------------------

SPECIAL_NUMBERS = [0, -1, 1, 2, -0.0, 0.5, 1e-300, 5e-324, 1e308, -1e308, 2**31, 2**63, -(2**63) - 1, 10**30,
                   math.nan, math.inf, -math.inf]
SCALARS = st.one_of(
    st.booleans(),
    st.sampled_from(SPECIAL_NUMBERS),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["", "nan", "25", "css", "arm8", "body34", "*", "r_elbow", "mpjpe_mm", "../x", "\x00"]),
)
JUNK = st.one_of(
    SCALARS,
    st.lists(SCALARS, max_size=4),
    st.lists(st.lists(SCALARS, max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=6), SCALARS, max_size=3),
)


def _paths(doc, prefix=()) -> list[tuple]:
    """Every key / index path inside `doc` (containers included, the root not)."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_paths(v, prefix + (k,)))
    return out


def _near(value):
    """Values close to a valid one, so that many mutations still pass validation."""
    if isinstance(value, bool):
        return st.booleans()
    if isinstance(value, (int, float)):
        return st.sampled_from([value * f for f in (0, -1, 0.5, 2, 10, 1e6)] + [value + 1, value - 1])
    if isinstance(value, str):
        return st.sampled_from([value, value + "x", value.upper(), ""])
    if isinstance(value, list):
        return st.sampled_from([value[:-1], value[1:], value + value[-1:], list(reversed(value))]) if value \
            else st.just([])
    return JUNK


@st.composite
def mutated(draw, base: dict, max_mutations: int = 3) -> dict:
    """`base` (deep-copied) with 1..max_mutations changes: a value replaced by junk or a nearby
    value, a key deleted, an unknown key added, or the whole container swapped for junk."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, max_mutations))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = draw(st.sampled_from(("junk", "near", "near", "delete", "extra")))
        if op == "delete":
            del parent[key]
        elif op == "extra" and isinstance(parent, dict):
            parent[draw(st.sampled_from(("extra", "Name", "fps ", "seeds", "z")))] = draw(JUNK)
        elif op == "near":
            parent[key] = draw(_near(parent[key]))
        else:
            parent[key] = draw(JUNK)
    return doc


def toml_value(v) -> str:
    """One TOML value (inline tables for dicts)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_dumps(doc: dict) -> str:
    """A TOML document of `doc`: one `key = value` line per top-level key."""
    return "".join(f"{json.dumps(str(k))} = {toml_value(v)}\n" for k, v in doc.items())


@st.composite
def raw_text_mutation(draw, text: str) -> bytes:
    """The valid `text` as bytes, truncated, or with bytes inserted / overwritten (non-UTF-8 included)."""
    data = text.encode()
    i = draw(st.integers(0, len(data)))
    junk = draw(st.one_of(st.sampled_from([b"\xff", b"\xc3", b"\x00", b"\xed\xa0\x80", b"[", b"{", b'"', b"\n"]),
                          st.binary(min_size=1, max_size=6)))
    op = draw(st.sampled_from(("truncate", "insert", "overwrite")))
    if op == "truncate":
        return data[:i]
    if op == "insert":
        return data[:i] + junk + data[i:]
    return data[:i] + junk + data[i + len(junk):]


def write_doc(path: Path, doc, *, kind: str) -> None:
    """Write `doc` (a dict, or raw bytes) as TOML or JSON (NaN / Infinity as JSON's extensions)."""
    if isinstance(doc, bytes):
        path.write_bytes(doc)
    elif kind == "toml":
        path.write_text(toml_dumps(doc), encoding="utf-8", errors="surrogatepass")
    else:
        path.write_text(json.dumps(doc), encoding="utf-8")


# --- scene TOML: simbench generate (planned, not rendered) ----------------------------------------------

SCENE = {
    "description": "fuzz base: a tiny arm scene",
    "sequence": {"fps": 25, "duration_s": 0.12, "image_size": [64, 48]},
    "camera": {"fovy_deg": 45, "position": [1.9, -0.45, 1.35], "look_at": [0.0, -0.3, 1.15],
               "jitter": {"position_m": 0.02, "angle_deg": 0.5}, "znear": 0.05, "zfar": 50.0},
    "subject": {"model": "arm8", "texture": "stripes", "stature_range": [1.65, 1.85],
                "length_variation": 0.05, "flesh_variation": 0.05, "loose_clothing": 0.0},
    "motion": [{"name": "arm_bend_rotate", "start_s": 0.0, "duration_s": 0.12,
                "params": {"arm": "right", "elbow_amplitude": 0.45, "depth_amplitude": 0.5, "rate_hz": 0.3}}],
    "clutter": {"background": "collage", "floor": "none", "props": 3, "pillar": True, "backdrop_distance_m": 1.2},
    "lighting": {"uneven": True, "specular": False, "shadows": False, "intensity": 1.0},
    "render": {"multisample": False},
    "noise": {"sigma": 2.0, "motion_blur": 0.0, "blur_samples": 4},
    "init": {"click_noise_px": 2.0},
    "outputs": {"masks": True, "depth": False, "parts": False, "flow": False},
    "physics": {"enabled": False},
}


class _Planned(Exception):
    """The stubbed generate was reached with a validated, planned scene."""


def _plan_only(scene, out, seed, force=False, progress=True):
    from simbench.generation.generate import plan_sequence

    if scene.physics.enabled or scene.sequence.num_frames > 50:
        raise _Planned  # valid, and planning it would take long: the spec's validation is what is fuzzed
    plan_sequence(scene, seed)  # motion synthesis and the per-frame view checks raise InputError here
    raise _Planned


def check_generate(doc) -> str:
    with tempfile.TemporaryDirectory() as tmp, pytest.MonkeyPatch.context() as mp:
        tmp = Path(tmp)
        mp.setattr("simbench.generation.generate.generate", _plan_only)
        scene = tmp / "fuzz-scene.toml"
        write_doc(scene, doc, kind="toml")
        before = tree(tmp)
        try:
            rc, _, err = run_cli(["generate", scene, "--out", tmp / "seq", "--seed", 0, "--quiet"])
        except _Planned:
            return "planned"
        assert_contract(rc, err, names=(str(scene),))
        assert rc == 2  # a run that returns normally without reaching generate() is not possible
        assert_left(before, tree(tmp), rc)
        return "refused"


@fuzz(60)
@given(mutated(SCENE))
@example({**SCENE, "sequence": {**SCENE["sequence"], "duration_s": 0.001}})  # 1 frame: refused
@example({**SCENE, "sequence": {**SCENE["sequence"], "fps": math.inf}})
def test_fuzzed_scene_toml_is_planned_or_refused_in_one_line(doc):
    check_generate(doc)


def test_the_scene_base_is_valid():
    assert check_generate(SCENE) == "planned"  # else the fuzzing above only sees refusals


@fuzz(25)
@given(raw_text_mutation(toml_dumps(SCENE)))
def test_scene_toml_with_broken_bytes_is_refused_in_one_line(data):
    check_generate(data)


# --- suite TOML: simbench run (validated, no job run) ---------------------------------------------------

SUITE = {
    "schema_version": 1, "name": "fuzz", "description": "fuzz base", "scenes": ["ci-arm", "ci-body"],
    "seeds": [0, 1], "variants": ["css", "ss"],
    "eval": {"recover_window": 10, "min_hold": 3, "lost_threshold_mm": 150.0},
    "overrides": {"css": {"search": {"scale": 4.0}, "budget": {"evals_per_frame": 100}}},
}


def check_run(doc) -> int:
    calls = []

    def fake_run_suite(suite, results, **kw):
        calls.append(suite)
        return RunSummary(suite.name, Path(results) / suite.name, ())

    with tempfile.TemporaryDirectory() as tmp, pytest.MonkeyPatch.context() as mp:
        tmp = Path(tmp)
        mp.setattr("simbench.runner.run_suite", fake_run_suite)
        path = tmp / "fuzz-suite.toml"
        write_doc(path, doc, kind="toml")
        before = tree(tmp)
        rc, _, err = run_cli(["run", path, "--results", tmp / "results", "--sequences", tmp / "seqs"])
        assert_contract(rc, err, names=(str(path),))
        assert (rc == 0) == bool(calls)
        assert_left(before, tree(tmp), rc)
        return rc


@fuzz(60)
@given(mutated(SUITE))
@example({**SUITE, "overrides": {"css": {"search": {"scale": math.nan}}}})
def test_fuzzed_suite_toml_runs_or_is_refused_in_one_line(doc):
    check_run(doc)


def test_the_suite_base_is_valid():
    assert check_run(SUITE) == 0


@fuzz(20)
@given(raw_text_mutation(toml_dumps(SUITE)))
def test_suite_toml_with_broken_bytes_is_refused_in_one_line(data):
    check_run(data)


# --- gates TOML: simbench gate on a real (fake-job) results folder ---------------------------------------

GATES = {
    "schema_version": 1,
    "gate": [{"scene": "toy-*", "variant": "good", "metric": "mpjpe_mm", "max": 1.0, "aggregate": "mean"},
             {"variant": "noisy", "metric": "tracked_frac", "min": 0.5, "aggregate": "worst"}],
}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """results/toy/ from the runner with the fake job pair (variants good, noisy; seeds 0-1)."""
    tmp = tmp_path_factory.mktemp("fuzz-gate")
    run_suite(load(write_suite(tmp, variants=("good", "noisy"), seeds=(0, 1))), tmp / "results",
              sequences=tmp / "seqs", workers=1, fns=FAKES)
    return tmp / "results" / "toy"


def check_gate(results: Path, doc) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz-gates.toml"
        write_doc(path, doc, kind="toml")
        before = tree(results)
        rc, _, err = run_cli(["gate", results, "--gates", path])
        assert_contract(rc, err, names=(str(path),), ok=(0, 1))
        assert tree(results) == before
        return rc


@fuzz(60)
@given(doc=mutated(GATES))
@example(doc={"schema_version": 1, "gate": [1, 2]})
@example(doc={"schema_version": 1, "gate": [["metric", "max"]]})
@example(doc={"schema_version": 1, "gate": [{"metric": ["mpjpe_mm"], "max": 1.0}]})
def test_fuzzed_gates_toml_checks_or_is_refused_in_one_line(results, doc):
    check_gate(results, doc)


def test_the_gates_base_is_valid(results):
    assert check_gate(results, GATES) == 0


@fuzz(20)
@given(data=raw_text_mutation(toml_dumps(GATES)))
def test_gates_toml_with_broken_bytes_is_refused_in_one_line(results, data):
    check_gate(results, data)


# --- meta.json / init.json: simbench track (every check of the folder, no tracking) ------------------------

@pytest.fixture(scope="module")
def track_seq(tmp_path_factory):
    """A hand-made arm8 sequence folder (64x48, 2 frames) the tracker would accept."""
    return _write_sequence(tmp_path_factory.mktemp("fuzz-track") / "seq")


class _Tracking(Exception):
    """The stubbed tracker was reached: every check of the sequence folder passed."""


def _no_tracking(*args, **kwargs):
    raise _Tracking


def check_track(base_seq: Path, file: str, doc) -> str:
    with tempfile.TemporaryDirectory() as tmp, pytest.MonkeyPatch.context() as mp:
        tmp = Path(tmp)
        mp.setattr("simbench.track_output.image_problem", _no_tracking)
        seq = shutil.copytree(base_seq, tmp / "seq")
        if doc is DELETE:
            (seq / file).unlink()
        else:
            write_doc(seq / file, doc, kind="json")
        before = tree(tmp)
        try:
            rc, _, err = run_cli(["track", seq, "--variant", "css", "--out", tmp / "out" / "track.npz",
                                  "--no-progress"])
        except _Tracking:
            return "tracking"
        assert_contract(rc, err, names=(str(seq),))
        assert rc == 2
        assert_left(before, tree(tmp), rc)
        return "refused"


def _meta(seq: Path) -> dict:
    return json.loads((seq / "meta.json").read_text())


def _init(seq: Path) -> dict:
    return json.loads((seq / "init.json").read_text())


@fuzz(50)
@given(data=st.data())
def test_fuzzed_meta_json_is_tracked_or_refused_in_one_line(track_seq, data):
    check_track(track_seq, "meta.json", data.draw(mutated(_meta(track_seq))))


@pytest.mark.parametrize("body_model", [[], {}, 3, None])
def test_meta_json_body_model_not_a_name_is_one_line(track_seq, body_model):
    # Found by the fuzzer (a list raised 'unhashable type' from the registry lookup).
    check_track(track_seq, "meta.json", {**_meta(track_seq), "body_model": body_model})


@fuzz(40)
@given(data=st.data())
def test_fuzzed_init_json_is_tracked_or_refused_in_one_line(track_seq, data):
    check_track(track_seq, "init.json", data.draw(mutated(_init(track_seq))))


@fuzz(25)
@given(data=st.data(), file=st.sampled_from(["meta.json", "init.json"]))
def test_meta_and_init_json_with_broken_bytes_are_refused_in_one_line(track_seq, data, file):
    text = (track_seq / file).read_text()
    doc = data.draw(st.one_of(raw_text_mutation(text), JUNK, st.just(DELETE)))
    check_track(track_seq, file, doc)


def test_the_track_base_is_valid(track_seq):
    assert check_track(track_seq, "meta.json", _meta(track_seq)) == "tracking"


# --- meta.json and track.npz: simbench eval (for real) -------------------------------------------------------

@pytest.fixture(scope="module")
def eval_seq(tmp_path_factory):
    """A hand-made arm8 sequence folder (meta.json, gt.npz; 6 frames) and a valid track of it."""
    tmp = tmp_path_factory.mktemp("fuzz-eval")
    seq = make_sequence(tmp / "seq", T=6)
    track = make_track(tmp / "track.npz", np.load(seq / "gt.npz")["joints_cam"] + 0.01)
    return seq, track


def check_eval(eval_seq, *, meta=None, track=None) -> int:
    """Eval with meta.json replaced by `meta` and/or track.npz by `track` (a dict of arrays or bytes)."""
    base_seq, base_track = eval_seq
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        seq = shutil.copytree(base_seq, tmp / "seq")
        track_path = tmp / "track.npz"
        shutil.copy(base_track, track_path)
        if meta is not None:
            write_doc(seq / "meta.json", meta, kind="json")
        if isinstance(track, bytes):
            track_path.write_bytes(track)
        elif track is not None:
            with open(track_path, "wb") as f:
                np.savez(f, **track)
        before = tree(tmp)
        rc, _, err = run_cli(["eval", seq, track_path, "--json", tmp / "out" / "metrics.json"])
        assert_contract(rc, err, names=(str(seq), str(track_path)))
        assert_left(before, tree(tmp), rc, {"out", "out/metrics.json"})
        if rc == 0:
            doc = json.loads((tmp / "out" / "metrics.json").read_text())  # strict JSON: no NaN
            assert doc["schema_version"] == 1
        return rc


@fuzz(50)
@given(data=st.data())
def test_fuzzed_meta_json_is_scored_or_refused_in_one_line(eval_seq, data):
    check_eval(eval_seq, meta=data.draw(st.one_of(mutated(_meta(eval_seq[0])), JUNK)))


def test_the_eval_base_is_valid(eval_seq):
    assert check_eval(eval_seq) == 0


def _dtype_variants(a: np.ndarray):
    out = []
    for dtype in (np.int64, np.float32, np.float16, bool, np.complex128, np.uint8, str, "S"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # complex -> real, overflow to inf: wanted here
                out.append(a.astype(dtype))
        except (ValueError, TypeError, UnicodeEncodeError):  # a string that is no number
            out.append(np.zeros(a.shape, dtype))
    return out


def _shape_variants(a: np.ndarray):
    out = [np.array(1.0), np.zeros((0,) + a.shape[1:], a.dtype), a[None], a.reshape(-1)]
    if a.ndim:
        out += [a[:-1], np.concatenate([a, a[:1]]), a[..., :1] if a.shape[-1] > 1 else np.repeat(a, 2, -1)]
    return out


def _value_variants(a: np.ndarray):
    if a.dtype.kind != "f":
        return [np.array("x"), np.array(["1"]), np.array(2), np.array(math.nan), np.array(True),
                np.array(b"\xff"), np.array([1, 1])]
    out = []
    for fill in (math.nan, math.inf, -math.inf, 1e308, -1e6, 0.0):
        b = a.copy()
        b.reshape(-1)[:: max(1, b.size // 3)] = fill
        out.append(b)
    return out


@st.composite
def mutated_track(draw, base: dict):
    arrays = dict(base)
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(sorted(arrays) + ["extra"]))
        op = draw(st.sampled_from(("delete", "dtype", "shape", "value", "value")))
        a = arrays.get(key, np.zeros(3))
        if op == "delete":
            arrays.pop(key, None)
        elif op == "dtype":
            arrays[key] = draw(st.sampled_from(_dtype_variants(a)))
        elif op == "shape":
            arrays[key] = draw(st.sampled_from(_shape_variants(a)))
        else:
            arrays[key] = draw(st.sampled_from(_value_variants(a)))
    return arrays


def _track_arrays(eval_seq) -> dict:
    with np.load(eval_seq[1]) as z:
        return {k: z[k] for k in z.files}


@fuzz(80)
@given(data=st.data())
def test_fuzzed_track_npz_is_scored_or_refused_in_one_line(eval_seq, data):
    check_eval(eval_seq, track=data.draw(mutated_track(_track_arrays(eval_seq))))


@fuzz(20)
@given(data=st.data())
def test_track_npz_with_broken_bytes_is_refused_in_one_line(eval_seq, data):
    raw = eval_seq[1].read_bytes()
    i = data.draw(st.integers(0, len(raw)))
    junk = data.draw(st.binary(min_size=1, max_size=64))
    mutated_raw = data.draw(st.sampled_from([raw[:i], raw[:i] + junk + raw[i + len(junk):], junk]))
    check_eval(eval_seq, track=mutated_raw)


def test_track_npz_given_as_a_single_npy_or_with_pickled_objects_is_refused(eval_seq):
    buf = io.BytesIO()
    np.save(buf, np.zeros((6, 8, 3)))
    assert check_eval(eval_seq, track=buf.getvalue()) == 2
    arrays = _track_arrays(eval_seq)
    arrays["variant"] = np.array([{"a": 1}], dtype=object)
    assert check_eval(eval_seq, track=arrays) == 2


# --- what the fuzzing found (each was a traceback or an accepted junk value) --------------------------------

@pytest.mark.parametrize("doc, field", [
    ({"schema_version": 1, "gate": [1, 2]}, "gate[0]"),                          # TypeError: int not iterable
    ({"schema_version": 1, "gate": [["metric", "max"]]}, "gate[0]"),             # AttributeError: list.get
    ({"schema_version": 1, "gate": [{"metric": ["mpjpe_mm"], "max": 1.0}]}, "gate[0].metric"),  # unhashable
])
def test_gates_that_are_not_tables_are_refused(results, doc, field):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "g.toml"
        write_doc(path, doc, kind="toml")
        rc, _, err = run_cli(["gate", results, "--gates", path])
    assert rc == 2 and f"{path}: {field}: " in err


@pytest.mark.parametrize("table", [{"lost_threshold_mm": math.nan}, {"min_dz_frac": math.inf},
                                   {"w_min": -math.inf}])
def test_suite_eval_values_must_be_finite(table):
    assert check_run({**SUITE, "eval": table}) == 2  # NaN lost_threshold_mm was accepted: nothing tracked


@pytest.mark.parametrize("meta, field", [
    (False, "top level"),                                    # TypeError: bool is not iterable
    ([1, 2], "top level"),
    ("__folder__", "file"),                                  # IsADirectoryError
    ("__edit__seed=\"abc\"", "seed"),                        # ValueError: int("abc")
    ("__edit__seed=inf", "seed"),                            # OverflowError: int(inf)
    ("__edit__joint_names=5", "joint_names"),                # TypeError: int is not iterable
    ("__edit__joint_names=[[1]]", "joint_names"),            # TypeError: unhashable list
    ("__edit__limbs=[[\"r_elbow\", \"r_wrist\", \"x\"]]", "limbs"),
    ("__edit__num_frames=true", "num_frames"),               # True taken as 1 frame
    ("__edit__K=[[NaN,0,0],[0,1,0],[0,0,1]]", "K"),
])
def test_eval_refuses_a_bad_meta_json_in_one_line(eval_seq, meta, field):
    base_seq, base_track = eval_seq
    with tempfile.TemporaryDirectory() as tmp:
        seq = shutil.copytree(base_seq, Path(tmp) / "seq")
        path = seq / "meta.json"
        if meta == "__folder__":
            path.unlink()
            path.mkdir()
        elif isinstance(meta, str):
            key, value = meta.removeprefix("__edit__").split("=", 1)
            write_doc(path, {**_meta(base_seq), key: json.loads(value.replace("inf", "Infinity"))}, kind="json")
        else:
            write_doc(path, meta, kind="json")
        before = tree(Path(tmp))
        rc, _, err = run_cli(["eval", seq, base_track, "--json", Path(tmp) / "m.json"])
        assert rc == 2 and f"{path}: {field}: " in err and len(err.splitlines()) == 1
        assert tree(Path(tmp)) == before


@pytest.mark.parametrize("version", [np.array("x"), np.array(1 + 0j), np.array(True), np.array(math.nan)])
def test_eval_refuses_a_track_schema_version_that_is_no_integer(eval_seq, version):
    arrays = {**_track_arrays(eval_seq), "schema_version": version}  # 'x', complex: int() raised
    assert check_eval(eval_seq, track=arrays) == 2


def test_eval_refuses_a_track_npz_with_corrupt_compressed_data(eval_seq):
    """A deflated member whose data is damaged gave a zlib.error traceback."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **_track_arrays(eval_seq))
    raw = bytearray(buf.getvalue())
    with zipfile.ZipFile(io.BytesIO(bytes(raw))) as z:
        info = z.getinfo("joints_cam.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)  # local header, then the data
    raw[start + 40 : start + 48] = b"\xff" * 8
    assert check_eval(eval_seq, track=bytes(raw)) == 2
