"""Surfaces from voxel masks: marching cubes (scikit-image), Taubin smoothing, clean label patches.

Used by :func:`otrbm.meshing.image.segment_to_mesh`. :func:`iso_surface` runs marching
cubes on a smoothed indicator (index coordinates) and keeps the largest connected
piece; :func:`taubin` smooths without shrinking (Taubin 1995: a step ``λ = 0.5``
towards the neighbours' mean, then ``μ = -0.53`` away from it); :func:`clean_codes`
makes the face labels into clean patches (majority filter, then every island
smaller than ``min_area`` mm² joins the label it borders most). All vectorised
with sparse matrices.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import MeshError, ParameterError, problem

#: Taubin's pass-band parameters (λ > 0 smooths, μ < -λ inflates back)
TAUBIN_LAMBDA = 0.5
TAUBIN_MU = -0.53


def _skimage_measure():
    try:
        from skimage import measure
    except ImportError:
        raise ParameterError("segment-to-mesh needs scikit-image (marching cubes), which is not installed. "
                             "Fix: pip install 'otrbm[images]' (or pip install scikit-image)") from None
    return measure


#: marching-cubes grid voxels set inside (by the repair) or left inside get at least 0.5 + this, outside ones
#: at most 0.5 - this, so that the 0.5 level follows the repaired mask (a one-voxel wall stays ~1 voxel thick)
CLAMP = 0.25
#: passes of the critical-configuration repair (each one only adds voxels; it stops when none is left)
REPAIR_PASSES = 20


def _critical(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inside voxels to add so that no 2×2 face or 2×2×2 cube of ``m`` is critical: ``(add mask, count)``.

    Critical (not well-composed): a face whose only inside voxels are a diagonal pair (or only outside
    ones, the complement), or a cube with just two opposite corners inside (or outside). Marching cubes
    joins such voxels by a pinched neck of near-zero thickness (a one-voxel wall on a tilted grid), which a
    remesher cannot follow. The lower-index outside voxel of each critical configuration is added.
    """
    add = np.zeros_like(m)
    n = 0
    for ax in ((0, 1), (0, 2), (1, 2)):  # 2×2 faces: a=(0,0), b=(1,0), c=(0,1), d=(1,1)
        def sl(i, j, ax=ax):
            out = [slice(None)] * 3
            out[ax[0]] = slice(i, m.shape[ax[0]] - 1 + i)
            out[ax[1]] = slice(j, m.shape[ax[1]] - 1 + j)
            return tuple(out)
        a, b, c, d = m[sl(0, 0)], m[sl(1, 0)], m[sl(0, 1)], m[sl(1, 1)]
        crit = (a == d) & (b == c) & (a != b)
        n += int(crit.sum())
        add[sl(0, 0)] |= crit & ~a  # the diagonal that is outside: its first voxel goes inside
        add[sl(1, 0)] |= crit & ~b
    corners = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]

    def at(q):
        return tuple(slice(q[x], m.shape[x] - 1 + q[x]) for x in range(3))

    cube = {q: m[at(q)] for q in corners}
    count = sum(cube[q].astype(np.int8) for q in corners)
    for q in corners[:4]:  # the four body diagonals q <-> 1 - q
        r = tuple(1 - x for x in q)
        inside = cube[q] & cube[r] & (count == 2)  # two opposite corners inside: add a neighbour of q
        outside = ~cube[q] & ~cube[r] & (count == 6)  # two opposite corners outside: fill q
        n += int(inside.sum() + outside.sum())
        add[at((1 - q[0], q[1], q[2]))] |= inside
        add[at(q)] |= outside
    return add & ~m, n


def well_composed(field: np.ndarray, level: float = 0.5) -> tuple[np.ndarray, int]:
    """``field`` with the voxels of its ``level`` mask that are critical repaired and the rest clamped
    (:data:`CLAMP`) to the repaired mask: ``(field, voxels added)``. See :func:`_critical`."""
    m = field > level
    m0 = m.copy()
    for _ in range(REPAIR_PASSES):
        add, n = _critical(m)
        if not add.any():
            break
        m |= add
    out = np.where(m, np.maximum(field, level + CLAMP), np.minimum(field, level - CLAMP))
    return out.astype(field.dtype), int((m & ~m0).sum())


