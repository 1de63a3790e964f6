"""`simbench gate`: thresholds on a results folder built by the runner with the fake job pair."""

import json
import math
import shutil

import pytest

import simbench.cli as cli
from simbench.studies.gate import GateStatus, check_gates, load_gates
from simbench.runner import SUITE_FILE, load_results, read_suite_record, run_suite
from test_runner import FAKES, load, write_suite
from tracker.errors import InputError


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """results/toy/ with variants good (exact), noisy (about 50 mm) and boom (fails), seeds 0-1."""
    tmp = tmp_path_factory.mktemp("gate")
    suite = load(write_suite(tmp, variants=("good", "noisy", "boom"), seeds=(0, 1)))
    run_suite(suite, tmp / "results", sequences=tmp / "seqs", workers=2, fns=FAKES)
    return tmp / "results" / "toy"


def gates(tmp_path, body: str):
    path = tmp_path / "gates.toml"
    path.write_text("schema_version = 1\n" + body)
    return path


def gate_cli(*argv) -> int:
    return cli.main(["gate", *map(str, argv)])


def test_above_threshold_exits_0(results, tmp_path, capsys):
    g = gates(tmp_path, '[[gate]]\nvariant = "good"\nmetric = "mpjpe_mm"\nmax = 1.0\n'
                        '[[gate]]\nvariant = "no*y"\nmetric = "tracked_frac"\nmin = 0.9\naggregate = "worst"\n')
    assert gate_cli(results, "--gates", g) == 0
    assert "2/2 checks pass" in capsys.readouterr().out


def test_below_threshold_exits_1_with_the_failing_rows(results, tmp_path, capsys):
    g = gates(tmp_path, '[[gate]]\nscene = "toy-*"\nvariant = "*"\nmetric = "mpjpe_mm"\nmax = 20.0\n')
    assert gate_cli(results, "--gates", g) == 1
    out = capsys.readouterr().out.splitlines()
    failing = [l for l in out if not l.startswith("gate:")]
    assert len(failing) == 2
    assert any("noisy" in l and "PAST THRESHOLD" in l and "max 20" in l for l in failing)
    assert any("boom" in l and "JOB FAILED" in l and "tracker exploded" in l for l in failing)
    assert "1/3 checks pass" in out[-1]


def test_mean_and_worst_aggregates(results, tmp_path):
    rows = load_results(results)
    noisy = [r.metrics["mpjpe_mm"] for r in rows if r.variant == "noisy"]
    assert len(noisy) == 2 and noisy[0] != noisy[1]
    mid = sum(noisy) / 2
    rules = load_gates(gates(tmp_path, f'[[gate]]\nvariant = "noisy"\nmetric = "mpjpe_mm"\nmax = {mid + 1e-6}\n'
                                       f'[[gate]]\nvariant = "noisy"\nmetric = "mpjpe_mm"\nmax = {mid + 1e-6}\n'
                                       'aggregate = "worst"\n'))
    mean, worst = check_gates(rules, rows, read_suite_record(results))
    assert mean.passed and mean.value == pytest.approx(mid)
    assert worst.status is GateStatus.THRESHOLD and worst.value == pytest.approx(max(noisy))


def test_rule_matching_nothing_fails(results, tmp_path):
    rules = load_gates(gates(tmp_path, '[[gate]]\nscene = "ci-arm"\nmetric = "mpjpe_mm"\nmax = 100\n'))
    (check,) = check_gates(rules, load_results(results), read_suite_record(results))
    assert check.status is GateStatus.NO_RESULTS


@pytest.mark.parametrize("body, field", [
    ('[[gate]]\nmetric = "mpjpe"\nmax = 1\n', "gate[0].metric"),
    ('[[gate]]\nmetric = "mpjpe_mm"\n', "gate[0]"),
    ('[[gate]]\nmetric = "mpjpe_mm"\nmax = "low"\n', "gate[0].max"),
    ('[[gate]]\nmetric = "mpjpe_mm"\nmax = 1\naggregate = "median"\n', "gate[0].aggregate"),
    ('[[gate]]\nmetric = "mpjpe_mm"\nmax = 1\nthreshold = 2\n', "gate[0].threshold"),
])
def test_bad_gates_file_is_an_input_error(tmp_path, body, field):
    path = gates(tmp_path, body)
    with pytest.raises(InputError) as err:
        load_gates(path)
    assert err.value.source == str(path) and err.value.field == field


def test_missing_results_folder_exits_2(tmp_path, capsys):
    g = gates(tmp_path, '[[gate]]\nmetric = "mpjpe_mm"\nmax = 1\n')
    assert gate_cli(tmp_path / "nope", "--gates", g) == 2
    assert "nope" in capsys.readouterr().err


@pytest.fixture
def copy(results, tmp_path):
    """A private copy of the module's results folder, to damage."""
    return shutil.copytree(results, tmp_path / "results" / "toy")


def metric_values(root, variant: str, metric: str) -> dict[int, float]:
    return {r.seed: r.metrics[metric] for r in load_results(root) if r.variant == variant}


def failing_lines(out: str) -> list[str]:
    return [l for l in out.splitlines() if not l.startswith("gate:")]


def set_metric(root, key: str, metric: str, text: str) -> None:
    """Rewrite one metric of a job's metrics.json as the literal JSON `text` (null, NaN, ...)."""
    path = root / key / "metrics.json"
    doc = json.loads(path.read_text())
    doc["metrics"][metric] = "__X__"
    path.write_text(json.dumps(doc).replace('"__X__"', text))


