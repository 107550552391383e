"""A built-in idealised biventricular heart with both outflow tracts and four valve openings.

:func:`generate_heart` builds the myocardium with the OpenCASCADE kernel of gmsh,
meshes it with tetrahedra and labels every boundary face with the canonical tags
(:mod:`otrbm.mesh.tags`), so that the whole OT-RBM pipeline runs without any data.

Axes (right-handed, mm): ``+z`` apex → base (base plane ``z = 0``, apices below it,
outflow tracts above), ``+x`` the patient's right (RV side), ``+y`` anterior.
Default size: ~12k nodes / ~50k tets at ``size = 2`` mm; ~70k nodes / ~320k tets at 1 mm.

The pieces, one job each:

* :mod:`.heart_params`: :class:`HeartParams` (shape and mesh size), ranges, TOML file;
* :mod:`.heart_layout`: the derived geometry (:func:`heart_layout`) and its consistency checks;
* :mod:`.heart_cad`: the OpenCASCADE solids (myocardium and cavities, conformal);
* :mod:`.heart_faces`: the canonical tag of every boundary face;
* this module: the gmsh session, meshing and the checks of the result.

The construction (ellipsoids, lofted tubes, boolean fragment), the valve openings
and the tagging rules are described in ``docs/methods/heart.md``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import MeshError
from ..io.gmsh import gmsh_session, renumber_for_locality
from ..mesh.core import Mesh, signed_volumes
from ..mesh.ordering import by_first_node
from ..mesh.topology import boundary_faces, tet_components
from .heart_cad import boundary_surfaces, build_geometry
from .heart_faces import classify_faces, face_entities
from .heart_layout import HeartLayout, heart_layout
from .heart_params import HeartParams, load_heart_params, param_docs
from .landmarks import add_apices

__all__ = ["HeartParams", "generate_heart", "load_heart_params", "heart_layout", "param_docs"]


def generate_heart(params: HeartParams | None = None, size: float | None = None) -> Mesh:
    """Mesh the idealised biventricle described by ``params`` (``size`` overrides ``params.size``, mm).

    Returns a :class:`Mesh` (mm) with positively oriented tetrahedra, every boundary
    face tagged ``lv_endo``, ``rv_endo``, ``epi``, ``mv``, ``av``, ``tv`` or ``pv``,
    and point sets ``lv_apex`` / ``rv_apex``. The result depends only on the
    parameters (same parameters → identical arrays). Raises :class:`MeshError`
    when the geometry or the mesh is unusable.
    """
    params = HeartParams() if params is None else params
    if size is not None:
        params = replace(params, size=size)
    lay = heart_layout(params)
    with gmsh_session(_gmsh_options(params.size), model="otrbm_heart") as gmsh:
        myo, cav_lv, cav_rv = build_geometry(gmsh, lay)
        s_myo = boundary_surfaces(gmsh, myo)
        s_lv = boundary_surfaces(gmsh, cav_lv) & s_myo
        s_rv = boundary_surfaces(gmsh, cav_rv) & s_myo
        if boundary_surfaces(gmsh, cav_lv) & boundary_surfaces(gmsh, cav_rv):
            raise MeshError("the LV and RV cavities touch. Fix: thicker septum or outflow tracts further apart")
        gmsh.model.occ.remove([(3, cav_lv), (3, cav_rv)], recursive=True)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(3, [myo], name="myocardium")
        try:
            gmsh.model.mesh.generate(3)
        except Exception as exc:  # gmsh raises a bare Exception carrying its last error
            raise MeshError(
                f"gmsh could not mesh the heart at size {params.size} mm ({exc}). "
                f"Fix: try a slightly different size, e.g. {0.9 * params.size:.2g}"
            ) from None
        points, tets, tri, tri_entity = _extract(gmsh, myo, s_myo)
    return _assemble(points, tets, tri, tri_entity, s_lv, s_rv, lay)


def _gmsh_options(size: float) -> dict[str, float]:
    """gmsh options of the heart mesh: quiet, one thread (reproducible numbering), tets of edge ≈ ``size`` mm."""
    return {
        "General.Terminal": 0,
        "General.Verbosity": 0,
        "General.NumThreads": 1,
        "Mesh.MeshSizeMax": size,
        "Mesh.MeshSizeMin": size / 4.0,
        "Mesh.MeshSizeFromPoints": 0,
        "Mesh.MeshSizeFromCurvature": 0,
        "Mesh.MeshSizeExtendFromBoundary": 1,
        "Mesh.Algorithm": 6,  # Frontal-Delaunay surfaces
        "Mesh.Algorithm3D": 10,  # HXT volumes
        "Mesh.Optimize": 1,
        "Mesh.ElementOrder": 1,
    }


def _extract(gmsh, myo: int, surfaces: set[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nodes and tets of the myocardium, and the triangles of its bounding ``surfaces`` with their surface tag.

    The nodes come in an order local in memory (:func:`otrbm.io.gmsh.renumber_for_locality`).
    """
    renumber_for_locality(gmsh)
    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    order = np.argsort(tags, kind="stable")
    index[tags[order].astype(np.int64)] = np.arange(len(tags))
    points = coords.reshape(-1, 3)[order]
    _types, _etags, enodes = gmsh.model.mesh.getElements(3, myo)
    if len(_types) != 1 or _types[0] != 4:
        raise MeshError(f"gmsh produced element types {list(_types)} instead of linear tetrahedra only")
    tets = index[np.asarray(enodes[0], dtype=np.int64).reshape(-1, 4)]
    tri, ent = [], []
    for s in sorted(surfaces):
        ttypes, _t, tnodes = gmsh.model.mesh.getElements(2, s)
        for ty, nd in zip(ttypes, tnodes):
            if ty == 2:
                f = index[np.asarray(nd, dtype=np.int64).reshape(-1, 3)]
                tri.append(f)
                ent.append(np.full(len(f), s, dtype=np.int64))
    return points, tets, np.concatenate(tri), np.concatenate(ent)