def iso_surface(field: np.ndarray, level: float = 0.5, step: int = 1,
                keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Marching cubes of ``field`` at ``level`` on every ``step``-th voxel, made well-composed first
    (:func:`well_composed`): ``(vertices in index coords, triangles, pieces dropped)``.

    ``keep`` (a mask of ``field``'s shape: e.g. the voxels of a wall thinner than the grid) stays inside: every
    grid voxel whose ``step``³ block holds one is set inside, so that the coarser grid cannot step over a thin
    wall (a hole through it), nor can the smoothing take a one-voxel wall below ``level``. Measured on a
    spherical cup 1-2 voxels thick on a tilted grid, at steps 2 and 3: 1-23 handles through the wall without,
    none with. At step 1 a one-voxel wall that joins only across voxel edges keeps a few (12 -> 2 on the cup; 2³
    blocks would close them, but thicken every thin wall by a voxel: +3-5 % myocardial volume on the biv-me hearts
    at 1.2 mm).

    Only the largest connected piece is kept (small pieces are segmentation noise).
    """
    measure = _skimage_measure()
    if not (field.max() > level > field.min()):
        raise MeshError("the myocardium mask gives no surface. Fix: check the myocardium labels")
    s = int(step)
    coarse = np.array(field[::s, ::s, ::s], order="C")  # a copy: ``field`` is not changed
    if keep is not None:
        if s > 1:  # the samples whose step³ block holds a kept voxel (a dilation, as 1-D maximum filters)
            keep = ndi.maximum_filter(keep, size=s, mode="constant", cval=False, origin=-1 if s % 2 == 0 else 0)
            keep = keep[::s, ::s, ::s]
        coarse[keep] = np.maximum(coarse[keep], level + CLAMP)
    coarse, _ = well_composed(coarse, level)
    verts, faces, _, _ = measure.marching_cubes(coarse, level=level, allow_degenerate=False)
    verts = verts * s
    faces = faces.astype(np.int64)
    n = len(verts)
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ncomp, comp = connected_components(g, directed=False)
    if ncomp > 1:
        big = np.argmax(np.bincount(comp[faces[:, 0]], minlength=ncomp))
        faces = faces[comp[faces[:, 0]] == big]
    used, inv = np.unique(faces, return_inverse=True)
    return verts[used].astype(np.float64), inv.reshape(-1, 3), ncomp - 1


def _umbrella(n: int, faces: np.ndarray) -> sp.csr_matrix:
    """Row-normalised vertex adjacency (the mean of the neighbours)."""
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(np.float64)
    deg = np.asarray(a.sum(axis=1)).ravel()
    return sp.diags(1.0 / np.maximum(deg, 1)) @ a


def taubin(points: np.ndarray, faces: np.ndarray, iterations: int = 20, lam: float = TAUBIN_LAMBDA,
           mu: float = TAUBIN_MU) -> np.ndarray:
    """Taubin-smoothed copy of ``points`` (iterations of a λ step and a μ step; volume is kept)."""
    if iterations < 0:
        raise ParameterError(f"smoothing iterations must be ≥ 0, got {iterations}")
    w = _umbrella(len(points), faces)
    x = np.asarray(points, dtype=np.float64).copy()
    for _ in range(int(iterations)):
        x += lam * (w @ x - x)
        x += mu * (w @ x - x)
    return x


def face_neighbours(faces: np.ndarray, n: int) -> np.ndarray:
    """(K, 3) the face across each edge of each face of a closed manifold (MeshError otherwise)."""
    e = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    key = e[:, 0] * n + e[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    pair = ks[0::2] == ks[1::2] if len(ks) % 2 == 0 else np.zeros(0, dtype=bool)
    if len(ks) % 2 or not pair.all() or (len(ks) > 2 and (ks[2::2] == ks[1:-1:2]).any()):
        raise MeshError(problem("the extracted surface is not a closed manifold",
                                fix="smooth the segmentation (holes or one-voxel bridges), or try another size"))
    nb = np.empty(len(key), dtype=np.int64)
    a, b = order[0::2], order[1::2]
    nb[a], nb[b] = b // 3, a // 3
    return nb.reshape(-1, 3)


def pinched_vertices(faces: np.ndarray, neighbours: np.ndarray, code: np.ndarray) -> np.ndarray:
    """Vertices around which one code covers two or more separate runs of faces: a patch that touches itself
    (or another patch of its code) at a single vertex. There, four or more of the vertex's edges have that
    code on one side and another on the other (one run: two such edges)."""
    f = np.repeat(np.arange(len(faces)), 3)
    g = neighbours.reshape(-1)
    edge = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    cut = (code[f] != code[g]) & (f < g)  # every edge between two codes, once
    ends, cf, cg = edge[cut], code[f[cut]], code[g[cut]]
    top = int(code.max()) + 2
    keys = np.concatenate([ends[:, 0], ends[:, 1], ends[:, 0], ends[:, 1]]) * top + np.concatenate(
        [cf, cf, cg, cg]) + 1
    uk, count = np.unique(keys, return_counts=True)
    return np.unique(uk[count >= 4] // top)


def _unpinch(faces: np.ndarray, code: np.ndarray, pinched: np.ndarray) -> None:
    """Give every face around each pinched vertex the code most of them have (ties: the lowest), in place."""
    at = np.isin(faces, pinched)
    rows, cols = np.nonzero(at)
    vertex = faces[rows, cols]
    top = int(code.max()) + 2
    uk, count = np.unique(vertex * top + code[rows] + 1, return_counts=True)
    v, c = uk // top, uk % top - 1
    order = np.lexsort((c, -count, v))
    first = np.r_[True, v[order][1:] != v[order][:-1]]
    code[rows] = c[order][first][np.searchsorted(v[order][first], vertex)]


def clean_codes(points: np.ndarray, faces: np.ndarray, code: np.ndarray, min_area: float | np.ndarray,
                passes: int = 3, neighbours: np.ndarray | None = None) -> np.ndarray:
    """Face codes made into clean patches: undecided (-1) and minority faces take their neighbours' code,
    then each connected patch under ``min_area`` mm² (one number, or one per code: ``min_area[code]``) takes
    the code it borders most, and the faces around a vertex where a code is pinched (:func:`pinched_vertices`)
    take the code most of them have, until neither is left (gmsh's reparametrisation of the patches fails on
    both). ``neighbours``: :func:`face_neighbours`, if already computed."""
    nb = face_neighbours(faces, len(points)) if neighbours is None else neighbours
    code = np.asarray(code, dtype=np.int64).copy()
    p = points[faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    for _ in range(passes):  # majority filter: two of three neighbours agree
        c = code[nb]
        two = np.where((c[:, 0] == c[:, 1]) | (c[:, 0] == c[:, 2]), c[:, 0], np.where(c[:, 1] == c[:, 2], c[:, 1], -1))
        change = (two >= 0) & (two != code)
        code[change] = two[change]
    if (code < 0).all():
        raise MeshError("no face of the extracted surface could be labelled. Fix: check the labels")
    for _ in range(10):
        k = len(code)
        same = code[nb] == code[:, None]
        rows = np.repeat(np.arange(k), 3)[same.ravel()]
        g = sp.coo_matrix((np.ones(len(rows)), (rows, nb.ravel()[same.ravel()])), shape=(k, k))
        ncomp, comp = connected_components(g, directed=False)
        patch_area = np.bincount(comp, weights=area, minlength=ncomp)
        least = min_area if np.ndim(min_area) == 0 else np.asarray(min_area)[np.maximum(code, 0)]
        small = (patch_area[comp] < least) | (code < 0)
        if not small.any():
            pinched = pinched_vertices(faces, nb, code)
            if not len(pinched):
                break
            _unpinch(faces, code, pinched)
            continue
        # the code each small patch borders most (by edge count), from faces outside the patch
        f = np.repeat(np.arange(k), 3)
        other = nb.ravel()
        cross = small[f] & (comp[f] != comp[other]) & (code[other] >= 0)
        if not cross.any():
            break
        keys = comp[f[cross]] * 16 + code[other[cross]]
        uk, cnt = np.unique(keys, return_counts=True)
        pc, cc = uk // 16, uk % 16
        order = np.lexsort((-cnt, pc))
        first = np.r_[True, pc[order][1:] != pc[order][:-1]]
        target = np.full(ncomp, -1, dtype=np.int64)
        target[pc[order][first]] = cc[order][first]
        move = small & (target[comp] >= 0)
        if not move.any():
            break
        code[move] = target[comp[move]]
    return code
