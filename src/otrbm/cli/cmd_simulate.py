"""``otrbm simulate``: activation times from a stimulus, monodomain (Mitchell–Schaeffer) or eikonal."""

from __future__ import annotations

import argparse
import math
import re
import time
from pathlib import Path

from ..errors import ParameterError
from .common import (
    add_backend,
    add_common,
    add_mesh_input,
    check_number,
    check_outputs,
    check_tag_names,
    label_spec_file,
    load_mesh,
    note_numpy_engine,
    output,
    plain,
    require_mm,
    require_tags,
    with_backend,
)

#: exit code when the run finished but left nodes unactivated (the output is written)
EXIT_UNREACHED = 3

EPILOG = f"""\
examples:
  otrbm simulate fibers.vtu --stimulus 10,-5,-40 -o activation.vtu
  otrbm simulate fibers.vtu --model eikonal --stimulus 10,-5,-40:3 -o activation.vtu
  otrbm simulate fibers.vtu --stimulus=-2.4,-0.4,-60.8 -o activation.vtu   (a leading '-' needs '=')
  otrbm simulate fibers.vtu --stimulus-tag lv_apex --cv 0.5 --anisotropy 2 --anisotropy-kind velocity -o act.vtu
  otrbm simulate fibers.vtu --stimulus-tag lv_apex --params ep.toml --snapshots out/ --every 2 -o act.vtu

duration (--model ms): without --t-end (or t_end in --params) the run lasts until every
node has activated, plus t_margin (5 ms), at most --t-max (1000 ms); it also stops 50 ms
after the last activation when the wave has died out. --t-end T runs exactly T ms.

conduction velocity: --cv (m/s along the fibres) and --anisotropy set both models: the
eikonal's v_l = cv, v_t = cv / speed ratio; the monodomain's D_l, D_t are calibrated to the
same speeds at the mesh's edge length (a few seconds, cached in $XDG_CACHE_HOME/otrbm or
~/.cache/otrbm). --anisotropy-kind conductivity (default): the ratio is D_l/D_t (speeds
sqrt of it); velocity: the ratio is v_l/v_t. D_l/D_t or v_l/v_t set in --params win.

output: point data 'activation' (ms; NaN where never activated) and 'activated' (uint8,
1/0). Where each stimulus landed (nodes, distance, coordinates) is printed on stderr and
stored in --summary; a point farther than max(3 mm, 3 mean edges) from the mesh is an error.

outputs (-o, --summary, --snapshots) are checked before the run and published together
when it ends: an error, Ctrl-C or SIGTERM leaves none of them (and no snapshot).

exit codes: 0 every node activated; 2 usage or input error (nothing written);
{EXIT_UNREACHED} the run finished but left tissue unreached (output written, with a warning);
130 interrupted, 143 terminated (nothing written)."""

#: snapshot files of an earlier run in a --snapshots folder (replaced or removed by a new run)
SNAPSHOT_FILE = re.compile(r"u_\d{5}\.vtu")


