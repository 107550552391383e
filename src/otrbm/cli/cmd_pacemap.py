"""``otrbm pacemap``: localise the site of origin of a target ECG on the outflow tracts (pace mapping)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import ParameterError
from .common import add_common, add_mesh_input, check_input, check_number, check_outputs, label_spec_file, output

#: the files ``otrbm pacemap`` writes into its output folder
FILES = ("pacemap.json", "map.vtu", "map.png")

EPILOG = """\
examples:
  otrbm ecg fibers.vtu --stimulus rvot-anterior --model ms -o target/
  otrbm pacemap fibers.vtu --target target/ecg.csv -o pacemap/
  otrbm pacemap fibers.vtu --target clinical.csv --window 40,170 --sites 300 -o pacemap/
  otrbm pacemap fibers.vtu --target target/ecg.csv --truth rvot-anterior -o pacemap/   (reports the error)
  otrbm pacemap fibers.vtu --target t.csv -o pacemap/ --scheduler tcp://head:8786       an existing Dask cluster
  otrbm pacemap fibers.vtu --target t.csv --electrodes electrodes.json -o pacemap/      measured electrodes

candidates (--sites, 200): endocardial nodes of the RVOT (1-20 mm below the pulmonary-valve plane)
and the LVOT (1-12 mm below the aortic-valve plane, the aortic-cusp region included), OT-RBM
w <= 0.8, spread by farthest-point sampling. Library: the eikonal + template-AP ECG of each
(cv 0.6 m/s, or --cv/--params), on Dask, each candidate cached at once in --cache (default
DIR/library; kept after a failure): a rerun, or a new target on the same heart, reuses them.
Electrodes: the default torso of `otrbm ecg`, or --electrodes (the same JSON file as there).

matching: the target's QRS (detected: RMS over the leads above 10 % of its peak, from 20 ms
before the onset; or --window) against each candidate, aligned at the QRS onsets and shifted
by up to --max-lag ms to the best mean correlation over the 12 leads. Score 'combined' (default):
mean correlation - 0.25 x the relative-amplitude mismatch across the leads (gain-free); 'corr':
the mean correlation. Probability map: softmax(score / --temperature); the chamber with the
larger probability mass is predicted, the best site is its top candidate.

