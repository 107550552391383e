"""``otrbm study otva``: the OTVA study of Doste et al. (2019) on Dask, resumable."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from ..errors import ParameterError
from .common import add_common, note_numpy_engine


def register(sub) -> None:
    """Add the ``otrbm study`` parser to ``sub``."""
    p = sub.add_parser(
        "study",
        help="the OTVA study: sites of origin x fibre configurations x hearts, 10 ms isochrones, clinical ratio",
        description="Simulate outflow-tract ventricular arrhythmias (paper Sec. 2.4, 3.2, 3.3): for every heart, fibre "
        "configuration, site of origin (RVOT below the pulmonary valve; aortic cusps RCC, LCC, NCC) and model, "
        "activate from the site, take the region of the RV endocardium activated within --dt-iso ms of its earliest "
        "point, and measure its area and clinical ratio (diameter along the RVOT axis, the pulmonary-valve normal, "
        "over the perpendicular one). Cases run on Dask (a local cluster sized to the machine, or --scheduler); each "
        "finished case is written at once to DIR/cases/<key>.json (+ .vtu, .png), so an interrupted study resumes "
        "where it stopped. Writes DIR/cases.csv, DIR/summary.md (the paper's Table layout, t-tests, sensitivity "
        "table, site-of-origin classifier), DIR/summary.csv and DIR/summary.json.",
        epilog="examples:\n"
        "  otrbm study otva --dump > otva.toml                      the settings, commented\n"
        "  otrbm study otva otva.toml -o otva/\n"
        "  otrbm study otva -o otva/ --hearts p1.vtu p2.vtu --methods otrbm,streeter --sites rvot,rcc,lcc\n"
        "  otrbm study otva -o sens/ --hearts p1.vtu --methods otrbm --sensitivity "
        "otrbm:rvot_endo=0,otrbm:rvot_endo=45,otrbm:rvot_endo=-45,random,streeter,bayer\n"
        "  otrbm study otva -o cv/ --hearts p1.vtu --cv 0.5 0.6 0.8 1.0 --anisotropy-kind conductivity velocity\n"
        "  otrbm study otva otva.toml -o otva/ --scheduler tcp://head:8786   an existing Dask cluster "
        "(e.g. dask-jobqueue on SLURM)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("study", choices=["otva"], help="the study to run (otva: outflow-tract ventricular arrhythmias)")
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="study settings (default: the paper's; see --dump)")
    p.add_argument("-o", "--output", metavar="DIR", help="output folder (resumed when it holds finished cases)")
    p.add_argument("--dump", action="store_true", help="print the settings (CONFIG's or the defaults) as TOML and exit")
    p.add_argument("--hearts", nargs="+", metavar="MESH", help="labelled meshes (.vtu/.vtk/.msh) or builtin:heart")
    p.add_argument("--methods", metavar="LIST",
                   help="fibre configurations, e.g. otrbm,streeter,bayer,otrbm:rvot_endo=45")
    p.add_argument("--sites", nargs="+", metavar="LIST", help="sites, e.g. rvot,rcc,lcc (also rvot-anterior, ncc, "
                   "node:N; a point x,y,z in mm as its own argument)")
    p.add_argument("--sensitivity", metavar="LIST", help="extra configurations run at the RVOT and RCC sites")
    p.add_argument("--model", nargs="+", choices=["eikonal", "monodomain"], help="EP model(s) (default eikonal)")
    p.add_argument("--dt-iso", type=float, metavar="MS", help="isochrone window in ms (default 10)")
    p.add_argument("--cv", type=float, nargs="+", metavar="M/S", help="conduction velocity along fibres (default 0.6)")
    p.add_argument("--anisotropy-kind", nargs="+", choices=["conductivity", "velocity"],
                   help="read the anisotropy ratio 2.5 as a conductivity (default) and/or a velocity ratio")
    p.add_argument("--diameter", choices=["tangent", "flattened"], help="diameters in the tangent plane (default) "
                   "or on the unrolled RV endocardial patch")
    p.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler")
    p.add_argument("--workers", type=int, metavar="N", help="local Dask workers (default: one per core)")
    p.add_argument("--no-vtu", action="store_true", help="no per-case VTU")
    p.add_argument("--no-png", action="store_true", help="no per-case PNG")
    add_common(p)
    p.set_defaults(func=run)


def _list(text: str | None) -> list[str] | None:
    if text is None:
        return None
    from ..study.configs import parse_configs

    return [c.spec for c in parse_configs(text)]


_POINT = re.compile(r"\s*[-+.\deE]+\s*,\s*[-+.\deE]+\s*,\s*[-+.\deE]+\s*")


def _sites(items: list[str]) -> list[str]:
    """Site names from ``--sites`` arguments: commas separate names; an ``x,y,z`` argument is one point."""
    out = []
    for item in items:
        out += [item.strip()] if _POINT.fullmatch(item) else [s.strip() for s in item.split(",") if s.strip()]
    return out


def spec_from_args(args):
    """The study settings: CONFIG (or the defaults) with the command-line flags on top."""
    from ..study.spec import load_spec

    spec = load_spec(args.config)
    changes = {}
    if args.hearts:
        changes["hearts"] = args.hearts
    if args.methods:
        changes["methods"] = _list(args.methods)
    if args.sensitivity:
        changes["sensitivity_methods"] = _list(args.sensitivity)
    if args.sites:
        changes["sites"] = _sites(args.sites)
    for flag, key in (("model", "models"), ("cv", "cv"), ("anisotropy_kind", "anisotropy_kind")):
        if getattr(args, flag):
            changes[key] = getattr(args, flag)
    for flag in ("dt_iso", "diameter", "scheduler", "workers"):
        if getattr(args, flag) is not None:
            changes[flag] = getattr(args, flag)
    if args.no_vtu:
        changes["vtu"] = False
    if args.no_png:
        changes["png"] = False
    return spec.with_(**changes)


def run(args, reporter) -> int:
    """Run ``otrbm study``; returns the exit code."""
    from ..study.report import write_summary
    from ..study.runner import run_study
    from ..study.spec import dump_spec

    spec = spec_from_args(args)
    if args.dump:
        print(dump_spec(spec), end="")
        return 0
    if not args.output:
        raise ParameterError("no output folder. Fix: give one with -o DIR (or --dump to see the settings)")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{out} exists and is not a folder. Fix: give a folder with -o")

    def progress(done: int, total: int, rec: dict) -> None:
        if rec.get("error"):
            reporter.warn(f"case {rec.get('heart')}/{rec.get('method')}/{rec.get('site')} failed: {rec['error']}")
        reporter.progress("cases", done / max(total, 1), f"{done}/{total}")

    note_numpy_engine(reporter, spec.models)
    res = run_study(spec, out, progress=progress)
    write_summary(out, res.records, spec, res.seconds)
    if not args.quiet:
        print(f"{out}/: {len(res.cases)} cases ({res.ran} run now, {res.reused} reused, {res.failed} failed) in "
              f"{res.seconds:.1f} s; summary.md, cases.csv")
    return 1 if res.failed else 0
