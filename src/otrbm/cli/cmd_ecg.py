"""``otrbm ecg``: the 12-lead pseudo-ECG of a paced beat (eikonal + template AP, or the monodomain)."""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

from ..errors import ParameterError
from .common import add_common, add_mesh_input, check_number, check_outputs, label_spec_file, load_mesh, output

#: ms simulated after the last activation by ``--model ms`` without ``--t-end`` (at least)
MS_MARGIN = 30.0
#: the files ``otrbm ecg`` writes into its output folder
FILES = ("ecg.csv", "ecg.png", "ecg.json")
_POINT = re.compile(r"\s*[-+.\deE]+\s*,\s*[-+.\deE]+\s*,\s*[-+.\deE]+\s*(:\s*[-+.\deE]+\s*)?")

EPILOG = """\
examples:
  otrbm ecg fibers.vtu --stimulus rvot -o ecg/                 RVOT site (10 mm below the PV, septal), eikonal
  otrbm ecg fibers.vtu --stimulus rcc --model ms -o ecg/        below the right coronary cusp, monodomain
  otrbm ecg fibers.vtu --stimulus=-2.4,-0.4,-60.8 -o ecg/       a point in mm (a leading '-' needs '=')
  otrbm ecg fibers.vtu --stimulus rvot-anterior@mid --cv 0.5 -o ecg/
  otrbm ecg fibers.vtu --stimulus rvot --electrodes electrodes.json -o ecg/   measured electrode positions

stimulus: a point x,y,z[:radius] in mm, or a named site of `otrbm study` (rvot, rvot-septal,
rvot-anterior, rvot-free, rvot-posterior, rcc, lcc, ncc, node:N; optional @endo/@mid/@epi/@0.3),
placed with the OT-RBM fields of the mesh (the point data of `otrbm fibers`; solved when absent).

signals: electrodes of the standard 12-lead ECG on a default torso around the heart (its own
anatomical frame), or --electrodes: a JSON file {"RA": [x, y, z], "LA": ..., "LL": ..., "V1": ...,
..., "V6": ...} in mm, mesh coordinates; an unbounded homogeneous bath (0.2 S/m), lead fields
with the monodomain's conductivities calibrated to the mesh. --model eikonal (default):
V_m(x, t) = AP(t - T(x)) with a Mitchell-Schaeffer template AP, the whole beat (QRS and T wave)
unless --t-end; --model ms: the monodomain, until 30 ms (or t_margin, if longer) after every
node has activated (the QRS) unless --t-end (e.g. 500 for the T wave). Sampled every --dt-ecg
ms (1).

outputs: DIR/ecg.csv (time ms, I, II, III, aVR, aVL, aVF, V1-V6 mV; `otrbm pacemap --target`
reads it), DIR/ecg.png (the printout at 25 mm/s, 10 mm/mV) and DIR/ecg.json (the site, model,
parameters, timings); checked before the run and written together at the end."""


def register(sub) -> None:
    """Add the ``otrbm ecg`` parser to ``sub``."""
    p = sub.add_parser(
        "ecg",
        help="12-lead pseudo-ECG of a beat paced at a point or a named site (eikonal + template AP, or monodomain)",
        description="Simulate a beat paced at one site of a mesh with fibres (from `otrbm fibers`) and record the "
        "12-lead pseudo-ECG by lead fields: CSV, printout (PNG) and run information (JSON) in the output folder.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_mesh_input(p)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder (ecg.csv, ecg.png, ecg.json)")
    p.add_argument("--stimulus", required=True, metavar="SITE", help="x,y,z[:radius] in mm, or a named site "
                   "(rvot, rvot-anterior, rcc, lcc, ncc, node:N, ...@depth)")
    p.add_argument("--model", choices=["eikonal", "ms"], default="eikonal",
                   help="'eikonal' + template AP (default) or 'ms' monodomain Mitchell-Schaeffer")
    p.add_argument("--params", metavar="TOML", help="EP parameter file (`otrbm params --dump --method ep`)")
    p.add_argument("--cv", type=float, metavar="M/S", help="conduction velocity along the fibres (default 0.6)")
    p.add_argument("--anisotropy", type=float, metavar="RATIO", help="along/across ratio (default 2.5)")
    p.add_argument("--anisotropy-kind", choices=["conductivity", "velocity"],
                   help="what --anisotropy is the ratio of: conductivities D_l/D_t (default) or speeds v_l/v_t")
    p.add_argument("--t-end", type=float, metavar="MS", help="end of the ECG in ms (default: the whole beat for "
                   "the eikonal, until every node has activated for ms)")
    p.add_argument("--dt-ecg", type=float, default=1.0, metavar="MS", help="ECG sampling step in ms (default 1)")
    p.add_argument("--electrodes", metavar="JSON", help="electrode positions (mm, mesh coordinates) of RA, LA, LL, "
                   "V1-V6 instead of the default torso")
    p.add_argument("--title", help="title of the printout")
    add_common(p)
    p.set_defaults(func=run)


