"""Valve planes fitted in a label image, the outflow cuts, and the face rules of image-derived surfaces.

Used by :func:`otrbm.meshing.image.segment_to_mesh`; the rules are listed in
``docs/methods/images.md``. Conventions: world coordinates in mm; a plane's normal
points from the ventricle's blood pool into the vessel (the "beyond" side); the
surface is wound outwards (normals out of the myocardium).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.ndimage as ndi
from scipy.spatial import cKDTree

from ..errors import ParameterError, fmt_mm
from ..io.images import LabelImage

#: face tag codes of the image labeller (the order of :data:`otrbm.meshing.labelling.WALL_TAGS`)
CODES: tuple[str, ...] = ("lv_endo", "rv_endo", "epi", "mv", "av", "tv", "pv")
#: valve -> (blood pool, vessel label) whose interface it is
VALVE_LABELS: dict[str, tuple[str, str]] = {"mv": ("lv_blood", "la"), "av": ("lv_blood", "aorta"),
                                            "tv": ("rv_blood", "ra"), "pv": ("rv_blood", "pa")}
#: valves whose myocardium is cut at the plane (the outflow tracts)
CUT_VALVES: tuple[str, ...] = ("av", "pv")
#: the smaller of two enclosed background pieces must hold this fraction of the larger to be a cavity
MIN_POOL = 0.1
#: largest closing (voxels) tried to seal gaps between the myocardium and the vessel/atrium labels
POOL_CLOSING = 3
#: samples along the outward normal, in voxels, to find what a face borders
SAMPLES: tuple[float, ...] = (0.75, 1.5, 2.25)
#: the radial reach of an outflow cut beyond the orifice (mm, at least): the wall
RIM_MARGIN = 5.0
#: faces bordering a valve's own vessel lie within this distance (mm) of its orifice (interface voxels)
#: to be its rim; so do faces facing across the plane when the wall thickness cannot be measured
RIM_REACH = 20.0
#: faces bordering a valve's own vessel may lie this far (mm) from its fitted plane: annuli are not flat
VESSEL_BAND = 5.0
#: rim reach = the wall thickness measured at the orifice + this many voxels (the rounded corners)
RIM_MARGIN_VOXELS = 1.5
#: endocardial faces within this many voxels of the orifice points measure the wall thickness there
THICKNESS_NEAR = 4.0
#: the wall thickness is measured along the inward normal up to this distance (mm)
THICKNESS_MAX = 25.0
#: fewest voxels on each side of a blood-pool/vessel interface for a plane to be fitted to it
MIN_INTERFACE = 6
#: faces whose normal is within this of the plane normal count as "facing across" the plane
FACING = 0.7
#: a face bordering a vessel must face at least this much along the valve normal to be its rim
VESSEL_FACING = 0.3


@dataclass(frozen=True)
class ValvePlane:
    """A valve plane (mm): centre, unit normal (into the vessel), orifice radius, where it came from."""

    name: str
    centre: np.ndarray
    normal: np.ndarray
    radius: float
    source: str  #: "interface lv_blood/aorta (n voxels)" or "given"
    rms: float = 0.0  #: rms distance of the interface voxels from the plane (flatness)
    orifice: np.ndarray | None = field(default=None, repr=False)  #: (n, 3) interface points (mm), subsampled
    rim_reach: float | None = None  #: how far (mm) rim faces may lie from the orifice; None: ``RIM_REACH``

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance (mm) of points (..., 3) from the plane, positive beyond it (vessel side)."""
        return (np.asarray(x) - self.centre) @ self.normal

    def radial(self, x: np.ndarray) -> np.ndarray:
        """Distance (mm) of points (..., 3) from the plane's axis."""
        rel = np.asarray(x) - self.centre
        return np.linalg.norm(rel - np.multiply.outer(rel @ self.normal, self.normal), axis=-1)

    def reach(self, spacing: float) -> float:
        """Radius (mm) of an outflow cut: orifice + wall margin."""
        return self.radius + max(RIM_MARGIN, 0.35 * self.radius, 3.0 * spacing)

    def near(self, x: np.ndarray, spacing: float, reach: float | None = None) -> np.ndarray:
        """Points (k, 3) within ``reach`` (mm; default ``rim_reach``, the wall thickness there, see
        :func:`rim_reach`, else ``RIM_REACH``) of the orifice, and at least 3 voxels: close enough to be on
        this valve's rim."""
        reach = max(reach or (RIM_REACH if self.rim_reach is None else self.rim_reach), 3.0 * spacing)
        if self.orifice is None or len(self.orifice) == 0:
            return self.radial(x) <= self.radius + reach
        d, _ = cKDTree(self.orifice).query(x, distance_upper_bound=reach)
        return np.isfinite(d)

    def line(self) -> str:
        """One line for reports."""
        reach = "" if self.rim_reach is None else f", rim within {self.rim_reach:.1f} mm of the orifice"
        return (f"{self.name}: centre {fmt_mm(self.centre)}, normal {np.round(self.normal, 3).tolist()}, "
                f"orifice radius {self.radius:.1f} mm{reach}, from {self.source}")


