"""The one path from a closed labelled surface to a labelled tetrahedral mesh with the canonical tags.

Every mesh source that ends in a surface (biv-me shapes, label images) calls
:func:`mesh_labelled_surface` (with its gmsh retries, one of them remeshing the surface as one patch):
the triangles carry integer *source codes* (biv-me regions, image rules, ...), each mapped
to a canonical tag (:mod:`otrbm.mesh.tags`);
:func:`otrbm.meshing.tetmesh.tetrahedralize` remeshes the surface at the target size
keeping the boundaries between codes, fills it with tetrahedra, and the boundary faces
get the canonical tag of their code (the code itself kept in ``face_data``); the
apices follow :func:`otrbm.meshing.landmarks.add_apices`. Units mm.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.spatial import cKDTree

from ..errors import LabelError, MeshError
from ..mesh.core import Mesh
from ..mesh.tags import CANONICAL_TAGS
from .landmarks import add_apices
from .tetmesh import tetrahedralize


def mesh_labelled_surface(
    points: np.ndarray,
    triangles: np.ndarray,
    codes: np.ndarray,
    code_tags: Mapping[int, str],
    size: float,
    *,
    code_names: Mapping[int, str] | None = None,
    face_data_name: str | None = None,
    threads: int = 1,
    min_across: float = 0.0,
    apices: bool = True,
    one_patch: bool = False,
    retries: bool = True,
    notes: list[str] | None = None,
) -> Mesh:
    """Tetrahedral mesh (mm) of the solid bounded by ``triangles``, boundary faces tagged canonically.

    ``codes`` (K,) integer per triangle; ``code_tags[code]`` its canonical tag name
    (several codes may share a tag); ``code_names[code]`` names the gmsh patches
    (default ``code_<n>``). ``face_data_name``: keep each boundary face's code in
    ``mesh.face_data[face_data_name]`` (int32). ``size``/``min_across``/``threads``: see
    :func:`~otrbm.meshing.tetmesh.tetrahedralize`. ``apices``: add ``lv_apex``/``rv_apex``.

    ``one_patch``: remesh the surface as one patch, keeping no boundary between codes, and give each
    boundary face the code of the nearest input triangle (centroids). The tag boundaries then follow the
    new triangles, within one triangle of the input's.

    ``retries``: gmsh occasionally leaves a flat tet on these surfaces, or its volume mesher stops on
    crossing remeshed facets across a wall thinner than the size (a thin wall next to a winding patch
    boundary), or runs past its time budget; the call is then retried as one patch, then (patches again)
    with sizes graded to 3 elements across every wall, then also 3 % smaller. Each retry is appended to
    ``notes``; a run past its budget is retried only the first time.
    """
    graded = max(min_across, 3.0)
    tries = [(one_patch, size, min_across)]
    if retries and not one_patch:
        tries += [(True, size, min_across), (False, size, graded), (False, 0.97 * size, graded)]
        tries = list(dict.fromkeys(tries))  # already graded (biv-me): not the same run twice
    for i, (one, h, across) in enumerate(tries):
        try:
            return _mesh_once(points, triangles, codes, code_tags, h, code_names, face_data_name, threads, across,
                              apices, one)
        except MeshError as exc:
            late = "time budget" in str(exc) and i == 0
            if i == len(tries) - 1 or not (late or "degenerate" in str(exc) or "gmsh could not mesh" in str(exc)):
                raise
            one2, h2, a2 = tries[i + 1]
            if notes is not None:
                notes.append(f"gmsh failed at size {h:.3g} mm, min_across {across:g} ({str(exc)[:50]}...): "
                             f"retried at {h2:.3g} mm, min_across {a2:g}"
                             + (", as one patch, tags from the nearest face" if one2 else ""))
    raise AssertionError("unreachable")  # pragma: no cover


def _mesh_once(points: np.ndarray, triangles: np.ndarray, codes: np.ndarray, code_tags: Mapping[int, str],
               size: float, code_names: Mapping[int, str] | None, face_data_name: str | None, threads: int,
               min_across: float, apices: bool, one_patch: bool) -> Mesh:
    """One gmsh run of :func:`mesh_labelled_surface` (same arguments)."""
    codes = np.asarray(codes).reshape(-1)
    present = np.unique(codes)
    unknown = [int(c) for c in present if int(c) not in code_tags or code_tags[int(c)] not in CANONICAL_TAGS]
    if unknown:
        raise LabelError(f"surface codes {unknown} have no canonical tag. Fix: map every code to one of "
                         f"{', '.join(CANONICAL_TAGS)}")
    names = {int(c): (code_names or {}).get(int(c), f"code_{int(c)}") for c in present}
    if one_patch:
        raw = tetrahedralize(points, triangles, np.zeros(len(codes), dtype=np.int64), {0: "surface"}, size,
                             threads=threads, min_across=min_across)
        centroids = np.asarray(points)[np.asarray(triangles)].mean(axis=1)
        _, nearest = cKDTree(centroids).query(raw.points[raw.faces].mean(axis=1))
        raw.face_tags = codes[nearest]
        present = np.unique(raw.face_tags)
    else:
        raw = tetrahedralize(points, triangles, codes, names, size, threads=threads, min_across=min_across)
    top = int(max(present.max(), 0)) + 1
    lut = np.full(top, -1, dtype=np.int32)
    for c in present:
        lut[int(c)] = CANONICAL_TAGS[code_tags[int(c)]]
    used = list(dict.fromkeys(code_tags[int(c)] for c in present))
    order = [t for t in CANONICAL_TAGS if t in used]
    mesh = Mesh(
        points=raw.points,
        tets=raw.tets,
        faces=raw.faces,
        face_tags=lut[raw.face_tags],
        tags={t: CANONICAL_TAGS[t] for t in order},
        face_data={} if face_data_name is None else {face_data_name: raw.face_tags.astype(np.int32)},
    )
    return add_apices(mesh) if apices else mesh