def ep_params(args):
    """The EP parameters: ``--params`` file, then ``--cv``, ``--anisotropy``, ``--anisotropy-kind``; for ``--model ms``
    ``--t-end``, or a ``t_margin`` of at least :data:`MS_MARGIN`."""
    from ..simulate import load_ep_params

    params = load_ep_params(args.params)
    changes = {k: getattr(args, k) for k in ("cv", "anisotropy", "anisotropy_kind") if getattr(args, k) is not None}
    if getattr(args, "model", None) == "ms":
        if getattr(args, "t_end", None) is not None:
            changes["t_end"] = args.t_end
        else:  # the QRS back at baseline: 30 ms after the last activation at least
            changes["t_margin"] = max(params.t_margin, MS_MARGIN)
    if ("anisotropy" in changes or "anisotropy_kind" in changes) and "ratio" not in params.derived:
        raise ParameterError(f"{args.params} sets ratio = {params.ratio:g} (D_l/D_t), which overrides --anisotropy/"
                             "--anisotropy-kind. Fix: remove ratio from the parameter file, or drop the option")
    return params.with_(**changes) if changes else params


def read_electrodes(path: str | None):
    """The electrodes of ``--electrodes`` (a JSON object name → [x, y, z] mm, validated), or None."""
    if path is None:
        return None
    import json

    from ..errors import MeshFormatError
    from ..simulate.leads import user_electrodes
    from .common import check_input

    check_input(path, "--electrodes file")
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MeshFormatError(f"--electrodes {path} is not JSON ({exc}). Fix: write an object like "
                              '{"RA": [x, y, z], "LA": [...], ..., "V6": [...]} (mm)') from None
    if not isinstance(data, dict):
        raise ParameterError(f"--electrodes {path} holds a {type(data).__name__}, not an object name → [x, y, z]. "
                             'Fix: e.g. {"RA": [-150, 0, 80], ...}')
    return user_electrodes(data)


def site_fields(mesh, reporter):
    """The OT-RBM fields the named sites need: the mesh's point data, or solved now (with a note)."""
    if all(k in mesh.point_data for k in ("ventricle", "w")) and ("depth" in mesh.point_data
                                                                   or "phi" in mesh.point_data):
        return None
    from ..rules import solve_ot_fields

    with reporter.step("solving the OT-RBM fields for the site (the mesh has no ventricle/w/depth point data)"):
        return solve_ot_fields(mesh)


def stimulus_site(text: str, mesh, reporter, fields=False):
    """``(Stimulus, description dict)`` of ``--stimulus``: a point, or a named site placed on the mesh
    (with ``fields``: OTFields or None for the point data; by default found by :func:`site_fields`)."""
    from ..simulate import Stimulus, parse_point
    from ..study.sites import named_sites, parse_site

    if _POINT.fullmatch(text):
        stim = parse_point(text)
        return stim, {"stimulus": text, "point": [float(v) for v in stim.point]}
    parse_site(text)  # an unknown name fails here, listing the valid ones
    (site,) = named_sites(mesh, site_fields(mesh, reporter) if fields is False else fields, [text])
    reporter.note(site.describe())
    return Stimulus(point=site.point), {"stimulus": text, "point": site.point.tolist(), "site": site.as_dict()}


