"""Reading and writing labelled meshes: VTU/VTK, Gmsh .msh v4, openCARP, and meshio/pyvista objects.

``read_mesh(path, labels=None)`` and ``write_mesh(mesh, path)`` dispatch on the file
extension. ``labels`` maps the file's own tag numbers or names onto canonical
names (see :func:`otrbm.mesh.tags.parse_label_map`).

=============  =====================================  ==========================================
format         extensions                             module
=============  =====================================  ==========================================
VTK XML        ``.vtu``                               :mod:`otrbm.io.vtk`
VTK legacy     ``.vtk``                               :mod:`otrbm.io.vtk`
Gmsh           ``.msh`` (written as MSH 4.1 binary)   :mod:`otrbm.io.gmsh`
openCARP       ``.pts`` / ``.elem`` / ``.carp`` /     :mod:`otrbm.io.carp`
               the base name without extension
=============  =====================================  ==========================================

Every writer goes through :mod:`otrbm.io.atomic`: a failed write leaves no file
(not even a temporary one), a write error (disk full, permission denied, ...) is
a :class:`~otrbm.io.atomic.WriteError` (a :class:`~otrbm.errors.MeshFormatError`
and an :class:`OSError`) naming the file, the reason and a fix, and what was
written is read back before it replaces the target. Run
:func:`check_output_path` before a long computation to refuse an output path
that cannot be written. The on-file layout (``cell_kind``, numeric field data,
NaN / -1 on the cells where an array does not apply) is described in
``docs/formats.md``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ..errors import MeshFormatError
from ..mesh.core import Mesh
from .atomic import WriteError, check_output_dir
from .interop import (
    LabelSpec,
    apply_labels,
    from_meshio,
    from_pyvista,
    to_meshio,
    to_pyvista,
)

PathLike = str | os.PathLike

#: format name -> extensions it is recognised by
FORMATS: dict[str, tuple[str, ...]] = {
    "vtu": (".vtu",),
    "vtk": (".vtk",),
    "msh": (".msh",),
    "carp": (".pts", ".elem", ".carp"),
}

SUPPORTED = ".vtu, .vtk, .msh (Gmsh), openCARP .pts/.elem (or .carp, or the base name)"


def detect_format(path: PathLike, reading: bool = True) -> str:
    """Format name (a key of :data:`FORMATS`) of ``path`` from its extension.

    A path without a known extension is openCARP when ``<path>.pts`` exists (reading)
    or has no extension at all (writing).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    for name, suffixes in FORMATS.items():
        if suffix in suffixes:
            return name
    if reading and path.with_name(path.name + ".pts").is_file():
        return "carp"
    if not reading and suffix == "":
        return "carp"
    hint = ""
    if suffix in (".vtp", ".stl"):
        hint = f" ({suffix} is a surface format: pass it as surface=/--surface next to a volume mesh)"
    raise MeshFormatError(
        f"{path}: unknown mesh format {suffix or '(no extension)'!r}{hint}. Fix: use one of {SUPPORTED}"
    )


def check_output_path(
    path: PathLike, kinds: Sequence[str] | str | None = None, create_dirs: bool = True
) -> str:
    """Check, before any work, that ``path`` can be written; return its kind (format name or extension).

    ``kinds``: what the caller writes there: format names of :data:`FORMATS`
    (``"vtu"``, ``"carp"``, ...) and/or extensions (``".csv"``, ``".json"``);
    default: any mesh format. Raises :class:`~otrbm.errors.MeshFormatError` when
    the extension is unknown or not one of ``kinds``, and
    :class:`~otrbm.io.atomic.WriteError` when ``path`` is an existing folder, its
    folder is not writable, or (``create_dirs=False``) does not exist. With
    ``create_dirs`` (the default, as the writers create missing folders) a missing
    folder is fine when it can be created. Nothing is created.
    """
    path = Path(path)
    wanted = [kinds] if isinstance(kinds, str) else list(kinds or FORMATS)
    formats = [k for k in wanted if k in FORMATS]
    extensions = [k.lower() for k in wanted if k not in FORMATS]
    bad = [k for k in extensions if not k.startswith(".")]
    if bad:
        raise ValueError(f"check_output_path: unknown kind(s) {bad}; use {sorted(FORMATS)} or extensions like '.csv'")
    if path.is_dir():
        check_output_dir(path)  # raises: a folder
    suffix = path.suffix.lower()
    if suffix in extensions:
        kind = suffix
    else:
        allowed = [s for f in formats for s in (FORMATS[f] if f != "carp" else (*FORMATS[f], "(no extension)"))]
        allowed += extensions
        try:
            kind = detect_format(path, reading=False)
        except MeshFormatError:
            if not formats:
                raise MeshFormatError(
                    f"{path}: unsupported output extension {suffix or '(no extension)'!r}. "
                    f"Fix: use one of {', '.join(allowed)}"
                ) from None
            raise
        if kind not in formats:
            raise MeshFormatError(
                f"{path}: cannot write {suffix or '(no extension)'!r} here. Fix: use one of {', '.join(allowed)}"
            )
    if kind == "carp":
        from .carp import carp_base

        base = carp_base(path)
        check_output_dir(base.with_name(base.name + ".pts"), create=create_dirs)
    else:
        check_output_dir(path, create=create_dirs)
    return kind


