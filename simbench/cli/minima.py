"""`simbench minima`: the sampling study of the paper's section 7 (Table 1, Figures 13 and 5).

Each body model's pose comes from a generated sequence: `--sequence DIR` for the study model, or
else the built-in scene for the model (body-complex-dark for body34, ci-body for body30, ci-arm for arm8), generated into a
temporary folder with `--scene-seed`. `--synthetic` uses poses drawn within the joint limits instead.
Figure 5's spectra are computed for every model of `--spectrum-models` at its own pose.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from tracker.errors import InputError
from tracker.skeleton import SKELETONS

if TYPE_CHECKING:
    from simbench.studies.minima import MinimaStudyResult


def _floats(flag: str, text: str, positive: bool = True) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InputError(flag, "value", f"comma-separated numbers, got {text!r}") from None
    if not vals or (positive and any(not v > 0 for v in vals)):
        raise InputError(flag, "value", f"one or more positive numbers, got {text!r}")
    return vals


def _ints(flag: str, text: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InputError(flag, "value", f"comma-separated non-negative integers, got {text!r}") from None
    if not vals or any(v < 0 for v in vals) or len(set(vals)) != len(vals):
        raise InputError(flag, "value", f"distinct non-negative integers, got {text!r}")
    return vals


def _models(flag: str, text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [n for n in names if n not in SKELETONS]
    if not names or bad:
        raise InputError(flag, "value", f"comma-separated body models from {', '.join(SKELETONS)}")
    return names


def _positive(flag: str, value: float) -> float:
    if not value > 0:
        raise InputError(flag, "value", f"a positive number, got {value!r}")
    return value


def _print_replicate(seed: int, result: MinimaStudyResult) -> None:
    print(f"seed {seed}: " + ", ".join(
        f"{m.value} s={s:g}: {summ.n_minima} minima" for (m, s), summ in result.summaries().items()))


def run(args: argparse.Namespace) -> int:
    # Imported here, not at start-up: the study needs the tracker's compiled kernels and matplotlib.
    from simbench.atomic import staging_dir
    from simbench.studies.minima import ExploreSettings, MergeTolerance, MinimaRun, run_minima
    from simbench.studies.minima_report import write_minima_report

    # The parser leaves these None (it imports no study code): the study's own defaults.
    max_iter = ExploreSettings.max_iter if args.max_iter is None else args.max_iter
    merge_param = MergeTolerance.param if args.merge_param is None else args.merge_param
    merge_cost = MergeTolerance.cost_rel if args.merge_cost is None else args.merge_cost
    scales = _floats("--scales", args.scales)
    seeds = _ints("--seeds", args.seeds)
    spectrum_models = _models("--spectrum-models", args.spectrum_models)
    _positive("--sigma-px", args.sigma_px)
    if args.samples < 1 or max_iter < 1:
        raise InputError("--samples/--max-iter", "value", "positive integers")
    if args.sequence is not None and args.synthetic:
        raise InputError("--sequence", "value", "either --sequence or --synthetic, not both")
    if args.sequence is not None and not Path(args.sequence).is_dir():
        raise InputError(args.sequence, "sequence folder", "an existing directory made by `simbench generate`")
    settings = ExploreSettings(
        scales=scales, samples=args.samples, max_iter=max_iter,
        merge=MergeTolerance(_positive("--merge-param", merge_param), _positive("--merge-cost", merge_cost)),
    )
    out = Path(args.out)
    if out.exists() and not args.force:
        raise InputError(out, "--out", "a folder that does not exist yet (or pass --force to replace it)")

    run_config = MinimaRun(model=args.model, sequence=None if args.sequence is None else Path(args.sequence),
                           synthetic=args.synthetic, scene_seed=args.scene_seed, sigma_px=args.sigma_px,
                           settings=settings, seeds=seeds, spectrum_models=spectrum_models)
    done = run_minima(run_config, on_replicate=_print_replicate)
    with staging_dir(out, force=args.force) as stage:
        write_minima_report(stage, done.results, done.spectra)
    for model, st in done.spectra.items():
        print(f"{model}: sigma_max/sigma_min = {st.condition:.4g} over {len(st.std_devs)} sampled directions")
    print(f"wrote {out}/table1.md, table1.csv, figure13.png, figure5.png, study.json")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("minima", help="sampling study: minima found by CSS vs spherical sampling (Table 1)",
                              description=__doc__)
    p.add_argument("--model", default="body34", choices=tuple(SKELETONS), help="body model of the study")
    p.add_argument("--scales", default="1,4,8", help="comma-separated covariance scales s (default 1,4,8)")
    p.add_argument("--samples", type=int, default=100, help="samples N per method and scale")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds, one replicate each")
    p.add_argument("--sequence", default=None, help="generated sequence folder for the study model")
    p.add_argument("--scene-seed", type=int, default=0, help="seed of the generated default scenes")
    p.add_argument("--synthetic", action="store_true", help="synthetic poses instead of generated sequences")
    p.add_argument("--spectrum-models", default="arm8,body34", help="models whose spectra Figure 5 shows")
    p.add_argument("--sigma-px", type=float, default=2.0, help="pixel noise of the reprojection cost")
    p.add_argument("--max-iter", type=int, default=None, help="optimizer iteration cap per sample")
    p.add_argument("--merge-param", type=float, default=None,
                   help="parameter distance under which two minima merge")
    p.add_argument("--merge-cost", type=float, default=None,
                   help="relative cost difference under which two minima merge")
    p.add_argument("--out", required=True, help="output folder (e.g. results/minima)")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(func=run)
