"""The catalogue of hostile inputs: one :class:`Row` per command line, with the exit code and message expected.

Each row runs in a fresh working directory (``tmp_path``) holding only the files the row
names (:attr:`Row.files`, copied from a 3 mm heart generated once per session, and what
:attr:`Row.setup` makes). ``test_catalogue.py`` checks, per row: the exit code, a
substring of the message, no Python traceback and no Python warning on stderr, and that
afterwards the directory holds exactly the files it held before plus :attr:`Row.outputs`
(none for a failure), with no temporary file anywhere and no input changed.

Run this file to rewrite ``README.md`` from the table (a test checks it is up to date)::

    python tests/hostile/catalogue.py
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

#: a 1 MB value (argv token ``{LONG}``)
LONG = "x" * 1_000_000
#: a 300-character file name (argv token ``{LONGNAME}``)
LONGNAME = "a" * 300
#: a file name that is not valid UTF-8 (the byte 0xff, as Python passes it: argv token ``{BADNAME}``)
BADNAME = "\udcff"

#: how a row is run
MODES = {
    "inproc": "in-process: otrbm.cli.main.main(argv)",
    "user": "as an unprivileged user (a subprocess when the tests run as root, else in-process)",
    "pipe": "subprocess whose stdout is closed before it writes (like `| head -0`)",
    "pipe-line": "subprocess whose stdout is closed after one line (like `| head -1`)",
    "sigterm": "subprocess sent SIGTERM once the time loop runs",
    "sigint": "subprocess sent SIGINT once the time loop runs",
    "concurrent": "two subprocesses writing the same output at the same time",
}


@dataclass(frozen=True)
class Row:
    """One hostile input: what is wrong (``input``), the command, and what must happen."""

    id: str
    input: str
    argv: tuple[str, ...]
    code: int | tuple[int, ...]
    message: str
    files: tuple[str, ...] = ()
    setup: tuple[tuple, ...] = ()
    outputs: tuple[str, ...] = ()
    mode: str = "inproc"
    fault: str | None = None
    max_seconds: float | None = None
    checks: tuple[str, ...] = field(default=())

    @property
    def codes(self) -> tuple[int, ...]:
        return self.code if isinstance(self.code, tuple) else (self.code,)


H = ("heart.vtu",)
F = ("fibers.vtu",)
HF = ("heart.vtu", "fibers.vtu")
EP = (("text", "ep.toml", "[tissue]\nD_l = 0.3\nD_t = 0.12\n"),)  # explicit conductivities: no calibration
EIK = ("simulate", "fibers.vtu", "--stimulus-tag", "lv_apex", "--model", "eikonal")
MS = ("simulate", "fibers.vtu", "--stimulus-tag", "lv_apex", "--params", "ep.toml")


def _ep(name: str, body: str) -> tuple[tuple, ...]:
    return (("text", name, body),)


ROWS: list[Row] = [
    # ------------------------------------------------------------------ outputs: the same file twice, = input
    Row("summary-is-output", "--summary and -o are the same file", ("fibers", "heart.vtu", "--summary", "out.vtu",
        "-o", "out.vtu"), 2, "--summary both write out.vtu", H),
    Row("table-is-output", "--table and -o are the same file", ("regions", "heart.vtu", "--table", "reg.vtu", "-o",
        "reg.vtu"), 2, "both write reg.vtu", H),
    Row("summary-is-output-spelled", "--summary is -o spelled another way", ("simulate", "fibers.vtu",
        "--stimulus-tag", "lv_apex", "--model", "eikonal", "-o", "a.json", "--summary", "./a.json"), 2,
        "both write", F),
    Row("fibers-output-is-input", "-o is the input mesh", ("fibers", "heart.vtu", "-o", "heart.vtu"), 2,
        "is also an input of this command", H),
    Row("convert-output-is-input", "output is the input, spelled differently", ("convert", "heart.vtu",
        "./heart.vtu"), 2, "is also an input", H),
    Row("check-fix-in-place", "check --fix -o the input", ("check", "heart.vtu", "--fix", "-o", "heart.vtu"), 2,
        "is also an input", H),
    Row("simulate-output-is-input", "simulate -o its own input", ("simulate", "fibers.vtu", "--stimulus-tag",
        "lv_apex", "-o", "fibers.vtu"), 2, "is also an input", F),
    Row("regions-output-is-input", "regions -o its own input", ("regions", "heart.vtu", "-o", "heart.vtu"), 2,
        "is also an input", H),
    Row("carp-output-is-input", "openCARP output base = openCARP input base", ("convert", "hc.pts", "hc.elem"), 2,
        "is also an input", setup=(("carp", "hc"),)),
    Row("symlink-output-is-input", "-o is a symbolic link to the input", ("convert", "heart.vtu", "link.vtu"), 2,
        "is also an input", H, (("symlink", "heart.vtu", "link.vtu"),)),
    Row("compare-writes-over-a", "compare -o DIR whose diff.vtu is mesh A", ("compare", "D/diff.vtu", "fibers.vtu",
        "-o", "D"), 2, "is also an input", F, (("mkdir", "D"), ("copy", "fibers.vtu", "D/diff.vtu"))),
    Row("params-is-summary", "--summary is the --params file", ("simulate", "fibers.vtu", "--stimulus-tag",
        "lv_apex", "--model", "eikonal", "-o", "a.vtu", "--params", "p.json", "--summary", "p.json"), 2,
        "is also an input", F, (("text", "p.json", "{}"),)),
    # ------------------------------------------------------------------ outputs: folders, files, devices
    Row("compare-o-file", "compare -o an existing file", ("compare", "fibers.vtu", "fibers.vtu", "-o", "f.txt"), 2,
        "exists and is a file, not a folder", F, (("text", "f.txt", "x"),)),
    Row("demo-o-file", "demo -o an existing file", ("demo", "-o", "f.txt"), 2, "exists and is a file", (),
        (("text", "f.txt", "x"),)),
    Row("snapshots-file", "simulate --snapshots an existing file", (*MS, "-o", "a.vtu", "--snapshots", "f.txt"), 2,
        "--snapshots f.txt: exists and is a file", F, (*EP, ("text", "f.txt", "x"))),
    Row("snapshots-every-0", "--snapshots DIR --every 0", (*MS, "-o", "a.vtu", "--snapshots", "S", "--every", "0"),
        2, "--every 0.0 is out of range", F, EP),
    Row("snapshots-every-nan", "--every nan", (*MS, "-o", "a.vtu", "--snapshots", "S", "--every", "nan"), 2,
        "--every nan is out of range", F, EP),
    Row("snapshots-every-negative", "--every -1", (*MS, "-o", "a.vtu", "--snapshots", "S", "--every=-1"), 2,
        "out of range", F, EP),
    Row("snapshots-eikonal", "--snapshots with the eikonal", (*EIK, "-o", "a.vtu", "--snapshots", "S"), 2,
        "--snapshots needs --model ms", F),
    Row("convert-o-dir", "output is an existing folder (no extension)", ("convert", "heart.vtu", "DIR"), 2,
        "is a folder, not a file", H, (("mkdir", "DIR"),)),
    Row("fibers-o-dir-carp", "-o an existing folder with --format carp", ("fibers", "heart.vtu", "-o", "DIR",
        "--format", "carp"), 2, "is a folder, not a file", H, (("mkdir", "DIR"),)),
    Row("generate-o-dir", "generate -o an existing folder", ("generate", "--size", "3", "-o", "DIR"), 2,
        "is a folder", (), (("mkdir", "DIR"),), max_seconds=5),
    Row("o-dev-full", "-o /dev/full (a device; no extension: openCARP)", ("convert", "builtin:box", "/dev/full"), 2,
        "/dev/full is a device, not a file", checks=("dev-clean",)),
    Row("o-dev-null", "-o /dev/null", ("convert", "builtin:box", "/dev/null"), 2, "is a device", checks=("dev-clean",)),
    Row("summary-dev-full", "--summary /dev/full", ("fibers", "heart.vtu", "-o", "out.vtu", "--summary",
        "/dev/full"), 2, "--summary /dev/full is a device", H),
    Row("o-fifo", "-o a named pipe", ("convert", "heart.vtu", "pipe.vtu"), 2, "is a pipe, not a file", H,
        (("fifo", "pipe.vtu"),)),
    Row("o-unknown-ext", "-o with an unknown extension", ("fibers", "heart.vtu", "-o", "out.xyz"), 2,
        "unknown mesh format '.xyz'", H),
    Row("generate-o-unknown-ext", "generate -o .xyz: refused before meshing", ("generate", "--size", "3", "-o",
        "g.xyz"), 2, "unknown mesh format", max_seconds=5),
    Row("summary-not-json", "--summary with a .txt name", ("fibers", "heart.vtu", "-o", "out.vtu", "--summary",
        "s.txt"), 2, "--summary s.txt: unsupported output extension '.txt'. Fix: use one of .json", H),
    Row("table-not-csv", "--table with a .txt name", ("regions", "heart.vtu", "-o", "r.vtu", "--table", "t.txt"), 2,
        "use one of .csv", H),
    Row("regions-o-carp", "regions -o an openCARP name", ("regions", "heart.vtu", "-o", "r.pts"), 2,
        "cannot write '.pts' here", H),
    Row("o-under-a-file", "-o inside a path whose folder is a file", ("convert", "heart.vtu", "f.txt/sub/o.vtu"), 2,
        "is a file, not a folder", H, (("text", "f.txt", "x"),)),
    Row("o-name-too-long", "a 300-character output name", ("convert", "heart.vtu", "{LONGNAME}.vtu"), 2,
        "characters is too long", H),
    Row("input-name-too-long", "a 300-character input name", ("info", "{LONGNAME}.vtu"), 2, "file name too long"),
    Row("o-unwritable-folder", "-o in a read-only folder", ("convert", "heart.vtu", "ro/out.vtu"), 2,
        "is not writable", H, (("mkdir", "ro"), ("chmod", "ro", 0o555)), mode="user"),
    Row("generate-o-unwritable", "generate -o in a read-only folder: refused before meshing", ("generate", "--size",
        "3", "-o", "ro/g.vtu"), 2, "is not writable", (), (("mkdir", "ro"), ("chmod", "ro", 0o555)), mode="user"),
    Row("compare-o-unwritable", "compare -o a folder that cannot be created", ("compare", "fibers.vtu",
        "fibers.vtu", "-o", "ro/diff"), 2, "cannot be created", F, (("mkdir", "ro"), ("chmod", "ro", 0o555)),
        mode="user"),
    # ------------------------------------------------------------------ all or nothing
    Row("summary-disk-full", "the disk fills while --summary is written (after the mesh)", ("fibers", "heart.vtu",
        "-o", "out.vtu", "--summary", "s.json"), 2, "no space left on device", H, fault="enospc-json"),
    Row("carp-disk-full", "the disk fills while the openCARP files are written", ("fibers", "heart.vtu", "-o",
        "out.vtu", "--format", "carp"), 2, "no space left on device", H, fault="enospc-carp"),
    Row("simulate-summary-disk-full", "the disk fills while simulate --summary is written (with snapshots)",
        (*MS, "--t-end", "3", "-o", "a.vtu", "--snapshots", "S", "--summary", "s.json"), 2,
        "no space left on device", F, EP, fault="enospc-json"),
    Row("summary-new-folders", "--summary in folders that do not exist yet (created)", ("fibers", "heart.vtu", "-o",
        "out.vtu", "--summary", "sub/x/s.json"), 0, "fibres on", H, outputs=("out.vtu", "sub"),
        checks=("mesh:out.vtu", "json:sub/x/s.json")),
    Row("carp-all-files", "fibers --format carp --summary: every file, together", ("fibers", "heart.vtu", "-o",
        "out.vtu", "--format", "carp", "--summary", "s.json"), 0, "fibres on", H,
        outputs=("out.vtu", "out.*", "s.json"), checks=("mesh:out.vtu", "mesh:out.pts", "json:s.json")),
    Row("carp-stale-tag-file", "an earlier openCARP set with an extra tag file at the same base", ("convert",
        "heart.vtu", "hc.pts"), 0, "hc.pts", H, (("carp", "hc"), ("text", "hc.old.surf", "1\nTr 0 1 2\n")),
        outputs=("hc.*",), checks=("mesh:hc.pts", "absent:hc.old.surf")),
    # ------------------------------------------------------------------ environment errors
    Row("input-unreadable", "an unreadable input mesh", ("info", "heart.vtu"), 2, "permission denied", H,
        (("chmod", "heart.vtu", 0),), mode="user"),
    Row("params-unreadable", "an unreadable --params file", ("fibers", "heart.vtu", "-o", "o.vtu", "--params",
        "p.toml"), 2, "cannot be read", H, (("text", "p.toml", "[lv]\n"), ("chmod", "p.toml", 0)), mode="user"),
    Row("labels-unreadable", "an unreadable --labels file", ("info", "heart.vtu", "--labels", "l.toml"), 2,
        "permission denied", H, (("text", "l.toml", "[labels]\nepi = 3\n"), ("chmod", "l.toml", 0)), mode="user"),
    Row("input-is-dir", "the input mesh is a folder", ("info", "d.vtu"), 2, "mesh d.vtu is a folder, not a file",
        setup=(("mkdir", "d.vtu"),)),
    Row("params-is-dir", "--params is a folder", ("fibers", "heart.vtu", "-o", "o.vtu", "--params", "d.toml"), 2,
        "is a directory, not a file", H, (("mkdir", "d.toml"),)),
    Row("ep-params-is-dir", "simulate --params is a folder", (*EIK, "-o", "a.vtu", "--params", "d.toml"), 2,
        "is a directory", F, (("mkdir", "d.toml"),)),
    Row("surface-is-dir", "--surface is a folder", ("info", "heart.vtu", "--surface", "s.vtp"), 2,
        "surface file s.vtp is a folder", H, (("mkdir", "s.vtp"),)),
    Row("input-fifo", "the input mesh is a named pipe (reading it would block forever)", ("info", "p.vtu"), 2,
        "mesh p.vtu is a pipe, not a file", setup=(("fifo", "p.vtu"),), max_seconds=10),
    Row("input-broken-link", "the input mesh is a link to itself", ("info", "loop.vtu"), 2,
        "a symbolic link to nothing", setup=(("symlink", "loop.vtu", "loop.vtu"),)),
    Row("input-not-utf8-missing", "a missing input whose name is not UTF-8", ("info", "{BADNAME}.vtu"), 2,
        "file not found"),
    Row("output-not-utf8", "an output name that is not UTF-8 (written; the name is printed with escapes)",
        ("convert", "heart.vtu", "{BADNAME}.vtu"), 0, ".vtu:", H, outputs=(BADNAME + ".vtu",),
        checks=("file:" + BADNAME + ".vtu",)),
    Row("input-not-utf8", "an input mesh whose name is not UTF-8", ("info", "{BADNAME}.vtu"), 2,
        "the file name is not valid UTF-8", setup=(("copy", "heart.vtu", BADNAME + ".vtu"),)),
    Row("input-missing", "the input mesh does not exist", ("info", "missing.vtu"), 2, "file not found"),
    Row("input-missing-unknown-ext", "a missing input with an unknown extension", ("info", "heart.xyz"), 2,
        "file not found"),
    Row("surface-missing", "--surface does not exist", ("info", "heart.vtu", "--surface", "no.vtp"), 2,
        "surface file no.vtp: file not found", H),
    Row("labels-file-missing", "--labels names a missing TOML file", ("info", "heart.vtu", "--labels", "no.toml"), 2,
        "label file no.toml: file not found", H),
    Row("landmarks-missing", "label --landmarks missing", ("label", "heart.vtu", "-o", "l.vtu", "--landmarks",
        "no.toml"), 2, "landmark file no.toml: file not found", H),
    Row("compare-b-missing", "compare with a missing reference", ("compare", "fibers.vtu", "no.vtu", "-o", "D"), 2,
        "reference B no.vtu: file not found", F),
    Row("bivme-missing", "import-bivme of a missing file", ("import-bivme", "no.txt", "-o", "h.vtu"), 2,
        "control-point file no.txt: file not found"),
    Row("generate-params-missing", "generate --params missing", ("generate", "--params", "no.toml", "-o", "g.vtu"),
        2, "does not exist"),
    Row("check-params-missing", "params --check of a missing file", ("params", "--check", "no.toml"), 2,
        "does not exist"),
    Row("read-eio", "the disk reports an I/O error while reading", ("info", "heart.vtu"), 2,
        "heart.vtu: Input/output error. Fix", H, fault="eio-read"),
    Row("read-eacces", "permission denied deep inside a reader", ("info", "heart.vtu"), 2, "permission denied", H,
        fault="eacces-read"),
    Row("read-eisdir", "a reader opens a folder", ("info", "heart.vtu"), 2, "is a folder, not a file", H,
        fault="eisdir-read"),
    Row("read-enoent", "a file vanishes while being read", ("info", "heart.vtu"), 2, "no such file or folder", H,
        fault="enoent-read"),
    Row("read-eexist", "a folder is in the way while writing", ("convert", "heart.vtu", "o.vtu"), 2,
        "o.vtu: cannot write the file: file exists", H, fault="eexist-write"),
    Row("name-too-long-inside", "ENAMETOOLONG deep inside", ("info", "heart.vtu"), 2, "file name too long", H,
        fault="enametoolong-read"),
    Row("out-of-memory", "MemoryError while computing fibres", ("fibers", "heart.vtu", "-o", "o.vtu"), 1,
        "out of memory: this mesh (4946 nodes, 16940 tets) needs roughly", H, fault="memory-fibers"),
    Row("out-of-memory-generate", "MemoryError while meshing", ("generate", "--size", "3", "-o", "g.vtu"), 1,
        "out of memory", fault="memory-generate"),
    Row("internal-error", "a bug (TypeError) inside a command", ("info", "heart.vtu"), 4,
        "internal error: TypeError", H, fault="bug-info"),
    Row("pipe-head-0", "stdout closed at once (`params --dump | head -0`)", ("params", "--dump"), 141, "",
        mode="pipe"),
    Row("pipe-head-1", "stdout closed after one line (`info heart.vtu | head -1`)", ("info", "heart.vtu"), (0, 141),
        "", H, mode="pipe-line"),
    Row("pipe-json", "stdout closed at once (`info --json | head -0`)", ("info", "heart.vtu", "--json"), (0, 141),
        "", H, mode="pipe"),
    # ------------------------------------------------------------------ signals and concurrency
    Row("sigterm-simulate", "SIGTERM during a monodomain run with snapshots and a summary", (*MS, "--t-end", "2000",
        "-o", "a.vtu", "--snapshots", "S", "--summary", "s.json", "--progress", "always"), 143, "terminated", F, EP,
        mode="sigterm"),
    Row("sigint-simulate", "Ctrl-C during a monodomain run with snapshots", (*MS, "--t-end", "2000", "-o", "a.vtu",
        "--snapshots", "S", "--progress", "always"), 130, "interrupted", F, EP, mode="sigint"),
    Row("concurrent-vtu", "two runs write the same .vtu at once", ("convert", "heart.vtu", "out.vtu", "-q"), 0, "",
        H, outputs=("out.vtu",), mode="concurrent", checks=("mesh:out.vtu",)),
    Row("concurrent-carp", "two runs write the same openCARP set at once", ("convert", "heart.vtu", "out.pts", "-q"),
        0, "", H, outputs=("out.*",), mode="concurrent", checks=("mesh:out.pts",)),
    # ------------------------------------------------------------------ malformed meshes and formats
    Row("empty-vtu", "an empty .vtu", ("info", "e.vtu"), 2, "e.vtu: not a readable VTK mesh",
        setup=(("text", "e.vtu", ""),)),
    Row("garbage-vtu", "random bytes named .vtu", ("info", "g.vtu"), 2, "g.vtu: not a readable VTK mesh",
        setup=(("junk", "g.vtu"),)),
    Row("truncated-vtu", "the first half of a .vtu", ("info", "t.vtu"), 2, "t.vtu: not a readable VTK mesh",
        setup=(("truncate", "heart.vtu", "t.vtu"),)),
    Row("damaged-vtu", "a .vtu whose fibre array holds a block of NUL bytes (a disk error)",
        EIK[:1] + ("d.vtu",) + EIK[2:] + ("-o", "a.vtu"), 2, "d.vtu: the file is damaged: the 'fiber' array holds a "
        "byte that is not base64", setup=(("damage", "fibers.vtu", "d.vtu", "fiber", b"\x00"),)),
    Row("input-is-cwd", "the input mesh is the working folder", ("fibers", ".", "-o", "out.vtu"), 2,
        "mesh . is a folder, not a file. Fix: give a file inside it (e.g. mesh.vtu)"),
    Row("input-is-root", "the input mesh is /", ("check", "/"), 2, "mesh / is a folder, not a file"),
    Row("truncated-vtk", "the first half of a legacy .vtk", ("info", "t.vtk"), 2, "the file is truncated",
        setup=(("convert", "t0.vtk"), ("truncate", "t0.vtk", "t.vtk"), ("remove", "t0.vtk"))),
    Row("garbage-msh", "random bytes named .msh", ("info", "g.msh"), 2, "g.msh: not a Gmsh mesh file",
        setup=(("junk", "g.msh"),)),
    Row("truncated-msh", "the first half of a .msh", ("info", "t.msh"), 2, "it is truncated",
        setup=(("convert", "t0.msh"), ("truncate", "t0.msh", "t.msh"), ("remove", "t0.msh"))),
    Row("text-vtk", "a .vtk holding prose", ("info", "p.vtk"), 2, "p.vtk: not a readable VTK mesh",
        setup=(("text", "p.vtk", "not a mesh\n"),)),
    Row("pts-without-elem", "openCARP .pts without .elem", ("info", "c.pts"), 2, "c.elem: file not found",
        setup=(("carp", "c"), ("remove", "c.elem"))),
    Row("elem-bad-index", "openCARP .elem with a node index past the end", ("info", "c.pts"), 2,
        "tetrahedra reference nodes outside",
        setup=(("carp", "c"), ("text", "c.elem", "1\nTt 0 1 2 999999 0\n"))),
    Row("pts-nan", "openCARP .pts with a NaN coordinate: check says unusable", ("check", "c.pts"), 1, "NaN",
        setup=(("carp", "c"), ("nan_pts", "c.pts"))),
    Row("surface-only-vtu", "a .vtu of triangles only (no tets)", ("info", "s.vtu"), 2, "no tetrahedra",
        setup=(("surface_vtu", "s.vtu"),)),
    Row("stl-as-mesh", "an .stl given as the volume mesh", ("info", "s.stl"), 2, "surface format",
        setup=(("text", "s.stl", "solid x\nendsolid x\n"),)),
    Row("unknown-input-ext", "an input with an unknown extension", ("info", "m.ply"), 2, "unknown mesh format",
        setup=(("text", "m.ply", "ply\n"),)),
    Row("label-unknown-type", "label an input of unknown type", ("label", "m.ply", "-o", "l.vtu"), 2,
        "unknown file type '.ply'", setup=(("text", "m.ply", "ply\n"),)),
    Row("fibers-no-tags", "fibres on a mesh without tags", ("fibers", "builtin:box", "-o", "o.vtu"), 2,
        "missing: lv_endo"),
    Row("fibers-shell", "fibres on the LV-only shell", ("fibers", "builtin:shell", "-o", "o.vtu"), 2,
        "missing: rv_endo"),
    Row("simulate-no-fibres", "simulate a mesh without a fibre array", (*EIK, "-o", "a.vtu"), 2, "no 'fiber' array",
        setup=(("copy", "heart.vtu", "fibers.vtu"),)),
    Row("compare-no-fibres", "compare a mesh without fibres", ("compare", "heart.vtu", "fibers.vtu", "-o", "D"), 2,
        "no point array 'fiber'", HF),
    # ------------------------------------------------------------------ malformed TOML
    Row("toml-binary", "a parameter file of random bytes", ("fibers", "heart.vtu", "-o", "o.vtu", "--params",
        "p.toml"), 2, "is not UTF-8 text", H, (("junk", "p.toml"),)),
    Row("toml-invalid", "invalid TOML", ("params", "--check", "p.toml"), 2, "is not valid TOML",
        setup=(("text", "p.toml", "[lv\nalpha = = 1\n"),)),
    Row("toml-unknown-section", "an unknown section", ("params", "--check", "p.toml"), 2,
        "unknown parameter section [nope]", setup=(("text", "p.toml", "[nope]\nx = 1\n"),)),
    Row("toml-unknown-key", "an unknown key", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "unknown EP parameter 'tau_inn'", setup=(("text", "p.toml", "[ionic]\ntau_inn = 1\n"),)),
    Row("toml-wrong-type", "a string where a number belongs", ("params", "--check", "p.toml"), 2,
        "has the wrong type", setup=(("text", "p.toml", "[lv]\nalpha_endo = 'sixty'\n"),)),
    Row("toml-1mb-value", "a 1 MB string value (the message is cut)", ("params", "--check", "p.toml"), 2,
        "has the wrong type", setup=(("text", "p.toml", "[lv]\nalpha_endo = '{LONG}'\n"),), checks=("short-err",)),
    Row("toml-out-of-range", "an angle of 500 degrees", ("params", "--check", "p.toml"), 2,
        "lv.alpha_endo = 500.0 is out of range", setup=(("text", "p.toml", "[lv]\nalpha_endo = 500\n"),)),
    Row("labels-toml-bad-target", "a label file mapping onto an unknown name", ("info", "heart.vtu", "--labels",
        "l.toml"), 2, "unknown target tag name(s) ['foo']", H, (("text", "l.toml", "[labels]\nfoo = 1\n"),)),
    Row("heart-params-unknown", "generate --params with an unknown key", ("generate", "--params", "h.toml", "-o",
        "g.vtu"), 2, "unknown heart parameter(s) 'nope'", setup=(("text", "h.toml", "[heart]\nnope = 1\n"),)),
    # ------------------------------------------------------------------ labels and tags
    Row("label-number-point-set", "lv_apex=8 where the file lists point set tag_8 (unnamed)", ("info",
        "unnamed.vtu", "--labels", "lv_apex=8"), 0, "lv_apex", ("unnamed.vtu",)),
    Row("label-two-targets", "one source tag mapped to two targets", ("info", "unnamed.vtu", "--labels",
        "lv_endo=1,rv_endo=1"), 2, "sends tag 1 to both lv_endo and rv_endo", ("unnamed.vtu",)),
    Row("label-two-targets-by-name", "one point set mapped to two targets", ("info", "unnamed.vtu", "--labels",
        "lv_apex=tag_8,rv_apex=tag_8"), 2, "to both lv_apex and rv_apex", ("unnamed.vtu",)),
    Row("label-name-and-number", "the same tag by name and by number onto two targets", ("info", "heart.vtu",
        "--labels", "lv_endo=1,rv_endo=lv_endo"), 2, "to both", H),
    Row("label-target-twice", "a target given twice", ("convert", "heart.vtu", "o.vtu", "--labels",
        "lv_endo=1,lv_endo=2"), 2, "gives 'lv_endo' twice", H),
    Row("label-missing-number", "a tag number that no face carries", ("info", "heart.vtu", "--labels",
        "lv_endo=99"), 2, "tag 99 is not in the mesh", H),
    Row("label-missing-name", "a tag name that is not in the file", ("info", "heart.vtu", "--labels", "epi=EPI"), 2,
        "tag 'EPI' is not in the mesh. Fix: use one of the non-empty tags", H),
    Row("label-empty-source", "mapping from a tag that is present but empty", ("info", "emptypv.vtu", "--labels",
        "pv=pv"), 2, "tag 'pv' is empty", setup=(("empty_tag", "emptypv.vtu", "pv"),)),
    Row("required-tag-empty", "fibres when a required tag is present but empty", ("fibers", "emptypv.vtu", "-o",
        "o.vtu"), 2, "present but empty: pv; the mesh has lv_endo #1, rv_endo #2, epi #3, mv #4, av #5, tv #6, "
        "lv_apex (point set", setup=(("empty_tag", "emptypv.vtu", "pv"),)),
    # ------------------------------------------------------------------ plausible geometry (silently wrong before)
    Row("tags-epi-lv-endo-swapped", "epi and lv_endo tag numbers swapped (fibres 37 deg off, exit 0 before)",
        ("fibers", "swapped.vtu", "-o", "o.vtu"), 2, "the faces tagged epi face the wrong way",
        setup=(("swap_tags", "swapped.vtu", "epi", "lv_endo"),)),
    Row("tags-epi-patch-as-lv-endo", "a 15 mm patch of the LV epicardium tagged lv_endo", ("fibers", "patch.vtu",
        "-o", "o.vtu"), 2, "tagged lv_endo face the other way", setup=(("epi_patch", "patch.vtu", "lv_endo"),)),
    Row("heart-in-metres-check", "a heart in metres (info said 0.000 mL, check ok before)", ("check", "m.vtu"), 0,
        "look like m (", setup=(("scale", "heart.vtu", "m.vtu", 1e-3),), files=H),
    Row("heart-in-metres-simulate", "simulate on fibres in metres (no node activated before)", ("simulate", "fm.vtu",
        "--stimulus-tag", "lv_apex", "--model", "eikonal", "-o", "a.vtu"), 1, "look like m. Conduction velocities",
        F, setup=(("scale", "fibers.vtu", "fm.vtu", 1e-3),)),
    Row("heart-mirrored-fibers", "a mirror image (x -> -x) of the heart (fibres not its mirror, no warning before)",
        ("fibers", "mirror.vtu", "-o", "o.vtu"), 0, "looks like a mirror image", outputs=("o.vtu",),
        setup=(("mirror", "mirror.vtu"),)),
    Row("label-unknown-target", "a label onto an unknown name", ("info", "heart.vtu", "--labels", "foo=1"), 2,
        "unknown target tag name(s)", H),
    Row("label-no-equals", "a label entry without '='", ("info", "heart.vtu", "--labels", "lv_endo"), 2,
        "has no '='", H),
    Row("label-empty-value", "an empty label value", ("info", "heart.vtu", "--labels", "lv_endo="), 2, "is empty", H),
    Row("label-1mb", "a 1 MB --labels value (the message is cut)", ("info", "heart.vtu", "--labels",
        "lv_endo={LONG}"), 2, "is not in the mesh", H, checks=("short-err",)),
    Row("stimulus-tag-missing", "simulate --stimulus-tag of a missing tag", (*EIK[:2], "--stimulus-tag", "nope",
        "--model", "eikonal", "-o", "a.vtu"), 2, "--stimulus-tag needs tags that are not there: missing: nope", F),
    Row("check-require-missing", "check --require a missing tag", ("check", "heart.vtu", "--require", "nope"), 1,
        "nope", H),
    Row("newline-tag-carp", "a tag name with a line break, written as openCARP", ("convert", "nl.pts", "out.pts"), 2,
        "cannot be part of an openCARP file name", setup=(("newline_tag", "nl"),)),
    Row("newline-tag-msh", "a tag name with a line break, written as Gmsh", ("convert", "nl.pts", "out.msh"), 2,
        "cannot be a Gmsh physical name", setup=(("newline_tag", "nl"),)),
    Row("label-builtin", "label a built-in mesh (accepted; the box has no cavities)", ("label", "builtin:box",
        "-o", "l.vtu"), 2, "endocardial component"),
    Row("builtin-unknown", "an unknown built-in", ("info", "builtin:nope"), 2, "unknown built-in mesh"),
    Row("label-builtin-unknown", "label an unknown built-in", ("label", "builtin:nope", "-o", "l.vtu"), 2,
        "unknown built-in mesh"),
    Row("builtin-with-surface", "--surface with a built-in", ("info", "builtin:box", "--surface", "heart.vtu"), 2,
        "--surface applies to mesh files", H),
    # ------------------------------------------------------------------ bad numbers
    Row("rvot-w-negative", "regions --rvot-w -5", ("regions", "heart.vtu", "-o", "r.vtu", "--rvot-w=-5"), 2,
        "--rvot-w -5.0 is out of range. Fix: give a number in (0, 1]", H),
    Row("rvot-w-nan", "regions --rvot-w nan", ("regions", "heart.vtu", "-o", "r.vtu", "--rvot-w", "nan"), 2,
        "--rvot-w nan is out of range", H),
    Row("rvot-w-big", "regions --rvot-w 1.5", ("regions", "heart.vtu", "-o", "r.vtu", "--rvot-w", "1.5"), 2,
        "out of range", H),
    Row("rvot-w-inf", "regions --rvot-w inf", ("regions", "heart.vtu", "-o", "r.vtu", "--rvot-w", "inf"), 2,
        "out of range", H),
    Row("size-zero", "generate --size 0", ("generate", "--size", "0", "-o", "g.vtu"), 2, "[0.2, 20.0]"),
    Row("size-nan", "generate --size nan", ("generate", "--size", "nan", "-o", "g.vtu"), 2, "not a finite number"),
    Row("size-inf", "generate --size inf", ("generate", "--size", "inf", "-o", "g.vtu"), 2, "size"),
    Row("size-tiny", "generate --size 0.01 (billions of tets)", ("generate", "--size", "0.01", "-o", "g.vtu"), 2,
        "[0.2, 20.0]"),
    Row("size-text", "generate --size abc", ("generate", "--size", "abc", "-o", "g.vtu"), 2, "invalid float value"),
    Row("demo-size-zero", "demo --size 0", ("demo", "-o", "D", "--size", "0"), 2, "[0.2, 20]"),
    Row("bivme-size-zero", "import-bivme --size 0", ("import-bivme", "fit.txt", "--size", "0", "-o", "h.vtu"), 2,
        "--size 0.0 is out of range", setup=(("text", "fit.txt", "1 2 3\n"),)),
    Row("bivme-threads-zero", "import-bivme --threads 0", ("import-bivme", "fit.txt", "--threads", "0", "-o",
        "h.vtu"), 2, "--threads 0 is out of range", setup=(("text", "fit.txt", "1 2 3\n"),)),
    Row("label-size-negative", "label --size -1", ("label", "heart.vtu", "-o", "l.vtu", "--size=-1"), 2,
        "--size -1.0 is out of range", H),
    Row("label-threads-zero", "label --threads 0", ("label", "heart.vtu", "-o", "l.vtu", "--threads", "0"), 2,
        "--threads 0 is out of range", H),
    Row("compare-k-zero", "compare -k 0", ("compare", "fibers.vtu", "fibers.vtu", "-o", "D", "-k", "0"), 2,
        "-k 0 is out of range", F),
    Row("compare-max-distance-nan", "compare --max-distance nan", ("compare", "fibers.vtu", "fibers.vtu", "-o", "D",
        "--max-distance", "nan"), 2, "must be a positive number of mm", F),
    Row("compare-max-distance-negative", "compare --max-distance -1", ("compare", "fibers.vtu", "fibers.vtu", "-o",
        "D", "--max-distance=-1"), 2, "must be a positive number", F),
    Row("compare-max-distance-text", "compare --max-distance far", ("compare", "fibers.vtu", "fibers.vtu", "-o", "D",
        "--max-distance", "far"), 2, "expected a number (mm), 'auto' or 'none'", F),
    Row("dt-tiny", "simulate --dt 1e-300 (would never end)", (*MS, "-o", "a.vtu", "--dt", "1e-300"), 2,
        "dt = 1e-300 ms is outside the physically meaningful range [0.0001, 10] ms", F, EP, max_seconds=10),
    Row("dt-ionic", "simulate --dt 5 (unstable ionic step)", (*MS, "-o", "a.vtu", "--dt", "5"), 2,
        "too long for the ionic step", F, EP),
    Row("dt-nan", "simulate --dt nan", (*MS, "-o", "a.vtu", "--dt", "nan"), 2, "dt = nan must be a positive", F, EP),
    Row("cv-huge", "simulate --cv 1e6", (*EIK, "-o", "a.vtu", "--cv", "1e6"), 2,
        "cv = 1e+06 m/s is outside the physically meaningful range [0.001, 10] m/s", F),
    Row("cv-tiny", "simulate --cv 1e-300", (*EIK, "-o", "a.vtu", "--cv", "1e-300"), 2,
        "cv = 1e-300 m/s is outside", F),
    Row("cv-negative", "simulate --cv -1", (*EIK, "-o", "a.vtu", "--cv=-1"), 2, "cv = -1.0 must be a positive", F),
    Row("t-end-negative", "simulate --t-end -1", (*MS, "-o", "a.vtu", "--t-end=-1"), 2, "t_end = -1.0 must be", F, EP),
    Row("t-end-huge", "simulate --t-end 1e9", (*MS, "-o", "a.vtu", "--t-end", "1e9"), 2, "t_end = 1e+09 ms is outside",
        F, EP),
    Row("t-max-zero", "simulate --t-max 0", (*MS, "-o", "a.vtu", "--t-max", "0"), 2, "t_max = 0.0 must be", F, EP),
    Row("anisotropy-zero", "simulate --anisotropy 0", (*EIK, "-o", "a.vtu", "--anisotropy", "0"), 2,
        "anisotropy = 0.0 must be a positive", F),
    Row("anisotropy-huge", "simulate --anisotropy 1e9", (*EIK, "-o", "a.vtu", "--anisotropy", "1e9"), 2,
        "anisotropy = 1e+09 is outside", F),
    Row("ep-v-l-tiny", "[eikonal] v_l = 1e-300", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "v_l = 1e-300 m/s is outside the physically meaningful range",
        setup=_ep("p.toml", "[eikonal]\nv_l = 1e-300\n")),
    Row("ep-v-l-huge", "[eikonal] v_l = 1e6", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "v_l = 1e+06 m/s is outside", setup=_ep("p.toml", "[eikonal]\nv_l = 1e6\n")),
    Row("ep-d-l-tiny", "[tissue] D_l = 1e-300", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "D_l = 1e-300 mm^2/ms is outside", setup=_ep("p.toml", "[tissue]\nD_l = 1e-300\n")),
    Row("ep-dt-tiny", "[time] dt = 1e-300", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "dt = 1e-300 ms is outside", setup=_ep("p.toml", "[time]\ndt = 1e-300\n")),
    Row("ep-tau-zero", "[ionic] tau_in = 0", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "tau_in = 0.0 must be a positive number", setup=_ep("p.toml", "[ionic]\ntau_in = 0\n")),
    Row("ep-tau-huge", "[ionic] tau_out = 1e30", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "tau_out = 1e+30 ms is outside", setup=_ep("p.toml", "[ionic]\ntau_out = 1e30\n")),
    Row("ep-threshold", "[time] threshold = 2", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "threshold = 2.0 is out of range", setup=_ep("p.toml", "[time]\nthreshold = 2\n")),
    Row("ep-radius-negative", "[stimulus] stim_radius = -1", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "stim_radius = -1.0 must be", setup=_ep("p.toml", "[stimulus]\nstim_radius = -1\n")),
    Row("ep-amplitude-huge", "[stimulus] stim_amplitude = 1e12", ("params", "--check", "p.toml", "--method", "ep"),
        2, "stim_amplitude = 1e+12 1/ms is outside", setup=_ep("p.toml", "[stimulus]\nstim_amplitude = 1e12\n")),
    Row("ep-nan", "[conduction] cv = nan", ("params", "--check", "p.toml", "--method", "ep"), 2,
        "cv = nan must be a positive number", setup=_ep("p.toml", "[conduction]\ncv = nan\n")),
    Row("ep-derived-out", "cv and tau_in whose derived D_l is absurd", ("params", "--check", "p.toml", "--method",
        "ep"), 2, "(derived from cv and tau_in)",
        setup=_ep("p.toml", "[conduction]\ncv = 10\n[ionic]\ntau_in = 100\n")),
    Row("ep-v-l-in-simulate", "simulate --params with v_l = 1e-300", (*EIK, "-o", "a.vtu", "--params", "p.toml"), 2,
        "v_l = 1e-300 m/s is outside", F, _ep("p.toml", "[eikonal]\nv_l = 1e-300\n")),
    Row("stimulus-far", "a stimulus point 1e9 mm away", (*EIK[:2], "--stimulus", "1e9,0,0", "--model", "eikonal",
        "-o", "a.vtu"), 2, "from the myocardium", F),
    Row("stimulus-nan", "a stimulus point with NaN", (*EIK[:2], "--stimulus", "nan,0,0", "--model", "eikonal", "-o",
        "a.vtu"), 2, "three finite coordinates", F),
    Row("stimulus-two-numbers", "a stimulus point with two coordinates", (*EIK[:2], "--stimulus", "1,2", "--model",
        "eikonal", "-o", "a.vtu"), 2, "stimulus", F),
    Row("stimulus-1mb", "a 1 MB --stimulus value (the message is cut)", (*EIK[:2], "--stimulus", "{LONG}", "--model",
        "eikonal", "-o", "a.vtu"), 2, "stimulus", F, checks=("short-err",)),
    Row("stimulus-none", "simulate without a stimulus", ("simulate", "fibers.vtu", "-o", "a.vtu"), 2,
        "no stimulus given", F),
    Row("ep-ratio-and-anisotropy", "--anisotropy while the file sets ratio", (*EIK, "-o", "a.vtu", "--params",
        "p.toml", "--anisotropy", "2"), 2, "overrides --anisotropy", F, _ep("p.toml", "[tissue]\nratio = 3\n")),
    # ------------------------------------------------------------------ usage
    Row("no-command", "no command", (), 2, "usage: otrbm"),
    Row("unknown-command", "an unknown command", ("frobnicate",), 2, "invalid choice: 'frobnicate'"),
    Row("fibers-no-output", "fibers without -o", ("fibers", "heart.vtu"), 2, "the following arguments are required",
        H),
    Row("params-no-action", "params without --dump or --check", ("params",), 2, "one of the arguments"),
    Row("check-o-without-fix", "check -o without --fix", ("check", "heart.vtu", "-o", "c.vtu"), 2,
        "-o is only written with --fix", H),
    Row("check-fix-without-o", "check --fix without -o", ("check", "heart.vtu", "--fix"), 2,
        "--fix needs -o OUTPUT", H),
    Row("generate-print-and-o", "generate --print-params -o", ("generate", "--print-params", "-o", "g.vtu"), 2,
        "writes no mesh"),
    Row("generate-no-output", "generate without -o", ("generate",), 2, "no output file"),
    Row("bad-progress", "an unknown --progress", ("info", "heart.vtu", "--progress", "maybe"), 2, "invalid choice",
        H),
    # ------------------------------------------------------------------ what works must still work
    Row("simulate-unreached", "a monodomain run too short to reach every node (exit 3, output written)", (*MS,
        "--t-end", "1", "-o", "a.vtu", "--summary", "s.json"), 3, "were not activated", F, EP,
        outputs=("a.vtu", "s.json"), checks=("mesh:a.vtu", "json:s.json")),
    Row("simulate-snapshots", "a short monodomain run with snapshots (all published together)", (*MS, "--t-end", "3",
        "-o", "a.vtu", "--snapshots", "S", "--every", "1"), (0, 3), "monodomain", F, EP,
        outputs=("a.vtu", "S"), checks=("mesh:a.vtu", "file:S/u.pvd", "mesh:S/u_00000.vtu")),
    Row("eikonal-summary", "an eikonal run with a summary", (*EIK, "-o", "a.vtu", "--summary", "s.json"), 0,
        "eikonal", F, outputs=("a.vtu", "s.json"), checks=("mesh:a.vtu", "json:s.json")),
    Row("regions-outputs", "regions with table and summary", ("regions", "heart.vtu", "-o", "r.vtu", "--summary",
        "r.json"), 0, "32 segments", H, outputs=("r.vtu", "r.segments.csv", "r.json"),
        checks=("mesh:r.vtu", "json:r.json")),
    Row("info-nan-json", "info --json of a mesh with NaN coordinates (valid JSON, no warning)", ("info", "c.pts",
        "--json"), 0, "nodes", setup=(("carp", "c"), ("nan_pts", "c.pts")), checks=("stdout-json",)),
]


#: every command that writes a mesh: (name, argv before the output, argv after it, shared files, setup)
MESH_WRITERS = [
    ("fibers", ("fibers", "heart.vtu", "-o"), (), H, ()),
    ("convert", ("convert", "heart.vtu"), (), H, ()),
    ("simulate", (*EIK, "-o"), (), F, ()),
    ("generate", ("generate", "--size", "3", "-o"), (), (), ()),
    ("import-bivme", ("import-bivme", "fit.txt", "-o"), (), (), (("text", "fit.txt", "1 2 3\n"),)),
    ("check-fix", ("check", "heart.vtu", "--fix", "-o"), (), H, ()),
    ("label", ("label", "heart.vtu", "-o"), (), H, ()),
    ("label-builtin", ("label", "builtin:heart", "-o"), (), (), ()),
    ("regions", ("regions", "heart.vtu", "-o"), (), H, ()),
]
#: every command that writes a folder: (name, argv before the folder, argv after it, shared files, setup)
FOLDER_WRITERS = [
    ("demo", ("demo", "-o"), (), (), ()),
    ("compare", ("compare", "fibers.vtu", "fibers.vtu", "-o"), (), F, ()),
    ("snapshots", (*MS, "-o", "a.vtu", "--snapshots"), (), F, EP),
]


def _every_command_rows() -> list[Row]:
    """The same output hazards for every command: all are refused before any work (within seconds)."""
    rows = []
    for name, pre, post, files, setup in MESH_WRITERS:
        rows += [
            Row(f"every-o-dir-{name}", f"{name}: the output is an existing folder", (*pre, "DIR", *post), 2,
                "is a folder, not a file", files, (*setup, ("mkdir", "DIR")), max_seconds=5),
            Row(f"every-o-ext-{name}", f"{name}: the output has an unknown extension", (*pre, "out.xyz", *post), 2,
                "unknown mesh format '.xyz'", files, setup, max_seconds=5),
            Row(f"every-o-dev-{name}", f"{name}: the output is a device", (*pre, "/dev/full", *post), 2,
                "/dev/full is a device", files, setup, max_seconds=5, checks=("dev-clean",)),
            Row(f"every-o-ro-{name}", f"{name}: the output folder is read-only", (*pre, "ro/out.vtu", *post), 2,
                "is not writable", files, (*setup, ("mkdir", "ro"), ("chmod", "ro", 0o555)), mode="user",
                max_seconds=20),
        ]
        if files:
            rows.append(Row(f"every-o-input-{name}", f"{name}: the output is the input", (*pre, files[0], *post), 2,
                            "is also an input", files, setup, max_seconds=5))
    for name, pre, post, files, setup in FOLDER_WRITERS:
        rows += [
            Row(f"every-folder-file-{name}", f"{name}: the output folder is an existing file", (*pre, "f.txt", *post),
                2, "f.txt: exists and is a file, not a folder", files, (*setup, ("text", "f.txt", "x")),
                max_seconds=5),
            Row(f"every-folder-dev-{name}", f"{name}: the output folder is a device", (*pre, "/dev/null", *post), 2,
                "/dev/null is a device", files, setup, max_seconds=5, checks=("dev-clean",)),
            Row(f"every-folder-ro-{name}", f"{name}: the output folder cannot be created", (*pre, "ro/D", *post), 2,
                "cannot be created", files, (*setup, ("mkdir", "ro"), ("chmod", "ro", 0o555)), mode="user",
                max_seconds=20),
        ]
    return rows


ROWS += _every_command_rows()


# ----------------------------------------------------------------------------------------- README
def _cell(text: str) -> str:
    text = text.replace(LONG, "<1 MB>").replace(LONGNAME, "<300 chars>").replace(BADNAME, "<byte 0xff>")
    return text.replace("|", "\\|").replace("\n", " ")


def _command(row: Row) -> str:
    args = ["otrbm", *row.argv]
    shown = " ".join(a if a and " " not in a else repr(a) for a in args)
    shown = shown.replace("{LONGNAME}", "<300 chars>").replace("{LONG}", "<1 MB>").replace("{BADNAME}", "<byte 0xff>")
    return "`" + _cell(shown) + "`"


def readme_text(rows: list[Row] | None = None) -> str:
    """``README.md`` of the catalogue, generated from :data:`ROWS`."""
    rows = ROWS if rows is None else rows
    lines = [
        "# Hostile inputs",
        "",
        "Generated from `catalogue.py` by `python tests/hostile/catalogue.py`; `test_catalogue.py` runs every row",
        "and checks that the README is up to date. Each row runs in its own empty working directory holding only",
        "the files it names; it passes when the exit code and the message are the expected ones, stderr holds no",
        "Python traceback or warning, no temporary file is left, no input changed, and nothing but the listed",
        "outputs appears.",
        "",
        "How a row is run: " + "; ".join(f"`{k}` {v}" for k, v in MODES.items()) + ".",
        "",
        f"{len(rows)} rows: {sum(1 for r in rows if set(r.codes) - {0, 3})} clear errors, "
        f"{sum(1 for r in rows if set(r.codes) <= {0, 3})} runs that must succeed (or exit 3) with exactly "
        "their outputs.",
        "",
        "| id | input | command | exit | message | mode |",
        "|----|-------|---------|------|---------|------|",
    ]
    for r in rows:
        code = "/".join(str(c) for c in r.codes)
        extra = f" ({r.fault})" if r.fault else ""
        lines.append(f"| {r.id} | {_cell(r.input)} | {_command(r)} | {code} | {_cell(r.message) or '-'} | "
                     f"{r.mode}{extra} |")
    return "\n".join(lines) + "\n"


README = Path(__file__).with_name("README.md")

if __name__ == "__main__":
    README.write_text(readme_text(), encoding="utf-8")
    print(f"wrote {README} ({len(ROWS)} rows)")
