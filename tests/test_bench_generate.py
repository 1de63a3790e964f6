"""`simbench bench generate`'s start-up measurement: a command's time to its first frame, read off
its progress bar. Fake commands stand in for the generator (they draw the same tqdm bar), and one
slow test runs the real `simbench generate`. No timing is asserted, only what the numbers mean."""

from __future__ import annotations

import sys

import pytest

from simbench.benchmarks.generate import startup


def _python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def test_startup_is_read_off_the_progress_bar():
    # Frame 0 is done only after its 0.3 s body: the first-frame time cannot be earlier, and the
    # whole run (three frames) cannot be shorter than it.
    first, wall, cpu = startup(_python(
        "import time\nfrom tqdm import tqdm\nfor t in tqdm(range(3), desc='generate x'):\n    time.sleep(0.3 if t == 0 else 0.0)"))
    assert 0.3 <= first <= wall and cpu > 0


def test_startup_refuses_a_command_that_fails_or_shows_no_frame():
    with pytest.raises(RuntimeError, match="exited 3: boom"):
        startup(_python("import sys\nprint('boom', file=sys.stderr)\nsys.exit(3)"))
    with pytest.raises(RuntimeError, match="showed no frame done"):
        startup(_python("from tqdm import tqdm\nfor _ in tqdm(range(0), total=5, desc='generate x'): pass"))


@pytest.mark.slow
@pytest.mark.render
def test_startup_of_the_real_generate_command(tmp_path):
    out = tmp_path / "seq"
    first, wall, _ = startup([sys.executable, "-m", "simbench.cli", "generate", "ci-arm", "--out", str(out),
                              "--seed", "0"])
    assert first < wall and (out / "meta.json").is_file()
