"""Label images made from labelled meshes: test data for :func:`otrbm.meshing.image.segment_to_mesh`.

:func:`voxelise` samples a labelled biventricle (the built-in heart, a biv-me import)
on a voxel grid with any affine (rotated, sheared, anisotropic): voxel centres inside
the myocardium get ``lv_myo``/``rv_myo`` (the nearer cavity decides), those inside the
LV/RV cavity get ``lv_blood``/``rv_blood`` (cavity = the region enclosed by the
endocardium and a fan closing each of its openings), and four *vessel stubs* stand on
the valves: ``aorta``/``pa``/``la``/``ra`` are the voxels above the valve's rim and
orifice (the projection of the rim faces onto the rim's fitted plane, holes filled),
from the lowest point of rim and orifice (a biv-me rim is a band, not flat) to ``stub_length``
mm along the plane's normal, away from the ventricle.
Priority: myocardium > blood > aorta/PA > atria. Inside tests are exact parity counts
along the image's k axis (voxel centres), vectorised over triangles. Units mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import ParameterError
from ..io.images import LabelImage, check_affine
from ..mesh.core import Mesh
from ..mesh.wall_holes import genus, wall_holes
from .surface import TRI_EDGES

#: the label numbers written by :func:`voxelise` (the default labels of ``segment_to_mesh``)
PHANTOM_LABELS: dict[str, int] = {"lv_myo": 1, "rv_myo": 2, "lv_blood": 3, "rv_blood": 4,
                                  "aorta": 5, "pa": 6, "la": 7, "ra": 8}
#: valve -> (vessel label, cavity endocardium tag)
STUBS: dict[str, tuple[str, str]] = {"av": ("aorta", "lv_endo"), "pv": ("pa", "rv_endo"),
                                     "mv": ("la", "lv_endo"), "tv": ("ra", "rv_endo")}
_JITTER = np.array([1.234567e-4, 7.654321e-5, 0.0])  # keeps grid columns off triangle edges


def tilted_affine(spacing: float | tuple[float, float, float], angles_deg=(0.0, 0.0, 0.0),
                  shear: float = 0.0) -> np.ndarray:
    """A 4×4 affine: ``R(angles, xyz Euler, degrees) @ shear(xy = shear) @ diag(spacing)``, origin 0."""
    ax, ay, az = np.radians(angles_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    sh = np.eye(3)
    sh[0, 1] = shear
    a = np.eye(4)
    a[:3, :3] = rz @ ry @ rx @ sh @ np.diag(np.broadcast_to(np.asarray(spacing, dtype=float), (3,)))
    return a


def fill_closed(q: np.ndarray, tri: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """Boolean volume: voxel centres (integer index points) inside the closed surface ``q[tri]`` (index coords).

    Parity of the crossings of each k column below the voxel; any closed surface (also
    self-intersecting fans) works, orientation is not used.
    """
    q = np.asarray(q, dtype=np.float64) + _JITTER
    a, b, c = q[tri[:, 0]], q[tri[:, 1]], q[tri[:, 2]]
    lo = np.ceil(np.minimum(np.minimum(a, b), c)[:, :2]).astype(np.int64)
    hi = np.floor(np.maximum(np.maximum(a, b), c)[:, :2]).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, np.array(shape[:2]) - 1)
    ni, nj = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0), np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    count = ni * nj
    tid = np.repeat(np.arange(len(tri)), count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    ii = lo[tid, 0] + local // np.maximum(nj[tid], 1)
    jj = lo[tid, 1] + local % np.maximum(nj[tid], 1)
    pa, pb, pc = a[tid], b[tid], c[tid]
    det = (pb[:, 0] - pa[:, 0]) * (pc[:, 1] - pa[:, 1]) - (pc[:, 0] - pa[:, 0]) * (pb[:, 1] - pa[:, 1])
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    w1 = ((ii - pa[:, 0]) * (pc[:, 1] - pa[:, 1]) - (pc[:, 0] - pa[:, 0]) * (jj - pa[:, 1])) / det
    w2 = ((pb[:, 0] - pa[:, 0]) * (jj - pa[:, 1]) - (ii - pa[:, 0]) * (pb[:, 1] - pa[:, 1])) / det
    w0 = 1.0 - w1 - w2
    ok &= (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    k = w0 * pa[:, 2] + w1 * pb[:, 2] + w2 * pc[:, 2]
    kk = np.clip(np.ceil(k), 0, shape[2]).astype(np.int64)
    toggle = np.zeros((shape[0], shape[1], shape[2] + 1), dtype=np.uint8)
    np.add.at(toggle, (ii[ok], jj[ok], kk[ok]), 1)
    return np.logical_xor.accumulate((toggle & 1).astype(bool), axis=2)[..., : shape[2]]


def _open_edges(faces: np.ndarray, n: int) -> np.ndarray:
    """Edges (e, 2) used by exactly one of ``faces``."""
    e = np.sort(faces[:, TRI_EDGES].reshape(-1, 2), axis=1)
    key = e[:, 0] * n + e[:, 1]
    u, idx, cnt = np.unique(key, return_index=True, return_counts=True)
    return e[idx[cnt == 1]]


def closed_cavity(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(points', triangles, loop)``: the open patch ``faces`` with a fan closing each boundary loop at its
    centroid; ``loop`` numbers the loop of each fan triangle (-1 for the patch's own faces)."""
    n = len(points)
    e = _open_edges(faces, n)
    if len(e) == 0:
        return points, faces, np.full(len(faces), -1)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, loop = connected_components(g, directed=False)
    lid = np.unique(loop[e[:, 0]], return_inverse=True)[1]
    centres = np.zeros((lid.max() + 1, 3))
    np.add.at(centres, lid, points[e[:, 0]] + points[e[:, 1]])
    centres /= np.bincount(lid)[:, None] * 2.0
    fan = np.column_stack([e, n + lid])
    return np.vstack([points, centres]), np.vstack([faces, fan]), np.r_[np.full(len(faces), -1), lid]


