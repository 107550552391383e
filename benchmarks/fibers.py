"""Benchmark: the whole OT-RBM (all Laplace solves + gradients + rules) on real and large meshes.

Cases (meshes are built once and cached in ``benchmarks/.cache``; building is not timed here; delete the
cache after a change to the meshers: they number the nodes for memory locality, and a mesh cached by an
older otrbm keeps gmsh's numbering, which runs slower):

* ``patient-1.0mm``, ``patient-0.7mm``: the real biv-me patient (frame 0) tetrahedralised at 1.0 / 0.7 mm
  (``patient-0.7mm`` only with ``--cases``: building it is a long gmsh run);
* ``heart-80k``: the built-in biventricle at 0.95 mm: 81 k nodes / 384 k tets, the paper's size;
* ``heart-1.0mm``: the built-in biventricle at 1.0 mm (71 k nodes);
* ``heart-1M``: the built-in biventricle at 0.8 mm, refined once uniformly (~1 M nodes).

Each case runs in its own process so its peak memory (max RSS, MB) is its own; ``first_call_s``
includes one-off lazy imports. Below 300 k nodes three more (warm) calls follow: ``total_s`` is
their median and ``warm_runs_s`` lists them (the machine's run-to-run noise is about ±10 %); above,
``total_s`` is the first call. Each case also times, in the same process, one AMG-CG Laplace solve on
the same mesh (Φ's Dirichlet problem; assembly, set-up and solve, tol 1e-8, median of 3):
``ratio_to_one_laplace`` = ``total_s`` / that (issue 15's target ≤ 2.2). Below 300 k nodes the CLI
is timed end to end (``otrbm fibers IN -o OUT -q``, process start to exit, median of 3 after an untimed
run that writes the bytecode cache) with the
input and output ``.vtu`` in each encoding (``OTRBM_VTU_COMPRESSION``): ``cli_s`` and
``cli_ratio`` = ``cli_s`` / ``total_s`` (target ≤ 1.3); and ``otrbm --help`` (median of 5). Where the
rest of the command's time goes (``cli.parts``): a bare interpreter's start (``python -c pass``), the
imports the command makes per encoding (:data:`CLI_IMPORTS`, plus :data:`VTK_IMPORTS` for files not in the default
layout; in a fresh interpreter, less its start), and, in this
process (warm), reading the input, the mesh checks (the element checks before the method, and the others,
which the command runs on a second thread beside it) and writing the output in each encoding (median of 3).
The markdown's ``import bound`` = (``total_s`` + start + imports) / ``total_s``: the CLI ratio with reading,
checking and writing free; ``rest`` = what is left of the CLI's time (the method's first-call costs,
``first_call_s`` − ``total_s``; making the output mesh; the interpreter's exit).
Writes ``benchmarks/results/fibers.json`` and ``.md``. Targets (2 cores): ≤ 3 s at 80 k nodes,
≤ 90 s and ≤ 4 GB at 1 M.

    python benchmarks/fibers.py [--cases heart-1.0mm,patient-1.0mm]
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CACHE = HERE / ".cache"
RESULTS = HERE / "results"
DATA = HERE.parents[1] / "shared" / "data" / "biv-me"
CASES = ["heart-80k", "heart-1.0mm", "patient-1.0mm", "patient-0.7mm", "heart-1M"]
#: the cases run without --cases (patient-0.7mm only on request: building it is a long gmsh run of its own)
DEFAULT_CASES = ["heart-80k", "heart-1.0mm", "patient-1.0mm", "heart-1M"]


def build(case: str):
    from otrbm.mesh.refine import refine_uniform
    from otrbm.meshing.heart import generate_heart

    if case.startswith("patient-"):
        from otrbm.meshing.bivme import import_bivme

        size = float(case.split("-")[1].rstrip("m"))
        return import_bivme(DATA / "fits" / "patient1_model_frame_000.txt", size=size)
    if case == "heart-80k":
        return generate_heart(size=0.95)
    if case == "heart-1.0mm":
        return generate_heart(size=1.0)
    if case == "heart-1M":
        from otrbm.meshing.landmarks import add_apices

        m = refine_uniform(generate_heart(size=0.8))
        return add_apices(m)
    raise SystemExit(f"unknown case {case}")


def mesh_for(case: str):
    from otrbm.io import read_mesh, write_mesh

    path = CACHE / f"{case}.vtu"
    if not path.exists():
        CACHE.mkdir(exist_ok=True)
        t = time.perf_counter()
        write_mesh(build(case), path)
        print(f"built {case} in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    return read_mesh(path)


def run_case(case: str, threads: int = 2) -> dict:
    import numpy as np

    from otrbm.rules import FiberParams, compute_fibers
    from otrbm.rules.params import SolverParams

    mesh = mesh_for(case)
    params = FiberParams(solver=SolverParams(threads=threads))
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t = time.perf_counter()
    r = compute_fibers(mesh, params)
    first = time.perf_counter() - t  # includes one-off lazy imports (pyamg, csgraph)
    warm = []
    if mesh.n_points < 300_000:  # warm calls: the steady-state cost
        for _ in range(3):
            t = time.perf_counter()
            r = compute_fibers(mesh, params)
            warm.append(time.perf_counter() - t)
    total = float(np.median(warm)) if warm else first
    unit = float(np.abs(np.linalg.norm(r.fiber, axis=1) - 1).max())
    one = one_laplace_s(mesh)
    return {
        "case": case, "threads": threads, "nodes": mesh.n_points, "tets": mesh.n_tets, "total_s": total,
        "first_call_s": first,
        "one_laplace_s": one, "ratio_to_one_laplace": total / one,
        "warm_runs_s": warm,
        "phases_s": {k: v for k, v in r.timings.items() if k != "total"},
        "solves": r.solves, "repaired": r.repaired,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rss_after_reading_mesh_mb": rss_before,
        "max_unit_error": unit, "finite": bool(np.isfinite(r.fiber).all()),
    }


def one_laplace_s(mesh, repeats: int = 3) -> float:
    """Median wall time of one AMG-CG Laplace solve (Φ's Dirichlet sets) from assembly to solution."""
    import numpy as np

    from otrbm.fields.laplace import LaplaceOperator

    dirichlet = [(mesh.nodes("epi"), 0.0), (mesh.nodes("lv_endo"), -2.0), (mesh.nodes("rv_endo"), 1.0)]
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        LaplaceOperator(mesh.points, mesh.tets, solver="amg", tol=1e-8).solve(dirichlet)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def _user_env(**extra: str) -> dict:
    """The environment of the timed commands: this one, but with Python's bytecode cache on (a sandbox's
    ``PYTHONDONTWRITEBYTECODE=1`` recompiles otrbm's modules in every process: 0.1-0.3 s; a user's install
    caches them)."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return {**env, **extra}


#: what ``otrbm fibers`` imports (checked: the top-level packages it loads are numpy, scipy, pyamg; and numba with
#: its compiled sweep from ``COMPILED_SWEEP_MIN`` nodes on, :mod:`otrbm.fields.solvers`); with files in the default
#: ``.vtu`` layout no VTK (:mod:`otrbm.io.vtu_binary`), with compressed ones also :data:`VTK_IMPORTS`
CLI_IMPORTS = ("otrbm.cli.main", "otrbm.cli.cmd_fibers", "otrbm.io.vtk", "otrbm.mesh.checks", "otrbm.rules.methods",
               "otrbm.rules.ot_rbm", "otrbm.fields.solvers", "pyamg", "scipy.sparse.csgraph")
VTK_IMPORTS = ("vtkmodules.vtkIOXML", "vtkmodules.vtkCommonDataModel", "vtkmodules.util.numpy_support")


def _median_wall(cmd: list[str], repeats: int, env: dict) -> float:
    import statistics

    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        runs.append(time.perf_counter() - t)
    return statistics.median(runs)


def _median_call(fn, repeats: int) -> float:
    import statistics

    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t)
    return statistics.median(runs)


def cli_parts(mesh, inputs: dict, repeats: int = 3) -> dict:
    """Seconds of the command's steps other than the method (see the module docstring): ``{"start_s",
    "<encoding>": {"imports_s", "read_s", "check_s", "check_beside_s", "write_s"}}`` (``check_s``: the element
    checks, before the method; ``check_beside_s``: the other checks, which the command runs beside the method)."""
    import tempfile
    from functools import partial

    from otrbm.fields.solvers import COMPILED_SWEEP_MIN
    from otrbm.io import read_mesh, write_mesh
    from otrbm.mesh.checks import check_elements, check_rest
    from otrbm.rules.methods import METHODS

    modules = CLI_IMPORTS + (("otrbm.fields.relax_kernel",) if mesh.n_points >= COMPILED_SWEEP_MIN else ())
    env = _user_env()
    start = _median_wall([sys.executable, "-c", "pass"], 5, env)
    imports = {enc: _median_wall([sys.executable, "-c", "import " + ", ".join(modules + (VTK_IMPORTS if enc != "none"
                                                                                        else ()))], repeats, env)
               - start for enc in inputs}
    method = METHODS["otrbm"]
    params = method.load(None)
    out = method.compute(mesh, params).to_mesh(mesh)
    required = method.required_tags(params, mesh)
    parts = {"start_s": start, "modules": list(modules), "vtk_modules": list(VTK_IMPORTS)}
    volume = check_elements(mesh)[2]
    with tempfile.TemporaryDirectory() as tmp:
        for enc, src in inputs.items():
            parts[enc] = {"imports_s": imports[enc], "read_s": _median_call(partial(read_mesh, src), repeats),
                          "check_s": _median_call(partial(check_elements, mesh), repeats),
                          "check_beside_s": _median_call(partial(check_rest, mesh, required, volume), repeats),
                          "write_s": _median_call(partial(write_mesh, out, Path(tmp) / "out.vtu", compression=enc),
                                                  repeats)}
    return parts


def cli_times(case: str, encodings=("none", "lz4"), repeats: int = 3) -> dict:
    """``otrbm fibers`` end to end per ``.vtu`` encoding (input written in it; median wall of ``repeats``)."""
    import statistics
    import tempfile

    from otrbm.io import read_mesh, write_mesh

    exe = Path(sys.executable).with_name("otrbm")
    mesh = read_mesh(CACHE / f"{case}.vtu")
    out, inputs = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for enc in encodings:
            src = inputs[enc] = Path(tmp) / f"in-{enc}.vtu"
            write_mesh(mesh, src, compression=enc)
            env = _user_env(OTRBM_VTU_COMPRESSION=enc)
            subprocess.run([str(exe), "fibers", str(src), "-o", str(Path(tmp) / "out.vtu"), "-q"], check=True,
                           env=env)  # untimed: writes otrbm's bytecode cache, as a user's first run does
            runs = []
            for _ in range(repeats):
                t = time.perf_counter()
                subprocess.run([str(exe), "fibers", str(src), "-o", str(Path(tmp) / "out.vtu"), "-q"], check=True,
                               env=env)
                runs.append(time.perf_counter() - t)
            out[enc] = {"median_s": statistics.median(runs), "runs_s": runs, "input_mb": src.stat().st_size / 1e6}
        helps = []
        for _ in range(5):
            t = time.perf_counter()
            subprocess.run([str(exe), "--help"], check=True, capture_output=True, env=_user_env())
            helps.append(time.perf_counter() - t)
        parts = cli_parts(mesh, inputs)
    return {"encodings": out, "help_s": statistics.median(helps), "parts": parts}


def _parts_row(c: dict) -> str:
    """One row of the table of the command's steps (values per encoding joined by " / ")."""
    p, enc = c["cli"]["parts"], c["cli"]["encodings"]

    def per_encoding(value) -> str:
        return " / ".join(f"{value(e):.2f}" for e in enc)

    def fixed(e: str) -> float:
        return c["total_s"] + p["start_s"] + p[e]["imports_s"]

    imports, read, check, write = (per_encoding(lambda e, k=k: p[e][k])
                                   for k in ("imports_s", "read_s", "check_s", "write_s"))
    rest = per_encoding(lambda e: enc[e]["median_s"] - fixed(e) - p[e]["read_s"] - p[e]["check_s"] - p[e]["write_s"])
    beside = f"{p[next(iter(enc))].get('check_beside_s', float('nan')):.2f}"
    return (f"| {c['case']} | {per_encoding(lambda e: enc[e]['median_s'])} | {c['total_s']:.2f} | "
            f"{p['start_s']:.2f} | {imports} | {read} | {check} | {beside} | {write} | {rest} | "
            f"{per_encoding(lambda e: fixed(e) / c['total_s'])} |")


