"""Geometric plausibility of a labelled heart: checks that hold on every real heart.

A mesh can pass every topological check and still give wrong fibres or a wrong
simulation without a word: surfaces tagged the wrong way round (epicardium ↔ an
endocardium, a patch of epicardium tagged as endocardium), coordinates in metres or
centimetres read as millimetres, a mirror image of a heart. Each function here returns
``(code, severity, count, message)`` findings for :func:`otrbm.mesh.checks.check_mesh`.

Surface sense. With the normals of the boundary faces pointing *out of the myocardium*,
the signed flux ``V(S, c) = ⅓ ∫_S (x − c)·n dA`` of a closed surface about any ``c`` is
the volume it encloses: positive for the epicardium (the outer boundary), negative for
an endocardium (the myocardium lies outside the cavity it bounds). The epicardium and
endocardia are open at the valves, so ``c`` is the centroid of the surface's own largest
patch, which makes the flux of the missing valve caps small beside the enclosed volume.
Each patch (edge-connected component) of ``epi``, ``lv_endo`` and ``rv_endo`` must have the
sign of its surface; a patch with the other sign faces the other way (e.g. a piece of
epicardium tagged ``lv_endo``).

Scale. The myocardium of an adult human heart is 60–300 mL, of a rat about 1 mL and of a
mouse about 0.1 mL. A volume outside [:data:`MIN_VOLUME_ML`, :data:`MAX_VOLUME_ML`] (any
heart) means the coordinates are not in mm; one below :data:`HUMAN_MIN_ML` is a small
animal's heart or a human heart in cm, and gets a warning that says both. The messages
name the likely unit.

Handedness. From the valve and apex layout (:func:`otrbm.mesh.anatomy.anatomical_frame`):
the pulmonary valve lies anterior of the aortic valve in a heart, posterior in its mirror.
"""

from __future__ import annotations

import numpy as np

from ..errors import LabelError, fmt_mm
from .anatomy import anatomical_frame
from .core import Mesh
from .topology import face_components

#: plausible myocardial volume (mL), from a mouse heart (≈0.1 mL) to a large human heart (≈300 mL), with margin
MIN_VOLUME_ML, MAX_VOLUME_ML = 0.01, 2000.0
#: below this (mL) a heart is a small animal's (or a human one in cm): a warning, not an error
HUMAN_MIN_ML = 10.0
#: unit -> length of one such unit in mm
UNITS_MM = {"um": 1e-3, "mm": 1.0, "cm": 10.0, "m": 1000.0}  # as otrbm.io.units names them
#: the surfaces whose sense is checked, and the sign their enclosed volume must have
SURFACE_SIGN = {"epi": +1.0, "lv_endo": -1.0, "rv_endo": -1.0}

Finding = tuple[str, str, int, str]


def outward_face_normals(mesh: Mesh, owner: np.ndarray) -> np.ndarray:
    """(F, 3) area-weighted normals (mm²) of ``mesh.faces`` pointing out of their tet ``owner`` (−1: left as is)."""
    p, f = mesh.points, mesh.faces
    n = 0.5 * np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    ok = owner >= 0
    tets = mesh.tets[owner[ok]]
    apex = p[tets.sum(axis=1) - f[ok].sum(axis=1)]  # the owner's fourth vertex (its index: sum of 4 minus sum of 3)
    inward = np.einsum("ij,ij->i", n[ok], apex - p[f[ok, 0]]) > 0
    flip = np.zeros(len(f), dtype=bool)
    flip[np.flatnonzero(ok)[inward]] = True
    n[flip] *= -1.0
    return n


def surface_sense(mesh: Mesh, owner: np.ndarray) -> list[Finding]:
    """Findings for surfaces (or patches of them) that face the wrong way; see the module docstring."""
    normals = outward_face_normals(mesh, owner)
    centres = mesh.points[mesh.faces].mean(axis=1)
    out: list[Finding] = []
    for tag, sign in SURFACE_SIGN.items():
        idx = np.flatnonzero(mesh.face_mask(tag) & (owner >= 0)) if tag in mesh.tags else np.zeros(0, int)
        if len(idx) == 0:
            continue
        ncomp, label = face_components(mesh.faces[idx], mesh.n_points)
        area = np.linalg.norm(normals[idx], axis=1)
        main = int(np.argmax(np.bincount(label, weights=area)))
        c = (centres[idx][label == main] * area[label == main, None]).sum(axis=0) / area[label == main].sum()
        flux = np.einsum("ij,ij->i", centres[idx] - c, normals[idx]) / 3.0
        vol = np.bincount(label, weights=flux, minlength=ncomp)
        wrong = np.flatnonzero(np.sign(vol) == -sign)
        if main in wrong:
            out.append(_reversed_surface(tag, float(vol[main]), int(len(idx))))
        elif len(wrong):
            k = wrong[np.argmax(np.bincount(label, weights=area)[wrong])]
            at = centres[idx][label == k].mean(axis=0)
            out.append((
                "surface_sense", "error", int(len(wrong)),
                f"{len(wrong)} separate patch(es) tagged {tag} face the other way from the rest of {tag} "
                f"(e.g. {int((label == k).sum())} faces around {fmt_mm(at)}): they look like "
                f"{'endocardium' if sign > 0 else 'epicardium'}. Fix: retag those faces (otrbm label, or your "
                "labelling tool); fibres from a mistagged surface are silently wrong"))
    return out