def read_mesh(
    path: PathLike,
    labels: LabelSpec = None,
    surface: PathLike | Sequence[PathLike] | None = None,
    units: str | None = None,
) -> Mesh:
    """Read a labelled tetrahedral mesh.

    ``labels``: label spec mapping the file's tags to canonical names (string,
    TOML path or dict). ``surface``: separate surface file(s) with tagged
    triangles (any format). ``units``: length unit of the file's coordinates,
    ``"mm"`` or ``"um"`` (default: ``"um"`` for openCARP, ``"mm"`` otherwise);
    the returned mesh is in mm.
    """
    path = Path(path)
    fmt = detect_format(path)
    if fmt != "carp" and not path.is_file():
        raise MeshFormatError(f"{path}: file not found. Fix: check the path")
    if fmt in ("vtu", "vtk"):
        from .vtk import read_vtk

        return read_vtk(path, labels=labels, surface=surface, units=units)
    if fmt == "msh":
        from .gmsh import read_msh

        mesh = read_msh(path, units=units)
    else:
        from .carp import read_carp

        mesh = read_carp(path, units=units)
    if surface is not None:
        from .surface_tags import add_surfaces

        add_surfaces(mesh, surface, units if units is not None or fmt != "carp" else "um")
    return apply_labels(mesh, labels)


def write_mesh(mesh: Mesh, path: PathLike, format: str | None = None, units: str | None = None,
               regions=None, compression: str | None = None) -> None:
    """Write ``mesh`` (format from the extension unless ``format`` is one of :data:`FORMATS`).

    ``units`` is the length unit of the written coordinates (openCARP: ``"um"`` by
    default; other formats are written in mm unless told otherwise). ``regions``
    (openCARP only): the ``.elem`` region ids per region, a TOML file or dict
    (:func:`otrbm.io.carp.carp_regions`). ``compression`` (``.vtu`` only): ``"none"`` (the default),
    ``"zlib"`` (half the size, 2x slower) or ``"lz4"`` (6x faster; meshio cannot read it); ``None``:
    ``$OTRBM_VTU_COMPRESSION`` or ``"none"`` (:func:`otrbm.io.vtk.vtu_compression`).
    """
    fmt = format or detect_format(path, reading=False)
    if fmt not in FORMATS:
        raise MeshFormatError(f"unknown format {fmt!r}. Fix: use one of {sorted(FORMATS)}")
    if regions is not None and fmt != "carp":
        raise MeshFormatError(f"{path}: a region map applies to openCARP output (.elem regions), not to {fmt}. "
                              "Fix: drop it, or write openCARP files (.pts)")
    if Path(path).is_dir() or fmt != "carp":
        check_output_dir(path)  # a folder, or not writable: refuse before encoding anything
    if fmt == "carp":
        from .carp import write_carp

        return write_carp(mesh, path, units=units, regions=regions)
    if units not in (None, "mm"):
        from .units import unit_factor

        mesh = mesh.copy()
        mesh.points = mesh.points / unit_factor(units)
    if fmt in ("vtu", "vtk"):
        from .vtk import write_vtk

        target = Path(path)
        if target.suffix.lower() != f".{fmt}":
            raise MeshFormatError(f"{target}: format {fmt!r} needs the extension .{fmt}")
        return write_vtk(mesh, target, compression=compression)
    from .gmsh import write_msh

    return write_msh(mesh, path)


__all__ = [
    "FORMATS",
    "WriteError",
    "check_output_path",
    "detect_format",
    "from_meshio",
    "from_pyvista",
    "read_mesh",
    "to_meshio",
    "to_pyvista",
    "write_mesh",
]
