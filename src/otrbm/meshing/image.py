"""Label images (segmentations) -> labelled biventricular tetrahedral meshes with outflow tracts.

:func:`segment_to_mesh` selects the biventricular myocardium of a label image (NIfTI,
NRRD/MHA, ``.npz``, ``.npy`` or a numpy volume with its affine; :mod:`otrbm.io.images`), fits
the four valve planes to the interfaces between the blood pools and the vessel / atrium
labels, cuts the outflow tracts flat at the aortic and pulmonary planes where the myocardium
runs on past them (farther than ``VESSEL_BAND``; not where it ends at its vessel label), extracts the
surface (marching cubes on a lightly smoothed indicator, Taubin smoothing: no
shrinking), labels every face from what the image shows beyond it
(:mod:`otrbm.meshing.image_labels`; unlabelled blood pools are derived from the background
that the vessel / atrium labels close off; ray casting, :mod:`otrbm.meshing.labelling`, when
that is not possible) and tetrahedralises it at the target size through the shared
:func:`otrbm.meshing.labelled_surface.mesh_labelled_surface`; :func:`segment_surface` stops
before the tetrahedra. World coordinates (mm) follow the image's affine. The rules and their
numbers: ``docs/methods/images.md``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.ndimage as ndi

from ..config import read_toml
from ..errors import LabelError, MeshError, MeshFormatError, ParameterError, problem
from ..io.images import LabelImage, read_label_image
from ..mesh.core import Mesh
from .image_labels import (
    CODES,
    CUT_VALVES,
    VALVE_LABELS,
    VESSEL_BAND,
    ValvePlane,
    classify_faces,
    close_rims,
    cut_field,
    enclosed_pools,
    fit_plane,
    given_plane,
)
from .image_surface import clean_codes, face_neighbours, iso_surface, taubin
from .image_walls import thin_wall, wall_gaps
from .labelled_surface import mesh_labelled_surface
from .surface import surface_volume

#: the default label numbers (split myocardium); ``{"myo": 1, ...}`` works as well
DEFAULT_LABELS: dict[str, int] = {"lv_myo": 1, "rv_myo": 2, "lv_blood": 3, "rv_blood": 4,
                                  "aorta": 5, "pa": 6, "la": 7, "ra": 8}
MYO_NAMES: tuple[str, ...] = ("myo", "lv_myo", "rv_myo", "septum")
LABEL_NAMES: tuple[str, ...] = MYO_NAMES + ("lv_blood", "rv_blood", "aorta", "pa", "la", "ra")
#: pieces of a label smaller than this fraction of it are dropped as noise (with a note)
NOISE_FRACTION = 0.01
#: marching cubes runs on a grid of about min(MC_FACTOR * size, MC_SPACING) mm, a whole number of voxels
#: (gmsh remeshes at ``size`` anyway; more triangles only slow its reparametrisation down); with blood pools,
#: whose thin walls are kept at least one grid voxel thick (:mod:`.image_walls`), at most KEPT_MC_SPACING:
#: 1.6 mm moved the thinnest biv-me rims at 0.5 mm voxels up to 1.2 mm farther (docs/methods/images.md, step 4)
MC_SPACING, KEPT_MC_SPACING = 1.6, 1.2
MC_FACTOR = 1.25
#: most rounds of closing the valve rims and cleaning the patches (see :func:`_closed_rims`)
CLOSE_ROUNDS = 5
#: smallest patch kept by the clean-up, in units of size²: a valve rim's (narrow bands, which the surface's
#: resolution breaks into pieces) and every other label's
RIM_PATCH, PATCH = 1.0, 2.25
#: a heart is this many mm across (bounding-box diagonal); outside it the affine's units are wrong
HEART_DIAGONAL_MM = (30.0, 600.0)


@dataclass
class SegmentInfo:
    """What :func:`segment_to_mesh` read, fitted, assumed and made (volumes mm³, times s)."""

    source: str
    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    labels: dict[str, list[int]]
    voxels: dict[str, int]
    labelling: str = ""
    planes: dict[str, ValvePlane] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    cut_voxels: dict[str, int] = field(default_factory=dict)
    #: how far (mm) the myocardium reached beyond each outflow plane (cut only past ``VESSEL_BAND`` where the
    #: vessel is labelled)
    cut_extent: dict[str, float] = field(default_factory=dict)
    rules: dict[str, int] = field(default_factory=dict)
    surface_triangles: int = 0
    voxel_volume: float = 0.0  #: myocardial voxels × voxel volume
    surface_volume: float = 0.0  #: enclosed by the smoothed surface
    myocardium_volume: float = 0.0  #: sum of tet volumes
    size: float = 0.0
    n_points: int = 0
    n_tets: int = 0
    seconds: dict[str, float] = field(default_factory=dict)

    def summary(self) -> list[str]:
        """Human-readable lines (volumes in mL)."""
        sp = "×".join(f"{s:.3g}" for s in self.spacing)
        lines = [f"image: {self.source}, {'×'.join(map(str, self.shape))} voxels of {sp} mm",
                 "labels: " + ", ".join(f"{k}={'+'.join(map(str, v))} ({self.voxels.get(k, 0)} voxels)"
                                        for k, v in self.labels.items()),
                 f"labelling: {self.labelling}"]
        lines += [f"valve {p.line()}" for p in self.planes.values()]
        if self.cut_voxels:
            lines.append("outflow cut: " + ", ".join(
                f"{k} {v} voxels (the myocardium reached {self.cut_extent.get(k, 0.0):.1f} mm beyond the plane)"
                for k, v in self.cut_voxels.items()))
        if self.rules:
            lines.append("face rules: " + ", ".join(f"{k} {v}" for k, v in self.rules.items())
                         + " (faces; rim gaps: edges, docs/methods/images.md)")
        mesh = f", mesh {self.myocardium_volume / 1000:.2f} mL" if self.n_points else ""
        lines.append(f"myocardium: {self.voxel_volume / 1000:.2f} mL of voxels, surface "
                     f"{self.surface_volume / 1000:.2f} mL ({self.surface_triangles} triangles){mesh}")
        if self.n_points:
            lines.append(f"mesh: {self.n_points} nodes, {self.n_tets} tets, target size {self.size:g} mm")
        lines += [f"note: {n}" for n in self.notes]
        lines.append("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.seconds.items()))
        return lines


def parse_labels(spec: str | os.PathLike | Mapping | None) -> dict[str, list[int]] | None:
    """``{name: [label values]}`` from ``"lv_myo=1,rv_myo=2+9,..."``, a TOML file (``[labels]``) or a dict."""
    if spec is None:
        return None
    if isinstance(spec, (Path, os.PathLike)) or (isinstance(spec, str) and spec.endswith(".toml")):
        data = read_toml(spec, what="label file", hint="a [labels] table, e.g. lv_myo = 1", error=LabelError)
        spec = data.get("labels", data)
    if isinstance(spec, str):
        items = [s.strip() for s in spec.split(",") if s.strip()]
        bad = [s for s in items if "=" not in s]
        if bad:
            raise LabelError(f"label entry {bad[0]!r} has no '='. Fix: write NAME=VALUE, e.g. lv_myo=1,rv_myo=2")
        spec = {k.strip(): v.split("+") for k, _, v in (s.partition("=") for s in items)}
    out: dict[str, list[int]] = {}
    for name, value in dict(spec).items():
        values = value if isinstance(value, (list, tuple)) else [value]
        try:
            out[str(name)] = [int(str(v).strip()) for v in values]
        except ValueError:
            raise LabelError(f"label {name} = {value!r}: label values must be integers, e.g. {name}=1") from None
    unknown = sorted(set(out) - set(LABEL_NAMES))
    if unknown:
        raise LabelError(f"unknown label name(s) {unknown}. Fix: use {', '.join(LABEL_NAMES)}")
    if not set(out) & set(MYO_NAMES):
        raise LabelError("no myocardium label given. Fix: give myo=N (or lv_myo=N and rv_myo=M)")
    return out


def _resolve(img: LabelImage, labels: dict[str, list[int]] | None) -> tuple[dict[str, list[int]], dict[str, int],
                                                                            list[str]]:
    """The label values present per name, their voxel counts, notes; LabelError for an empty label.

    Given labels must all be present; of the default ones, absent names are skipped (noted),
    but the myocardium must be there.
    """
    explicit = labels is not None
    labels = labels or {k: [v] for k, v in DEFAULT_LABELS.items()}
    values, counts = np.unique(img.data, return_counts=True)
    count = dict(zip(values.tolist(), counts.tolist()))
    groups, voxels, notes = {}, {}, []

    def empty(name: str, vals: list[int]) -> LabelError:
        return LabelError(problem(f"label {name}={'+'.join(map(str, vals))} is empty in {img.source}",
                                  example=f"the image holds labels {values[values != 0][:12].tolist()}"
                                  if (values != 0).any() else "the image holds only background (0)",
                                  fix="give the label numbers of this segmentation, e.g. --labels "
                                  "lv_myo=1,rv_myo=2,lv_blood=3,rv_blood=4,aorta=5,pa=6,la=7,ra=8"))

    for name, vals in labels.items():
        n = sum(count.get(v, 0) for v in vals)
        if n == 0 and explicit:
            raise empty(name, vals)
        if n == 0:
            notes.append(f"default label {name}={vals[0]} is not in the image")
            continue
        groups[name], voxels[name] = [v for v in vals if count.get(v, 0)], n
    groups["myo"] = sorted({v for k in MYO_NAMES for v in groups.get(k, [])})
    voxels["myo"] = sum(count.get(v, 0) for v in groups["myo"])
    if not groups["myo"]:
        raise empty("myocardium", sorted({v for k in MYO_NAMES for v in labels.get(k, [])}))
    return groups, voxels, notes


def _one_piece(mask: np.ndarray, name: str, keep_largest: bool, notes: list[str]) -> np.ndarray:
    """``mask`` as one 26-connected piece: noise (< 1 %) dropped with a note, bigger pieces an error."""
    lab, n = ndi.label(mask, structure=np.ones((3, 3, 3), dtype=bool))
    if n <= 1:
        return mask
    sizes = np.bincount(lab.ravel())[1:]
    big = int(np.argmax(sizes)) + 1
    rest = int(sizes.sum() - sizes.max())
    if rest > NOISE_FRACTION * sizes.sum() and not keep_largest:
        raise LabelError(problem(f"label {name} is not one connected piece: {n} pieces, the largest holds "
                                 f"{100 * sizes.max() / sizes.sum():.1f} % of its voxels", count=n - 1,
                                 fix="clean the segmentation, or keep the largest piece with keep_largest=True "
                                 "(--keep-largest)"))
    notes.append(f"{name}: {n - 1} smaller piece(s) ({rest} voxels) dropped")
    return lab == big


def _crop(img: LabelImage, groups: dict[str, list[int]], keep_largest: bool, notes: list[str]
          ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(offset, masks)``: the masks of every present name on the box of the myocardium (+4 voxels)."""
    myo = np.isin(img.data, groups["myo"])
    idx = np.argwhere(myo)
    lo = np.maximum(idx.min(axis=0) - 4, 0)
    hi = np.minimum(idx.max(axis=0) + 5, img.shape)
    a, b = idx.min(axis=0), idx.max(axis=0)
    corners = img.world(np.array([[i, j, k] for i in (a[0], b[0]) for j in (a[1], b[1]) for k in (a[2], b[2])]))
    diag = float(np.linalg.norm(np.ptp(corners, axis=0)))
    if not HEART_DIAGONAL_MM[0] <= diag <= HEART_DIAGONAL_MM[1]:
        raise MeshFormatError(problem(f"{img.source}: the myocardium is {diag:.3g} mm across, not a heart in mm",
                                      example=f"voxel spacing {np.round(img.spacing, 4).tolist()} mm",
                                      fix="check the affine / spacing units (they must be mm), or pass affine="))
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
    sub = img.data[box]
    masks = {name: np.isin(sub, vals) for name, vals in groups.items() if vals}
    masks["myo"] = _one_piece(masks["myo"], "myocardium", keep_largest, notes)
    for name in ("lv_blood", "rv_blood"):
        if name in masks:
            masks[name] = _one_piece(masks[name], name, keep_largest, notes)
    return lo, masks


