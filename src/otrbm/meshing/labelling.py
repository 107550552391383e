"""Semi-automatic labelling of an unlabelled biventricular mesh or surface (paper Sec. 2.2).

:func:`label_mesh` (tetrahedral mesh) and :func:`label_surface` (triangle surface,
tetrahedralised afterwards with :func:`otrbm.meshing.tetmesh.tetrahedralize`) tag every
boundary face ``lv_endo``, ``rv_endo``, ``epi``, ``mv``, ``av``, ``tv`` or ``pv`` and
add the ``lv_apex`` / ``rv_apex`` point sets; :func:`label_file` does it for files
(``otrbm label``). The input is the closed boundary of the myocardium whose valve
openings are closed by *rim* faces (the wall cross-section at each valve), or a
*valve-open* surface whose rims are missing: :func:`close_openings` first fills each
gap with a strip of rim triangles.

:func:`label_faces` applies the rules in order (numbered as in ``docs/methods/labelling.md``):

* rules 1-3, :mod:`.cavities`: endo/epi by ray casting along the outward normals,
  cleaned by a graph cut; the two cavities, the LV being the thicker-walled one;
* rules 4-6, :mod:`.valves`: the openings (loops) of each cavity, their rim faces
  (a second graph cut) and the valve names (coplanar openings merged; the longer
  loop is the inflow valve);
* rule 7: the apices, :func:`otrbm.meshing.landmarks.add_apices`.

Landmarks override the heuristics at every step. The rules, their constants and
the limitations are described there.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import LabelError, MeshError, fmt_mm, problem
from ..mesh.core import Mesh, signed_volumes
from ..mesh.tags import CANONICAL_TAGS
from ..mesh.topology import boundary_faces
from .cavities import MARGIN as MARGIN
from .cavities import MIN_REGION as MIN_REGION
from .cavities import SMOOTHING as SMOOTHING
from .cavities import classify_endo_epi, name_cavities
from .landmarks import place_apices, read_landmarks
from .openings import close_openings
from .surface_graph import face_components, face_geometry, face_graph
from .valves import COPLANAR_DEG as COPLANAR_DEG
from .valves import COPLANAR_OFFSET as COPLANAR_OFFSET
from .valves import RIM_WIDTH as RIM_WIDTH
from .valves import Opening as Opening
from .valves import assign_rims, find_openings, find_rims, name_valves, valve_landmark_cavities

#: face tags written by the labeller, in order
WALL_TAGS: tuple[str, ...] = ("lv_endo", "rv_endo", "epi", "mv", "av", "tv", "pv")


# --------------------------------------------------------------------------- report
@dataclass
class LabelReport:
    """What :func:`label_faces` found and which rule decided (lengths mm, areas mm²)."""

    n_faces: int = 0
    ray_endo: int = 0  #: faces whose ray hit the surface
    cleaned: int = 0  #: faces whose endo/epi label the cleaning changed
    cavity_rule: str = ""
    wall_thickness: dict[str, float] = field(default_factory=dict)
    valve_rule: dict[str, str] = field(default_factory=dict)
    perimeter: dict[str, float] = field(default_factory=dict)
    openings: int = 0
    #: per cavity ("lv", "rv"), the openings taken as holes in the wall: (loop length mm, centre mm)
    holes: dict[str, list[tuple[float, np.ndarray]]] = field(default_factory=dict)
    faces: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    def lines(self) -> list[str]:
        """Human-readable summary."""
        out = [f"ray casting: {self.ray_endo} of {self.n_faces} boundary faces hit the surface (endocardial); "
               f"cleaning changed {self.cleaned}"]
        th = ", ".join(f"{k} {v:.1f} mm" for k, v in self.wall_thickness.items())
        out.append(f"cavities: {self.cavity_rule}" + (f" (median wall thickness {th})" if th else ""))
        per = ", ".join(f"{k} {v:.0f} mm" for k, v in self.perimeter.items())
        out.append(f"openings: {self.openings}; valves by {', '.join(sorted(set(self.valve_rule.values())))}"
                   + (f" (orifice perimeters {per})" if per else ""))
        for key, found in self.holes.items():
            where = "; ".join(f"{length:.0f} mm at {fmt_mm(c)}" for length, c in found)
            out.append(f"holes in the {key.upper()} wall (openings too short to be a valve, labelled "
                       f"{key}_endo): {len(found)} ({where})")
        out.append("faces: " + ", ".join(f"{k} {v}" for k, v in self.faces.items()))
        return out


def label_faces(
    points: np.ndarray, faces: np.ndarray, landmarks: Mapping[str, np.ndarray] | None = None,
    report: LabelReport | None = None, rims: np.ndarray | None = None,
) -> np.ndarray:
    """Canonical tag name index (into :data:`WALL_TAGS`) of every face of a closed, outward-wound surface.

    ``points`` (N, 3) mm, ``faces`` (K, 3) with normals ``(b - a) x (c - a)`` pointing
    out of the myocardium. Applies rules 1-6 (docs/methods/labelling.md). ``rims``: a
    boolean mask of faces known to be valve rims (e.g. from :func:`close_openings`);
    it replaces the rim cut of rule 4.
    """
    t0 = time.perf_counter()
    landmarks = dict(landmarks or {})
    report = report if report is not None else LabelReport()
    p = np.asarray(points, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    centroids, normals, areas = face_geometry(p, f)
    if (areas <= 0).any():
        i = int(np.argmax(areas <= 0))
        raise MeshError(problem("zero-area boundary faces", count=int((areas <= 0).sum()),
                                example=f"face {i} at {fmt_mm(centroids[i])}", fix="remove degenerate elements"))
    graph = face_graph(p, f, normals)
    endo = classify_endo_epi(p, f, graph, normals, centroids, areas, report)
    if rims is not None:
        endo &= ~np.asarray(rims, dtype=bool)

    valve_guess = None
    if not ("lv" in landmarks or "rv" in landmarks) and any(v in landmarks for v in ("mv", "av", "tv", "pv")):
        ncomp, comp = face_components(endo, graph)
        if ncomp == 2:
            cav = comp.copy()
            pre, _, _ = find_openings(p, cav, graph, centroids)
            valve_guess = valve_landmark_cavities(pre, [o.cavity for o in pre], p, centroids, landmarks)
    cavity = name_cavities(p, f, endo, graph, normals, centroids, areas, landmarks, report, valve_guess)
    openings, loop_of_edge, outer = find_openings(p, cavity, graph, centroids)
    if rims is None:
        rim = find_rims(cavity, graph, areas, loop_of_edge, outer)
    else:
        rim = np.asarray(rims, dtype=bool) & (cavity < 0)
    which = assign_rims(rim, cavity, graph, centroids, normals, openings, loop_of_edge, outer)
    report.openings = len(openings)
    valve_of = name_valves(openings, p, centroids, landmarks, report)

    code = np.full(len(f), WALL_TAGS.index("epi"), dtype=np.int64)
    code[cavity == 0] = WALL_TAGS.index("lv_endo")
    code[cavity == 1] = WALL_TAGS.index("rv_endo")
    lut = np.array([WALL_TAGS.index(valve_of[i]) for i in range(len(openings))], dtype=np.int64)
    code[which >= 0] = lut[which[which >= 0]]
    report.faces = {name: int((code == i).sum()) for i, name in enumerate(WALL_TAGS)}
    missing = [name for name in WALL_TAGS if report.faces[name] == 0]
    if missing:
        raise LabelError(
            problem(f"labelling left tag(s) {', '.join(missing)} without faces", count=len(missing),
                    fix="check that every valve opening is closed by rim faces, or give landmarks")
        )
    report.seconds = time.perf_counter() - t0
    return code


def _tagged(points: np.ndarray, tets: np.ndarray, faces: np.ndarray, code: np.ndarray, base: Mesh | None) -> Mesh:
    tags = {name: CANONICAL_TAGS[name] for name in WALL_TAGS}
    lut = np.array([tags[name] for name in WALL_TAGS], dtype=np.int32)
    return Mesh(
        points=points,
        tets=tets,
        faces=faces,
        face_tags=lut[code],
        tags=tags,
        point_data={} if base is None else {k: v.copy() for k, v in base.point_data.items()},
        cell_data={} if base is None else {k: v.copy() for k, v in base.cell_data.items()},
    )


# --------------------------------------------------------------------------- public entry points
def label_mesh(
    mesh: Mesh, landmarks: Mapping[str, np.ndarray] | str | os.PathLike | None = None,
    report: LabelReport | None = None,
) -> Mesh:
    """Label the boundary of a tetrahedral myocardium (existing face tags are ignored).

    Returns a new :class:`Mesh`: the same points and tets (inverted tets re-oriented),
    every boundary face tagged with one of :data:`WALL_TAGS` (canonical numbers),
    ``lv_apex``/``rv_apex`` point sets; point and cell data are kept, face data
    dropped. ``landmarks``: dict or TOML path, see :func:`read_landmarks`.
    """
    marks = read_landmarks(landmarks)
    if mesh.n_tets == 0:
        raise MeshError("the mesh has no tetrahedra. Fix: give a tetrahedral mesh, or a surface to label_surface")
    tets = mesh.tets.copy()
    neg = signed_volumes(mesh.points, tets) < 0
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    faces, _ = boundary_faces(tets, mesh.n_points)
    code = label_faces(mesh.points, faces, marks, report)
    out = _tagged(mesh.points.copy(), tets, faces, code, mesh)
    place_apices(out, marks)
    return out


def label_surface(
    points: np.ndarray, triangles: np.ndarray, size: float | None = None,
    landmarks: Mapping[str, np.ndarray] | str | os.PathLike | None = None, threads: int = 1,
    report: LabelReport | None = None,
) -> Mesh:
    """Label a myocardial triangle surface and tetrahedralise it (mm).

    ``points`` (N, 3) mm, ``triangles`` (K, 3), any winding. A valve-open surface
    first gets its rim strips from :func:`close_openings`. The closed surface is
    checked and wound outwards with :func:`otrbm.meshing.surface.orient_surface`
    (holes, non-manifold edges, self-intersections are :class:`MeshError`),
    labelled with rules 1-6 and meshed by :func:`otrbm.meshing.tetmesh.tetrahedralize`
    at target edge length ``size`` (default: the median edge length of the
    surface), which keeps the label patches; the apices come last (rule 7).
    """
    from .surface import orient_surface
    from .tetmesh import tetrahedralize

    marks = read_landmarks(landmarks)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(t) == 0:
        raise MeshError("the surface has no triangles. Fix: give a closed triangle surface")
    used, inv = np.unique(t, return_inverse=True)
    p, t = p[used], inv.reshape(-1, 3)
    t, rims = close_openings(p, t)
    t = orient_surface(p, t)
    code = label_faces(p, t, marks, report, rims=rims if rims.any() else None)
    if size is None:
        e = np.linalg.norm(p[t[:, [1, 2, 0]]] - p[t], axis=2)
        size = float(np.median(e))
    raw = tetrahedralize(p, t, code, list(WALL_TAGS), size, threads=threads)
    lut = np.array([CANONICAL_TAGS[name] for name in WALL_TAGS], dtype=np.int32)
    mesh = Mesh(points=raw.points, tets=raw.tets, faces=raw.faces, face_tags=lut[raw.face_tags],
                tags={name: CANONICAL_TAGS[name] for name in WALL_TAGS})
    place_apices(mesh, marks)
    return mesh