def _assemble(points: np.ndarray, tets: np.ndarray, tri: np.ndarray, tri_entity: np.ndarray,
              s_lv: set[int], s_rv: set[int], lay: HeartLayout) -> Mesh:
    """Drop unused nodes, orient tets, tag boundary faces, add apices, validate."""
    used = np.unique(tets)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    points, tets, tri = points[used], by_first_node(remap[tets]), remap[tri]
    if (tri < 0).any():
        raise MeshError("gmsh surface triangles use nodes outside the myocardium")
    vol = signed_volumes(points, tets)
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    faces, _owner = boundary_faces(tets, len(points))
    entity = face_entities(faces, tri, tri_entity, len(points))  # each boundary face -> its OCC surface
    labels = classify_faces(points, faces, entity, s_lv, s_rv, lay)
    mesh = Mesh(points, tets)
    for name in ("lv_endo", "rv_endo", "epi", "mv", "av", "tv", "pv"):
        mesh.add_tag(name, faces[labels == name])
    add_apices(mesh)
    _validate(mesh)
    return mesh


def _validate(mesh: Mesh) -> None:
    """Raise :class:`MeshError` unless the mesh is usable by the fibre pipeline."""
    vol = mesh.tet_volumes()
    scale = float(np.median(np.abs(vol)))
    if (vol <= 1e-9 * scale).any():
        raise MeshError(f"{int((vol <= 1e-9 * scale).sum())} degenerate or inverted tetrahedra. Fix: try another size")
    ncomp, _ = tet_components(mesh.tets, mesh.n_points)
    if ncomp != 1:
        raise MeshError(f"the heart mesh has {ncomp} connected components. Fix: try another size")
    empty = [t for t in ("lv_endo", "rv_endo", "epi", "mv", "av", "tv", "pv", "lv_apex", "rv_apex")
             if not mesh.has_tag(t)]
    if empty:
        raise MeshError(f"tags {', '.join(empty)} are empty. Fix: change the heart parameters")
