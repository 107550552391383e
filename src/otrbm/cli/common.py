"""Helpers shared by CLI commands: common options, inputs (files or built-in shapes, label maps), tags.

Everything here imports only the standard library at module level, so that ``otrbm --help``
and ``otrbm COMMAND --help`` start fast; the heavy modules (numpy, the readers, ...) are
imported inside the functions that need them. Outputs: :mod:`otrbm.cli.outputs` (re-exported here).
"""

from __future__ import annotations

import argparse
import os
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import MeshFormatError, ParameterError

BUILTIN_HELP = "builtin:heart (idealised biventricle), builtin:shell (ellipsoidal LV shell), builtin:box"
BUILTINS = ("heart", "shell", "box")

#: the tags the OT-RBM needs (a light copy of :data:`otrbm.mesh.tags.FIBER_TAGS`; a test checks they match)
FIBER_TAG_NAMES: tuple[str, ...] = ("lv_endo", "rv_endo", "epi", "mv", "av", "tv", "pv", "lv_apex", "rv_apex")
#: the fibre methods (a light copy of the keys of :data:`otrbm.rules.methods.METHODS`; a test checks they match)
METHOD_NAMES: tuple[str, ...] = ("otrbm", "bayer", "streeter")

#: what the size of the mesh being worked on is, for the out-of-memory message of :mod:`otrbm.cli.main`
CONTEXT: dict[str, Any] = {}


# ------------------------------------------------------------------ options
def add_common(p: argparse.ArgumentParser) -> None:
    """Options every command has: ``--quiet`` and ``--progress`` (read by :class:`otrbm.cli.progress.Reporter`)."""
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but results and errors")
    p.add_argument("--progress", choices=["always", "auto", "never"], default="auto",
                   help="status and progress on stderr: 'auto' on a terminal only (default), 'always' also "
                   "when stderr is a file or pipe (log lines with elapsed time and ETA every few seconds), "
                   "'never'; --quiet silences them")


def add_mesh_input(p: argparse.ArgumentParser, name: str = "mesh") -> None:
    """Positional mesh argument plus --labels / --surface options."""
    p.add_argument(name, help=f"mesh file (.vtu, .vtk, .msh, openCARP .pts/.elem) or a built-in: {BUILTIN_HELP}")
    p.add_argument(
        "--labels",
        metavar="SPEC",
        help="map the file's tags to otrbm names: 'lv_endo=1,rv_endo=3+4,epi=EPI' or a TOML file "
        "with a [labels] table (numbers or names; '+' merges several)",
    )
    p.add_argument("--surface", metavar="FILE", help="separate surface file carrying the boundary tags")


def echo(value: Any) -> str:
    """``repr(value)`` cut for messages (see :func:`otrbm.config.echo`)."""
    from ..config import echo as _echo

    return _echo(value)


# ------------------------------------------------------------------- numbers
def check_number(option: str, value: float | None, lo: float | None = None, hi: float | None = None,
                 unit: str = "", lo_open: bool = False, integer: bool = False) -> None:
    """Raise :class:`ParameterError` unless ``value`` (when given) is finite and in range."""
    import math

    if value is None:
        return
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if ok and integer:
        ok = float(value).is_integer()
    if not ok:
        left = "(" if lo_open else "["
        bounds = (f"in {left}{lo:g}, {hi:g}]" if lo is not None and hi is not None else
                  f"{'>' if lo_open else '≥'} {lo:g}" if lo is not None else f"≤ {hi:g}")
        what = "an integer" if integer else "a number"
        raise ParameterError(f"{option} {echo(value)} is out of range. Fix: give {what} {bounds}"
                             + (f" ({unit})" if unit else ""))


# -------------------------------------------------------------------- inputs
def is_builtin(spec: str | None) -> bool:
    """True for ``builtin:NAME``."""
    return isinstance(spec, str) and spec.startswith("builtin:")


def builtin_mesh(spec: str):
    """Generate a built-in mesh from ``builtin:NAME``."""
    name = spec.split(":", 1)[1]
    if name == "shell":
        from ..meshing.shapes import ellipsoidal_shell

        return ellipsoidal_shell()
    if name == "box":
        from ..meshing.shapes import box

        return box(8, 10.0)
    if name == "heart":
        from ..meshing.heart import generate_heart

        return generate_heart()
    raise MeshFormatError(f"unknown built-in mesh {echo(spec)}. Fix: use one of {BUILTIN_HELP}")


