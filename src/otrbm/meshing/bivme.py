"""Biventricular shapes of the biv-me pipeline / UK Biobank atlas -> labelled tetrahedral meshes.

A biv-me shape is 388 control points ``C`` (3 columns); the subdivision matrix
``S`` (5810 × 388, ``subdivision_matrix_sparse.mat``) gives the 5810 surface
points ``X = S @ C``, which ``ETIndicesSorted.txt`` connects into 11760
triangles (1-based in the file, 0-based here), each with a region name from
``ETIndicesMaterials.txt``. The wall (endocardia, epicardia and the four
``*_CUT`` valve rim bands) is a closed surface that bounds the myocardium; the
four valve caps only close the cavities.

Region names and their codes (``BIVME_REGIONS[code]``; kept per boundary face in
``mesh.face_data["bivme_region"]``) and the canonical tags they become:

====  ======================  ===========
code  biv-me region           tag
====  ======================  ===========
0     LV_ENDOCARDIAL          lv_endo
1     RV_SEPTUM               rv_endo
2     RV_FREEWALL             rv_endo
3     LV_EPICARDIAL           epi
4     RV_EPICARDIAL           epi
5     MITRAL_VALVE_CUT        mv
6     AORTA_VALVE_CUT         av
7     TRICUSPID_VALVE_CUT     tv
8     PULMONARY_VALVE__CUT    pv
9     MITRAL_VALVE            (cap, LV cavity only)
10    AORTA_VALVE             (cap, LV cavity only)
11    TRICUSPID_VALVE         (cap, RV cavity only)
12    PULMONARY_VALVE         (cap, RV cavity only)
====  ======================  ===========

Units: the template ``model.txt`` is in centimetres, patient fits are in
millimetres. ``units="auto"`` decides from the size of the shape (see
:func:`detect_units`) and reports what it assumed in :class:`BivmeInfo`.

The model files ship with otrbm as package data (``otrbm/data/bivme``: biv-me pipeline,
University of Auckland, Apache-2.0, ``LICENSE`` and ``NOTICE`` beside them; cite Dillon et
al., FIMH 2025, and Mauger et al., EMBC 2018), so :func:`load_bivme_model` needs no
download; ``$OTRBM_BIVME_MODEL`` or an explicit folder use another copy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp

from ..errors import MeshFormatError, problem
from ..mesh.core import Mesh
from ..mesh.plausibility import HUMAN_MIN_ML, MAX_VOLUME_ML, likely_unit
from .labelled_surface import mesh_labelled_surface
from .surface import orient_surface, surface_volume

#: biv-me region names; the index is the integer code stored in ``face_data["bivme_region"]``
BIVME_REGIONS: tuple[str, ...] = (
    "LV_ENDOCARDIAL",
    "RV_SEPTUM",
    "RV_FREEWALL",
    "LV_EPICARDIAL",
    "RV_EPICARDIAL",
    "MITRAL_VALVE_CUT",
    "AORTA_VALVE_CUT",
    "TRICUSPID_VALVE_CUT",
    "PULMONARY_VALVE__CUT",
    "MITRAL_VALVE",
    "AORTA_VALVE",
    "TRICUSPID_VALVE",
    "PULMONARY_VALVE",
)

#: wall region -> canonical tag (caps are not part of the wall)
REGION_TAGS: dict[str, str] = {
    "LV_ENDOCARDIAL": "lv_endo",
    "RV_SEPTUM": "rv_endo",
    "RV_FREEWALL": "rv_endo",
    "LV_EPICARDIAL": "epi",
    "RV_EPICARDIAL": "epi",
    "MITRAL_VALVE_CUT": "mv",
    "AORTA_VALVE_CUT": "av",
    "TRICUSPID_VALVE_CUT": "tv",
    "PULMONARY_VALVE__CUT": "pv",
}

#: regions that close each cavity
CAVITY_REGIONS: dict[str, tuple[str, ...]] = {
    "lv": ("LV_ENDOCARDIAL", "MITRAL_VALVE", "AORTA_VALVE"),
    "rv": ("RV_SEPTUM", "RV_FREEWALL", "TRICUSPID_VALVE", "PULMONARY_VALVE"),
}

WALL_REGIONS: tuple[str, ...] = tuple(REGION_TAGS)

N_CONTROL = 388
#: default elements across a wall: sizes are graded by wall thickness (the RVOT free wall is 2-3 mm)
MIN_ACROSS = 3.0
N_SURFACE = 5810
UNITS = ("auto", "mm", "cm")
_SCALE = {"mm": 1.0, "cm": 10.0}
_MODEL_FILES = ("subdivision_matrix_sparse.mat", "ETIndicesSorted.txt", "ETIndicesMaterials.txt")


@dataclass(frozen=True)
class BivmeModel:
    """The biv-me template topology: subdivision matrix, triangles and their regions."""

    S: sp.csr_matrix  #: (5810, 388) subdivision matrix, ``X = S @ C``
    triangles: np.ndarray  #: (11760, 3) 0-based triangles into X
    region: np.ndarray  #: (11760,) region code per triangle, index into BIVME_REGIONS
    directory: Path

    def mask(self, *regions: str) -> np.ndarray:
        """Boolean mask over triangles of the named regions."""
        codes = [BIVME_REGIONS.index(r) for r in regions]
        return np.isin(self.region, codes)

    def wall(self) -> tuple[np.ndarray, np.ndarray]:
        """Wall triangles (k, 3) and their region codes (k,)."""
        m = self.mask(*WALL_REGIONS)
        return self.triangles[m], self.region[m]


@dataclass
class BivmeInfo:
    """What :func:`import_bivme` read, assumed and measured (volumes in mm³)."""

    source: str
    kind: str  #: "control points" (388) or "surface points" (5810)
    units: str  #: units the file was taken to be in: "mm" or "cm"
    units_how: str  #: "given" or the reason of the auto-detection
    scale: float  #: factor applied to reach mm
    frame: int | None = None  #: the Frame column of a fit CSV, if any
    size: float | None = None  #: target edge length (mm)
    wall_volume: float | None = None  #: volume enclosed by the oriented wall
    lv_cavity: float | None = None
    rv_cavity: float | None = None
    myocardium_volume: float | None = None  #: sum of tet volumes
    n_points: int | None = None
    n_tets: int | None = None
    extra: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  #: e.g. a gmsh retry (:func:`mesh_labelled_surface`)

    def units_line(self) -> str:
        how = "as given" if self.units_how == "given" else f"auto-detected: {self.units_how}"
        factor = f", scaled ×{self.scale:g} to mm" if self.scale != 1.0 else ""
        return f"units: {self.units} ({how}){factor}"

    def summary(self) -> list[str]:
        """Human-readable lines (volumes in mL)."""
        lines = [f"source: {self.source} ({self.kind}{'' if self.frame is None else f', frame {self.frame}'})",
                 self.units_line()]
        if self.n_points is not None:
            lines.append(f"mesh: {self.n_points} nodes, {self.n_tets} tets, target size {self.size:g} mm")
        for label, v in (("myocardium (tets)", self.myocardium_volume), ("wall-enclosed", self.wall_volume),
                         ("LV cavity", self.lv_cavity), ("RV cavity", self.rv_cavity)):
            if v is not None:
                lines.append(f"{label} volume: {v / 1000.0:.1f} mL")
        return lines + [f"note: {n}" for n in self.notes]


# --------------------------------------------------------------------------- model files
def packaged_model_dir() -> Path:
    """The folder of the biv-me model files shipped with otrbm (package data ``otrbm/data/bivme``)."""
    return Path(str(resources.files("otrbm") / "data" / "bivme"))


def default_model_dir() -> Path:
    """``$OTRBM_BIVME_MODEL`` if set, else the packaged model files (:func:`packaged_model_dir`)."""
    env = os.environ.get("OTRBM_BIVME_MODEL")
    if env:
        return Path(env)
    return packaged_model_dir()


def template_file(model_dir: str | os.PathLike | None = None) -> Path:
    """``model.txt``, the template's 388 control points (cm), of ``model_dir`` (default :func:`default_model_dir`)."""
    d = Path(model_dir) if model_dir is not None else default_model_dir()
    for path in (d / "model.txt", d / "model" / "model.txt"):
        if path.is_file():
            return path
    raise MeshFormatError(f"no biv-me template model.txt in {d}. Fix: pass the folder of the biv-me model files "
                          "(or leave it out: otrbm ships them)")