def simulate_ecg(mesh, fibers, per_tet, stim, params, model: str, dt: float, t_end, reporter, electrodes=None):
    """``(ecg, activation, lead field)`` of one paced beat (see the epilog); ``electrodes`` default: the torso's."""
    from ..simulate import Eikonal, Monodomain
    from ..simulate.calibrate import resolve_conductivities
    from ..simulate.ecg import eikonal_ecg, lead_field, monodomain_ecg, template_ap
    from ..simulate.leads import standard_electrodes

    electrodes = standard_electrodes(mesh) if electrodes is None else electrodes
    if model == "ms":
        with reporter.step("assembling the monodomain"):
            mono = Monodomain(mesh, fibers, params, per_tet=per_tet)
        with reporter.step("assembling the lead field"):
            lf = lead_field(mesh, fibers, electrodes, mono.params, per_tet=per_tet)
        with reporter.step("monodomain"):
            ecg, act = monodomain_ecg(mono, stim, lf, every=dt)
        return ecg, act, lf
    with reporter.step("assembling the lead field (conductivities calibrated to the mesh)"):
        lf = lead_field(mesh, fibers, electrodes, resolve_conductivities(mesh, params)[0], per_tet=per_tet)
    with reporter.step("eikonal"):
        act = Eikonal(mesh, fibers, params, per_tet=per_tet).solve(stim)
    return eikonal_ecg(lf, act, template_ap(params), t_end=t_end, dt=dt), act, lf


def run(args, reporter) -> int:
    """Run ``otrbm ecg``; returns the exit code."""
    check_number("--dt-ecg", args.dt_ecg, 0.05, 10.0, "ms")
    check_number("--t-end", args.t_end, 0.0, None, "ms", lo_open=True)
    out = Path(args.output)
    check_outputs([output(out, "folder", "-o", files=FILES)], [args.mesh, args.surface, label_spec_file(args.labels),
                                                               args.params, args.electrodes])
    electrodes = read_electrodes(args.electrodes)
    from ..simulate.run import mesh_fibers
    from ..viz.ecg import plot_ecg
    from .common import OutputSet, note_numpy_engine, plain

    params = ep_params(args)
    with reporter.step(f"reading {args.mesh}"):
        mesh = load_mesh(args.mesh, args.labels, args.surface)
    fibers, per_tet = mesh_fibers(mesh)
    stim, where = stimulus_site(args.stimulus, mesh, reporter)
    note_numpy_engine(reporter, ["monodomain" if args.model == "ms" else "eikonal"])
    t0 = time.perf_counter()
    ecg, act, lf = simulate_ecg(mesh, fibers, per_tet, stim, params, args.model, args.dt_ecg, args.t_end, reporter,
                                electrodes)
    seconds = time.perf_counter() - t0
    model = "monodomain" if args.model == "ms" else "eikonal"
    title = args.title or f"{model} ECG paced at {args.stimulus}"
    info = {**where, "model": model, "nodes": mesh.n_points, "tets": mesh.n_tets, "seconds": seconds,
            "params": params.to_dict(), "samples": len(ecg.time), "dt_ms": args.dt_ecg,
            "activated_fraction": float(act.activated.mean()), "lead_field_seconds": lf.info["seconds"],
            "electrodes": {k: v.tolist() for k, v in zip(lf.names, lf.positions)},
            "electrodes_from": args.electrodes or "default torso"}
    with OutputSet() as outs:
        outs.add_file(out / "ecg.csv", lambda tmp: ecg.to_csv(tmp))
        outs.add_file(out / "ecg.png", lambda tmp: plot_ecg(ecg, tmp, title=title))
        outs.add_json(out / "ecg.json", plain(info))
        with reporter.step(f"writing {out}/"):
            outs.publish()
    if not args.quiet:
        print(f"{out}/: {model} ECG, {len(ecg.time)} samples ({ecg.time[0]:.0f}-{ecg.time[-1]:.0f} ms) in "
              f"{seconds:.1f} s; ecg.csv, ecg.png, ecg.json")
    return 0