def markdown(report: dict) -> str:
    """The results as a markdown table."""
    rows = ["# OT-RBM speed (benchmarks/fibers.py)", "", f"{report['date']}; load average at start "
            f"{report.get('load_average')}; 2 cores. Ratios are of times measured in the same run.", "",
            "| case | nodes | OT-RBM s | one Laplace s | ratio (target ≤ 2.2) | CLI s (none / lz4) | "
            "CLI ratio (target ≤ 1.3) | --help s | peak MB |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in report["cases"]:
        if "total_s" not in c:
            rows.append(f"| {c['case']} | {c.get('skipped') or 'failed'} |||||||| ")
            continue
        cli = c.get("cli", {}).get("encodings", {})
        cli_s = " / ".join(f"{cli[e]['median_s']:.2f}" for e in cli) or "-"
        ratio = " / ".join(f"{cli[e]['median_s'] / c['total_s']:.2f}" for e in cli) or "-"
        help_s = f"{c['cli']['help_s']:.2f}" if "cli" in c else "-"
        rows.append(f"| {c['case']} | {c['nodes']} | {c['total_s']:.2f} | {c['one_laplace_s']:.2f} | "
                    f"{c['ratio_to_one_laplace']:.2f} | {cli_s} | {ratio} | {help_s} | {c['peak_rss_mb']:.0f} |")
    parted = [c for c in report["cases"] if "parts" in c.get("cli", {})]
    if parted:
        rows += ["", "Where the command's time goes (s; start and imports in fresh interpreters, read / check / write "
                 "warm in the benchmark's process, per encoding none / lz4 (imports: with lz4 also VTK); `check`: the "
                 "element checks, before the method; `beside`: the other checks, run on a second thread while the "
                 "method runs, so not in `rest`; `import bound`: the CLI ratio if reading, checking and writing were "
                 "free):", "",
                 "| case | CLI s | OT-RBM s | start | imports | read | check | beside | write | rest | import bound |",
                 "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    rows += [_parts_row(c) for c in parted]
    return "\n".join(rows) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=2, help="solver.threads (1: serial; results go to "
                    "fibers-threads1.json / .md)")
    ap.add_argument("--no-cli", action="store_true", help="skip the command-line timings")
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(args.case, args.threads)))
        return
    out = []
    load = list(__import__("os").getloadavg())
    for case in args.cases.split(","):
        if case.startswith("patient-") and not DATA.exists():
            out.append({"case": case, "skipped": f"no data at {DATA}"})
            continue
        mesh_for(case)  # build outside the timed process
        proc = subprocess.run([sys.executable, __file__, "--case", case, "--threads", str(args.threads)],
                              capture_output=True, text=True)
        if proc.returncode:
            out.append({"case": case, "error": proc.stderr[-3000:]})
        else:
            out.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            if out[-1]["nodes"] < 300_000 and not args.no_cli:
                out[-1]["cli"] = cli_times(case)
        print(json.dumps(out[-1])[:400], file=sys.stderr)
    report = {
        "benchmark": "fibers (OT-RBM, all phases)",
        "machine": {"python": platform.python_version(), "cpu_count": __import__("os").cpu_count()},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"), "load_average": load, "cases": out,
    }
    RESULTS.mkdir(exist_ok=True)
    stem = "fibers" if args.threads == 2 else f"fibers-threads{args.threads}"
    (RESULTS / f"{stem}.json").write_text(json.dumps(report, indent=2))
    (RESULTS / f"{stem}.md").write_text(markdown(report))
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
