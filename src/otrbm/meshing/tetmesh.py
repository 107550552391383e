"""Closed triangle surfaces -> labelled tetrahedral meshes (gmsh).

:func:`tetrahedralize` checks and orients the surface (:mod:`otrbm.meshing.surface`,
whose :func:`orient_surface` is usable on its own), remeshes it with gmsh at a target
edge length, keeping the boundaries between label patches, fills it with tetrahedra,
carries the labels onto the boundary faces of the result and removes the flat tets
lying on the surface (:func:`remove_boundary_slivers`). Coordinates in mm; "outward"
as in :mod:`otrbm.meshing.surface`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import MeshError, ParameterError, fmt_mm, problem
from ..io.gmsh import gmsh_session, renumber_for_locality
from ..mesh.checks import tet_quality
from ..mesh.core import Mesh, signed_volumes
from ..mesh.ordering import by_first_node
from ..mesh.topology import TET_FACES, boundary_faces, match_rows, row_keys
from .budget import budget_from_env, run_in_child
from .sizing import GradedSizes, graded_sizes, node_sizes
from .surface import TRI_EDGES, check_triangles, component_parents, orient_components
from .surface import orient_surface as orient_surface
from .surface import self_intersections as self_intersections
from .surface import surface_volume as surface_volume
from .surface import winding_numbers as winding_numbers

#: boundary slivers (two faces on the surface, same label) below this normalised quality are removed
SLIVER_QUALITY = 0.03


def _gmsh_session(threads: int):
    """The package's gmsh session (:func:`otrbm.io.gmsh.gmsh_session`) with ``threads`` and a fresh model."""
    names = ("General.NumThreads", "Mesh.MaxNumThreads1D", "Mesh.MaxNumThreads2D", "Mesh.MaxNumThreads3D")
    return gmsh_session({name: threads for name in names}, model="otrbm_tetrahedralize")


def _label_names(label_names: Mapping[int, str] | Sequence[str] | None, labels: np.ndarray) -> dict[int, str]:
    if label_names is None:
        return {int(v): f"surface_{int(v)}" for v in labels}
    if isinstance(label_names, Mapping):
        names = {int(k): str(v) for k, v in label_names.items()}
    else:
        names = {i: str(v) for i, v in enumerate(label_names)}
    missing = [int(v) for v in labels if int(v) not in names]
    if missing:
        raise ParameterError(
            problem("face labels without a name", count=len(missing), example=f"label {missing[0]}",
                    fix="give a name for every label value in label_names")
        )
    return {int(v): names[int(v)] for v in labels}


