"""simbench.benchmarks.texture: the clothing edit and the report's cells."""

import dataclasses

from simbench.benchmarks import TARGETS, load_target
from simbench.benchmarks import texture as tx
from simbench.generation.scenes import load_scene


def test_registered():
    target = load_target("texture")
    assert TARGETS["texture"] == target.__name__ and target.RESULTS_FILE == "results/texture.md"


def test_dressed_changes_the_clothing_texture_alone():
    spec = load_scene("arm-clutter")
    assert spec.subject.texture == tx.TEXTURES[0]          # the first row is the scene as it is
    edited = tx.dressed("loose-plaid")(spec)
    assert edited.subject.texture == "loose-plaid"
    others = [f.name for f in dataclasses.fields(spec.subject) if f.name != "texture"]
    assert [getattr(edited.subject, n) for n in others] == [getattr(spec.subject, n) for n in others]
    assert (edited.camera, edited.motion, edited.clutter, edited.lighting) == \
        (spec.camera, spec.motion, spec.clutter, spec.lighting)


def test_every_scene_is_striped_as_it_is():
    assert all(load_scene(s).subject.texture == tx.TEXTURES[0] == "stripes" for s in tx.SCENES)


def test_report_pools_nodes_and_pairs_seeds_to_the_scene_as_it_is():
    # seed -> (ratios, end-point errors, mpjpe mm, tracked, the oracle run's mpjpe mm, its tracked)
    table = {
        ("ci-arm", "stripes"): {0: ([0.2, 0.4], [2.0, 1.0], 100.0, 0.5, 30.0, 1.0),
                                1: ([0.6], [3.0], 120.0, 0.7, 20.0, 0.9)},
        ("ci-arm", "loose-plaid"): {0: ([0.9, 1.0], [0.2, 0.4], 40.0, 1.0, 34.0, 1.0),
                                    1: ([0.8], [0.3], 80.0, 0.9, 30.0, 0.8)},
    }
    out = tx.report(table, scenes=("ci-arm",), textures=("stripes", "loose-plaid"), seeds=(0, 1))
    assert f"{tx.ORACLE_VARIANT} (oracle) MPJPE mm" in out.splitlines()[4]
    rows = [line for line in out.splitlines() if line.startswith("| ci-arm")]
    assert rows[0] == "| ci-arm | stripes | 0.40 | 2.00 | 110 ± 14 | - | 0.60 ± 0.14 | 25 ± 7 | - | 0.95 ± 0.07 |"
    # plaid - stripes per seed: measured -60 and -40 -> mean -50, SE 10; oracle +4 and +10 -> +7, SE 3
    assert rows[1] == ("| ci-arm | loose-plaid | 0.90 | 0.30 | 60 ± 28 | -50.0 ± 10.0 | 0.95 ± 0.07 "
                       "| 32 ± 3 | +7.0 ± 3.0 | 0.90 ± 0.14 |")