def _planes(img: LabelImage, masks: dict[str, np.ndarray], offset: np.ndarray,
            given: Mapping | None) -> dict[str, ValvePlane]:
    """Valve planes: given ones, else fitted to the blood-pool/vessel interfaces present."""
    out = {}
    for name, (pool, vessel) in VALVE_LABELS.items():
        if given and name in given:
            out[name] = given_plane(name, given[name])
        elif pool in masks and vessel in masks:
            plane = fit_plane(name, img, masks[pool], masks[vessel], offset, pool, vessel)
            if plane is not None:
                out[name] = plane
    return out


def _mode(masks: dict, planes: dict[str, ValvePlane], no_outflow: bool, notes: list[str]) -> str:
    """"image" when both pools and all four planes are known, else "ray casting (why)"; the outflow error."""
    for pool, valve, vessel in (("lv_blood", "av", "aorta"), ("rv_blood", "pv", "pa")):
        if pool in masks and valve not in planes and not no_outflow:
            raise LabelError(problem(f"the {pool[:2].upper()} has a blood pool but no outflow: no {vessel} label "
                                     f"touching {pool}, and no {valve} valve plane",
                                     fix=f"label the {vessel} (--labels {vessel}=N), give the plane "
                                     f"(valve_planes={{'{valve}': {{'centre': ..., 'normal': ...}}}}, "
                                     f"--valve-plane {valve}=X,Y,Z/NX,NY,NZ), "
                                     "or accept a ventricle without an outflow label with no_outflow=True "
                                     "(--no-outflow: its valves are then found by ray casting)"))
    missing = [n for n in ("lv_blood", "rv_blood") if n not in masks] + [v for v in VALVE_LABELS if v not in planes]
    if not missing:
        return "image"
    notes.append(f"labelled by ray casting: no {', '.join(missing)} in the image")
    return "ray casting"