def load_bivme_model(model_dir: str | os.PathLike | None = None) -> BivmeModel:
    """Read the subdivision matrix, triangles (to 0-based) and region names from ``model_dir``.

    ``model_dir`` is the folder holding ``subdivision_matrix_sparse.mat``,
    ``ETIndicesSorted.txt`` and ``ETIndicesMaterials.txt`` (or a folder with a
    ``model/`` subfolder holding them); default :func:`default_model_dir`
    (``$OTRBM_BIVME_MODEL``, else the files shipped with otrbm).
    """
    d = Path(model_dir) if model_dir is not None else default_model_dir()
    if not (d / _MODEL_FILES[0]).is_file() and (d / "model" / _MODEL_FILES[0]).is_file():
        d = d / "model"
    missing = [f for f in _MODEL_FILES if not (d / f).is_file()]
    if missing:
        if model_dir is None and not os.environ.get("OTRBM_BIVME_MODEL"):
            where, fix = "shipped with otrbm", "reinstall otrbm (pip install --force-reinstall otrbm), or pass " \
                "--model DIR (model_dir=...) pointing at a biv-me model folder"
        elif model_dir is None:
            where, fix = "named by $OTRBM_BIVME_MODEL", "point OTRBM_BIVME_MODEL at the biv-me model folder, or " \
                "unset it to use the files shipped with otrbm"
        else:
            where, fix = "given", "pass --model DIR (model_dir=...) pointing at the biv-me model folder, or leave " \
                "it out to use the files shipped with otrbm"
        raise MeshFormatError(
            problem(f"biv-me model files not found in {d} (the folder {where})", count=len(missing),
                    example=missing[0], fix=fix)
        )
    try:
        mat = scipy.io.loadmat(d / _MODEL_FILES[0])
    except Exception as exc:  # scipy raises several types for bad .mat files
        raise MeshFormatError(f"cannot read {d / _MODEL_FILES[0]}: {exc}. Fix: use the biv-me MATLAB v5 file") from None
    if "S" not in mat or not sp.issparse(mat["S"]) or mat["S"].shape != (N_SURFACE, N_CONTROL):
        raise MeshFormatError(
            f"{d / _MODEL_FILES[0]} has no sparse {N_SURFACE}×{N_CONTROL} variable 'S'. "
            "Fix: use the biv-me subdivision_matrix_sparse.mat"
        )
    S = sp.csr_matrix(mat["S"], dtype=np.float64)
    try:
        tri = np.loadtxt(d / _MODEL_FILES[1], dtype=np.int64, ndmin=2) - 1
        mats = np.loadtxt(d / _MODEL_FILES[2], dtype=str, delimiter="\t", ndmin=2)
    except ValueError as exc:
        raise MeshFormatError(f"cannot parse the biv-me model files in {d}: {exc}") from None
    if tri.shape[1] != 3 or tri.min() < 0 or tri.max() >= N_SURFACE:
        raise MeshFormatError(f"{d / _MODEL_FILES[1]} must hold 1-based triangles into {N_SURFACE} points")
    if len(mats) != len(tri) or mats.shape[1] != 2:
        raise MeshFormatError(
            f"{d / _MODEL_FILES[2]} has {len(mats)} rows for {len(tri)} triangles. "
            "Fix: one 'index<TAB>NAME' line per triangle"
        )
    names = np.char.strip(mats[np.argsort(mats[:, 0].astype(np.int64), kind="stable"), 1])
    unknown = sorted(set(names.tolist()) - set(BIVME_REGIONS))
    if unknown:
        raise MeshFormatError(
            problem(f"unknown biv-me region names in {d / _MODEL_FILES[2]}", count=len(unknown),
                    example=unknown[0], fix=f"use the names {', '.join(BIVME_REGIONS)}")
        )
    uniq, inv = np.unique(names, return_inverse=True)
    region = np.array([BIVME_REGIONS.index(n) for n in uniq], dtype=np.int32)[inv.reshape(-1)]
    return BivmeModel(S=S, triangles=tri, region=region, directory=d)