def orifice_fan(mesh: Mesh, valve: str, cavity_tag: str) -> tuple[np.ndarray, np.ndarray]:
    """``(points', triangles)``: the fan closing the opening of ``cavity_tag`` that shares most nodes with ``valve``."""
    p, t, loop = closed_cavity(mesh.points, mesh.faces_of(cavity_tag))
    rim = np.unique(mesh.faces_of(valve))
    fans = loop >= 0
    if not fans.any():
        return p, t[:0]
    shared = np.bincount(loop[fans], weights=np.isin(t[fans, 0], rim).astype(float))
    return p, t[fans][loop[fans] == int(np.argmax(shared))]


def valve_frame(mesh: Mesh, valve: str, cavity_tag: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(centre, normal, u, v)`` of a valve rim: area-weighted centroid, fitted plane normal pointing away
    from the cavity (``cavity_tag``'s centroid), and an in-plane orthonormal pair (mm)."""
    f = mesh.faces_of(valve)
    area = mesh.face_areas(f)
    centre = (mesh.points[f].mean(axis=1) * area[:, None]).sum(axis=0) / area.sum()
    nodes = mesh.points[np.unique(f)]
    _, _, vt = np.linalg.svd(nodes - nodes.mean(axis=0), full_matrices=False)
    n = vt[2]
    if np.dot(n, centre - mesh.points[mesh.nodes(cavity_tag)].mean(axis=0)) < 0:
        n = -n
    return centre, n, vt[0], np.cross(n, vt[0])


def _stub_mask(mesh: Mesh, valve: str, cavity_tag: str, img_affine: np.ndarray, shape: tuple[int, int, int],
               length: float, res: float) -> tuple[tuple[slice, ...], np.ndarray]:
    """The voxels of one vessel stub: ``(sub-box slices, boolean mask on the sub-box)``."""
    c, n, u, v = valve_frame(mesh, valve, cavity_tag)
    po, fo = orifice_fan(mesh, valve, cavity_tag)
    corners = np.vstack([mesh.points[mesh.faces_of(valve)].reshape(-1, 3), po[fo].reshape(-1, 3)]) - c
    radius = float(np.max(np.hypot(corners @ u, corners @ v))) + 2 * res
    lowest = min(float((corners @ n).min()), 0.0)  # a non-planar rim band (biv-me): start at its lowest point
    # rim + orifice projected on the plane and rasterised at `res` mm: a flat triangle at k = -0.5
    # toggles the single layer k = 0 of every grid cell it covers
    m = int(np.ceil(radius / res)) + 2
    q = np.column_stack([corners @ u / res + m, corners @ v / res + m, np.full(len(corners), -0.5)])
    grid = fill_closed(q, np.arange(len(q)).reshape(-1, 3), (2 * m + 1, 2 * m + 1, 1))[..., 0]
    grid = ndi.binary_fill_holes(ndi.binary_closing(grid, iterations=2))
    inv = np.linalg.inv(img_affine)
    corners = np.array([c + s * radius * u + t * radius * v + h * n
                        for s in (-1, 1) for t in (-1, 1) for h in (lowest, length)])
    idx = corners @ inv[:3, :3].T + inv[:3, 3]
    lo = np.maximum(np.floor(idx.min(axis=0)).astype(int), 0)
    hi = np.minimum(np.ceil(idx.max(axis=0)).astype(int) + 1, shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
    if any(b <= a for a, b in zip(lo, hi)):
        return box, np.zeros([max(b - a, 0) for a, b in zip(lo, hi)], dtype=bool)
    g = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), axis=-1)
    x = g @ img_affine[:3, :3].T + img_affine[:3, 3] - c
    d = x @ n
    gi = np.rint(x @ u / res + m).astype(int)
    gj = np.rint(x @ v / res + m).astype(int)
    inside = (gi >= 0) & (gi <= 2 * m) & (gj >= 0) & (gj <= 2 * m)
    hit = np.zeros(d.shape, dtype=bool)
    hit[inside] = grid[gi[inside], gj[inside]]
    return box, hit & (d > lowest) & (d <= length)


def grid_for(mesh: Mesh, affine: np.ndarray, margin: float, extra: np.ndarray | None = None,
             shape: tuple[int, int, int] | None = None) -> tuple[np.ndarray, tuple[int, int, int]]:
    """``affine`` with its origin moved so the grid covers the mesh (and ``extra`` points) with ``margin`` mm
    (or, with ``shape``, so that a grid of that shape is centred on them)."""
    a = check_affine(affine, "phantom affine").copy()
    lin = a[:3, :3]
    pts = mesh.points if extra is None else np.vstack([mesh.points, extra])
    q = np.linalg.solve(lin, pts.T).T
    pad = margin / np.linalg.norm(lin, axis=0)
    lo = q.min(axis=0) - pad
    if shape is None:
        shape = tuple(int(s) for s in np.ceil(q.max(axis=0) + pad - lo) + 1)
    else:
        lo = 0.5 * (q.min(axis=0) + q.max(axis=0)) - 0.5 * (np.asarray(shape) - 1)
    a[:3, 3] = lin @ np.floor(lo)
    return a, tuple(int(s) for s in shape)  # type: ignore[return-value]


def voxelise(mesh: Mesh, affine: np.ndarray, *, stub_length: float = 6.0, margin: float = 4.0,
             labels: dict[str, int] | None = None, split_myo: bool = True,
             shape: tuple[int, int, int] | None = None) -> LabelImage:
    """Label image of ``mesh`` on the grid of ``affine`` (its origin is moved to cover the heart).

    ``labels``: numbers for the names of :data:`PHANTOM_LABELS` (a name left out is not
    written); with ``split_myo=False`` the myocardium is one label, ``labels["myo"]``.
    ``stub_length``: mm of vessel above each valve. ``shape``: a fixed grid shape, centred on the heart.
    """
    labels = dict(PHANTOM_LABELS if labels is None else labels)
    if not split_myo and "myo" not in labels:
        labels["myo"] = labels.get("lv_myo", 1)
    mesh.require("lv_endo", "rv_endo", "epi", "mv", "av", "tv", "pv")
    if not (np.isfinite(stub_length) and stub_length > 0):
        raise ParameterError(f"stub_length = {stub_length!r} must be a positive number of mm")
    tips = np.array([valve_frame(mesh, v, cav)[0] + stub_length * valve_frame(mesh, v, cav)[1]
                     for v, (_, cav) in STUBS.items()])
    a, shape = grid_for(mesh, affine, margin, tips, shape)
    inv = np.linalg.inv(a)
    to_idx = mesh.points @ inv[:3, :3].T + inv[:3, 3]
    myo = fill_closed(to_idx, mesh.faces, shape)
    cav = {}
    for tag in ("lv_endo", "rv_endo"):
        p, t, _ = closed_cavity(mesh.points, mesh.faces_of(tag))
        cav[tag] = fill_closed(p @ inv[:3, :3].T + inv[:3, 3], t, shape) & ~myo
    out = np.zeros(shape, dtype=np.int16)
    res = float(np.linalg.norm(a[:3, :3], axis=0).min()) / 2
    for valve in ("mv", "tv", "av", "pv"):  # atria first: the arteries overwrite them
        name, tag = STUBS[valve]
        if name in labels:
            box, m = _stub_mask(mesh, valve, tag, a, shape, stub_length, res)
            out[box][m] = labels[name]
    for tag, name in (("lv_endo", "lv_blood"), ("rv_endo", "rv_blood")):
        if name in labels:
            out[cav[tag]] = labels[name]
    if split_myo:
        d_lv = ndi.distance_transform_edt(~cav["lv_endo"], sampling=np.linalg.norm(a[:3, :3], axis=0))
        d_rv = ndi.distance_transform_edt(~cav["rv_endo"], sampling=np.linalg.norm(a[:3, :3], axis=0))
        out[myo & (d_lv <= d_rv)] = labels["lv_myo"]
        out[myo & (d_lv > d_rv)] = labels["rv_myo"]
    else:
        out[myo] = labels["myo"]
    return LabelImage(out, a, "voxelised mesh", (f"voxelised at spacing {np.round(2 * res, 3)} mm",))


@dataclass(frozen=True)
class Recovery:
    """How well a mesh made from an image recovers its source mesh (errors in mm, fractions 0-1)."""

    volume_error: float  #: relative myocardial volume error (result / source - 1)
    tag_agreement: float  #: fraction of result faces whose nearest source face has the same tag
    area_agreement: float  #: the same, weighted by face area
    valve_error: dict[str, float]  #: distance between the area-weighted rim centroids, per valve
    genus: int = 0  #: of the result's boundary (a biventricle cut at its four valves: 2; :mod:`otrbm.mesh.wall_holes`)
    wall_holes: int = 0  #: holes through the wall of the result (:func:`otrbm.mesh.wall_holes.wall_holes`)


def _rim_centre(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    p = points[faces]
    a = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return (p.mean(axis=1) * a[:, None]).sum(axis=0) / a.sum()


def _names(mesh: Mesh) -> np.ndarray:
    """(K,) tag name of every boundary face of ``mesh``."""
    lut = {v: k for k, v in mesh.tags.items()}
    u, inv = np.unique(mesh.face_tags, return_inverse=True)
    return np.array([lut.get(int(t), "") for t in u], dtype=object)[inv.reshape(-1)]


def surface_recovery(source: Mesh, points: np.ndarray, faces: np.ndarray, names: np.ndarray) -> Recovery:
    """Compare a closed outward surface (mm) whose faces carry tag ``names`` with ``source``: the volume it
    encloses, tags by nearest face (centroids), valve centres (area-weighted rim centroids)."""
    from scipy.spatial import cKDTree

    from .surface import surface_volume

    names = np.asarray(names, dtype=object)
    cs = source.points[source.faces].mean(axis=1)
    cr = points[faces].mean(axis=1)
    _, j = cKDTree(cs).query(cr)
    ok = _names(source)[j] == names
    p = points[faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    valves = {v: float(np.linalg.norm(_rim_centre(source.points, source.faces_of(v))
                                      - _rim_centre(points, faces[names == v])))
              for v in ("mv", "av", "tv", "pv")}
    return Recovery(surface_volume(points, faces) / source.volume() - 1.0, float(ok.mean()),
                    float((area * ok).sum() / area.sum()), valves)


def recovery(source: Mesh, result: Mesh) -> Recovery:
    """Compare the tetrahedral ``result`` with ``source``: myocardial (tet) volume, tags by nearest face
    (centroids), valve centres."""
    rec = surface_recovery(source, result.points, result.faces, _names(result))
    return Recovery(result.volume() / source.volume() - 1.0, rec.tag_agreement, rec.area_agreement, rec.valve_error,
                    genus(result.faces), len(wall_holes(result)))