@pytest.mark.parametrize("text", ["null", "NaN", "Infinity", '"12.0"'])
def test_undefined_metric_of_one_seed_fails_naming_it(copy, tmp_path, capsys, text):
    set_metric(copy, "toy-arm/seed-1/good", "mpjpe_mm", text)
    g = gates(tmp_path, '[[gate]]\nvariant = "good"\nmetric = "mpjpe_mm"\nmax = 1e9\n')
    assert gate_cli(copy, "--gates", g) == 1
    (line,) = failing_lines(capsys.readouterr().out)
    assert "NO VALUE" in line and "seed 1:" in line and "mpjpe_mm" in line and "good" in line


def test_metric_undefined_for_every_seed_fails(copy, tmp_path, capsys):
    for seed in (0, 1):
        set_metric(copy, f"toy-arm/seed-{seed}/noisy", "tracked_frac", "null")
    g = gates(tmp_path, '[[gate]]\nvariant = "noisy"\nmetric = "tracked_frac"\nmin = 0\n')
    assert gate_cli(copy, "--gates", g) == 1
    (line,) = failing_lines(capsys.readouterr().out)
    assert "NO VALUE" in line and "seed 0, 1:" in line and "n/a" in line


@pytest.mark.parametrize("deleted", [(1,), (0, 1)])
def test_fewer_seeds_than_the_suite_declares_fails(copy, tmp_path, capsys, deleted):
    for seed in deleted:
        shutil.rmtree(copy / f"toy-arm/seed-{seed}/good")
    g = gates(tmp_path, '[[gate]]\nvariant = "good"\nmetric = "mpjpe_mm"\nmax = 1e9\n')
    assert gate_cli(copy, "--gates", g) == 1
    (line,) = failing_lines(capsys.readouterr().out)
    seeds = ", ".join(map(str, deleted))
    assert "MISSING SEEDS" in line and f"seed {seeds} of the declared 0, 1" in line
    assert f"n={2 - len(deleted)}" in line


def test_results_without_suite_record_fail(copy, tmp_path, capsys):
    (copy / SUITE_FILE).unlink()
    g = gates(tmp_path, '[[gate]]\nvariant = "good"\nmetric = "mpjpe_mm"\nmax = 1e9\n')
    assert gate_cli(copy, "--gates", g) == 1
    (line,) = failing_lines(capsys.readouterr().out)
    assert "MISSING SEEDS" in line and SUITE_FILE in line


def test_hidden_and_undeclared_job_folders_are_not_counted(copy, tmp_path, capsys):
    good = copy / "toy-arm/seed-0/good"
    shutil.copytree(good, good.with_name(".good.x1.partial"))     # a stale staging folder
    shutil.copytree(good, copy / "toy-arm/.seed-5/good")           # a hidden copy
    rec = json.loads((good / "job.json").read_text())
    extra = copy / "toy-arm/seed-7/good"                           # a seed the suite does not declare
    shutil.copytree(good, extra)
    (extra / "job.json").write_text(json.dumps({**rec, "seed": 7, "status": "failed", "error": "old"}))
    assert sorted(r.seed for r in load_results(copy) if r.variant == "good") == [0, 1, 7]
    g = gates(tmp_path, '[[gate]]\nvariant = "good"\nmetric = "mpjpe_mm"\nmax = 1e9\n')
    assert gate_cli(copy, "--gates", g, "--all") == 0
    (line,) = failing_lines(capsys.readouterr().out)
    assert line.startswith("PASS") and "n=2" in line


def bound_rule(tmp_path, variant, metric, bound, value, aggregate):
    return load_gates(gates(tmp_path, f'[[gate]]\nvariant = "{variant}"\nmetric = "{metric}"\n'
                                      f'{bound} = {value!r}\naggregate = "{aggregate}"\n'))


@pytest.mark.parametrize("aggregate", ["mean", "worst"])
def test_a_value_on_a_bound_passes_and_just_past_it_fails(results, tmp_path, aggregate):
    rows, suite = load_results(results), read_suite_record(results)
    values = metric_values(results, "noisy", "mpjpe_mm")
    assert len(values) == 2 and len(set(values.values())) == 2
    for bound, far, step in (("max", 1e9, -math.inf), ("min", -1e9, math.inf)):
        (probe,) = check_gates(bound_rule(tmp_path, "noisy", "mpjpe_mm", bound, far, aggregate), rows, suite)
        value = probe.value  # the aggregate the gate compares: for "worst" one seed's value as stored
        if aggregate == "worst":
            assert value == (max if bound == "max" else min)(values.values())
        else:
            assert value == pytest.approx(sum(values.values()) / 2, rel=1e-12)
        (on,) = check_gates(bound_rule(tmp_path, "noisy", "mpjpe_mm", bound, value, aggregate), rows, suite)
        assert on.status is GateStatus.PASS, (bound, on)
        past = math.nextafter(value, step)
        (off,) = check_gates(bound_rule(tmp_path, "noisy", "mpjpe_mm", bound, past, aggregate), rows, suite)
        assert off.status is GateStatus.THRESHOLD, (bound, off)


def test_worst_with_both_bounds_checks_each_extreme(results, tmp_path):
    rows, suite = load_results(results), read_suite_record(results)
    lo, hi = sorted(metric_values(results, "noisy", "mpjpe_mm").values())
    body = '[[gate]]\nvariant = "noisy"\nmetric = "mpjpe_mm"\naggregate = "worst"\n'
    for bounds, ok in (((lo, hi), True), ((math.nextafter(lo, math.inf), hi), False),
                       ((lo, math.nextafter(hi, -math.inf)), False)):
        rules = load_gates(gates(tmp_path, body + f"min = {bounds[0]!r}\nmax = {bounds[1]!r}\n"))
        (c,) = check_gates(rules, rows, suite)
        assert c.passed is ok, (bounds, c)
