"""`simbench gate`: thresholds on a results folder built by the runner with the fake job pair."""

import pytest

import simbench.cli as cli
from simbench.gate import GateStatus, check_gates, load_gates
from simbench.runner import load_results, run_suite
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
    mean, worst = check_gates(rules, rows)
    assert mean.passed and mean.value == pytest.approx(mid)
    assert worst.status is GateStatus.THRESHOLD and worst.value == pytest.approx(max(noisy))


def test_rule_matching_nothing_fails(results, tmp_path):
    rules = load_gates(gates(tmp_path, '[[gate]]\nscene = "ci-arm"\nmetric = "mpjpe_mm"\nmax = 100\n'))
    (check,) = check_gates(rules, load_results(results))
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