outputs: DIR/pacemap.json (best site x, y, z, chamber, score; chamber probabilities; the ranked
candidates; settings), DIR/map.vtu (point arrays pacemap_log10_rel, pacemap_score,
pacemap_probability, pacemap_candidate, pacemap_best) and DIR/map.png, written together."""


def register(sub) -> None:
    """Add the ``otrbm pacemap`` parser to ``sub``."""
    p = sub.add_parser(
        "pacemap",
        help="pace mapping: rank RVOT/LVOT candidate sites by how well their simulated ECG matches a target ECG",
        description="Localise the site of origin of a target 12-lead ECG (a CSV as written by `otrbm ecg`) on a mesh "
        "with fibres: simulate a library of candidate sites over the RVOT and LVOT (eikonal + template AP, Dask, "
        "cached), score each against the target (mean lead correlation, amplitude pattern), and report the best "
        "site, the predicted chamber (RVOT or LVOT) and a probability map.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_mesh_input(p)
    p.add_argument("--target", required=True, metavar="CSV", help="target ECG: columns time (ms), I, II, III, aVR, "
                   "aVL, aVF, V1-V6 (mV)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder (pacemap.json, map.vtu, "
                   "map.png)")
    p.add_argument("--sites", type=int, default=200, metavar="N", help="number of candidate sites (default 200)")
    p.add_argument("--score", choices=["combined", "corr"], default="combined", help="ranking score (default "
                   "combined)")
    p.add_argument("--temperature", type=float, default=0.01, metavar="T", help="softmax temperature in score units "
                   "(default 0.01)")
    p.add_argument("--max-lag", type=float, default=20.0, metavar="MS", help="largest alignment shift in ms (20)")
    p.add_argument("--window", metavar="START,END", help="the target's QRS window in ms (default: detected)")
    p.add_argument("--truth", metavar="SITE", help="a known site of origin (x,y,z or a named site): its distance to "
                   "the best site is reported and it is drawn")
    p.add_argument("--top", type=int, default=50, metavar="N", help="ranked candidates listed in pacemap.json (50; "
                   "0 for all)")
    p.add_argument("--cache", metavar="DIR", help="library cache folder (default DIR/library)")
    p.add_argument("--params", metavar="TOML", help="EP parameter file (`otrbm params --dump --method ep`)")
    p.add_argument("--cv", type=float, metavar="M/S", help="conduction velocity along the fibres (default 0.6)")
    p.add_argument("--anisotropy", type=float, metavar="RATIO", help="along/across ratio (default 2.5)")
    p.add_argument("--anisotropy-kind", choices=["conductivity", "velocity"], help="ratio of conductivities "
                   "(default) or speeds")
    p.add_argument("--electrodes", metavar="JSON", help="electrode positions (mm) of RA, LA, LL, V1-V6, as for "
                   "`otrbm ecg --electrodes` (default: the default torso)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler")
    p.add_argument("--workers", type=int, metavar="N", help="local Dask workers (default: one per core)")
    add_common(p)
    p.set_defaults(func=run)


def _window(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(f"--window {text!r} is not START,END (two numbers, ms). Fix: e.g. --window 40,170") \
            from None
    return a, b


def read_target(path: str):
    """The target ECG, checked (leads, finite values, length) before anything is computed."""
    from ..simulate.leads import ECG
    from ..study.pacemap import ecg_array

    check_input(path, "--target ECG")
    ecg = ECG.from_csv(path)
    ecg_array(ecg, f"target ECG {path}")
    return ecg


def report(pm, mesh, args, library, truth, seconds: float) -> dict:
    """The contents of pacemap.json."""
    import numpy as np

    data = pm.to_dict(top=args.top or None)
    data["inputs"] = {"mesh": args.mesh, "target": args.target, "nodes": mesh.n_points, "tets": mesh.n_tets}
    data["library"] = {"cache": str(args.cache), "ran": library.ran, "reused": library.reused,
                       "failed": library.failed, "seconds": library.seconds, "heart": library.info,
                       "params": library.settings.params.to_dict(), "dt_ms": library.dt,
                       "electrodes": args.electrodes or "default torso"}
    if truth is not None:
        g = pm.library.grid
        data["truth"] = {"x": float(truth[0]), "y": float(truth[1]), "z": float(truth[2]),
                         "error_mm": float(np.linalg.norm(g.points[pm.best] - truth)),
                         "nearest_candidate_mm": float(np.min(np.linalg.norm(g.points - truth, axis=1)))}
    data["seconds"] = seconds
    return data


def run(args, reporter) -> int:
    """Run ``otrbm pacemap``; returns the exit code."""
    check_number("--sites", args.sites, 2, 100_000, integer=True)
    check_number("--top", args.top, 0, None, integer=True)
    check_number("--workers", args.workers, 1, None, integer=True)
    from ..study.pacemap import MatchSettings

    settings = MatchSettings(score=args.score, temperature=args.temperature, max_lag_ms=args.max_lag,
                             window=_window(args.window))
    out = Path(args.output)
    args.cache = Path(args.cache) if args.cache else out / "library"
    check_outputs([output(out, "folder", "-o", files=FILES),
                   output(args.cache, "folder", "--cache", files=("cases/candidate.json",))],
                  [args.mesh, args.surface, label_spec_file(args.labels), args.params, args.target,
                   args.electrodes])
    target = read_target(args.target)
    from ..simulate.run import mesh_fibers
    from ..study.pacemap import match_ecg
    from ..study.pacemap_library import LibrarySettings, build_library
    from ..study.pacemap_output import map_mesh, render_map
    from ..study.pacemap_sites import candidate_sites
    from .cmd_ecg import ep_params, read_electrodes, site_fields, stimulus_site
    from .common import OutputSet, load_mesh, note_numpy_engine

    params = ep_params(args)
    electrodes = read_electrodes(args.electrodes)
    with reporter.step(f"reading {args.mesh}"):
        mesh = load_mesh(args.mesh, args.labels, args.surface)
    fibers, per_tet = mesh_fibers(mesh)
    fields = site_fields(mesh, reporter)
    truth = stimulus_site(args.truth, mesh, reporter, fields)[0].point if args.truth else None
    note_numpy_engine(reporter, ["eikonal"])
    t0 = time.perf_counter()
    grid = candidate_sites(mesh, fields, n=args.sites)
    reporter.info(f"{len(grid)} candidates ({', '.join(f'{c} {n}' for c, n in grid.info['candidates'].items())}), "
                  f"spacing {grid.spacing_mm:.1f} mm")

    def progress(done: int, total: int, rec: dict) -> None:
        if rec.get("error"):
            reporter.warn(f"candidate node {rec.get('node')} failed: {rec['error']}")
        reporter.progress("candidates", done / max(total, 1), f"{done}/{total}")

    library = build_library(mesh, fibers, grid, args.cache, LibrarySettings(params=params), per_tet,
                            workers=args.workers, scheduler=args.scheduler, progress=progress, electrodes=electrodes)
    with reporter.step("matching"):
        pm = match_ecg(library, target, settings)
    data = report(pm, mesh, args, library, truth, time.perf_counter() - t0)
    with OutputSet() as outs:
        outs.add_json(out / "pacemap.json", data)
        outs.add_mesh(map_mesh(mesh, pm), out / "map.vtu")
        outs.add_file(out / "map.png", lambda tmp: render_map(mesh, pm, tmp, truth))
        with reporter.step(f"writing {out}/"):
            outs.publish()
    if not args.quiet:
        b = data["best"]
        cp = data["chamber"]["probability"]
        err = f"; {data['truth']['error_mm']:.1f} mm from the true site" if truth is not None else ""
        print(f"{out}/: best site {b['chamber']} {b['sector']} at ({b['x']:.1f}, {b['y']:.1f}, {b['z']:.1f}) mm, "
              f"score {b['score']:.3f}; P(RVOT) = {cp['RVOT']:.2f}, P(LVOT) = {cp['LVOT']:.2f}{err} "
              f"({library.ran} candidates simulated, {library.reused} reused)")
    return 1 if library.failed == len(grid) else 0
