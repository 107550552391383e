"""``otrbm check``: validate a mesh; exit 1 when it is unusable."""

from __future__ import annotations

import argparse

from .common import FIBER_TAG_NAMES, add_common, add_mesh_input, check_outputs, label_spec_file, load_mesh, output


def register(sub) -> None:
    """Add the ``otrbm check`` parser to ``sub``."""
    p = sub.add_parser(
        "check",
        help="validate a mesh (orientation, degenerate tets, duplicates, components, tags)",
        description="Run every mesh check: NaN coordinates, inverted tets (re-oriented automatically), "
        "degenerate tets, duplicate or unreferenced nodes, disconnected parts, boundary faces that belong "
        "to no tet, required tags; then plausibility: surfaces tagged the wrong way round, a size that is "
        "not mm, a mirror image, and holes through the wall (an endocardium meeting the epicardium around a "
        "closed loop: a warning). Exit code 0 = usable, 1 = unusable, 2 = unreadable input.",
        epilog="examples:\n  otrbm check heart.vtu\n  otrbm check heart.vtu --require fibers\n"
        "  otrbm check raw.vtu --fix -o clean.vtu   # merge duplicates, drop loose nodes, re-orient",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_mesh_input(p)
    p.add_argument(
        "--require",
        default="",
        metavar="TAGS",
        help="comma-separated tags that must be present and non-empty; 'fibers' = all tags the OT-RBM needs "
        f"({', '.join(FIBER_TAG_NAMES)})",
    )
    p.add_argument("--fix", action="store_true", help="merge duplicate nodes, remove unreferenced ones, re-orient "
                   "inverted tets, and write the result to -o")
    p.add_argument("-o", "--output", help="where --fix writes the cleaned mesh (written even when the mesh stays "
                   "unusable, with exit code 1)")
    add_common(p)
    p.set_defaults(func=run)


#: walls with fewer elements across than this are reported (EP engines see per-tet fibres)
MIN_ACROSS = 3.0


def thin_walls(mesh, min_across: float = MIN_ACROSS) -> str | None:
    """A warning when part of the wall (endocardial/epicardial faces) has fewer than ``min_across`` elements
    across (:func:`otrbm.mesh.topology.elements_across`), else None.

    Thickness per face by ray casting (:func:`otrbm.meshing.sizing.face_thickness`); valve rims and hits
    closer than a quarter edge (creases) are left out.
    """
    import numpy as np

    from ..errors import fmt_mm
    from ..mesh.topology import elements_across, node_edge_lengths
    from ..meshing.sizing import face_thickness

    thick = face_thickness(mesh.points, mesh.faces)
    edge = node_edge_lengths(mesh)[mesh.faces].mean(axis=1)
    wall = np.zeros(mesh.n_faces, dtype=bool)
    for tag in ("lv_endo", "rv_endo", "epi"):
        wall |= mesh.face_mask(tag)
    if not wall.any():
        wall[:] = True  # untagged mesh: every face
    use = wall & np.isfinite(thick) & (thick > 0.25 * edge)
    across = elements_across(thick, edge)
    few = use & (across < min_across)
    if not few.any():
        return None
    area = mesh.face_areas()
    share = float(area[few].sum() / area[use].sum())
    k = int(np.flatnonzero(few)[np.argmin(across[few])])
    where = fmt_mm(mesh.points[mesh.faces[k]].mean(axis=0))
    return (f"{100 * share:.0f} % of the wall surface lies in walls with fewer than {min_across:g} elements across "
            f"(median there {float(np.median(across[few])):.1f}; the thinnest {thick[k]:.1f} mm with "
            f"{across[k]:.1f} elements, at {where}). The per-tet fibres the EP engines use then average the "
            f"endocardial and epicardial rules there. Fix for EP studies: remesh finer there, e.g. "
            f"`otrbm import-bivme --min-across {min_across:g}`")


def run(args, reporter) -> int:
    """Run ``otrbm check``; returns the exit code."""
    from ..errors import ParameterError

    required = [] if not args.require else (
        list(FIBER_TAG_NAMES) if args.require == "fibers" else [s.strip() for s in args.require.split(",") if s.strip()]
    )
    if args.fix and not args.output:
        raise ParameterError("--fix needs -o OUTPUT for the cleaned mesh. Fix: add e.g. -o clean.vtu")
    if args.output and not args.fix:
        raise ParameterError("-o is only written with --fix. Fix: add --fix, or drop -o")
    check_outputs([output(args.output)], [args.mesh, args.surface, label_spec_file(args.labels)])
    from ..mesh.checks import check_mesh, clean_mesh

    with reporter.step(f"reading {args.mesh}"):
        mesh = load_mesh(args.mesh, args.labels, args.surface)
    if args.fix:
        from .common import check_tag_names

        check_tag_names(mesh, args.output)
        mesh, counts = clean_mesh(mesh)
        if not args.quiet:
            print(f"merged {counts['merged']} duplicate nodes, removed {counts['removed']} unreferenced nodes")
    with reporter.step("checking"):
        mesh, report = check_mesh(mesh, required)
    if not args.quiet:
        print(f"{args.mesh}: {mesh.n_points} nodes, {mesh.n_tets} tets")
        print(report)
    if report.ok and mesh.n_faces:
        thin = thin_walls(mesh)
        if thin:
            reporter.warn(thin)
    if args.fix:
        from .common import OutputSet

        with reporter.step(f"writing {args.output}"), OutputSet() as outs:
            outs.add_mesh(mesh, args.output)
            outs.publish()
        if not args.quiet:
            print(f"wrote {args.output}")
    return 0 if report.ok else 1