def register(sub) -> None:
    """Add the ``otrbm simulate`` parser to ``sub``."""
    p = sub.add_parser(
        "simulate",
        help="activation map from a stimulus: monodomain (Mitchell-Schaeffer) or eikonal, on a mesh with fibres",
        description="Simulate electrical activation on a mesh that carries a 'fiber' point array (from "
        "`otrbm fibers`). --model ms: monodomain with Mitchell-Schaeffer kinetics (P1 FE, lumped mass, "
        "operator splitting; explicit diffusion when stable, else backward Euler). --model eikonal: anisotropic "
        "eikonal (fast iterative method). Both share one conduction velocity (--cv, --anisotropy). Units: mm, "
        "ms, mm^2/ms, m/s; other settings come from --params (`otrbm params --dump --method ep`).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_mesh_input(p)
    p.add_argument("-o", "--output", required=True, help="output mesh (.vtu, .vtk, .msh) with the activation map")
    p.add_argument("--model", choices=["ms", "eikonal"], default="ms",
                   help="'ms' monodomain Mitchell-Schaeffer (default) or 'eikonal'")
    p.add_argument("--stimulus", action="append", default=[], metavar="X,Y,Z[:R]",
                   help="point stimulus in mm, optional radius in mm (default stim_radius); repeatable")
    p.add_argument("--stimulus-tag", action="append", default=[], metavar="TAG",
                   help="stimulate the nodes of a tag (e.g. lv_apex, pv); repeatable")
    p.add_argument("--params", metavar="TOML", help="EP parameter file (`otrbm params --dump --method ep`)")
    p.add_argument("--cv", type=float, metavar="M/S", help="conduction velocity along the fibres, both models "
                   "(default 0.6)")
    p.add_argument("--anisotropy", type=float, metavar="RATIO", help="along/across ratio (default 2.5)")
    p.add_argument("--anisotropy-kind", choices=["conductivity", "velocity"],
                   help="what --anisotropy is the ratio of: conductivities D_l/D_t (default) or speeds v_l/v_t")
    p.add_argument("--t-end", type=float, metavar="MS", help="simulated time in ms (default: until every node "
                   "has activated)")
    p.add_argument("--t-max", type=float, metavar="MS", help="longest run without --t-end, ms (default 1000)")
    p.add_argument("--dt", type=float, metavar="MS", help="time step in ms (overrides dt)")
    p.add_argument("--snapshots", metavar="DIR", help="write u/V snapshots as VTU files + u.pvd into DIR (ms model)")
    p.add_argument("--every", type=float, default=1.0, metavar="MS", help="snapshot interval in ms (default 1)")
    p.add_argument("--summary", metavar="JSON", help="write run information (stimuli, conductivities, scheme, "
                   "timings, total activation time, fraction activated) as JSON")
    p.add_argument("--png", metavar="PNG", help="also draw the activation map: colours with isochrone lines every "
                   "10 ms on the opaque heart, the stimuli, anterior / posterior / base views (off-screen)")
    add_backend(p, "the monodomain's implicit diffusion steps (scheme implicit, or auto when dt needs more "
                "than max_substeps explicit sub-steps; explicit steps and the eikonal stay on rank 0)")
    add_common(p)
    p.set_defaults(func=run)


def cli_params(args):
    """The EP parameters: ``--params`` file, then the command-line settings (explicit D/v in the file win)."""
    from ..simulate import load_ep_params

    params = load_ep_params(args.params)
    changes = {name: getattr(args, name) for name in ("cv", "anisotropy", "anisotropy_kind", "t_end", "t_max", "dt")
               if getattr(args, name) is not None}
    if ("anisotropy" in changes or "anisotropy_kind" in changes) and "ratio" not in params.derived:
        raise ParameterError(
            f"{args.params} sets ratio = {params.ratio:g} (D_l/D_t), which overrides --anisotropy/--anisotropy-kind. "
            "Fix: remove ratio from the parameter file (use [conduction] anisotropy), or drop the option")
    return params.with_(**changes) if changes else params


def run(args, reporter) -> int:
    """Run ``otrbm simulate``; returns the exit code (see :data:`EXIT_UNREACHED`). With ``--backend petsc`` rank 0
    works, the other ranks serve its implicit diffusion solves."""
    return with_backend(args, "simulate", lambda: _run(args, reporter))


def _run(args, reporter) -> int:
    if args.snapshots and args.model != "ms":
        raise ParameterError("--snapshots needs --model ms (the eikonal has no time course). Fix: drop --snapshots "
                             "or use --model ms")
    if args.snapshots:
        check_number("--every", args.every, 0.0, None, "ms", lo_open=True)
    check_outputs([output(args.output), output(args.summary, ".json", "--summary"), output(args.png, ".png", "--png"),
                   output(args.snapshots, "folder", "--snapshots", files=("u.pvd", "u_00000.vtu"))],
                  [args.mesh, args.surface, label_spec_file(args.labels), args.params])
    from ..simulate import Eikonal, Monodomain, Stimulus, parse_point, resolve
    from ..simulate.run import mesh_fibers
    from .common import OutputSet

    params = cli_params(args)
    stimuli = [parse_point(s) for s in args.stimulus] + [Stimulus(tag=t) for t in args.stimulus_tag]
    if not stimuli:
        raise ParameterError("no stimulus given. Fix: add --stimulus x,y,z[:radius] or --stimulus-tag TAG")
    with reporter.step(f"reading {args.mesh}"):
        mesh = load_mesh(args.mesh, args.labels, args.surface)
    check_tag_names(mesh, args.output)
    require_tags(mesh, args.stimulus_tag, "--stimulus-tag needs tags that are not there")
    fibers, per_tet = mesh_fibers(mesh)
    require_mm(mesh)
    landed = resolve(stimuli, mesh, params)  # before any long computation: a far point fails here
    for s in landed:
        reporter.note(s.landing(mesh.points))
    note_numpy_engine(reporter, ["monodomain" if args.model == "ms" else "eikonal"])
    with OutputSet() as outs:
        t0 = time.perf_counter()
        if args.model == "ms":
            label = "assembling the monodomain"
            if "D_l" in params.derived:
                label += f" (conductivities for cv = {params.cv:g} / {params.cv_t:.3g} m/s at this mesh size)"
            with reporter.step(label):
                model = Monodomain(mesh, fibers, params, per_tet=per_tet)
                scheme, n_sub = model.choose_scheme(params.dt)
            _report_conductivity(reporter, model)
            reporter.info(f"dt = {params.dt:g} ms, explicit limit {model.dt_limit:.4g} ms: {scheme}"
                          + (f" ({n_sub} sub-steps)" if n_sub > 1 else ""))
            used = model.params

            def progress(t: float, t_end: float) -> None:
                text = f"t = {t:6.1f} / {t_end:g} ms" if params.t_end is not None else \
                    f"t = {t:6.1f} ms (until all activated, end ~{t_end:.0f} ms)"
                reporter.progress("monodomain", t / t_end if t_end > 0 else 1.0, text)

            stage = outs.staging_folder(args.snapshots) if args.snapshots else None
            result = model.run(stimuli, snapshots=str(stage) if stage else None, every=args.every,
                               progress=progress)
            if stage is not None:
                outs.add_folder(args.snapshots, stage, stale=lambda name: SNAPSHOT_FILE.fullmatch(name) is not None)
                result.info["snapshots"] = str(Path(args.snapshots) / "u.pvd")
        else:
            with reporter.step("eikonal"):
                result = Eikonal(mesh, fibers, params, per_tet=per_tet).solve(stimuli)
            used = params
            reporter.info(f"eikonal speeds v_l = {params.v_l:.4g}, v_t = {params.v_t:.4g} m/s")
        seconds = time.perf_counter() - t0
        outs.add_mesh(result.to_mesh(mesh), args.output)
        if args.summary:
            info = {"model": result.model, "nodes": mesh.n_points, "tets": mesh.n_tets, "seconds": seconds,
                    "params": used.to_dict(), "derived_params": sorted(params.derived), **result.info,
                    "exit_code": EXIT_UNREACHED if result.n_unactivated else 0}
            outs.add_json(args.summary, info)
        if args.png:
            outs.add_file(args.png, lambda tmp: _picture(mesh, result, landed, tmp))
        with reporter.step(f"writing {args.output}" + (f" and {args.snapshots}" if args.snapshots else "")):
            outs.publish()
    if not args.quiet:
        print(f"{args.output}: {result.model} {result.summary()} in {seconds:.1f} s")
    if result.n_unactivated:
        reporter.warn(_unreached_message(result, mesh.n_points, params))
        return EXIT_UNREACHED
    return 0


def _picture(mesh, result, landed, path) -> None:
    """The activation map of ``result`` with the stimuli (``resolve``'s output) marked, PNG at ``path``."""
    import numpy as np

    from ..viz.activation import render_activation

    act = np.where(result.activated, result.activation, np.nan)
    sites = [(s.label, np.asarray(s.centroid if s.centroid is not None else mesh.points[s.nodes].mean(axis=0)))
             for s in landed]
    render_activation(mesh, act, path, sites=sites, title=f"{result.model} activation")


def _report_conductivity(reporter, model) -> None:
    c = model.conductivity
    p = model.params
    if c.get("source") == "explicit":
        reporter.info(f"conductivities D_l = {p.D_l:.4g}, D_t = {p.D_t:.4g} mm^2/ms (given)")
        return
    how = {"calibrated": f"calibrated in {c['seconds']:.1f} s", "cache": f"from the cache {c['cache_file']}",
           "memory": "calibrated earlier in this process"}.get(c["source"], c["source"])
    speeds = f"{c['cv_l']:.3g} / {c['cv_t']:.3g} m/s" if c["target_t"] is not None else \
        f"{c['cv_l']:.3g} m/s (D_t given)"
    reporter.note(f"conductivities D_l = {p.D_l:.4g}, D_t = {p.D_t:.4g} mm^2/ms for plane waves at {speeds} "
                  f"on a slab at h = {c['mesh_size']:g} mm ({how})")
    if c.get("cache_note"):
        reporter.info(f"calibration {c['cache_note']}")


def _unreached_message(result, n: int, params) -> str:
    info = result.info
    stop = info.get("stop")
    if stop == "t_end":
        why = f"t_end = {info['requested_t_end_ms']:g} ms was too short"
        fix = "omit --t-end (the run then lasts until every node has activated) or give a longer one"
    elif stop == "t_max":
        why = f"t_max = {info['t_max_ms']:g} ms was reached"
        fix = "raise --t-max"
    else:
        why = {"stalled": "the wave stopped (no node activated for 50 ms): a conduction block, or tissue not "
                          "connected to the stimulus",
               "complete": "those nodes are not connected to any stimulus"}.get(stop, f"stop: {stop}")
        fix = ("check the mesh (otrbm check) and the stimulus; a larger stim_amplitude or radius helps a stimulus "
               "that does not capture")
    t = info.get("t_end_ms")
    at = f" by t = {t:g} ms" if t is not None and math.isfinite(t) else ""
    return (f"{result.n_unactivated} of {n} nodes ({100 * (1 - result.fraction_activated):.1f} %) were not "
            f"activated{at}: {why}. They are written as activation = NaN, activated = 0; exit code "
            f"{EXIT_UNREACHED}. Fix: {fix}")


#: ``v`` with numpy values as Python ones and non-finite floats as ``None`` (valid JSON); see :func:`plain`
_plain = plain