def _reversed_surface(tag: str, volume_mm3: float, n_faces: int) -> Finding:
    what = ("the outer boundary (its faces look out of the heart)" if tag == "epi"
            else "a cavity's wall (its faces look into the cavity)")
    seen = "an endocardium (it bounds a cavity)" if tag == "epi" else "epicardium (the outer boundary)"
    return ("surface_sense", "error", n_faces,
            f"the faces tagged {tag} face the wrong way: {tag} must be {what}, but these enclose "
            f"{volume_mm3 / 1e3:+.1f} mL seen from the myocardium, like {seen}. The tags are probably swapped "
            "(e.g. epi <-> lv_endo). Fix: check the tag numbers given to --labels, or relabel with `otrbm label`")


def likely_unit(volume_mm3: float, raw_volume: float | None = None, units: dict[str, float] = UNITS_MM,
                lowest_ml: float = MIN_VOLUME_ML) -> str | None:
    """``None`` when a myocardium of ``volume_mm3`` is plausible (``lowest_ml`` to :data:`MAX_VOLUME_ML`), else
    the unit of ``units`` (name -> mm) that brings ``raw_volume`` (the volume in the file's own coordinates;
    default ``volume_mm3``) nearest a human heart's ≈150 mL: the coordinates' likely unit."""
    ml = volume_mm3 / 1e3
    if lowest_ml <= ml <= MAX_VOLUME_ML or not ml > 0:
        return None
    raw = ml if raw_volume is None else raw_volume / 1e3
    return min(units, key=lambda u: abs(np.log(raw * units[u] ** 3 / 150.0)))


def scale_finding(mesh: Mesh, volume_mm3: float | None = None) -> Finding | None:
    """A warning when the myocardial volume (``volume_mm3``, default the mesh's) is implausible for a human heart
    in mm (naming the likely unit)."""
    ml = (mesh.volume() if volume_mm3 is None else volume_mm3) / 1e3
    unit = likely_unit(ml * 1e3, lowest_ml=HUMAN_MIN_ML)
    if unit is None:
        return None
    factor = UNITS_MM[unit]
    small = MIN_VOLUME_ML <= ml < HUMAN_MIN_ML
    animal = "; a small animal's heart (mouse ≈0.1 mL, rat ≈1 mL) is right as it is" if small else ""
    return ("units", "warning", 1,
            f"the myocardium is {ml:.3g} mL if the coordinates are in mm (a human heart: {HUMAN_MIN_ML:g}–"
            f"{MAX_VOLUME_ML:g} mL); the coordinates look like {unit} ({ml * factor**3:.3g} mL then){animal}. "
            f"otrbm works in mm: fibres do not depend on the scale, but conduction velocities, stimulus radii "
            f"and sizes do. Fix: convert it to mm, `otrbm convert IN heart.vtu --units {unit}`")


def handedness_finding(mesh: Mesh) -> Finding | None:
    """A warning when the valve and apex layout is that of a mirror image (needs the frame's tags; else None)."""
    try:
        frame = anatomical_frame(mesh)
    except LabelError:
        return None
    if not frame.mirrored:
        return None
    return ("mirrored", "warning", 1,
            f"the heart looks like a mirror image: the pulmonary valve lies {abs(frame.pv_anterior_mm):.1f} mm "
            "posterior of the aortic valve in the frame (apex->base) x (LV->RV), anterior in every real heart. "
            "Fibre rules have a handedness: the fibres will not be the mirror of a heart's. Fix: mirror the "
            "coordinates back (e.g. x -> -x) or check that the valves are tagged right; regions and compare "
            "take --mirrored for meshes that are mirror images on purpose")