def check_input(spec: str | os.PathLike | None, what: str = "input file") -> None:
    """Refuse, with the reason and a fix, an input that is a folder, missing or unreadable (built-ins pass)."""
    if spec is None or is_builtin(spec):
        if is_builtin(spec) and str(spec).split(":", 1)[1] not in BUILTINS:
            raise MeshFormatError(f"unknown built-in mesh {echo(str(spec))}. Fix: use one of {BUILTIN_HELP}")
        return
    path = Path(spec)
    name = shown(path)
    try:
        if path.is_dir():
            meshy = "mesh" in what or what in ("input", "surface file")
            example = f" (e.g. {shown(path / 'mesh.vtu')})" if meshy else ""
            raise MeshFormatError(f"{what} {name} is a folder, not a file. Fix: give a file inside it{example}")
        if not path.exists() and path.suffix == "" and path.with_name(path.name + ".pts").is_file():
            path = path.with_name(path.name + ".pts")  # an openCARP base name
        if not path.exists():
            if os.path.islink(path):
                raise MeshFormatError(f"{what} {name}: a symbolic link to nothing (broken, or a loop of links). "
                                      "Fix: point the link at the file, or give the file itself")
            raise MeshFormatError(f"{what} {name}: file not found. Fix: check the path")
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode):  # reading a pipe or a device would block or never end
            kind = "a pipe" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "a device"
            raise MeshFormatError(f"{what} {name} is {kind}, not a file. Fix: save the data to a file and give "
                                  "that")
    except OSError as exc:  # ENAMETOOLONG, ELOOP, ...
        raise MeshFormatError(f"{what} {name}: cannot be opened ({os.strerror(exc.errno or 0).lower()}). "
                              "Fix: check the path") from None
    try:
        os.fspath(path).encode("utf-8")
    except UnicodeEncodeError:  # bytes that are not UTF-8 (surrogate escapes): the C readers cannot open it
        raise MeshFormatError(f"{what} {name}: the file name is not valid UTF-8, which the mesh readers cannot "
                              "open. Fix: rename the file (e.g. mv -- <it> heart.vtu)") from None
    if not os.access(path, os.R_OK):
        raise MeshFormatError(f"{what} {name}: permission denied (the file is not readable). Fix: check its "
                              f"permissions (e.g. chmod u+r {name}), or copy it somewhere you may read it")


def label_spec_file(labels: str | None) -> str | None:
    """The TOML file of a ``--labels`` spec, if it names one."""
    return labels if isinstance(labels, str) and labels.strip().endswith(".toml") else None


def load_mesh(spec: str, labels: str | None = None, surface: str | None = None, units: str | None = None):
    """Read a mesh file (or generate ``builtin:NAME``) and apply a label mapping (see :func:`relabel`)."""
    check_input(spec, "mesh")
    check_input(surface, "surface file")
    check_input(label_spec_file(labels), "label file")
    if is_builtin(spec):
        if surface:
            raise ParameterError("--surface applies to mesh files, not to built-in meshes. Fix: drop --surface")
        mesh = builtin_mesh(spec)
    else:
        from ..io import read_mesh

        mesh = read_mesh(spec, surface=surface, units=units)
    note_mesh(mesh)
    return relabel(mesh, labels)


def note_mesh(mesh) -> None:
    """Remember the size of the mesh being worked on (for the out-of-memory message)."""
    CONTEXT["mesh"] = (int(mesh.n_points), int(mesh.n_tets))


def write_imported(mesh, output: str, reporter, summary: Iterable[str], quiet: bool) -> int:
    """The end of every importer (import-bivme, segment-to-mesh, import-fourchamber): warn for a mirror image and
    for holes through the wall, write ``mesh`` to ``output`` all or nothing, print the ``summary`` lines; returns
    exit code 0."""
    from ..mesh.plausibility import handedness_finding
    from ..mesh.wall_holes import wall_hole_finding
    from .outputs import OutputSet

    note_mesh(mesh)
    for finding in (handedness_finding(mesh), wall_hole_finding(mesh)):
        if finding is not None:
            reporter.warn(finding[3])
    with reporter.step(f"writing {output}"), OutputSet() as outs:
        outs.add_mesh(mesh, output)  # all or nothing: no file is left behind on failure
        outs.publish()
    if not quiet:
        for line in summary:
            print(line)
        print(f"wrote {output}")
    return 0


def relabel(mesh, labels: str | None):
    """``mesh`` with the ``--labels`` mapping applied (:meth:`otrbm.mesh.Mesh.relabel` checks it: a target
    given twice, a source sent to two targets, a missing or empty source are refused, listing the tags present)."""
    if labels is None or (isinstance(labels, str) and not labels.strip()):
        return mesh
    from ..mesh.tags import parse_label_map

    return mesh.relabel(parse_label_map(labels))


