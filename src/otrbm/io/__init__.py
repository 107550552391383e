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

Every writer goes through :mod:`otrbm.io.atomic`: a failed write leaves no file.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ..errors import MeshFormatError
from ..mesh.core import Mesh
from .interop import LabelSpec, apply_labels, from_meshio, from_pyvista, to_meshio, to_pyvista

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
        from .vtk import add_surfaces

        add_surfaces(mesh, surface, units if units is not None or fmt != "carp" else "um")
    return apply_labels(mesh, labels)


def write_mesh(mesh: Mesh, path: PathLike, format: str | None = None, units: str | None = None) -> None:
    """Write ``mesh`` (format from the extension unless ``format`` is one of :data:`FORMATS`).

    ``units`` is the length unit of the written coordinates (openCARP: ``"um"`` by
    default; other formats are written in mm unless told otherwise).
    """
    fmt = format or detect_format(path, reading=False)
    if fmt not in FORMATS:
        raise MeshFormatError(f"unknown format {fmt!r}. Fix: use one of {sorted(FORMATS)}")
    if fmt == "carp":
        from .carp import write_carp

        return write_carp(mesh, path, units=units)
    if units not in (None, "mm"):
        from .interop import unit_factor

        mesh = mesh.copy()
        mesh.points = mesh.points / unit_factor(units)
    if fmt in ("vtu", "vtk"):
        from .vtk import write_vtk

        target = Path(path)
        if target.suffix.lower() != f".{fmt}":
            raise MeshFormatError(f"{target}: format {fmt!r} needs the extension .{fmt}")
        return write_vtk(mesh, target)
    from .gmsh import write_msh

    return write_msh(mesh, path)


__all__ = [
    "FORMATS",
    "detect_format",
    "from_meshio",
    "from_pyvista",
    "read_mesh",
    "to_meshio",
    "to_pyvista",
    "write_mesh",
]