# --------------------------------------------------------------------------- control points
def _parse_points(path: Path) -> tuple[np.ndarray, int | None]:
    """(n, 3) coordinates from whitespace text or a CSV with header x,y,z[,Frame]; plus the frame."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MeshFormatError(f"cannot read control-point file {path}: {exc}") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise MeshFormatError(f"control-point file {path} is empty. Fix: give 388 rows of x y z")
    delim = "," if "," in lines[0] else None
    first = [c.strip().lower() for c in (lines[0].split(delim))]
    header = None
    try:
        [float(c) for c in first]
    except ValueError:
        header, lines = first, lines[1:]
    cols = [0, 1, 2]
    frame_col = None
    if header is not None:
        if not {"x", "y", "z"} <= set(header):
            raise MeshFormatError(
                f"control-point file {path}: header {header} has no x,y,z columns. "
                "Fix: use a CSV with header x,y,z[,Frame] or a headerless 3-column file"
            )
        cols = [header.index(c) for c in ("x", "y", "z")]
        frame_col = header.index("frame") if "frame" in header else None
    try:
        data = np.loadtxt(lines, delimiter=delim, ndmin=2, dtype=np.float64)
    except ValueError:
        for i, ln in enumerate(lines):  # error path only: find the offending line
            try:
                [float(c) for c in ln.split(delim)]
            except ValueError:
                raise MeshFormatError(
                    problem(f"control-point file {path} has non-numeric content",
                            example=f"data line {i + 1}: {ln.strip()[:60]!r}",
                            fix="give numbers only (x y z per line, or CSV x,y,z,Frame)")
                ) from None
        raise MeshFormatError(f"control-point file {path}: rows have different numbers of columns. "
                              "Fix: give x y z on every line") from None
    if data.shape[1] <= max(cols + [frame_col or 0]):
        raise MeshFormatError(
            f"control-point file {path} has {data.shape[1]} column(s). Fix: give at least x, y, z per row"
        )
    frame = None
    if frame_col is not None:
        frames = np.unique(data[:, frame_col])
        if len(frames) > 1:
            raise MeshFormatError(
                problem(f"control-point file {path} holds several frames", count=len(frames),
                        example=f"frames {frames[:5].astype(int).tolist()}", fix="give one frame per file")
            )
        frame = int(frames[0])
    xyz = data[:, cols]
    if not np.isfinite(xyz).all():
        raise MeshFormatError(
            problem(f"control-point file {path} has non-finite values",
                    count=int((~np.isfinite(xyz)).any(axis=1).sum()),
                    fix="replace NaN/inf coordinates")
        )
    return xyz, frame


def detect_units(points: np.ndarray) -> tuple[str, str]:
    """Guess "mm" or "cm" from the bounding-box diagonal ``D`` of a heart shape.

    Hearts are 80-250 mm across: ``D`` in [30, 600] means mm, ``D`` in [3, 30) means
    cm. Anything else is refused (MeshFormatError) and the caller must say.
    Returns ``(units, reason)``.
    """
    diag = float(np.linalg.norm(np.ptp(points, axis=0)))
    if 30.0 <= diag <= 600.0:
        return "mm", f"bounding-box diagonal {diag:.3g} looks like millimetres"
    if 3.0 <= diag < 30.0:
        return "cm", f"bounding-box diagonal {diag:.3g} looks like centimetres"
    raise MeshFormatError(
        problem(f"cannot tell the units of a shape with bounding-box diagonal {diag:.3g}",
                fix="pass --units mm or --units cm (units='mm'/'cm')")
    )


def read_control_points(
    path: str | os.PathLike, units: str = "auto", surface_points: bool = False
) -> tuple[np.ndarray, BivmeInfo]:
    """Read a biv-me control-point file (or 5810 surface points); return ``(points in mm, info)``.

    Formats: whitespace-separated ``x y z`` rows (the template ``model.txt``) or CSV
    with a header containing ``x,y,z`` (and optionally ``Frame``, as in the fits).
    ``units`` is "auto", "mm" or "cm"; what was assumed is in ``info.units``.
    """
    if units not in UNITS:
        raise MeshFormatError(f"unknown units {units!r}. Fix: use one of {', '.join(UNITS)}")
    path = Path(path)
    if not path.is_file():
        raise MeshFormatError(f"control-point file {path} does not exist")
    xyz, frame = _parse_points(path)
    want = N_SURFACE if surface_points else N_CONTROL
    if xyz.shape[0] != want:
        hint = ""
        if not surface_points and xyz.shape[0] == N_SURFACE:
            hint = "; these look like surface points: pass --surface-points"
        elif surface_points and xyz.shape[0] == N_CONTROL:
            hint = "; these look like control points: drop --surface-points"
        raise MeshFormatError(
            problem(
                f"control-point file {path} has {xyz.shape[0]}×3 values, expected {want}×3 "
                f"({'surface points' if surface_points else 'control points'}){hint}",
                fix=f"give the {N_CONTROL} control points of a biv-me fit (or {N_SURFACE} surface points "
                "with --surface-points)",
            )
        )
    if units == "auto":
        used, how = detect_units(xyz)
    else:
        used, how = units, "given"
    info = BivmeInfo(
        source=str(path),
        kind="surface points" if surface_points else "control points",
        units=used,
        units_how=how,
        scale=_SCALE[used],
        frame=frame,
    )
    return xyz * _SCALE[used], info


def bivme_surface(points: np.ndarray, model: BivmeModel, surface_points: bool = False) -> np.ndarray:
    """The 5810 surface points ``X = S @ C`` (mm) of control points ``C`` (388, 3) (or ``points`` itself)."""
    c = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if surface_points:
        if len(c) != N_SURFACE:
            raise MeshFormatError(f"expected {N_SURFACE} surface points, got {len(c)}")
        return c.copy()
    if len(c) != model.S.shape[1]:
        raise MeshFormatError(f"expected {model.S.shape[1]} control points, got {len(c)}")
    return np.asarray(model.S @ c)


# --------------------------------------------------------------------------- volumes
def cavity_volumes(surface: np.ndarray, model: BivmeModel) -> dict[str, float]:
    """``{"lv": mm³, "rv": mm³}``: volumes of the cavities closed by the valve caps.

    LV: LV endocardium + mitral + aortic caps; RV: septum + free wall + tricuspid +
    pulmonary caps. Each surface is oriented outwards and integrated with the
    divergence theorem. ``surface`` is the (5810, 3) surface in mm.
    """
    x = np.asarray(surface, dtype=np.float64)
    out = {}
    for name, regions in CAVITY_REGIONS.items():
        tri = orient_surface(x, model.triangles[model.mask(*regions)], check_intersections=False)
        out[name] = surface_volume(x, tri)
    return out


def wall_enclosed_volume(surface: np.ndarray, model: BivmeModel) -> float:
    """Volume (mm³) enclosed by the oriented wall (endo + epi + valve rims) = myocardial volume."""
    x = np.asarray(surface, dtype=np.float64)
    tri, _ = model.wall()
    return surface_volume(x, orient_surface(x, tri, check_intersections=False))


# --------------------------------------------------------------------------- meshing
def mesh_bivme_surface(surface: np.ndarray, model: BivmeModel, size: float = 1.0, threads: int = 1,
                       min_across: float = MIN_ACROSS, notes: list[str] | None = None) -> Mesh:
    """Tetrahedral mesh of the wall of a (5810, 3) biv-me surface (mm), labelled with canonical tags.

    Boundary faces get ``lv_endo``, ``rv_endo``, ``epi``, ``mv``, ``av``, ``tv``, ``pv``
    (see the module table); ``face_data["bivme_region"]`` keeps the biv-me region code
    (index into :data:`BIVME_REGIONS`); ``lv_apex``/``rv_apex`` point sets come from
    :func:`otrbm.meshing.landmarks.add_apices`. gmsh retries, if any, are appended to ``notes``.
    """
    tri, region = model.wall()
    return mesh_labelled_surface(
        surface, tri, region, {BIVME_REGIONS.index(r): t for r, t in REGION_TAGS.items()}, size,
        code_names=dict(enumerate(BIVME_REGIONS)), face_data_name="bivme_region", threads=threads,
        min_across=min_across, notes=notes,
    )


def import_bivme(
    path: str | os.PathLike,
    model_dir: str | os.PathLike | None = None,
    size: float = 1.0,
    units: str = "auto",
    surface_points: bool = False,
    threads: int = 1,
    return_info: bool = False,
    min_across: float = MIN_ACROSS,
) -> Mesh | tuple[Mesh, BivmeInfo]:
    """Read a biv-me / UK Biobank atlas shape and return its labelled tetrahedral mesh (mm).

    ``path``: 388 control points (``model.txt`` style or fit CSV ``x,y,z,Frame``) or,
    with ``surface_points=True``, the 5810 surface points. ``size``: target edge
    length (mm). ``units``: "auto" (see :func:`detect_units`), "mm" or "cm". With
    ``return_info=True`` also returns a :class:`BivmeInfo` with the units assumed
    and the wall, cavity and myocardium volumes.
    """
    model = load_bivme_model(model_dir)
    pts, info = read_control_points(path, units=units, surface_points=surface_points)
    x = bivme_surface(pts, model, surface_points=surface_points)
    info.wall_volume = wall_enclosed_volume(x, model)
    # biv-me is an atlas of human hearts; checked before meshing, where a 1000-fold heart would take gmsh hours
    unit = likely_unit(info.wall_volume, info.wall_volume / info.scale**3, _SCALE, lowest_ml=HUMAN_MIN_ML)
    if unit is not None:
        raise MeshFormatError(
            f"the shape's wall encloses {info.wall_volume / 1e3:.3g} mL ({info.units_line()}), not a heart's "
            f"myocardium (a human heart: {HUMAN_MIN_ML:g}-{MAX_VOLUME_ML:g} mL); the points look like {unit}. "
            f"Fix: pass --units {unit} (units='{unit}')")
    mesh = mesh_bivme_surface(x, model, size=size, threads=threads, min_across=min_across, notes=info.notes)
    if not return_info:
        return mesh
    cav = cavity_volumes(x, model)
    info.size = float(size)
    info.lv_cavity, info.rv_cavity = cav["lv"], cav["rv"]
    info.myocardium_volume = mesh.volume()
    info.n_points, info.n_tets = mesh.n_points, mesh.n_tets
    return mesh, info