def given_plane(name: str, spec) -> ValvePlane:
    """A :class:`ValvePlane` from ``{"centre": xyz, "normal": xyz, "radius": mm}`` (or a tuple in that order)."""
    if isinstance(spec, ValvePlane):
        return spec
    if isinstance(spec, dict):
        parts = (spec.get("centre", spec.get("center")), spec.get("normal"), spec.get("radius", 12.0))
    else:
        parts = tuple(spec) + (12.0,) * (3 - len(tuple(spec)))
    try:
        c = np.asarray(parts[0], dtype=np.float64).reshape(3)
        n = np.asarray(parts[1], dtype=np.float64).reshape(3)
        r = float(parts[2])
    except (TypeError, ValueError):
        raise ParameterError(f"valve plane {name}: give centre=[x, y, z], normal=[x, y, z] (mm) and radius") from None
    if not (np.isfinite(c).all() and np.isfinite(n).all() and np.linalg.norm(n) > 0 and r > 0):
        raise ParameterError(f"valve plane {name}: centre/normal must be finite, the normal non-zero, radius > 0")
    return ValvePlane(name, c, n / np.linalg.norm(n), r, "given")


def fit_plane(name: str, image: LabelImage, pool: np.ndarray, vessel: np.ndarray, offset: np.ndarray,
              pool_label: str, vessel_label: str) -> ValvePlane | None:
    """The plane fitted to the interface of two masks (on a crop starting at index ``offset``); None if none."""
    for grow in (1, 2, 3):
        a = vessel & ndi.binary_dilation(pool, iterations=grow)
        b = pool & ndi.binary_dilation(vessel, iterations=grow)
        if a.sum() >= MIN_INTERFACE and b.sum() >= MIN_INTERFACE:
            break
    else:
        return None
    pa = image.world(np.argwhere(a) + offset)
    pb = image.world(np.argwhere(b) + offset)
    centre = 0.5 * (pa.mean(axis=0) + pb.mean(axis=0))
    both = np.vstack([pa, pb])
    _, _, vt = np.linalg.svd(both - both.mean(axis=0), full_matrices=False)
    n = vt[2] if np.dot(vt[2], pa.mean(axis=0) - pb.mean(axis=0)) >= 0 else -vt[2]
    plane = ValvePlane(name, centre, n, 1.0, "")
    r = plane.radial(both)
    d = plane.distance(both)
    keep = both[:: max(1, len(both) // 5000)]
    return ValvePlane(name, centre, n, float(np.percentile(r, 98)) + 0.5 * float(image.spacing.max()),
                      f"the {pool_label}/{vessel_label} interface ({len(pa)} voxels)", float(np.sqrt(np.mean(d**2))),
                      keep)


def enclosed_pools(masks: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """``{"lv_blood", "rv_blood"}`` masks when the blood pools are not labelled: the background enclosed by the
    myocardium and the vessel/atrium labels (gaps up to ``POOL_CLOSING`` voxels closed by a morphological
    closing), in its two largest pieces (the smaller ≥ ``MIN_POOL`` of the larger);
    the LV is the piece touching more of the aorta/LA (and LV myocardium) than the other. None if the
    cavities are not closed off (a valve without its vessel or atrium label) or not two."""
    vessels = [n for n in ("aorta", "la", "pa", "ra") if n in masks]
    if not vessels:
        return None
    wall = masks["myo"].copy()
    for n in vessels:
        wall |= masks[n]
    for close in range(POOL_CLOSING + 1):  # gaps of a few voxels between the labels are closed first
        shut = wall if close == 0 else ndi.binary_closing(np.pad(wall, close + 1), iterations=close)[
            tuple(slice(close + 1, -close - 1) for _ in range(3))]
        lab, n = ndi.label(ndi.binary_fill_holes(shut) & ~wall)
        sizes = np.bincount(lab.ravel())[1:]
        order = np.argsort(sizes)[::-1]
        if n >= 2 and sizes[order[1]] >= MIN_POOL * sizes[order[0]]:
            break
    else:
        return None
    pieces = [lab == order[k] + 1 for k in (0, 1)]
    score = []
    for piece in pieces:
        near = ndi.binary_dilation(piece, iterations=2)
        side = [sum(int((near & masks[m]).sum()) for m in names if m in masks)
                for names in (("aorta", "la", "lv_myo"), ("pa", "ra", "rv_myo"))]
        score.append(side[0] - side[1])
    if score[0] == score[1]:
        return None
    lv = 0 if score[0] > score[1] else 1
    return {"lv_blood": pieces[lv], "rv_blood": pieces[1 - lv]}


def cut_field(field: np.ndarray, image: LabelImage, offset: np.ndarray, plane: ValvePlane,
              side: Callable[[tuple[slice, ...]], np.ndarray], band: float | None = None,
              ) -> tuple[np.ndarray, int, float]:
    """Cut the smoothed myocardium ``field`` (level 0.5) flat at ``plane``, in place (with ``band``: only if the
    myocardium runs on more than ``band`` mm beyond it); returns (field, voxels cut, how far (mm) it reached beyond).

    Within the plane's reach and on the ventricle's own ``side`` (``side(box)``: a boolean mask of a crop box),
    ``field = min(field, 0.5 - d / h)`` where ``d`` is the signed distance to the plane
    and ``h`` the voxel size: the 0.5 level is exactly the plane there. Nothing is cut when the myocardium
    there reaches at most ``band`` beyond the plane (a wall that ends at its vessel label: ``VESSEL_BAND``,
    within which annuli depart from their plane).
    """
    h = float(image.spacing.mean())
    reach = plane.reach(h)
    corners = [plane.centre + s * reach * e for s in (-1, 1) for e in np.eye(3)]
    idx = image.index(np.array(corners)) - offset
    beyond = image.index(plane.centre + plane.normal * (reach + 5 * h)) - offset
    lo = np.maximum(np.floor(np.minimum(idx.min(axis=0), beyond)).astype(int) - 2, 0)
    hi = np.minimum(np.ceil(np.maximum(idx.max(axis=0), beyond)).astype(int) + 3, field.shape)
    if (hi <= lo).any():
        return field, 0, 0.0
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
    g = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), axis=-1) + offset
    x = image.world(g)
    d = plane.distance(x)
    zone = (plane.radial(x) <= reach) & (d > -2 * h) & side(box)
    sub = field[box]
    wall = zone & (sub >= 0.5)
    extent = max(float(d[wall].max()), 0.0) if wall.any() else 0.0
    if band is not None and extent <= band:
        return field, 0, extent
    g_plane = (0.5 - d / h).astype(field.dtype)
    cut = zone & (g_plane < sub)
    n_cut = int((cut & (sub >= 0.5)).sum())
    sub[cut] = g_plane[cut]
    return field, n_cut, extent


def rim_reach(plane: ValvePlane, centroids: np.ndarray, normals: np.ndarray, endo: np.ndarray, image: LabelImage,
              is_myo: np.ndarray) -> float | None:
    """How far (mm) this valve's rim faces may lie from its orifice: the wall thickness measured there + a margin.

    The rim is the top of the wall around the orifice, as wide as the wall is thick. The thickness is measured
    from the endocardial faces (``endo``, a mask) just below the plane (within ``THICKNESS_NEAR`` voxels of the
    orifice points, 0.5–4 voxels below the plane, facing sideways): along each one's inward normal, the
    distance to the first sample that is not myocardium (``is_myo``: label value -> bool), in half-voxel steps.
    Their median + ``RIM_MARGIN_VOXELS`` voxels; None when fewer than 3 faces measure it.
    """
    if plane.orifice is None or len(plane.orifice) == 0:
        return None
    h, hmax = float(image.spacing.mean()), float(image.spacing.max())
    d = plane.distance(centroids)
    cand = np.flatnonzero(endo & (d <= -0.5 * h) & (d >= -4.0 * hmax) & (np.abs(normals @ plane.normal) <= FACING))
    if len(cand):
        dist, _ = cKDTree(plane.orifice).query(centroids[cand], distance_upper_bound=THICKNESS_NEAR * hmax)
        cand = cand[np.isfinite(dist)]
    if len(cand) < 3:
        return None
    steps = np.arange(0.5 * h, THICKNESS_MAX + 0.5 * h, 0.5 * h)
    x = centroids[cand, None, :] - steps[None, :, None] * normals[cand, None, :]  # (k, S, 3), into the wall
    ijk = np.rint(image.index(x.reshape(-1, 3))).astype(np.int64)
    inside = ((ijk >= 0) & (ijk < np.array(image.shape))).all(axis=1)
    vals = image.data[tuple(np.clip(ijk, 0, np.array(image.shape) - 1).T)].astype(np.int64)
    myo = (inside & is_myo[np.clip(vals, 0, len(is_myo) - 1)] & (vals >= 0)).reshape(len(cand), len(steps))
    started = myo[:, 0]  # the first half-voxel inside the wall is myocardium
    if started.sum() < 3:
        return None
    out = np.where(myo[started].all(axis=1), len(steps) - 1, np.argmax(~myo[started], axis=1))
    return float(np.median(steps[out])) + RIM_MARGIN_VOXELS * hmax


def classify_faces(centroids: np.ndarray, normals: np.ndarray, image: LabelImage, groups: dict[str, np.ndarray],
                   planes: dict[str, ValvePlane], cut: tuple[str, ...] = CUT_VALVES,
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, ValvePlane]]:
    """Code (index into :data:`CODES`, -1 undecided) and rule number of every face (see docs/methods/images.md),
    and the planes as used: with the rim reach measured (:func:`rim_reach`) where it was not given.

    ``groups``: label name -> the label values of that name in ``image`` (``myo`` holds
    all myocardial values); ``cut``: the valves whose outflow tract was cut at the plane (their flat cut
    faces are rim: rule 3). Rule numbers: 1 blood pool, 2 vessel, 3 cut plane, 4 facing across a valve plane,
    5 background (epi), 0 undecided.
    """
    h = float(image.spacing.mean())
    hmax = float(image.spacing.max())
    kind = np.full(int(image.data.max()) + 2, -2, dtype=np.int64)  # label value -> class; -2 background
    lut = {"lv_blood": 0, "rv_blood": 1, "la": 3, "aorta": 4, "ra": 5, "pa": 6}
    for name, values in groups.items():
        for v in values:
            if 0 <= v < len(kind) - 1:
                kind[v] = -1 if name == "myo" else lut.get(name, -2)
    seen = np.full(len(centroids), -1, dtype=np.int64)  # what each face borders: class, -2 background
    hit_at = np.zeros((len(centroids), 3))
    for t in SAMPLES:
        x = centroids + t * h * normals
        ijk = np.rint(image.index(x)).astype(np.int64)
        inside = ((ijk >= 0) & (ijk < np.array(image.shape))).all(axis=1)
        lab = np.full(len(x), -1, dtype=np.int64)
        vals = image.data[tuple(np.clip(ijk, 0, np.array(image.shape) - 1).T)]
        lab[inside] = vals[inside]
        cls = np.where(lab < 0, -2, kind[np.clip(lab, 0, len(kind) - 1)])
        new = (seen == -1) & (cls != -1)
        seen[new] = cls[new]
        hit_at[new] = x[new]
    code = np.full(len(centroids), -1, dtype=np.int64)
    rule = np.zeros(len(centroids), dtype=np.int64)
    blood = (seen == 0) | (seen == 1)
    code[blood], rule[blood] = seen[blood], 1
    code[seen == -2], rule[seen == -2] = 2, 5
    band = 2.5 * hmax
    best = np.full(len(centroids), np.inf)
    is_myo = kind == -1
    used: dict[str, ValvePlane] = {}
    for name, plane in planes.items():
        v = CODES.index(name)
        if plane.rim_reach is None:
            endo = seen == (1 if name in ("tv", "pv") else 0)
            plane = replace(plane, rim_reach=rim_reach(plane, centroids, normals, endo, image, is_myo))
        used[name] = plane
        d = plane.distance(centroids)
        near = plane.near(centroids, hmax)
        along = normals @ plane.normal
        vessel = ((seen == v) & plane.near(centroids, hmax, RIM_REACH) & (np.abs(d) <= max(band, VESSEL_BAND))
                  & (along >= VESSEL_FACING))
        code[vessel], rule[vessel] = v, 2
        facing = along >= FACING
        # the fallback for a valve whose vessel label borders no face: where the label covers the wall top, the
        # flat epicardium beside the rim faces across the plane too (biv-me phantoms: 200-250 mm² of it per valve)
        across = (seen == -2) & near & facing & (np.abs(d) <= band) & (np.abs(d) < best) & (not vessel.any())
        if name in cut:
            flat = (plane.radial(centroids) <= plane.reach(h)) & facing & (np.abs(d) <= 0.5 * h) & ~blood
            code[flat], rule[flat] = v, 3
        code[across], rule[across] = v, 4
        best[across] = np.abs(d[across])
    stray = np.isin(seen, (3, 4, 5, 6)) & (rule == 0)  # a vessel far from its valve: epicardium
    code[stray], rule[stray] = 2, 5
    return code, rule, used


