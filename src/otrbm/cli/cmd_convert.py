"""``otrbm convert``: read a mesh in one format, write it in another (tags, point sets and data kept)."""

from __future__ import annotations

import argparse

from .common import add_common, add_mesh_input, check_input, check_outputs, label_spec_file, load_mesh, output


def register(sub) -> None:
    """Add the ``otrbm convert`` parser to ``sub``."""
    p = sub.add_parser(
        "convert",
        help="convert a labelled mesh between .vtu, .vtk, .msh and openCARP",
        description="Convert a labelled tetrahedral mesh between formats: VTK (.vtu, .vtk), Gmsh (.msh, "
        "written as MSH 4.1) and openCARP (.pts/.elem/.lon plus <base>.<tag>.surf and <base>.<set>.vtx; "
        "give the base name or either file). Boundary tags, their names, point sets and data arrays are "
        "kept where the output format can hold them. Coordinates are in mm inside otrbm; openCARP files "
        "are read and written in micrometres.",
        epilog="examples:\n"
        "  otrbm convert heart.msh heart.vtu\n"
        "  otrbm convert heart.vtu out/heart.pts            openCARP heart.pts, heart.elem, heart.<tag>.surf\n"
        "  otrbm convert tets.vtu heart.vtu --surface tags.vtp --labels lv_endo=1,rv_endo=2,epi=3\n"
        "  otrbm convert mesh_mm.pts heart.vtu --units mm   openCARP input whose coordinates are in mm\n"
        "  otrbm convert heart_in_m.vtu heart.vtu --units m  a mesh written in metres, to mm\n"
        "  otrbm convert fibers.vtu archive.vtu --compress zlib   half the size, for archiving",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_mesh_input(p, "input")
    p.add_argument("output", help="output file: .vtu, .vtk, .msh, or openCARP .pts/.elem/.carp/base name")
    p.add_argument(
        "--units",
        choices=["um", "mm", "cm", "m"],
        help="length unit of the INPUT coordinates (default: um for openCARP, mm otherwise; `otrbm check` names "
        "the likely unit of a heart whose size is implausible in mm); openCARP output is always written in um",
    )
    p.add_argument("--carp-regions", metavar="TOML",
                   help="openCARP output: region ids of LV, RV, LVOT, RVOT, septum as a [regions] table (default: the "
                   "codes of the mesh's region array, LV 0, RV 1, LVOT 2, RVOT 3, septum 4)")
    p.add_argument("--compress", choices=["none", "zlib", "lz4"], default=None,
                   help=".vtu output: none (the default of every command, or $OTRBM_VTU_COMPRESSION; every tool "
                   "reads it), zlib (half the size, 2x slower to write) or lz4 (6x faster to write and 18x "
                   "faster to read; ParaView, pyvista and VTK read it, meshio cannot)")
    add_common(p)
    p.set_defaults(func=run)


def run(args, reporter) -> int:
    """Run ``otrbm convert``; returns the exit code."""
    from .common import OutputSet

    check_outputs([output(args.output, option="OUTPUT")],
                  [args.input, args.surface, label_spec_file(args.labels), args.carp_regions])
    if args.carp_regions:
        check_input(args.carp_regions, "openCARP region file")
    with reporter.step(f"reading {args.input}"):
        mesh = load_mesh(args.input, args.labels, args.surface, units=args.units)
    with reporter.step(f"writing {args.output}"), OutputSet() as outs:
        outs.add_mesh(mesh, args.output, regions=args.carp_regions, compression=args.compress)
        outs.publish()
    if not args.quiet:
        tags = ", ".join(mesh.tag_names()) or "none"
        print(
            f"{args.input} -> {args.output}: {mesh.n_points} nodes, {mesh.n_tets} tets, "
            f"{mesh.n_faces} boundary faces; tags: {tags}"
        )
    return 0