def remove_boundary_slivers(
    points: np.ndarray, tets: np.ndarray, faces: np.ndarray, face_tags: np.ndarray, threshold: float = SLIVER_QUALITY
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Drop flat tets that sit on the surface with two boundary faces of the same label.

    Such a sliver (all four nodes on the surface, normalised quality below
    ``threshold``) cannot be improved by moving interior nodes; removing it swaps
    its two boundary faces for its two inner ones (same label), which changes the
    volume by the sliver's own, negligible volume. Skipped where the new boundary
    edge is a boundary edge already (the result would be non-manifold). Returns
    ``(tets, faces, face_tags, n_removed)``; ``faces`` is the outward boundary of
    the new tets.
    """
    n = len(points)
    removed = 0
    big = np.iinfo(np.int64).max
    for _ in range(3):  # a few passes: slivers sharing a face go one per pass
        cand = np.flatnonzero(tet_quality(points, tets) < threshold)
        if len(cand) == 0:
            break
        tf = tets[cand][:, TET_FACES]  # (c, 4, 3); face i is opposite vertex i
        hit = match_rows(tf.reshape(-1, 3), faces, n).reshape(-1, 4)
        on = hit >= 0
        lab = face_tags[np.maximum(hit, 0)].astype(np.int64)
        hi = np.where(on, lab, -big).max(axis=1)
        lo = np.where(on, lab, big).min(axis=1)
        ok = (on.sum(axis=1) == 2) & (hi == lo)
        # the inner faces share the edge through the two vertices opposite the boundary faces
        new_edge = np.zeros((len(cand), 2), dtype=np.int64)
        new_edge[ok] = tets[cand][ok][on[ok]].reshape(-1, 2)
        bedges = np.sort(faces[:, TRI_EDGES].reshape(-1, 2), axis=1)
        ok &= match_rows(new_edge, bedges, n) < 0
        # slivers sharing a face: only the first of them this pass
        keys = row_keys(tf.reshape(-1, 3), n).reshape(-1, 4)
        uk, cnt = np.unique(keys[ok], return_counts=True)
        shared = ok & np.isin(keys, uk[cnt > 1]).any(axis=1)
        if shared.any():
            ok &= ~shared
            ok[np.argmax(shared)] = True
        if not ok.any():
            break
        mask = np.ones(len(tets), dtype=bool)
        mask[cand[ok]] = False
        new_tets = tets[mask]
        new_faces, _ = boundary_faces(new_tets, n)
        inner = tf[ok][~on[ok]]  # (2k, 3): the faces that become boundary
        inner_tag = np.repeat(hi[ok], 2)
        old = match_rows(new_faces, faces, n)
        fresh = match_rows(new_faces, inner, n)
        if ((old < 0) & (fresh < 0)).any():  # not expected; keep the mesh unchanged
            break
        tags = np.where(old >= 0, face_tags[np.maximum(old, 0)], inner_tag[np.maximum(fresh, 0)])
        tets, faces, face_tags = new_tets, new_faces, tags.astype(face_tags.dtype)
        removed += int(ok.sum())
    return tets, faces, face_tags, removed


#: time budget of one gmsh run (s): this base plus this much per estimated tetrahedron (gmsh makes ~50 k/s)
GMSH_BASE_S, GMSH_S_PER_TET = 600.0, 1e-3


def tetrahedralize(
    points: np.ndarray,
    triangles: np.ndarray,
    face_labels: np.ndarray | None = None,
    label_names: Mapping[int, str] | Sequence[str] | None = None,
    size: float = 1.0,
    *,
    feature_angle: float = 180.0,
    optimize_netgen: bool = False,
    threads: int = 1,
    max_tets: int = 20_000_000,
    check_intersections: bool = True,
    min_across: float = 0.0,
) -> Mesh:
    """Tetrahedral mesh (mm) of the solid bounded by a closed labelled triangle surface.

    Parameters
    ----------
    points, triangles
        (N, 3) coordinates in mm and (K, 3) 0-based triangles of a closed two-manifold
        (any winding; it is oriented here with :func:`orient_surface`).
    face_labels
        (K,) integer label per triangle (default: all 0). Each label is a patch whose
        boundary curves are kept exactly; inside a patch the surface is remeshed.
    label_names
        Names of the labels: a ``{label: name}`` mapping or a sequence indexed by label
        (default ``surface_<label>``).
    size
        Target edge length in mm (gmsh size, uniform). Surface edges come out at about
        ``size``; interior edges of gmsh's tets at about 1.45 × ``size``, so the mean
        over all edges is about 1.3 × ``size`` on a heart wall.
    feature_angle
        Angle (degrees) between neighbouring triangle normals above which an edge
        inside a patch is kept as a sharp feature. The default 180 keeps only the
        patch boundaries (right for smooth shapes such as biv-me, whose patches have
        creases up to ~70° between coarse triangles); use e.g. 40 for surfaces with
        sharp edges inside one label, which are otherwise rounded off.
    optimize_netgen
        Also run the Netgen optimiser (about 4× the meshing time; on biv-me at 1.5 mm
        the worst tet quality goes from ~0.05 to ~0.13).
    threads
        gmsh threads. 1 (default) gives bit-identical output from run to run; more
        threads are faster but not reproducible.
    max_tets
        Refuse (ParameterError) when the estimated tetrahedron count exceeds this.
    min_across
        Grade the size by the local wall thickness so that every wall has about this many
        elements across (size ``min(size, thickness / min_across)``, at least ``size / 4``;
        :mod:`otrbm.meshing.sizing`); 0 (default here) keeps the size uniform.

    Returns
    -------
    Mesh
        Positively oriented tets; its boundary faces are those of the tets (outward),
        ``face_tags`` holds the label of the patch each came from and ``tags`` maps
        each label name to its label value. The surface is remeshed with gmsh
        (discrete surfaces + ``classifySurfaces``/``createGeometry`` reparametrisation,
        Delaunay surface meshing, HXT volume meshing, gmsh optimiser); new surface
        nodes lie on the input triangles, so the enclosed volume is kept up to the
        chord error of curved patches (< 0.1 % on biv-me hearts at 1-2.5 mm). Flat
        tets lying on the surface are removed (:func:`remove_boundary_slivers`).
    """
    p, t, lab, labels, names = _checked_input(points, triangles, face_labels, label_names, size, threads)
    sizes = _graded(p, t, size, min_across)
    h_eff = size if sizes is None else float(np.mean(sizes.size ** -3.0) ** (-1.0 / 3.0))
    p, t, comp, depth, parent = _prepared_surface(p, t, h_eff, max_tets, check_intersections)
    job = (p, t, lab, labels, comp, depth, parent, size, feature_angle, optimize_netgen, threads, sizes)
    node_tags, xyz, tet_nodes, surf_tris, surf_labs = _gmsh_in_budget(job, 5.0 * surface_volume(p, t) / h_eff**3)
    keep, pts, tets = _renumbered(node_tags, xyz, tet_nodes, size)
    faces, face_tags = _boundary_labels(pts, tets, keep, surf_tris, surf_labs)
    tets, faces, face_tags, _ = remove_boundary_slivers(pts, tets, faces, face_tags)
    return Mesh(
        points=pts,
        tets=tets,
        faces=faces,
        face_tags=face_tags.astype(np.int32),
        tags={names[int(v)]: int(v) for v in labels},
    )


def _gmsh_in_budget(job: tuple, estimate: float) -> tuple:
    """:func:`_gmsh_tetrahedra` of ``job`` in a child process with a time budget for about ``estimate`` tets, so that
    a gmsh crash or hang becomes a MeshError (:mod:`otrbm.meshing.budget`); in this process when the budget is 0."""
    seconds, memory_gb = budget_from_env(GMSH_BASE_S + GMSH_S_PER_TET * estimate)
    if seconds > 0:
        return run_in_child(_gmsh_tetrahedra, job, seconds=seconds, memory_gb=memory_gb, what="gmsh")
    return _gmsh_tetrahedra(*job)


def _graded(p: np.ndarray, t: np.ndarray, size: float, min_across: float) -> GradedSizes | None:
    """Sizes graded by wall thickness (``min_across`` > 0), on the outward-wound surface; None for uniform."""
    if not (np.isfinite(min_across) and min_across >= 0):
        raise ParameterError(f"min_across = {min_across!r} must be ≥ 0 (elements across a wall; 0: uniform size)")
    if min_across == 0:
        return None
    check_triangles(p, t)
    used, inv = np.unique(t, return_inverse=True)
    q, tq = p[used], inv.reshape(-1, 3)
    tq, _, _ = orient_components(q, tq, False)
    return graded_sizes(q, tq, size, min_across)


def _checked_input(
    points: np.ndarray, triangles: np.ndarray, face_labels: np.ndarray | None,
    label_names: Mapping[int, str] | Sequence[str] | None, size: float, threads: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[int, str]]:
    """Arrays and arguments of :func:`tetrahedralize` checked: ``(points, triangles, labels, label values, names)``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    lab = np.zeros(len(t), dtype=np.int64) if face_labels is None else np.asarray(face_labels).reshape(-1)
    if len(lab) != len(t):
        raise ParameterError(f"{len(t)} triangles but {len(lab)} face labels. Fix: give one label per triangle")
    if not np.issubdtype(lab.dtype, np.integer):
        raise ParameterError("face labels must be integers. Fix: map label names to integer codes first")
    lab = lab.astype(np.int64)
    if int(threads) != threads or threads < 1:
        raise ParameterError(f"threads must be a positive integer, got {threads!r}")
    if not (np.isfinite(size) and size > 0):
        raise ParameterError(f"mesh size must be a positive number of mm, got {size!r}. Fix: e.g. size=1.0")
    if not np.isfinite(p).all():
        raise MeshError(problem("non-finite point coordinates", count=int((~np.isfinite(p)).any(axis=1).sum()),
                                fix="remove NaN/inf points"))
    labels = np.unique(lab)
    names = _label_names(label_names, labels)
    if len(set(names.values())) != len(names):
        raise ParameterError("label names must be distinct. Fix: give each label its own name")
    return p, t, lab, labels, names


def _prepared_surface(
    p: np.ndarray, t: np.ndarray, size: float, max_tets: int, check_intersections: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Checked, compacted, outward-wound surface: ``(points, triangles, component, depth, parent)``.

    Raises :class:`ParameterError` when ``size`` would give more than ``max_tets`` tetrahedra.
    """
    check_triangles(p, t)
    # only the points used by the surface, 0..n-1
    used, inv = np.unique(t, return_inverse=True)
    p = p[used]
    t = inv.reshape(-1, 3).astype(np.int64)
    t, comp, depth = orient_components(p, t, check_intersections)
    enclosed = surface_volume(p, t)
    estimate = 5.0 * enclosed / size**3  # HXT gives about 5 V / h³ tets
    if estimate > max_tets:
        raise ParameterError(
            problem(
                f"size {size} mm would give about {estimate:.3g} tetrahedra (limit {max_tets:.3g})",
                fix=f"use a larger size (e.g. {size * (estimate / max_tets) ** (1 / 3):.2g} mm) or raise max_tets",
            )
        )
    parent = component_parents(p, t, comp, depth)
    return p, t, comp, depth, parent


def _gmsh_tetrahedra(
    p: np.ndarray, t: np.ndarray, lab: np.ndarray, labels: np.ndarray, comp: np.ndarray, depth: np.ndarray,
    parent: np.ndarray, size: float, feature_angle: float, optimize_netgen: bool, threads: int,
    sizes: GradedSizes | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list, list]:
    """Remesh and fill the surface in a gmsh session: ``(node tags, coordinates, tets, patch triangles, labels)``."""
    with _gmsh_session(threads) as gmsh:
        try:
            surf_label = _add_surface(gmsh, p, t, lab, labels, comp, depth, parent, feature_angle)
            _generate(gmsh, size, optimize_netgen, sizes)
            return _read_mesh(gmsh, surf_label)
        except MeshError:
            raise
        except Exception as exc:  # gmsh raises plain Exceptions carrying its last error
            raise MeshError(
                problem(
                    f"gmsh could not mesh the surface: {exc}",
                    fix="check the surface for near-touching or self-intersecting walls, "
                    "or try another size",
                )
            ) from None


def _add_surface(gmsh, p: np.ndarray, t: np.ndarray, lab: np.ndarray, labels: np.ndarray, comp: np.ndarray,
                 depth: np.ndarray, parent: np.ndarray, feature_angle: float) -> dict[int, int]:
    """The labelled surface as discrete gmsh patches, reparametrised, and the volumes it bounds.

    Returns the label of every (possibly split) gmsh surface.
    """
    entity = {int(v): gmsh.model.addDiscreteEntity(2) for v in labels}
    first = entity[int(labels[0])]
    gmsh.model.mesh.addNodes(2, first, np.arange(1, len(p) + 1), p.ravel())
    elem = np.arange(1, len(t) + 1)
    for v, s in entity.items():
        sel = lab == v
        gmsh.model.mesh.addElementsByType(s, 2, elem[sel], (t[sel] + 1).ravel())
    gmsh.model.mesh.createTopology()
    gmsh.model.mesh.classifySurfaces(np.radians(min(feature_angle, 180.0)), True, True, np.pi)
    gmsh.model.mesh.createGeometry()
    surf_label, surf_comp = _patch_sources(gmsh, p, t, lab, comp)
    loops = {c: gmsh.model.geo.addSurfaceLoop([s for s, cc in surf_comp.items() if cc == c])
             for c in range(len(depth))}
    for c in np.flatnonzero(depth % 2 == 0):
        holes = [loops[int(h)] for h in np.flatnonzero(parent == c)]
        gmsh.model.geo.addVolume([loops[int(c)], *holes])
    gmsh.model.geo.synchronize()
    return surf_label


def _patch_sources(gmsh, p: np.ndarray, t: np.ndarray, lab: np.ndarray,
                   comp: np.ndarray) -> tuple[dict[int, int], dict[int, int]]:
    """The label and the surface component each gmsh surface came from (MeshError if it mixes labels)."""
    surf_label: dict[int, int] = {}
    surf_comp: dict[int, int] = {}
    for _, s in gmsh.model.getEntities(2):
        nodes = np.asarray(gmsh.model.mesh.getElementsByType(2, s)[1], dtype=np.int64).reshape(-1, 3) - 1
        idx = match_rows(nodes, t, len(p))
        if len(idx) == 0 or (idx < 0).any() or len(np.unique(lab[idx])) != 1:
            raise MeshError(
                "gmsh merged triangles of different labels into one patch. "
                "Fix: check that each label forms clean patches, or report this surface"
            )
        surf_label[s] = int(lab[idx[0]])
        surf_comp[s] = int(comp[idx[0]])
    return surf_label, surf_comp


def _generate(gmsh, size: float, optimize_netgen: bool, sizes: GradedSizes | None = None) -> None:
    """Mesh sizes and algorithms (Delaunay surfaces, HXT volumes, optimiser), then the 3-D mesh.

    Graded sizes: a first uniform mesh carries the target size of each of its nodes (the
    nearest surface vertex's, :func:`~otrbm.meshing.sizing.node_sizes`) as a background
    view; the final mesh is generated against it (gmsh interpolates in C++).
    """
    for name, value in (
        ("Mesh.MeshSizeMin", size), ("Mesh.MeshSizeMax", size), ("Mesh.MeshSizeFromPoints", 0),
        ("Mesh.MeshSizeFromCurvature", 0), ("Mesh.MeshSizeExtendFromBoundary", 0),
        ("Mesh.Algorithm", 5), ("Mesh.Algorithm3D", 10), ("Mesh.Optimize", 1),
    ):
        gmsh.option.setNumber(name, value)
    gmsh.model.mesh.generate(3)
    if sizes is not None:
        _background_sizes(gmsh, sizes)
        gmsh.option.setNumber("Mesh.MeshSizeMin", float(sizes.size.min()))
        gmsh.model.mesh.clear()
        gmsh.model.mesh.generate(3)
    if optimize_netgen:  # Mesh.OptimizeNetgen is not applied after HXT: call it explicitly
        gmsh.model.mesh.optimize("Netgen")


def _background_sizes(gmsh, sizes: GradedSizes) -> None:
    """Set the graded sizes at the nodes of the current (uniform) mesh as the background mesh field."""
    tags, xyz, _ = gmsh.model.mesh.getNodes()
    xyz = np.asarray(xyz).reshape(-1, 3)
    order = np.argsort(tags)
    tet = np.asarray(gmsh.model.mesh.getElementsByType(4)[1], dtype=np.int64).reshape(-1, 4)
    idx = np.searchsorted(np.asarray(tags)[order], tet)
    corner = order[idx]  # (M, 4) rows of xyz
    h = node_sizes(sizes, xyz)
    # list-based view "SS" (scalar tetrahedra): x1..x4, y1..y4, z1..z4, then the 4 values
    data = np.concatenate([xyz[corner].transpose(0, 2, 1).reshape(-1, 12), h[corner]], axis=1)
    view = gmsh.view.add("otrbm graded sizes")
    gmsh.view.addListData(view, "SS", len(tet), data.ravel())
    field = gmsh.model.mesh.field.add("PostView")
    gmsh.model.mesh.field.setNumber(field, "ViewTag", view)
    gmsh.model.mesh.field.setAsBackgroundMesh(field)


def _read_mesh(gmsh, surf_label: dict[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, list, list]:
    """gmsh's nodes, tets and the triangles of every surface with its label (gmsh node tags).

    The nodes are first renumbered for memory locality (:func:`otrbm.io.gmsh.renumber_for_locality`).
    """
    renumber_for_locality(gmsh)
    node_tags, xyz, _ = gmsh.model.mesh.getNodes()
    tet_nodes = np.asarray(gmsh.model.mesh.getElementsByType(4)[1], dtype=np.int64).reshape(-1, 4)
    surf_tris, surf_labs = [], []
    for s, v in surf_label.items():
        tr = np.asarray(gmsh.model.mesh.getElementsByType(2, s)[1], dtype=np.int64).reshape(-1, 3)
        surf_tris.append(tr)
        surf_labs.append(np.full(len(tr), v, dtype=np.int64))
    return node_tags, xyz, tet_nodes, surf_tris, surf_labs


def _renumbered(node_tags: np.ndarray, xyz: np.ndarray, tet_nodes: np.ndarray,
                size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes used by tets renumbered 0..n-1 by gmsh tag, tets positively oriented and sorted by their first node:
    ``(kept tags, points, tets)``."""
    if len(tet_nodes) == 0:
        raise MeshError(f"gmsh produced no tetrahedra at size {size} mm. Fix: try a smaller size")
    # renumber gmsh node tags -> 0..n-1 (sorted by tag: deterministic), keep nodes used by tets
    node_tags = np.asarray(node_tags, dtype=np.int64)
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    keep = np.unique(tet_nodes)
    order = np.argsort(node_tags)
    pos = order[np.searchsorted(node_tags, keep, sorter=order)]
    pts = xyz[pos]
    tets = np.searchsorted(keep, tet_nodes)
    tets = by_first_node(tets)
    vol = signed_volumes(pts, tets)
    neg = vol < 0
    if neg.any():
        tets[neg, 2], tets[neg, 3] = tets[neg, 3], tets[neg, 2].copy()
    bad = np.abs(vol) <= 1e-9 * size**3
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeshError(
            problem("gmsh produced degenerate tetrahedra", count=int(bad.sum()),
                    example=f"near {fmt_mm(pts[tets[i]].mean(axis=0))}", fix="try another size or optimize_netgen=True")
        )
    return keep, pts, tets


def _boundary_labels(pts: np.ndarray, tets: np.ndarray, keep: np.ndarray, surf_tris: list,
                     surf_labs: list) -> tuple[np.ndarray, np.ndarray]:
    """Outward boundary faces of ``tets`` and the label of the remeshed patch each lies on."""
    faces, _ = boundary_faces(tets, len(pts))
    st = np.searchsorted(keep, np.concatenate(surf_tris))
    hit = match_rows(faces, st, len(pts))
    if (hit < 0).any() or len(st) != len(faces):
        raise MeshError(
            problem(
                "the boundary of the tetrahedral mesh does not match the remeshed surface",
                count=int((hit < 0).sum()),
                fix="try another size; the surface may be too thin for it",
            )
        )
    face_tags = np.concatenate(surf_labs)[hit]
    return faces, face_tags