#: endocardium that a valve's rim separates from the epicardium
RIM_CAVITY: dict[str, str] = {"mv": "lv_endo", "av": "lv_endo", "tv": "rv_endo", "pv": "rv_endo"}


def close_rims(neighbours: np.ndarray, centroids: np.ndarray, codes: np.ndarray, planes: dict[str, ValvePlane],
               spacing: float) -> tuple[np.ndarray, int]:
    """Close the gaps of the valve rims: ``(codes, gap edges closed)``.

    Around an open valve the rim separates the endocardium from the epicardium, so the two never share an
    edge there (none of the biv-me source meshes has such an edge). Where an endocardial face of a valve's
    cavity and an epicardial face share an edge within that valve's rim reach of its orifice (the midpoint of
    their centroids; the nearest such valve wins), both become that valve's rim: a steep part of an annulus,
    or rim faces that the face rules or the patch clean-up lost. ``neighbours``: (K, 3) the face across each
    edge (:func:`otrbm.meshing.image_surface.face_neighbours`); ``spacing``: the largest voxel size (mm).
    """
    codes = np.asarray(codes).copy()
    f = np.repeat(np.arange(len(codes)), 3)
    g = neighbours.reshape(-1)
    gap = np.isin(codes[f], (CODES.index("lv_endo"), CODES.index("rv_endo"))) & (codes[g] == CODES.index("epi"))
    f, g = f[gap], g[gap]
    mid = 0.5 * (centroids[f] + centroids[g])
    best, owner = np.full(len(f), np.inf), np.full(len(f), -1)
    for name, plane in planes.items():
        if plane.orifice is None or len(plane.orifice) == 0:
            continue
        reach = max(RIM_REACH if plane.rim_reach is None else plane.rim_reach, 3.0 * spacing)
        dist, _ = cKDTree(plane.orifice).query(mid, distance_upper_bound=reach)
        win = (codes[f] == CODES.index(RIM_CAVITY[name])) & (dist < best)
        best[win], owner[win] = dist[win], CODES.index(name)
    hit = owner >= 0
    codes[f[hit]] = owner[hit]
    codes[g[hit]] = owner[hit]
    return codes, int(hit.sum())
