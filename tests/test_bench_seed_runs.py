"""simbench.benchmarks.seed_runs: every (scene, seed) generated once, jobs run in order, folder gone."""

from pathlib import Path

import pytest

from simbench.benchmarks.seed_runs import map_over_sequences


@pytest.mark.render
def test_jobs_run_over_each_generated_sequence_in_order():
    seen = []

    def jobs_of(scene, seed, seq, tmp):
        assert (Path(seq) / "gt.npz").is_file() and Path(seq).parent == Path(tmp)
        seen.append((scene, seed, Path(tmp)))
        return [(scene, seed, k) for k in range(2)]

    # repr is a module-level function the spawned workers can unpickle.
    out = map_over_sequences("test-seed-runs-", ("ci-arm",), (1, 0), jobs_of, repr, workers=2)
    assert out == [repr(("ci-arm", s, k)) for s in (1, 0) for k in range(2)]
    assert [s[:2] for s in seen] == [("ci-arm", 1), ("ci-arm", 0)]
    assert not seen[0][2].exists()