def _surface(field_: np.ndarray, img: LabelImage, offset: np.ndarray, step: int, smoothing: int,
             keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """World points, outward triangles and pieces dropped of the 0.5 level of ``field_`` (``keep``: thin walls
    kept, see :func:`~otrbm.meshing.image_surface.iso_surface`)."""
    pad = np.pad(field_, 1)
    verts, faces, dropped = iso_surface(pad, 0.5, step, None if keep is None else np.pad(keep, 1))
    pts = taubin(img.world(verts - 1 + offset), faces, smoothing)
    if surface_volume(pts, faces) < 0:
        faces = faces[:, [0, 2, 1]]
    return pts, faces, dropped


def _label(pts: np.ndarray, faces: np.ndarray, img: LabelImage, groups: dict, planes: dict, mode: str,
           min_area: np.ndarray, info: SegmentInfo) -> np.ndarray:
    """Face codes (index into :data:`CODES`), with the ray-casting fallback; LabelError if a tag stays empty."""
    from .labelling import LabelReport, label_faces

    codes = None
    if mode == "image":
        p = pts[faces]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
        cut = tuple(v for v, n_cut in info.cut_voxels.items() if n_cut > 0)
        raw, rule, used = classify_faces(p.mean(axis=1), n, img, groups, planes, cut)
        info.planes.update(used)
        info.rules = {name: int((rule == i).sum()) for i, name in enumerate(
            ("undecided", "blood pool", "vessel", "cut plane", "facing a valve plane", "background"))}
        codes, closed, left = _closed_rims(pts, faces, raw, info.planes, float(img.spacing.max()), min_area)
        info.rules["rim gap closed"], info.rules["rim gap left"] = closed, left
        empty = [CODES[i] for i in range(len(CODES)) if not (codes == i).any()]
        if empty:
            info.notes.append(f"image labelling left {', '.join(empty)} empty: ray casting instead")
            codes = None
    if codes is None:
        report = LabelReport()
        try:
            codes = label_faces(pts, faces, report=report)
            info.notes += [line for line in report.lines() if line.startswith("holes in the")]
        except (LabelError, MeshError) as exc:
            raise LabelError(problem(f"the surface could not be labelled: {exc}",
                                     fix="label the blood pools in the image (or the aorta, PA and both "
                                     "atria, which close the cavities off: the pools are then derived)")) from None
        info.labelling = "ray casting (otrbm.meshing.labelling)" + ("" if mode == "ray casting" else
                                                                     " after the image rules failed")
    return codes


def _closed_rims(pts: np.ndarray, faces: np.ndarray, raw: np.ndarray, planes: dict, spacing: float,
                 min_area: np.ndarray) -> tuple[np.ndarray, int, int]:
    """``(codes, gap edges closed, gap edges left)``: the rims closed (:func:`close_rims`), then the patches
    cleaned (:func:`clean_codes`); again while that leaves fewer gaps, at most ``CLOSE_ROUNDS`` times.

    The clean-up removes a closing strip that is an island under ``min_area`` (a gap edge on its own), so
    that gap opens again: those are the gaps left.
    """
    nb = face_neighbours(faces, len(pts))
    centroids = pts[faces].mean(axis=1)
    closing, closed = close_rims(nb, centroids, raw, planes, spacing)
    codes = clean_codes(pts, faces, closing, min_area, neighbours=nb)
    closing, left = close_rims(nb, centroids, codes, planes, spacing)
    for _ in range(CLOSE_ROUNDS - 1):
        if left == 0:
            break
        again = clean_codes(pts, faces, closing, min_area, neighbours=nb)
        closing_again, left_again = close_rims(nb, centroids, again, planes, spacing)
        if left_again >= left:
            break
        codes, closing, left = again, closing_again, left_again
    return codes, closed, left


@dataclass(frozen=True)
class ImageSurface:
    """The closed, outward-wound, labelled surface of the myocardium (mm) made from a label image."""

    points: np.ndarray  #: (N, 3) world mm
    faces: np.ndarray  #: (K, 3) outward triangles
    codes: np.ndarray  #: (K,) index into :data:`~otrbm.meshing.image_labels.CODES` (canonical tag names)

    def tag_names(self) -> np.ndarray:
        """(K,) canonical tag name of every face."""
        return np.asarray(CODES, dtype=object)[self.codes]


def segment_surface(
    image: str | os.PathLike | np.ndarray | LabelImage,
    labels: str | os.PathLike | Mapping | None = None,
    size: float = 1.0,
    *,
    affine: np.ndarray | None = None,
    no_outflow: bool = False,
    valve_planes: Mapping | None = None,
    keep_largest: bool = False,
    sigma: float = 0.6,
    smoothing: int = 20,
    step: int | None = None,
) -> tuple[ImageSurface, SegmentInfo]:
    """The labelled surface of the myocardium of a label image, before tetrahedralisation; see
    :func:`segment_to_mesh` (same arguments) and docs/methods/images.md."""
    t0 = time.perf_counter()
    img = image if isinstance(image, LabelImage) else read_label_image(image, affine)
    if not (np.isfinite(size) and size > 0):
        raise ParameterError(f"size = {size!r} must be a positive number of mm, e.g. size=1.0")
    groups, voxels, notes = _resolve(img, parse_labels(labels))
    info = SegmentInfo(img.source, img.shape, tuple(float(s) for s in img.spacing), groups, voxels,
                       notes=list(img.notes) + notes, size=float(size))
    offset, masks = _crop(img, groups, keep_largest, info.notes)
    img, groups = _pools(img, groups, masks, offset, info)
    planes = _planes(img, masks, offset, valve_planes)
    mode = _mode(masks, planes, no_outflow, info.notes)
    info.planes, info.labelling = planes, "image labels (blood pools, vessels, valve planes)"
    info.voxel_volume = float(masks["myo"].sum()) * img.voxel_volume
    t1 = time.perf_counter()
    fld = ndi.gaussian_filter(masks["myo"].astype(np.float32), sigma) if sigma > 0 else masks["myo"].astype(np.float32)
    pools = "lv_blood" in masks or "rv_blood" in masks  # their thin walls are kept (image_walls)
    uncut = fld.copy() if pools else None
    for valve in CUT_VALVES:
        if valve in planes:
            own, other = ("lv", "rv") if valve == "av" else ("rv", "lv")
            band = VESSEL_BAND if VALVE_LABELS[valve][1] in masks else None  # the vessel label caps the wall
            fld, info.cut_voxels[valve], info.cut_extent[valve] = cut_field(fld, img, offset, planes[valve],
                                                                            _side(masks, own, other), band)
    grid = min(MC_FACTOR * size, KEPT_MC_SPACING if pools else MC_SPACING)
    # + 1e-9: a half rounds up (1.2 / 0.8 is 1.4999...)
    step = step if step is not None else max(1, int(grid / float(img.spacing.min()) + 0.5 + 1e-9))
    keep = None
    if pools:
        keep = thin_wall(masks, wall_gaps(img, masks, offset, planes, info.notes), step) & (fld >= uncut)  # not cut
        del uncut
    pts, faces, dropped = _surface(fld, img, offset, step, smoothing, keep=keep)
    if dropped:
        info.notes.append(f"{dropped} small surface piece(s) dropped")
    info.surface_triangles, info.surface_volume = len(faces), surface_volume(pts, faces)
    t2 = time.perf_counter()
    codes = _label(pts, faces, img, groups, planes, mode, min_patch_areas(size), info)
    info.seconds = {"read+masks": t1 - t0, "surface": t2 - t1, "labels": time.perf_counter() - t2}
    return ImageSurface(pts, faces, codes), info


def min_patch_areas(size: float) -> np.ndarray:
    """(len(CODES),) smallest patch (mm²) the clean-up keeps per face code at target edge ``size`` (mm):
    ``RIM_PATCH`` · size² for the valve rims, ``PATCH`` · size² for the rest."""
    return np.array([(RIM_PATCH if name in VALVE_LABELS else PATCH) * size**2 for name in CODES])


def _pools(img: LabelImage, groups: dict[str, list[int]], masks: dict[str, np.ndarray], offset: np.ndarray,
           info: SegmentInfo) -> tuple[LabelImage, dict[str, list[int]]]:
    """Blood pools not labelled but closed off by the vessel/atrium labels: derived (noted), written into a
    copy of the image as two new label values so that the face rules see them; else unchanged."""
    if "lv_blood" in masks or "rv_blood" in masks:
        return img, groups
    pools = enclosed_pools(masks)
    if pools is None:
        return img, groups
    data = img.data.copy()
    box = tuple(slice(int(o), int(o) + n) for o, n in zip(offset, masks["myo"].shape))
    top = int(data.max())
    for k, name in enumerate(("lv_blood", "rv_blood")):
        masks[name] = pools[name]
        data[box][pools[name]] = top + 1 + k
        groups = {**groups, name: [top + 1 + k]}
        info.voxels[name] = int(pools[name].sum())
    info.notes.append("blood pools not labelled: taken as the background enclosed by the myocardium and the "
                      f"vessel/atrium labels (LV {info.voxels['lv_blood']} voxels, RV {info.voxels['rv_blood']})")
    return LabelImage(data, img.affine, img.source, img.notes), groups


def segment_to_mesh(
    image: str | os.PathLike | np.ndarray | LabelImage,
    labels: str | os.PathLike | Mapping | None = None,
    size: float = 1.0,
    *,
    affine: np.ndarray | None = None,
    min_across: float = 0.0,
    no_outflow: bool = False,
    valve_planes: Mapping | None = None,
    keep_largest: bool = False,
    sigma: float = 0.6,
    smoothing: int = 20,
    step: int | None = None,
    threads: int = 1,
    return_info: bool = False,
) -> Mesh | tuple[Mesh, SegmentInfo]:
    """Labelled tetrahedral biventricle (mm) of a label image; see the module docstring and docs/methods/images.md.

    ``labels``: ``{name: value or [values]}`` (names :data:`LABEL_NAMES`), a string
    ``"myo=1,lv_blood=3,..."`` or a TOML file; default :data:`DEFAULT_LABELS` (names
    whose value is absent are skipped). ``size``: target edge length (mm). ``affine``: the
    voxel-to-world matrix (mm), replacing the file's. ``sigma``: Gaussian smoothing of the
    myocardial indicator (voxels) before marching cubes; ``smoothing``: Taubin iterations;
    ``step``: marching-cubes step (voxels; default from ``size``). ``valve_planes``:
    ``{valve: {"centre", "normal", "radius"}}`` overriding or replacing fitted planes.
    ``no_outflow``: accept a blood pool without an outflow label. ``keep_largest``: keep the
    largest piece of a fragmented label. ``min_across``/``threads``: see
    :func:`~otrbm.meshing.labelled_surface.mesh_labelled_surface`.
    """
    surf, info = segment_surface(image, labels, size, affine=affine, no_outflow=no_outflow,
                                 valve_planes=valve_planes, keep_largest=keep_largest, sigma=sigma,
                                 smoothing=smoothing, step=step)
    t = time.perf_counter()
    mesh = mesh_labelled_surface(surf.points, surf.faces, surf.codes, dict(enumerate(CODES)), size,
                                 code_names=dict(enumerate(CODES)), threads=threads, min_across=min_across,
                                 notes=info.notes)
    info.seconds["tetrahedralize"] = time.perf_counter() - t
    info.myocardium_volume, info.n_points, info.n_tets = mesh.volume(), mesh.n_points, mesh.n_tets
    return (mesh, info) if return_info else mesh


def _side(masks: dict[str, np.ndarray], own: str, other: str):
    """A callable giving, on a crop box, the voxels nearer the ``own`` ventricle's labels than the other's."""
    names = {"lv": ("lv_blood", "aorta", "la", "lv_myo"), "rv": ("rv_blood", "pa", "ra", "rv_myo")}

    def side(box: tuple[slice, ...]) -> np.ndarray:
        a = np.zeros(masks["myo"][box].shape, dtype=bool)
        b = a.copy()
        for n in names[own]:
            if n in masks:
                a |= masks[n][box]
        for n in names[other]:
            if n in masks:
                b |= masks[n][box]
        if not b.any():
            return np.ones_like(a)
        if not a.any():
            return np.zeros_like(a)
        return ndi.distance_transform_edt(~a) <= ndi.distance_transform_edt(~b)

    return side


__all__ = ["DEFAULT_LABELS", "LABEL_NAMES", "ImageSurface", "SegmentInfo", "parse_labels", "segment_surface",
           "segment_to_mesh"]
