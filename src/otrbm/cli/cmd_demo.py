"""``otrbm demo``: the main job on a heart that ships with otrbm (no data needed), ending in ``report.html``."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_common, check_number, check_outputs, output


def register(sub) -> None:
    """Add the ``otrbm demo`` parser to ``sub``."""
    p = sub.add_parser(
        "demo",
        help="the whole pipeline on a shipped heart: mesh, three fibre methods, comparison, pacing, report.html",
        description="The whole pipeline on a heart that ships with otrbm: the biv-me template shape (default, "
        "meshed with gmsh) or the built-in idealised biventricle (--heart builtin). Mesh -> OT-RBM, BY-RBM and "
        "ST-RBM fibres -> AHA 17 + RV 15 regions and the angle between the methods -> eikonal activation from the "
        "RVOT and RCC sites with each fibre field -> the 10 ms RV endocardial isochrones. Writes DIR/report.html "
        "(one self-contained page: pictures, tables, parameters, timings, versions), DIR/heart.vtu (the labelled "
        "mesh), DIR/fibers.vtu (mesh + all OT-RBM fields, the baselines' fiber_*/helix_* and the angles between "
        "them, segment), the pictures (fibers.png, methods.png, profiles.png, regions.png, bullseye.png, "
        "activation_*.png, isochrone_*.png) and DIR/summary.json (the numbers of the report).",
        epilog="examples:\n  otrbm demo -o demo\n  otrbm demo -o demo --heart builtin\n"
        "  otrbm demo -o demo --size 2 --params params.toml\n  otrbm demo -o demo --no-picture --quiet",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("-o", "--output", default="otrbm-demo", metavar="DIR", help="output folder (default: otrbm-demo)")
    p.add_argument("--heart", choices=("bivme", "builtin"), default="bivme",
                   help="bivme: the biv-me template shape (default); builtin: the idealised biventricle")
    p.add_argument("--size", type=float, default=None, metavar="MM",
                   help="target edge length in mm (default 3: the demo takes about a minute on 2 cores; "
                   "smaller is finer and slower)")
    p.add_argument("--params", metavar="TOML", help="OT-RBM parameter file")
    p.add_argument("--no-picture", action="store_true",
                   help="skip the pictures (report.html then has tables only; pictures of an earlier run in DIR are "
                   "removed, so that the folder matches its report)")
    add_common(p)
    p.set_defaults(func=run)


def run(args, reporter) -> int:
    """Run ``otrbm demo``; returns the exit code."""
    from ..study.demo import DEMO_FILES, PICTURES

    if args.size is not None:
        check_number("--size", args.size, 0.2, 20.0, "mm")
    names = set(DEMO_FILES) | set(PICTURES)
    files = list(DEMO_FILES) + ([] if args.no_picture else list(PICTURES))
    check_outputs([output(args.output, "folder", files=files)], [args.params])
    from ..rules import load_params
    from ..study.demo import DemoSettings, run_demo, write_demo
    from .common import OutputSet, note_numpy_engine

    settings = DemoSettings(heart=args.heart, size=args.size, params=load_params(args.params),
                            pictures=not args.no_picture)
    out = Path(args.output)
    note_numpy_engine(reporter, ["eikonal"])
    result = run_demo(settings, step=reporter.step)
    for w in result.warnings:
        reporter.warn(w)
    with OutputSet() as outs:
        stage = outs.staging_folder(out)
        written = write_demo(result, stage, step=reporter.step)
        outs.add_folder(out, stage, stale=lambda name: name in names)
        with reporter.step(f"writing {len(written)} files in {out}/"):
            outs.publish()
    if not args.quiet:
        t = sum(result.timings.values())
        print(f"{out}/report.html: {result.settings.heart} heart, {result.mesh.n_points} nodes, 3 fibre methods, "
              f"{len(result.cases)} simulations, {len(written)} files in {t:.0f} s")
    return 0