#: median edge lengths (mm) an EP mesh can have: outside, the coordinates are not in mm
EP_EDGE_MM = (0.01, 50.0)


def require_mm(mesh) -> None:
    """Raise :class:`MeshError` when the mesh's edges are implausible in mm (EP speeds and radii are in mm).

    Judged by the median edge length (:data:`EP_EDGE_MM`), so that small tissue slabs pass; the likely unit
    is named from the volume (:func:`otrbm.mesh.plausibility.likely_unit`).
    """
    import numpy as np

    from ..errors import MeshError
    from ..mesh.plausibility import likely_unit

    edge = float(np.median(mesh.edge_lengths()))
    if EP_EDGE_MM[0] <= edge <= EP_EDGE_MM[1]:
        return
    unit = likely_unit(mesh.volume()) or ("m" if edge < EP_EDGE_MM[0] else "um")
    raise MeshError(f"the median edge is {edge:.3g} mm if the coordinates are in mm (the myocardium "
                    f"{mesh.volume() / 1e3:.3g} mL): they look like {unit}. Conduction velocities (m/s = mm/ms), "
                    "stimulus radii and the time step's stability are in mm, so the simulation would be "
                    f"meaningless. Fix: convert the mesh to mm, `otrbm convert IN heart.vtu --units {unit}`")


def add_backend(p: argparse.ArgumentParser, solves: str) -> None:
    """The ``--backend scipy|petsc`` option of a command whose ``solves`` can run in PETSc over MPI ranks."""
    p.add_argument("--backend", choices=["scipy", "petsc"], default="scipy",
                   help=f"linear algebra of {solves}: scipy (serial, default) or petsc (CG + AMG in PETSc; run "
                   f"under `mpirun -n N otrbm {p.prog.split()[-1]} ...` to partition the matrices over N ranks; "
                   "needs petsc4py, see docs/petsc.md)")


def with_backend(args, command: str, work) -> int:
    """``work()`` on the backend of ``args.backend``: with ``petsc`` rank 0 works inside a PETSc session and the
    other ranks serve its solves (they return 0). Under ``mpirun`` a serial backend is refused: every rank would
    do the whole run and write the same files."""
    ranks = int(os.environ.get("OMPI_COMM_WORLD_SIZE") or os.environ.get("PMI_SIZE") or 1)  # Open MPI, MPICH
    if ranks > 1 and args.backend != "petsc":
        raise ParameterError(f"otrbm {command} runs on {ranks} MPI ranks, but --backend {args.backend} is serial: "
                             "every rank would do the whole work and write the same files. Fix: add --backend "
                             "petsc, or run it without mpirun")
    if args.backend != "petsc":
        return work()
    from ..fields.petsc_backend import session

    with session() as root:
        return work() if root else 0


#: what numba's engines gain over the numpy ones (``benchmarks/results/ep.md``, 81 k nodes: eikonal solve 4.5x,
#: monodomain time loop 2.2x)
NUMBA_GAIN = {"eikonal": "about 4x", "monodomain": "about 2x"}


def note_numpy_engine(reporter, models: Iterable[str]) -> None:
    """Tell the user (unless ``--quiet``) when numba is missing, so that ``models`` (``eikonal``, ``monodomain``) run
    on their numpy engines, and what installing it gains."""
    from ..simulate.eikonal import numba_available

    if numba_available():
        return
    gains = " and ".join(f"the {m} {NUMBA_GAIN[m]}" for m in dict.fromkeys(models))
    reporter.note(f"numba is not installed, so the numpy engine runs: pip install 'otrbm[fast]' makes {gains} "
                  "faster, with the same activation times (within 1e-6 ms)")


def require_tags(mesh, names: Iterable[str], why: str = "") -> None:
    """Raise :class:`LabelError` naming every tag of ``names`` that is missing or empty (:meth:`Mesh.require`)."""
    mesh.require(*names, why=why)


from .outputs import (  # noqa: E402 - re-exported: the commands import their output helpers from here
    CARP_FILES as CARP_FILES,
)
from .outputs import Output as Output  # noqa: E402
from .outputs import OutputSet as OutputSet  # noqa: E402
from .outputs import check_outputs as check_outputs  # noqa: E402
from .outputs import check_tag_names as check_tag_names  # noqa: E402
from .outputs import output as output  # noqa: E402
from .outputs import plain as plain  # noqa: E402
from .outputs import shown as shown  # noqa: E402
from .outputs import write_json as write_json  # noqa: E402
