"""``otrbm segment-to-mesh``: a label image (segmentation) -> labelled biventricular tetrahedral mesh."""

from __future__ import annotations

import argparse

from .common import add_common, check_input, check_number, check_outputs, output, write_imported


def register(sub) -> None:
    """Add the ``otrbm segment-to-mesh`` parser to ``sub``."""
    p = sub.add_parser(
        "segment-to-mesh",
        help="labelled tetrahedral biventricle from a label image (NIfTI, NRRD/MHA, .npz/.npy)",
        description="Select the biventricular myocardium of a label image, fit the valve planes to the interfaces of "
        "the blood pools with the aorta, pulmonary artery and atria, cut the outflow tracts flat at the aortic and "
        "pulmonary planes where the myocardium runs on more than 5 mm past them (a wall that ends at its aorta/PA "
        "label is kept as it is), extract the surface (marching cubes, Taubin smoothing), label it from the image "
        "(endocardium: faces bordering the LV/RV blood pool; valve rims: faces bordering the aorta/PA/atria near "
        "their valve plane, or facing across it; the rest epicardium; ray casting where the blood pools are not "
        "labelled), tetrahedralise it at the target edge length and add the apices. World coordinates (mm) follow the "
        "image's affine (NIfTI sform/qform; ITK's LPS turned into RAS). Prints the labels found, the valve planes, "
        "every assumption and the volumes. NRRD/MHA need SimpleITK (pip install 'otrbm[images]').",
        epilog="examples:\n"
        "  otrbm segment-to-mesh labels.nii.gz -o heart.vtu\n"
        "  otrbm segment-to-mesh seg.nrrd --labels myo=1,lv_blood=2,rv_blood=3,aorta=4,pa=5,la=6,ra=7 -o heart.msh\n"
        "  otrbm segment-to-mesh seg.nii.gz --labels labels.toml --size 0.8 --min-across 3 -o heart.vtu\n"
        "  otrbm segment-to-mesh seg.nii.gz --no-outflow -o heart.vtu      no aorta/PA labels: ray casting\n"
        "  otrbm segment-to-mesh seg.npy --affine seg_affine.txt -o heart.vtu   a bare numpy volume",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("image", metavar="LABELS", help="label image: .nii/.nii.gz, .nrrd/.nhdr/.mha/.mhd, .npz "
                   "(arrays 'labels' and 'affine'), or .npy (with --affine)")
    p.add_argument("--affine", metavar="FILE", default=None,
                   help="4×4 voxel-to-world matrix in mm (voxel centres; text rows or .npy), replacing the image's "
                   "own; required for .npy volumes")
    p.add_argument("--labels", metavar="SPEC", default=None,
                   help="label numbers: 'lv_myo=1,rv_myo=2,lv_blood=3,rv_blood=4,aorta=5,pa=6,la=7,ra=8' (the "
                   "default; 'myo=N' for one myocardium label, '+' joins several values) or a TOML file with a "
                   "[labels] table")
    p.add_argument("--size", metavar="H", type=float, default=1.0, help="target edge length in mm (default 1.0)")
    p.add_argument("--min-across", metavar="N", type=float, default=0.0,
                   help="grade the size so that every wall has about N elements across (default 0: uniform)")
    p.add_argument("--no-outflow", action="store_true",
                   help="accept a blood pool without an aorta/PA label (its valves are then found by ray casting)")
    p.add_argument("--valve-plane", metavar="V=X,Y,Z/NX,NY,NZ[/R]", action="append", default=[],
                   help="give (or override) a valve plane: V one of mv, av, tv, pv; a centre and a normal (towards "
                   "the vessel) in world mm, optionally the orifice radius R (default 12 mm); repeatable")
    p.add_argument("--keep-largest", action="store_true",
                   help="keep the largest piece of a myocardium or blood-pool label that is in several pieces")
    p.add_argument("--smoothing", metavar="N", type=int, default=20, help="Taubin smoothing iterations (default 20)")
    p.add_argument("--threads", type=int, default=1, help="gmsh threads (default 1)")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="output mesh (.vtu, .vtk, .msh, openCARP base name); written only on success")
    add_common(p)
    p.set_defaults(func=run)


def valve_planes(items: list[str]) -> dict[str, dict]:
    """``{"av": {"centre": [...], "normal": [...], "radius": r}}`` from ``--valve-plane`` arguments."""
    from ..errors import ParameterError

    out = {}
    for item in items:
        name, _, rest = item.partition("=")
        parts = rest.split("/")
        try:
            if name.strip() not in ("mv", "av", "tv", "pv") or len(parts) not in (2, 3):
                raise ValueError
            centre, normal = ([float(v) for v in part.split(",")] for part in parts[:2])
            if len(centre) != 3 or len(normal) != 3:
                raise ValueError
            out[name.strip()] = {"centre": centre, "normal": normal, "radius": float(parts[2]) if len(parts) == 3
                                 else 12.0}
        except ValueError:
            raise ParameterError(f"--valve-plane {item!r}: write V=X,Y,Z/NX,NY,NZ[/R] with V one of mv, av, tv, pv, "
                                 "e.g. av=10,5,13/0.3,0.2,0.9/11") from None
    return out


def run(args, reporter) -> int:
    """Run ``otrbm segment-to-mesh``; returns the exit code."""
    check_number("--size", args.size, 0.0, None, "mm", lo_open=True)
    check_number("--min-across", args.min_across, 0.0, None)
    check_number("--smoothing", args.smoothing, 0, None, integer=True)
    check_number("--threads", args.threads, 1, None, integer=True)
    planes = valve_planes(args.valve_plane)
    check_input(args.image, "label image")
    if args.affine is not None:
        check_input(args.affine, "affine file")
    check_outputs([output(args.output)], [args.image, args.affine])
    from ..io.images import read_affine
    from ..meshing.image import segment_to_mesh

    affine = read_affine(args.affine) if args.affine is not None else None
    with reporter.step(f"reading {args.image} and meshing the myocardium at {args.size:g} mm"):
        mesh, info = segment_to_mesh(args.image, labels=args.labels, size=args.size, affine=affine,
                                     min_across=args.min_across, no_outflow=args.no_outflow,
                                     keep_largest=args.keep_largest, valve_planes=planes or None,
                                     smoothing=args.smoothing, threads=args.threads, return_info=True)
    for note in info.notes:
        reporter.warn(note)
    summary = [line for line in info.summary() if not line.startswith("note: ")]
    return write_imported(mesh, args.output, reporter, summary, args.quiet)
