"""``otrbm fibers``: assign fibre, sheet and normal directions."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import ParameterError
from .common import (
    METHOD_NAMES,
    add_backend,
    add_common,
    add_mesh_input,
    check_input,
    check_number,
    check_outputs,
    check_tag_names,
    label_spec_file,
    load_mesh,
    output,
    with_backend,
)


def register(sub) -> None:
    """Add the ``otrbm fibers`` parser to ``sub``."""
    p = sub.add_parser(
        "fibers",
        help="rule-based fibres (OT-RBM of Doste et al. 2019, or the BY-/ST-RBM baselines) on a labelled mesh",
        description="Solve the OT-RBM Laplace problems (Phi, Psi_basal, Psi_OT, w per ventricle, sigma), build the "
        "local basis and apply the paper's alpha/beta rules with septal continuity. Writes point data fiber, "
        "sheet, normal, phi, depth, w, sigma, psi_basal, psi_ot, ventricle (0 LV, 1 RV), region (0 LV, 1 RV, "
        "2 LVOT, 3 RVOT, 4 septum), alpha, beta, helix (degrees) and the basis e_l, e_t, e_c. "
        "--method bayer (Bayer et al. 2012, bislerp of quaternions) or streeter (helix linear in depth) runs a "
        "baseline instead: fields phi_epi, phi_lv, phi_rv, psi (base on mv+tv by default), septal_depth, plus "
        "fiber, sheet, normal, depth, ventricle, region (0 LV, 1 RV), alpha, beta, helix, e_l, e_t, e_c.",
        epilog="examples:\n  otrbm fibers heart.vtu -o fibers.vtu\n"
        "  otrbm fibers heart.vtu -o fibers.vtu --params params.toml --cell-data\n"
        "  otrbm fibers heart.vtu -o out/heart.vtu --format carp   # also heart.pts/.elem/.lon\n"
        "  otrbm fibers builtin:heart -o fibers.vtu --summary summary.json\n"
        "  otrbm params --dump --method bayer > bayer.toml\n"
        "  otrbm fibers heart.vtu -o bayer.vtu --method bayer --params bayer.toml",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_mesh_input(p)
    p.add_argument("-o", "--output", required=True, help="output mesh (.vtu, .vtk, .msh, or an openCARP base name)")
    p.add_argument("--method", choices=list(METHOD_NAMES), default="otrbm",
                   help="otrbm (default: Doste et al. 2019), bayer (BY-RBM, Bayer et al. 2012) or streeter (ST-RBM)")
    p.add_argument("--params", metavar="TOML",
                   help="parameter file of the method (write the defaults with `otrbm params --dump --method M`)")
    p.add_argument("--cell-data", action="store_true", help="also write per-tet fiber/sheet/normal")
    p.add_argument("--format", choices=["vtu", "carp"], default="vtu",
                   help="'carp' also writes openCARP .pts/.elem/.lon beside the output")
    p.add_argument("--apex", nargs="+", metavar="V=X,Y,Z",
                   help="apex points when the mesh has none (or to override them): lv=x,y,z and/or rv=x,y,z in mm "
                   "(the nearest LV-epicardial / RV-endocardial node; an error farther than --apex-tol)")
    p.add_argument("--apex-tol", type=float, default=5.0, metavar="MM",
                   help="largest distance from an --apex point to its node (default 5 mm)")
    p.add_argument("--carp-regions", metavar="TOML",
                   help="with --format carp: openCARP region ids of LV, RV, LVOT, RVOT, septum as a [regions] table "
                   "(default: the codes of the region array: LV 0, RV 1, LVOT 2, RVOT 3, septum 4)")
    p.add_argument("--summary", metavar="JSON", help="write timings, solver iterations and field statistics "
                   "(.json; written together with the mesh, all or nothing)")
    add_backend(p, "the Laplace solves")
    p.add_argument("--png", metavar="PNG", help="also draw the fibres: glyphs coloured by the helix angle on the "
                   "opaque heart, anterior / posterior / base views and a long-axis cut (off-screen)")
    add_common(p)
    p.set_defaults(func=run)


def carp_output(args) -> Path | None:
    """The extra openCARP base (``.pts``) that ``--format carp`` writes beside ``-o`` (``None`` when not needed)."""
    if args.format != "carp" or Path(args.output).suffix.lower() in ("", ".pts", ".elem", ".carp"):
        return None
    return Path(args.output).with_suffix(".pts")


def run(args, reporter) -> int:
    """Run ``otrbm fibers``; returns the exit code. With ``--backend petsc`` rank 0 works, the other ranks serve."""
    return with_backend(args, "fibers", lambda: _run(args, reporter))


def _run(args, reporter) -> int:
    from .common import OutputSet

    carp = carp_output(args)
    check_outputs([output(args.output), output(carp, "carp", "--format carp"),
                   output(args.summary, ".json", "--summary"), output(args.png, ".png", "--png")],
                  [args.mesh, args.surface, label_spec_file(args.labels), args.params, args.carp_regions])
    if args.carp_regions:
        check_input(args.carp_regions, "openCARP region file")
        if carp is None:
            raise ParameterError("--carp-regions needs --format carp (openCARP output). Fix: add --format carp")
    check_number("--apex-tol", args.apex_tol, 0.0, None, "mm", lo_open=True)
    from ..rules.methods import METHODS
    from .checked import checked_compute

    method = METHODS[args.method]
    params = method.load(args.params)
    with reporter.step(f"reading {args.mesh}"):
        mesh = load_mesh(args.mesh, args.labels, args.surface)
    check_tag_names(mesh, args.output, carp)
    if args.apex:
        from ..meshing.landmarks import parse_apex_args, set_apices

        mesh = set_apices(mesh, **parse_apex_args(args.apex), tol=args.apex_tol)
    method.require(mesh, params)  # LV-only meshes for the OT-RBM, missing tags: named, with the fix

    def compute(checked):
        with reporter.step(method.label):
            return method.compute(checked, params)

    # the element checks first, the rest beside the method (reported before anything is written)
    mesh, result = checked_compute(reporter, mesh, method.required_tags(params, mesh), compute)
    out = result.to_mesh(mesh, cell_data=args.cell_data or carp is not None)
    with reporter.step(f"writing {args.output}"), OutputSet() as outs:
        outs.add_mesh(out, args.output)
        if carp is not None:
            outs.add_mesh(out, carp, regions=args.carp_regions)
        if args.summary:
            outs.add_json(args.summary, result.summary(mesh))
        if args.png:
            from ..viz import render_fibers

            title = method.label.split(" (")[0]
            outs.add_file(args.png, lambda tmp: render_fibers(mesh, result.fiber, tmp, color=result.helix,
                                                              title=title))
        outs.publish()
    if not args.quiet:
        t = result.timings["total"]
        print(f"{args.output}: fibres on {mesh.n_points} nodes / {mesh.n_tets} tets in {t:.2f} s "
              f"({len(result.solves)} Laplace solves)")
    return 0
